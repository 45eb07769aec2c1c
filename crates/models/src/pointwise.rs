//! Point-wise layers on the host: one sample's `W (C_out × C_in) · X (C_in × N)` by `gemm`
//! straight into a caller's buffer, then one pass that adds the bias and, as asked, applies ReLU
//! and takes each channel's maximum and sum over the points.
//!
//! Through Burn's tensor ops the same layer costs five passes over fresh memory: the product's
//! output is allocated zeroed, copied once more to be re-aligned, and bias, ReLU, max and mean
//! each read and write it again; on the service's maps (up to 512 × 2048 per sample) that was a
//! fifth of the server's CPU, much of it page faults (profile and measurements in
//! BENCHMARKS.md). Here the buffers are the caller's and live as long as the worker thread.

use gemm::{Parallelism, gemm};

/// Products with at least this many multiply-adds are split over Rayon's pool (the threshold
/// Burn's flex backend uses for its own matmuls).
const PARALLEL_MIN_MACS: usize = 192 * 192 * 192;

/// Where element (channel `c`, point `j`) of one sample's input lies: `c * channel + j * point`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    /// Step between channels.
    pub channel: usize,
    /// Step between points.
    pub point: usize,
}

impl Layout {
    /// A channel-first `(C, N)` map, as the layers write them.
    pub(crate) fn channel_first(n: usize) -> Self {
        Self {
            channel: n,
            point: 1,
        }
    }

    /// A point list `(N, 3)`, read as three channels.
    pub(crate) fn point_list() -> Self {
        Self {
            channel: 1,
            point: 3,
        }
    }
}

/// What the pass after the product does besides adding the bias.
pub(crate) enum Epilogue<'a> {
    /// Nothing more.
    Linear,
    /// ReLU.
    Relu,
    /// ReLU, then each channel's maximum and sum over the points (`C_out` each).
    ReluPool {
        /// Per-channel maximum (ReLU output, so at least 0).
        max: &'a mut [f32],
        /// Per-channel sum.
        sum: &'a mut [f32],
    },
}

