//! Fully connected layers at inference batch sizes (a few rows): `y = x W + b` on the host,
//! streaming `W` (`[in, out]`, row-major) once for all rows. At batch 1 to 8 these layers are
//! memory-bound (PF-Net's `fc1_1` is 256 MB of weights for 67 M multiply-adds per sample) and a
//! general GEMM with M ≤ 8 reads them no faster; rows of `W` whose input is zero (after ReLU,
//! often half of them) are skipped for every row of `x`, which saves their memory traffic at
//! batch 1. The widest vector unit the CPU has is used (AVX-512, AVX2, else portable code); large
//! layers are split by output columns over Rayon's global pool (no thread is started per call,
//! so no allocator heap is created per call either).

use std::ops::Range;

use rayon::prelude::*;

/// Output columns per cache block: one block of every row of the output stays in L2.
const COL_BLOCK: usize = 4096;
/// Layers with at least this many weights (8 MiB of f32) are split over threads.
const PARALLEL_MIN_WEIGHTS: usize = 1 << 21;
/// Most column ranges one layer is split into.
const MAX_THREADS: usize = 4;

/// `x W + b` for `rows` rows of `x` (`rows × d_in`), `W` `d_in × d_out`, `b` `d_out`.
pub(crate) fn dense_forward(
    x: &[f32],
    rows: usize,
    w: &[f32],
    bias: &[f32],
    [d_in, d_out]: [usize; 2],
) -> Vec<f32> {
    debug_assert_eq!(x.len(), rows * d_in);
    debug_assert_eq!(w.len(), d_in * d_out);
    let threads = if d_in * d_out >= PARALLEL_MIN_WEIGHTS {
        rayon::current_num_threads().clamp(1, MAX_THREADS)
    } else {
        1
    };
    let layer = Layer {
        x,
        rows,
        w,
        bias,
        d_in,
        d_out,
    };
    if threads == 1 {
        return columns(&layer, 0..d_out);
    }
    let chunk = d_out.div_ceil(threads).next_multiple_of(16);
    let ranges: Vec<Range<usize>> = (0..d_out)
        .step_by(chunk)
        .map(|c0| c0..(c0 + chunk).min(d_out))
        .collect();
    let parts: Vec<(Range<usize>, Vec<f32>)> = ranges
        .into_par_iter()
        .map(|r| (r.clone(), columns(&layer, r)))
        .collect();
    let mut out = vec![0.0; rows * d_out];
    for (r, part) in parts {
        let len = r.len();
        for row in 0..rows {
            out[row * d_out + r.start..row * d_out + r.end]
                .copy_from_slice(&part[row * len..(row + 1) * len]);
        }
    }
    out
}

struct Layer<'a> {
    x: &'a [f32],
    rows: usize,
    w: &'a [f32],
    bias: &'a [f32],
    d_in: usize,
    d_out: usize,
}

aranet_geometry::widest! {
    /// Output columns `cols` of every row of `layer`, `rows × cols.len()`, on the widest
    /// vector unit the CPU has.
    fn columns(layer: &Layer<'_>, cols: Range<usize>) -> Vec<f32> => columns_generic
}

#[inline(always)]
fn columns_generic(layer: &Layer<'_>, cols: Range<usize>) -> Vec<f32> {
    let (c0, len) = (cols.start, cols.len());
    let mut out = vec![0.0f32; layer.rows * len];
    for row in out.chunks_exact_mut(len.max(1)).take(layer.rows) {
        row.copy_from_slice(&layer.bias[cols.clone()]);
    }
    for b0 in (cols.start..cols.end).step_by(COL_BLOCK) {
        let b1 = (b0 + COL_BLOCK).min(cols.end);
        for k in 0..layer.d_in {
            let w = &layer.w[k * layer.d_out + b0..k * layer.d_out + b1];
            for r in 0..layer.rows {
                let xk = layer.x[r * layer.d_in + k];
                if xk == 0.0 {
                    continue;
                }
                let o = &mut out[r * len + (b0 - c0)..r * len + (b1 - c0)];
                for (o, &wv) in o.iter_mut().zip(w) {
                    *o += xk * wv;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_naive_product_with_zeros_and_threads() {
        for (rows, d_in, d_out) in [(1, 5, 3), (3, 64, 4100), (2, 1024, 2048 + 7), (8, 3, 17)] {
            let x: Vec<f32> = (0..rows * d_in)
                .map(|i| {
                    if i % 3 == 0 {
                        0.0
                    } else {
                        (i as f32 * 0.37).sin()
                    }
                })
                .collect();
            let w: Vec<f32> = (0..d_in * d_out).map(|i| (i as f32 * 0.11).cos()).collect();
            let b: Vec<f32> = (0..d_out).map(|i| i as f32 * 0.01).collect();
            let got = dense_forward(&x, rows, &w, &b, [d_in, d_out]);
            for r in 0..rows {
                for o in 0..d_out {
                    let want: f64 = f64::from(b[o])
                        + (0..d_in)
                            .map(|k| f64::from(x[r * d_in + k]) * f64::from(w[k * d_out + o]))
                            .sum::<f64>();
                    let g = f64::from(got[r * d_out + o]);
                    assert!(
                        (g - want).abs() < 1e-3,
                        "{rows}×{d_in}×{d_out} [{r},{o}]: {g} vs {want}"
                    );
                }
            }
        }
    }
}
