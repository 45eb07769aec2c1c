//! bf16 products with f32 accumulation for the fused form's two kinds of layer (`precision =
//! "bf16"` in `model.toml`, D14): the point-wise products `W (C_out × C_in) · X (C_in ×
//! N)` of [`super::pointwise`] and the fully connected `x W` of [`super::gemv`]. Weights are
//! rounded to bf16 once, at load; the activations of each call are rounded as they are packed;
//! every product accumulates in f32 (`vdpbf16ps`: two bf16 products added to an f32 lane per
//! instruction, twice the multiply-adds of an f32 FMA, half the weight bytes).
//!
//! The kernel is chosen by CPU features ([`Kernel::detect`]): AVX512-BF16 where the CPU has it,
//! else the f32 kernels on the f32 weights (a model asking for bf16 on such a CPU runs as f32,
//! and says so). AMX tiles are not used: rustc rejects the `amx-*` target features, and no
//! machine here has AMX to test an `asm!` kernel on.

use std::fmt;
use std::str::FromStr;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ModelError;

/// The arithmetic a model's fused layers run in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// f32 weights and products (the default).
    #[default]
    F32,
    /// bf16 weights and activations, f32 accumulation, where the CPU has AVX512-BF16.
    Bf16,
}

impl Precision {
    /// Both, default first.
    pub const ALL: [Precision; 2] = [Precision::F32, Precision::Bf16];

    /// The name (`f32`, `bf16`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::F32 => "f32",
            Precision::Bf16 => "bf16",
        }
    }
}

impl fmt::Display for Precision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Precision {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Precision::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| ModelError::Config(format!("unknown precision `{s}` (f32, bf16)")))
    }
}

/// The kernel bf16 layers run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// `vdpbf16ps` on 512-bit vectors.
    Avx512Bf16,
    /// The f32 kernels on the f32 weights: the CPU has no bf16 dot product.
    F32,
}

/// The CPU features the kernel choice reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuFeatures {
    /// AVX-512 F and BW (loads, permutes, masks).
    pub avx512: bool,
    /// AVX512-BF16 (`vdpbf16ps`, `vcvtne2ps2bf16`).
    pub avx512_bf16: bool,
}

impl CpuFeatures {
    /// What this CPU reports.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            CpuFeatures {
                avx512: std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw"),
                avx512_bf16: std::arch::is_x86_feature_detected!("avx512bf16"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        CpuFeatures {
            avx512: false,
            avx512_bf16: false,
        }
    }
}

impl Kernel {
    /// The first kernel of the chain AVX512-BF16 → f32 that `features` allow.
    pub fn select(features: CpuFeatures) -> Kernel {
        if features.avx512 && features.avx512_bf16 {
            Kernel::Avx512Bf16
        } else {
            Kernel::F32
        }
    }

    /// The kernel for this CPU.
    pub fn detect() -> Kernel {
        Kernel::select(CpuFeatures::detect())
    }

    /// The precision a model asking for `wanted` runs in on this kernel.
    pub fn effective(self, wanted: Precision) -> Precision {
        match self {
            Kernel::Avx512Bf16 => wanted,
            Kernel::F32 => Precision::F32,
        }
    }
}

/// `x` rounded to the nearest bf16, ties to even (NaN stays NaN).
pub(crate) fn to_bf16(x: f32) -> u16 {
    let bits = x.to_bits();
    if x.is_nan() {
        return ((bits >> 16) | 0x40) as u16;
    }
    let round = 0x7fff + ((bits >> 16) & 1);
    (bits.wrapping_add(round) >> 16) as u16
}

/// A bf16 value widened back to f32.
#[cfg(test)]
fn from_bf16(h: u16) -> f32 {
    f32::from_bits(u32::from(h) << 16)
}

/// Two bf16 values in one 32-bit lane, `lo` first (the order `vdpbf16ps` pairs them in).
fn pair(lo: f32, hi: f32) -> u32 {
    u32::from(to_bf16(lo)) | (u32::from(to_bf16(hi)) << 16)
}

/// Output rows one micro-kernel call computes.
const MR: usize = 8;
/// Points (columns) one micro-kernel call computes: two 16-lane vectors.
const NR: usize = 32;
/// Products with at least this many multiply-adds are split over Rayon's pool (as the f32
/// product's).
const PARALLEL_MIN_MACS: usize = 192 * 192 * 192;