/// `out` (`d_out × n`, row-major) `= W x`, `W` `d_out × d_in` row-major, `x` one sample of
/// `d_in` channels by `n` points laid out as `layout`.
pub(crate) fn product(
    w: &[f32],
    [d_out, d_in]: [usize; 2],
    x: &[f32],
    layout: Layout,
    n: usize,
    out: &mut [f32],
) {
    assert_eq!(w.len(), d_out * d_in, "weight is not {d_out} × {d_in}");
    assert_eq!(out.len(), d_out * n, "output is not {d_out} × {n}");
    if n == 0 || d_out == 0 {
        return;
    }
    let last = (d_in.max(1) - 1) * layout.channel + (n - 1) * layout.point;
    assert!(d_in == 0 || last < x.len(), "input shorter than its layout");
    if d_in == 0 {
        out.fill(0.0);
        return;
    }
    let parallelism = if d_out * d_in * n >= PARALLEL_MIN_MACS {
        Parallelism::Rayon(0)
    } else {
        Parallelism::None
    };
    // SAFETY: `out` holds d_out × n elements (row stride n, column stride 1), `w` d_out × d_in
    // (row stride d_in), and every x offset c·channel + j·point for c < d_in, j < n is at most
    // `last`, inside `x`: all asserted above. Nothing else aliases `out`.
    unsafe {
        gemm(
            d_out,
            n,
            d_in,
            out.as_mut_ptr(),
            1,
            n as isize,
            false,
            w.as_ptr(),
            1,
            d_in as isize,
            x.as_ptr(),
            layout.point as isize,
            layout.channel as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Adds `bias[c]` to every point of channel `c` of `out` (`bias.len() × n`) and applies
/// `epilogue`.
pub(crate) fn finish(out: &mut [f32], bias: &[f32], n: usize, epilogue: Epilogue<'_>) {
    assert_eq!(
        out.len(),
        bias.len() * n,
        "output is not {} × {n}",
        bias.len()
    );
    finish_widest(out, bias, n, epilogue);
}

aranet_geometry::widest! {
    /// [`finish_generic`] on the widest vector unit the CPU has.
    fn finish_widest(out: &mut [f32], bias: &[f32], n: usize, epilogue: Epilogue<'_>)
        => finish_generic
}

/// Lanes of the per-row accumulators: independent lanes let the compiler vectorise the
/// maximum and the sum (float addition is not reassociated otherwise).
const LANES: usize = 16;

#[inline(always)]
fn finish_generic(out: &mut [f32], bias: &[f32], n: usize, mut epilogue: Epilogue<'_>) {
    if n == 0 {
        if let Epilogue::ReluPool { max, sum } = &mut epilogue {
            max.fill(0.0);
            sum.fill(0.0);
        }
        return;
    }
    for (c, (row, &b)) in out.chunks_exact_mut(n).zip(bias).enumerate() {
        match &mut epilogue {
            Epilogue::Linear => row.iter_mut().for_each(|v| *v += b),
            Epilogue::Relu => row.iter_mut().for_each(|v| *v = (*v + b).max(0.0)),
            Epilogue::ReluPool { max, sum } => {
                let (mut mx, mut sm) = ([0.0f32; LANES], [0.0f32; LANES]);
                let mut chunks = row.chunks_exact_mut(LANES);
                for chunk in &mut chunks {
                    for l in 0..LANES {
                        let v = (chunk[l] + b).max(0.0);
                        chunk[l] = v;
                        mx[l] = mx[l].max(v);
                        sm[l] += v;
                    }
                }
                for (l, v) in chunks.into_remainder().iter_mut().enumerate() {
                    *v = (*v + b).max(0.0);
                    mx[l] = mx[l].max(*v);
                    sm[l] += *v;
                }
                max[c] = mx.iter().fold(0.0, |a, &v| a.max(v));
                sum[c] = sm.iter().sum();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wave(len: usize, k: f32) -> Vec<f32> {
        (0..len).map(|i| (i as f32 * k).sin()).collect()
    }

    /// `W x + b` in f64, element (c, j) of `x` at `c * channel + j * point`.
    fn naive(w: &[f32], d_out: usize, d_in: usize, x: &[f32], l: Layout, n: usize) -> Vec<f64> {
        (0..d_out * n)
            .map(|e| {
                let (o, j) = (e / n, e % n);
                (0..d_in)
                    .map(|c| f64::from(w[o * d_in + c]) * f64::from(x[c * l.channel + j * l.point]))
                    .sum()
            })
            .collect()
    }

    #[test]
    fn the_product_matches_a_naive_one_on_both_layouts_and_both_paths() {
        // (d_out, d_in, n): small ones run in-thread, the last is above the parallel threshold.
        for (d_out, d_in, n) in [(5, 3, 7), (17, 33, 130), (64, 3, 2048), (256, 128, 300)] {
            let w = wave(d_out * d_in, 0.37);
            for layout in [Layout::channel_first(n), Layout::point_list()] {
                if layout == Layout::point_list() && d_in != 3 {
                    continue;
                }
                let x = wave(d_in * n, 0.11);
                let mut out = vec![f32::NAN; d_out * n];
                product(&w, [d_out, d_in], &x, layout, n, &mut out);
                let want = naive(&w, d_out, d_in, &x, layout, n);
                for (e, (&g, &w)) in out.iter().zip(&want).enumerate() {
                    assert!(
                        (f64::from(g) - w).abs() < 1e-3,
                        "{d_out}×{d_in}×{n} [{e}]: {g} vs {w}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_epilogue_adds_the_bias_rectifies_and_pools_each_channel() {
        let n = 37; // two full lanes and a remainder
        let raw = wave(3 * n, 0.7);
        let bias = [0.25, -2.0, 0.0];
        let mut linear = raw.clone();
        finish(&mut linear, &bias, n, Epilogue::Linear);
        let mut relu = raw.clone();
        finish(&mut relu, &bias, n, Epilogue::Relu);
        let (mut max, mut sum) = ([f32::NAN; 3], [f32::NAN; 3]);
        let mut pooled = raw.clone();
        finish(
            &mut pooled,
            &bias,
            n,
            Epilogue::ReluPool {
                max: &mut max,
                sum: &mut sum,
            },
        );
        for c in 0..3 {
            let row = |v: &[f32]| v[c * n..(c + 1) * n].to_vec();
            let want: Vec<f32> = row(&raw).iter().map(|v| v + bias[c]).collect();
            assert_eq!(row(&linear), want);
            let rectified: Vec<f32> = want.iter().map(|v| v.max(0.0)).collect();
            assert_eq!(row(&relu), rectified);
            assert_eq!(row(&pooled), rectified);
            assert_eq!(max[c], rectified.iter().fold(0.0f32, |a, &v| a.max(v)));
            let total: f32 = rectified.iter().sum();
            assert!((sum[c] - total).abs() < 1e-5, "{} vs {total}", sum[c]);
        }
        // Channel 1 is shifted below zero everywhere: all zeros, maximum 0.
        assert_eq!(max[1], 0.0);
        assert_eq!(sum[1], 0.0);
    }
}