/// A point-wise layer's `W` (`d_out × d_in`, row-major) in bf16: each row as `⌈d_in / 2⌉`
/// pairs of consecutive inputs (an odd last input paired with 0), rows padded with zeros to a
/// multiple of [`MR`].
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct PackedRows {
    pairs: Vec<u32>,
    d_out: usize,
    d_in: usize,
}

impl PackedRows {
    /// Packs `w` (`d_out × d_in`, row-major).
    pub(crate) fn new(w: &[f32], dims: [usize; 2]) -> Self {
        let mut packed = Self::default();
        packed.pack(w, dims, None);
        packed
    }

    /// Packs `w` (`d_out × d_in`), each input column times `scale` when given, into this
    /// buffer, reusing its memory.
    fn pack(&mut self, w: &[f32], [d_out, d_in]: [usize; 2], scale: Option<&[f32]>) {
        assert_eq!(w.len(), d_out * d_in, "weight is not {d_out} × {d_in}");
        let k2 = d_in.div_ceil(2);
        (self.d_out, self.d_in) = (d_out, d_in);
        self.pairs.clear();
        self.pairs.resize(d_out.next_multiple_of(MR) * k2, 0);
        let s = |k: usize| scale.map_or(1.0, |s| s[k]);
        for (row, packed) in w
            .chunks_exact(d_in.max(1))
            .zip(self.pairs.chunks_exact_mut(k2.max(1)))
        {
            for (p, slot) in packed.iter_mut().enumerate() {
                let hi = row.get(2 * p + 1).map_or(0.0, |v| v * s(2 * p + 1));
                *slot = pair(row[2 * p] * s(2 * p), hi);
            }
        }
    }
}

thread_local! {
    /// A worker thread's packed `W diag(scale)` for [`product_scaled`], kept between calls.
    static SCALED: std::cell::RefCell<PackedRows> = std::cell::RefCell::new(PackedRows::default());
}

/// [`product`] with `W diag(scale)` (`w` in f32, `d_out × d_in`), packed for this call.
pub(crate) fn product_scaled(
    w: &[f32],
    dims: [usize; 2],
    scale: &[f32],
    x: &[f32],
    n: usize,
    out: &mut [f32],
) {
    let mut packed = SCALED.with(|s| s.take());
    packed.pack(w, dims, Some(scale));
    product(&packed, x, n, out);
    SCALED.with(|s| s.replace(packed));
}

thread_local! {
    /// A worker thread's packed activations, kept between calls.
    static PACKED_X: std::cell::RefCell<Vec<u32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// `out` (`d_out × n`, row-major) `= W x`, `x` one channel-first sample (`d_in × n`), on
/// [`Kernel::Avx512Bf16`] (the caller checked it).
pub(crate) fn product(w: &PackedRows, x: &[f32], n: usize, out: &mut [f32]) {
    let (d_out, d_in) = (w.d_out, w.d_in);
    assert_eq!(out.len(), d_out * n, "output is not {d_out} × {n}");
    assert!(x.len() >= d_in * n, "input shorter than {d_in} × {n}");
    if n == 0 || d_out == 0 {
        return;
    }
    let n_pad = n.next_multiple_of(NR);
    let k2 = d_in.div_ceil(2);
    let mut xp = PACKED_X.with(|s| s.take());
    xp.clear();
    xp.resize(k2 * n_pad, 0);
    pack_activations(x, d_in, n, n_pad, &mut xp);
    let parallel = d_out * d_in * n >= PARALLEL_MIN_MACS && rayon::current_num_threads() > 1;
    // Row blocks of the output: each a whole number of micro-kernel rows.
    let block_rows = if parallel {
        (d_out.div_ceil(rayon::current_num_threads() * 2)).next_multiple_of(MR)
    } else {
        d_out.next_multiple_of(MR)
    };
    let run = |(b, out): (usize, &mut [f32])| {
        let o0 = b * block_rows;
        let rows = out.len() / n;
        // SAFETY: the caller checked that the CPU has AVX512-BF16 (`Kernel::Avx512Bf16`).
        #[cfg(target_arch = "x86_64")]
        unsafe {
            avx512::block(&w.pairs[o0 * k2..], k2, rows, &xp, n, n_pad, out);
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = (o0, rows, out);
    };
    if parallel {
        out.par_chunks_mut(block_rows * n).enumerate().for_each(run);
    } else {
        out.chunks_mut(block_rows * n).enumerate().for_each(run);
    }
    PACKED_X.with(|s| s.replace(xp));
}

/// `xp[p · n_pad + j]` = the pair (x[2p][j], x[2p + 1][j]); columns past `n` stay 0.
fn pack_activations(x: &[f32], d_in: usize, n: usize, n_pad: usize, xp: &mut [u32]) {
    #[cfg(target_arch = "x86_64")]
    {
        // SAFETY: only reached with Kernel::Avx512Bf16 chosen, which checked the features.
        unsafe { avx512::pack_activations(x, d_in, n, n_pad, xp) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    for p in 0..d_in.div_ceil(2) {
        for j in 0..n {
            let hi = if 2 * p + 1 < d_in {
                x[(2 * p + 1) * n + j]
            } else {
                0.0
            };
            xp[p * n_pad + j] = pair(x[2 * p * n + j], hi);
        }
    }
}

/// Output columns of one fully connected micro-kernel call (two vectors).
const COLS: usize = 32;

/// A fully connected layer's `W` (`d_in × d_out`, row-major) in bf16, packed for streaming:
/// blocks of [`COLS`] outputs, each block `⌈d_in / 2⌉` rows of [`COLS`] pairs of consecutive
/// inputs; outputs padded with zeros to a multiple of [`COLS`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PackedColumns {
    blocks: Vec<u32>,
    d_in: usize,
    d_out: usize,
}

impl PackedColumns {
    /// Packs `w` (`d_in × d_out`, row-major).
    pub(crate) fn new(w: &[f32], [d_in, d_out]: [usize; 2]) -> Self {
        assert_eq!(w.len(), d_in * d_out, "weight is not d_in × d_out");
        let k2 = d_in.div_ceil(2);
        let nb = d_out.div_ceil(COLS);
        let mut blocks = vec![0u32; nb * k2 * COLS];
        for (b, block) in blocks.chunks_exact_mut((k2 * COLS).max(1)).enumerate() {
            for p in 0..k2 {
                for c in 0..COLS {
                    let o = b * COLS + c;
                    if o >= d_out {
                        break;
                    }
                    let lo = w[2 * p * d_out + o];
                    let hi = if 2 * p + 1 < d_in {
                        w[(2 * p + 1) * d_out + o]
                    } else {
                        0.0
                    };
                    block[p * COLS + c] = pair(lo, hi);
                }
            }
        }
        Self {
            blocks,
            d_in,
            d_out,
        }
    }
}

/// Layers with at least this many weights are split over threads (as the f32 kernel's).
const DENSE_PARALLEL_MIN_WEIGHTS: usize = 1 << 21;

/// `x W + b` for `rows` rows of `x` (`rows × d_in`) on [`Kernel::Avx512Bf16`] (the caller
/// checked it).
pub(crate) fn dense(x: &[f32], rows: usize, w: &PackedColumns, bias: &[f32]) -> Vec<f32> {
    let (d_in, d_out) = (w.d_in, w.d_out);
    assert_eq!(x.len(), rows * d_in, "input is not {rows} × {d_in}");
    assert_eq!(bias.len(), d_out, "bias is not {d_out} long");
    let k2 = d_in.div_ceil(2);
    // Each row's inputs as pairs, and the pairs that are non-zero in some row (after a ReLU
    // often half of them): the others' weights are never read.
    let xp: Vec<u32> = (0..rows)
        .flat_map(|r| {
            let row = &x[r * d_in..(r + 1) * d_in];
            (0..k2).map(move |p| pair(row[2 * p], row.get(2 * p + 1).copied().unwrap_or(0.0)))
        })
        .collect();
    let active: Vec<u32> = (0..k2)
        .filter(|&p| (0..rows).any(|r| xp[r * k2 + p] & 0x7fff_7fff != 0))
        .map(|p| p as u32)
        .collect();
    let nb = d_out.div_ceil(COLS);
    let mut out = vec![0.0f32; rows * nb * COLS];
    let threads = if d_in * d_out >= DENSE_PARALLEL_MIN_WEIGHTS {
        rayon::current_num_threads().clamp(1, 4)
    } else {
        1
    };
    // Blocks of outputs per task; `out` is block-major (`nb × rows × COLS`) while computed.
    let per_task = nb.div_ceil(threads);
    let run = |(t, part): (usize, &mut [f32])| {
        for (i, tile) in part.chunks_exact_mut(rows * COLS).enumerate() {
            let b = t * per_task + i;
            let block = &w.blocks[b * k2 * COLS..(b + 1) * k2 * COLS];
            // SAFETY: the caller checked that the CPU has AVX512-BF16.
            #[cfg(target_arch = "x86_64")]
            unsafe {
                avx512::dense_block(block, &xp, k2, rows, &active, tile);
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = (block, tile);
        }
    };
    if rows > 0 && threads > 1 {
        out.par_chunks_mut(per_task * rows * COLS)
            .enumerate()
            .for_each(run);
    } else if rows > 0 {
        out.chunks_mut((per_task * rows * COLS).max(1))
            .enumerate()
            .for_each(run);
    }
    let mut y = vec![0.0f32; rows * d_out];
    for b in 0..nb {
        let width = COLS.min(d_out - b * COLS);
        for r in 0..rows {
            let src = &out[(b * rows + r) * COLS..][..width];
            let dst = &mut y[r * d_out + b * COLS..][..width];
            for ((d, s), bias) in dst.iter_mut().zip(src).zip(&bias[b * COLS..]) {
                *d = s + bias;
            }
        }
    }
    y
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{COLS, MR, NR};
    use std::arch::x86_64::*;

    /// A 32-bit lane of two bf16 values as the operand type of `vdpbf16ps`.
    #[inline(always)]
    fn bh(v: __m512i) -> __m512bh {
        // SAFETY: both are 512 bits of plain data.
        unsafe { std::mem::transmute::<__m512i, __m512bh>(v) }
    }

    /// The column mask of a 16-lane store at column `j` of `n`.
    #[inline(always)]
    fn mask(j: usize, n: usize) -> __mmask16 {
        let left = n.saturating_sub(j).min(16);
        ((1u32 << left) - 1) as __mmask16
    }

    /// Rows `0..rows` of one output row block (`out`: `rows × n`) from the block's packed
    /// weights (`w`: at least `⌈rows / MR⌉ · MR` rows of `k2` pairs) and the packed
    /// activations (`xp`: `k2 × n_pad`).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) fn block(
        w: &[u32],
        k2: usize,
        rows: usize,
        xp: &[u32],
        n: usize,
        n_pad: usize,
        out: &mut [f32],
    ) {
        debug_assert!(w.len() >= rows.next_multiple_of(MR) * k2);
        debug_assert!(xp.len() >= k2 * n_pad && out.len() >= rows * n);
        // SAFETY: every weight read is inside `w`'s padded rows, every activation read inside
        // `xp`'s `k2 × n_pad` (`j0 + 31 < n_pad`), every store inside `out`'s `rows × n`
        // (masked past `n`); the callers size them so.
        unsafe {
            for j0 in (0..n).step_by(NR) {
                for r0 in (0..rows).step_by(MR) {
                    let mut acc = [[_mm512_setzero_ps(); 2]; MR];
                    let wrow = w.as_ptr().add(r0 * k2);
                    let xcol = xp.as_ptr().add(j0);
                    for p in 0..k2 {
                        let b0 = bh(_mm512_loadu_si512(xcol.add(p * n_pad).cast()));
                        let b1 = bh(_mm512_loadu_si512(xcol.add(p * n_pad + 16).cast()));
                        for (r, acc) in acc.iter_mut().enumerate() {
                            let a = bh(_mm512_set1_epi32(*wrow.add(r * k2 + p) as i32));
                            acc[0] = _mm512_dpbf16_ps(acc[0], a, b0);
                            acc[1] = _mm512_dpbf16_ps(acc[1], a, b1);
                        }
                    }
                    for (r, acc) in acc.iter().enumerate().take(rows - r0) {
                        let dst = out.as_mut_ptr().add((r0 + r) * n + j0);
                        _mm512_mask_storeu_ps(dst, mask(j0, n), acc[0]);
                        _mm512_mask_storeu_ps(dst.add(16), mask(j0 + 16, n), acc[1]);
                    }
                }
            }
        }
    }

    /// `xp[p · n_pad + j]` = bf16 pair (x[2p][j], x[2p + 1][j]) for a channel-first `x`
    /// (`d_in × n`); columns past `n` are left as they are (zeroed by the caller).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) fn pack_activations(x: &[f32], d_in: usize, n: usize, n_pad: usize, xp: &mut [u32]) {
        debug_assert!(x.len() >= d_in * n && xp.len() >= d_in.div_ceil(2) * n_pad);
        // (a₀ … a₁₅, b₀ … b₁₅) as 16-bit elements → (a₀, b₀, a₁, b₁, …).
        let interleave = _mm512_set_epi16(
            31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8, 23, 7, 22, 6, 21, 5, 20,
            4, 19, 3, 18, 2, 17, 1, 16, 0,
        );
        let zero = _mm512_setzero_ps();
        // SAFETY: loads are masked to the `n` columns of rows `2p`, `2p + 1 < d_in` of `x`;
        // stores to the first `n` of row `p`'s `n_pad` columns of `xp`.
        unsafe {
            for p in 0..d_in.div_ceil(2) {
                let lo = x.as_ptr().add(2 * p * n);
                let hi = (2 * p + 1 < d_in).then(|| x.as_ptr().add((2 * p + 1) * n));
                for j in (0..n).step_by(16) {
                    let m = mask(j, n);
                    let a = _mm512_maskz_loadu_ps(m, lo.add(j));
                    let b = match hi {
                        Some(hi) => _mm512_maskz_loadu_ps(m, hi.add(j)),
                        None => zero,
                    };
                    // cvtne2ps: the second operand fills the low half.
                    let halves: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(b, a));
                    let pairs = _mm512_permutexvar_epi16(interleave, halves);
                    _mm512_mask_storeu_epi32(xp.as_mut_ptr().add(p * n_pad + j).cast(), m, pairs);
                }
            }
        }
    }

    /// One block of [`COLS`] outputs for `rows` rows: `tile` (`rows × COLS`) `= x W` over the
    /// `active` input pairs, `w` the block's `k2 × COLS` pairs, `xp` the rows' pairs.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub(super) fn dense_block(
        w: &[u32],
        xp: &[u32],
        k2: usize,
        rows: usize,
        active: &[u32],
        tile: &mut [f32],
    ) {
        debug_assert!(w.len() >= k2 * COLS && xp.len() >= rows * k2 && tile.len() >= rows * COLS);
        // SAFETY: `active` holds pair indices below `k2`: weight reads stay in the block's
        // `k2 × COLS`, activation reads in `rows × k2`, stores in `tile`'s `rows × COLS`.
        unsafe {
            for r0 in (0..rows).step_by(MR) {
                let take = (rows - r0).min(MR);
                let mut acc = [[_mm512_setzero_ps(); 2]; MR];
                for &p in active {
                    let p = p as usize;
                    let b0 = bh(_mm512_loadu_si512(w.as_ptr().add(p * COLS).cast()));
                    let b1 = bh(_mm512_loadu_si512(w.as_ptr().add(p * COLS + 16).cast()));
                    for (r, acc) in acc.iter_mut().enumerate().take(take) {
                        let a = bh(_mm512_set1_epi32(
                            *xp.get_unchecked((r0 + r) * k2 + p) as i32
                        ));
                        acc[0] = _mm512_dpbf16_ps(acc[0], a, b0);
                        acc[1] = _mm512_dpbf16_ps(acc[1], a, b1);
                    }
                }
                for (r, acc) in acc.iter().enumerate().take(take) {
                    let dst = tile.as_mut_ptr().add((r0 + r) * COLS);
                    _mm512_storeu_ps(dst, acc[0]);
                    _mm512_storeu_ps(dst.add(16), acc[1]);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(len: usize, seed: f32) -> Vec<f32> {
        (0..len)
            .map(|i| {
                let v = ((i as f32 + seed) * 0.731).sin();
                if i % 5 == 0 { 0.0 } else { v }
            })
            .collect()
    }

    #[test]
    fn rounding_to_bf16_is_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3f80);
        // 1 + 2⁻⁸ lies halfway between 1 and 1 + 2⁻⁷: ties go to the even 1.
        assert_eq!(to_bf16(1.0 + 1.0 / 256.0), 0x3f80);
        assert_eq!(to_bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert_eq!(from_bf16(to_bf16(-2.5)), -2.5);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        assert_eq!(from_bf16(to_bf16(f32::INFINITY)), f32::INFINITY);
    }

    #[test]
    fn the_kernel_chain_falls_back_to_f32_without_the_features() {
        let with = |avx512, avx512_bf16| {
            Kernel::select(CpuFeatures {
                avx512,
                avx512_bf16,
            })
        };
        assert_eq!(with(true, true), Kernel::Avx512Bf16);
        assert_eq!(with(true, false), Kernel::F32);
        assert_eq!(with(false, true), Kernel::F32);
        assert_eq!(Kernel::F32.effective(Precision::Bf16), Precision::F32);
        assert_eq!(
            Kernel::Avx512Bf16.effective(Precision::Bf16),
            Precision::Bf16
        );
        assert_eq!("bf16".parse::<Precision>().unwrap(), Precision::Bf16);
        assert!("f16".parse::<Precision>().is_err());
    }

    /// The product of the bf16-rounded operands in f64: what the kernel computes, up to the
    /// order of the f32 additions.
    fn rounded(a: f32, b: f32) -> f64 {
        f64::from(from_bf16(to_bf16(a))) * f64::from(from_bf16(to_bf16(b)))
    }

    #[test]
    fn the_point_wise_product_equals_the_rounded_operands_product() {
        if Kernel::detect() != Kernel::Avx512Bf16 {
            eprintln!("no AVX512-BF16 on this CPU: the f32 kernels serve bf16 models");
            return;
        }
        for (d_out, d_in, n) in [
            (1, 1, 1),
            (9, 7, 33),
            (64, 64, 100),
            (130, 257, 47),
            (200, 300, 700),
        ] {
            let w = values(d_out * d_in, 0.5);
            let x = values(d_in * n, 1.5);
            let packed = PackedRows::new(&w, [d_out, d_in]);
            let mut out = vec![f32::NAN; d_out * n];
            product(&packed, &x, n, &mut out);
            for o in 0..d_out {
                for j in 0..n {
                    let want: f64 = (0..d_in)
                        .map(|k| rounded(w[o * d_in + k], x[k * n + j]))
                        .sum();
                    let got = f64::from(out[o * n + j]);
                    assert!(
                        (got - want).abs() <= 1e-5 * (1.0 + want.abs()) * (d_in as f64).sqrt(),
                        "{d_out}×{d_in}×{n} [{o},{j}]: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn the_dense_product_equals_the_rounded_operands_product() {
        if Kernel::detect() != Kernel::Avx512Bf16 {
            eprintln!("no AVX512-BF16 on this CPU: the f32 kernels serve bf16 models");
            return;
        }
        for (rows, d_in, d_out) in [(1, 5, 3), (3, 64, 4100), (2, 1024, 2048 + 7), (9, 3, 17)] {
            let x = values(rows * d_in, 2.5);
            let w = values(d_in * d_out, 3.5);
            let b: Vec<f32> = (0..d_out).map(|i| i as f32 * 0.01).collect();
            let got = dense(&x, rows, &PackedColumns::new(&w, [d_in, d_out]), &b);
            for r in 0..rows {
                for o in 0..d_out {
                    let want: f64 = f64::from(b[o])
                        + (0..d_in)
                            .map(|k| rounded(x[r * d_in + k], w[k * d_out + o]))
                            .sum::<f64>();
                    let g = f64::from(got[r * d_out + o]);
                    assert!(
                        (g - want).abs() <= 1e-5 * (1.0 + want.abs()) * (d_in as f64).sqrt(),
                        "{rows}×{d_in}×{d_out} [{r},{o}]: {g} vs {want}"
                    );
                }
            }
        }
    }
}
