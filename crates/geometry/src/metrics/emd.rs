//! Earth Mover's Distance between equal-size clouds by Bertsekas' auction algorithm with
//! ε-scaling.
//!
//! EMD(P, G) = min over bijections σ: P→G of mean_p c(p, σ(p)), with c the Euclidean distance
//! (PCN's convention; not squared) or, on request, its square. The n×n cost matrix is held
//! in f32 (n ≤ [`EMD_MAX_POINTS`]: 16 MiB), prices and sums in f64. Persons (predicted points)
//! bid one at a time (Gauss–Seidel) for the object (ground-truth point) of least cost + price;
//! each phase divides ε by [`EPS_FACTOR`] and keeps the prices. After every phase the prices
//! give a dual lower bound on the optimum, so the run stops as soon as the certified gap
//! (assignment cost − bound) is within [`EMD_REL_TOLERANCE`] of the bound: the result is
//! ε-exact with a proof, returned as [`EmdResult::gap`].

use super::{MetricsError, Role, check};
use crate::cloud::{Point, dist_sq};

/// Largest cloud (points per side) EMD accepts: the cost matrix is n² f32.
pub const EMD_MAX_POINTS: usize = 2048;

/// Relative optimality gap at which the auction stops: `gap ≤ EMD_REL_TOLERANCE · bound`.
pub const EMD_REL_TOLERANCE: f64 = 1e-4;

/// ε is divided by this after each auction phase.
const EPS_FACTOR: f64 = 5.0;
/// First phase's ε as a share of the largest cost.
const EPS_START: f64 = 0.25;
/// Smallest ε as a share of the largest cost: below this, f32 costs carry no more information.
const EPS_MIN: f64 = 1e-9;
/// f64 lanes of the row scan: one AVX-512 register.
const LANES: usize = 8;
/// Marks an unassigned person or object.
const NONE: usize = usize::MAX;

/// The ground cost between matched points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EmdCost {
    /// ‖p − g‖ (PCN's EMD, the default).
    #[default]
    Euclidean,
    /// ‖p − g‖² (the 2-Wasserstein convention).
    SquaredEuclidean,
}

/// An (ε-)optimal matching and its cost.
#[derive(Debug, Clone, PartialEq)]
pub struct EmdResult {
    /// `assignment[i]` is the ground-truth point matched to predicted point `i` (a permutation).
    pub assignment: Vec<usize>,
    /// Mean cost of that matching: the EMD.
    pub mean_cost: f64,
    /// Certified bound on `mean_cost − optimum` (≥ 0; 0 when the matching is provably optimal).
    pub gap: f64,
}

/// EMD between `pred` and `gt` (equal sizes, at most [`EMD_MAX_POINTS`]) under `cost`.
pub fn emd(pred: &[Point], gt: &[Point], cost: EmdCost) -> Result<EmdResult, MetricsError> {
    check(pred, Role::Prediction)?;
    check(gt, Role::GroundTruth)?;
    if pred.len() != gt.len() {
        return Err(MetricsError::SizeMismatch {
            pred: pred.len(),
            gt: gt.len(),
        });
    }
    let n = pred.len();
    if n > EMD_MAX_POINTS {
        return Err(MetricsError::TooLarge {
            got: n,
            max: EMD_MAX_POINTS,
        });
    }
    let costs = CostMatrix::new(pred, gt, cost);
    if !costs.max.is_finite() {
        return Err(MetricsError::CostOverflow);
    }
    let (assignment, total, gap) = auction(&costs);
    Ok(EmdResult {
        assignment,
        mean_cost: total / n as f64,
        gap: gap / n as f64,
    })
}

/// Row-major n×n costs, rows padded with +inf to whole chunks of [`LANES`].
struct CostMatrix {
    n: usize,
    stride: usize,
    c: Vec<f32>,
    max: f32,
}

impl CostMatrix {
    fn new(pred: &[Point], gt: &[Point], cost: EmdCost) -> Self {
        let n = pred.len();
        let stride = n.div_ceil(LANES) * LANES;
        let mut c = vec![f32::INFINITY; n * stride];
        let mut max = 0.0f32;
        for (p, row) in pred.iter().zip(c.chunks_exact_mut(stride)) {
            for (g, x) in gt.iter().zip(row.iter_mut()) {
                let d = dist_sq(p, g);
                *x = match cost {
                    EmdCost::Euclidean => d.sqrt(),
                    EmdCost::SquaredEuclidean => d,
                };
                max = max.max(*x);
            }
        }
        Self { n, stride, c, max }
    }

    fn row(&self, i: usize) -> &[f32] {
        &self.c[i * self.stride..(i + 1) * self.stride]
    }
}

/// Forward auction with ε-scaling; returns (assignment, total cost, certified total gap).
fn auction(costs: &CostMatrix) -> (Vec<usize>, f64, f64) {
    let n = costs.n;
    let max = f64::from(costs.max);
    if n == 1 || max == 0.0 {
        // One point, or all points coincide: every bijection is optimal.
        let total = if n == 1 { max } else { 0.0 };
        return ((0..n).collect(), total, 0.0);
    }
    // Padding columns have +inf cost, so their price never matters; keep it 0.
    let mut prices = vec![0.0f64; costs.stride];
    let mut owner = vec![NONE; n];
    let mut assigned = vec![NONE; n];
    let mut queue = Vec::with_capacity(n);
    let mut eps = EPS_START * max;
    loop {
        owner.fill(NONE);
        assigned.fill(NONE);
        queue.extend((0..n).rev());
        while let Some(i) = queue.pop() {
            let (j, w1, w2) = best_two(costs.row(i), &prices);
            // n ≥ 2 real columns, so w2 is finite: i is now ε-indifferent between j and the rest.
            prices[j] += (w2 - w1) + eps;
            let prev = std::mem::replace(&mut owner[j], i);
            assigned[i] = j;
            if prev != NONE {
                assigned[prev] = NONE;
                queue.push(prev);
            }
        }
        let total: f64 = (0..n).map(|i| f64::from(costs.row(i)[assigned[i]])).sum();
        // Weak duality: for any prices, Σ_i min_j (c_ij + p_j) − Σ_j p_j ≤ optimum.
        let bound = (0..n)
            .map(|i| best_two(costs.row(i), &prices).1)
            .sum::<f64>()
            - prices.iter().sum::<f64>();
        let gap = (total - bound).max(0.0);
        if total <= 0.0 || gap <= EMD_REL_TOLERANCE * bound || eps <= EPS_MIN * max {
            return (assigned, total, gap.min(total));
        }
        eps /= EPS_FACTOR;
    }
}

/// Over one cost row: (argmin_j c_j + p_j, that minimum, the second smallest value), on the
/// widest vector unit the CPU has.
fn best_two(row: &[f32], prices: &[f64]) -> (usize, f64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F, checked just above.
            return unsafe { best_two_avx512(row, prices) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { best_two_avx2(row, prices) };
        }
    }
    best_two_generic(row, prices)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn best_two_avx512(row: &[f32], prices: &[f64]) -> (usize, f64, f64) {
    best_two_generic(row, prices)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn best_two_avx2(row: &[f32], prices: &[f64]) -> (usize, f64, f64) {
    best_two_generic(row, prices)
}

/// The scan proper: per lane a running best, its index and a running second best, merged
/// at the end. Written branch-free so the compiler turns each lane step into vector selects.
#[inline(always)]
fn best_two_generic(row: &[f32], prices: &[f64]) -> (usize, f64, f64) {
    let mut b1 = [f64::INFINITY; LANES];
    let mut b2 = [f64::INFINITY; LANES];
    let mut i1 = [0u64; LANES];
    for (c, (r, p)) in row
        .chunks_exact(LANES)
        .zip(prices.chunks_exact(LANES))
        .enumerate()
    {
        for l in 0..LANES {
            let v = f64::from(r[l]) + p[l];
            let lt = v < b1[l];
            b2[l] = if lt { b1[l] } else { min(b2[l], v) };
            i1[l] = if lt { (c * LANES + l) as u64 } else { i1[l] };
            b1[l] = if lt { v } else { b1[l] };
        }
    }
    let (mut j, mut w1, mut w2) = (i1[0], b1[0], b2[0]);
    for l in 1..LANES {
        if b1[l] < w1 {
            w2 = min(w1, b2[l]);
            w1 = b1[l];
            j = i1[l];
        } else {
            w2 = min(w2, b1[l]);
        }
    }
    (j as usize, w1, w2)
}

/// Minimum without NaN handling (values are finite or +inf).
#[inline(always)]
fn min(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_cloud(n: usize, rng: &mut ChaCha8Rng) -> Vec<Point> {
        (0..n)
            .map(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)))
            .collect()
    }

    /// Minimum over all n! bijections, by Heap's algorithm.
    fn brute_force(p: &[Point], g: &[Point], cost: EmdCost) -> f64 {
        let c = |i: usize, j: usize| {
            let d = f64::from(dist_sq(&p[i], &g[j]));
            match cost {
                EmdCost::Euclidean => d.sqrt(),
                EmdCost::SquaredEuclidean => d,
            }
        };
        let n = p.len();
        let mut perm: Vec<usize> = (0..n).collect();
        let total = |perm: &[usize]| (0..n).map(|i| c(i, perm[i])).sum::<f64>();
        let mut best = total(&perm);
        let mut counters = vec![0; n];
        let mut k = 0;
        while k < n {
            if counters[k] < k {
                perm.swap(if k % 2 == 0 { 0 } else { counters[k] }, k);
                best = best.min(total(&perm));
                counters[k] += 1;
                k = 0;
            } else {
                counters[k] = 0;
                k += 1;
            }
        }
        best / n as f64
    }

    #[test]
    fn matches_brute_force_on_tiny_sets() {
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        for n in 1..=7 {
            for cost in [EmdCost::Euclidean, EmdCost::SquaredEuclidean] {
                for _ in 0..5 {
                    let p = random_cloud(n, &mut rng);
                    let g = random_cloud(n, &mut rng);
                    let want = brute_force(&p, &g, cost);
                    let got = emd(&p, &g, cost).unwrap();
                    let mut sorted = got.assignment.clone();
                    sorted.sort_unstable();
                    assert_eq!(sorted, (0..n).collect::<Vec<_>>());
                    assert!(got.mean_cost >= want * (1.0 - 1e-6), "{n} {cost:?}");
                    assert!(
                        got.mean_cost - want <= EMD_REL_TOLERANCE * want + 1e-12,
                        "n={n} {cost:?}: {} vs {want}",
                        got.mean_cost
                    );
                    // The certificate holds up to f32 rounding of the costs.
                    let excess = got.mean_cost - want - got.gap;
                    assert!(excess <= 1e-6 * want, "n={n} {cost:?}: {got:?} vs {want}");
                }
            }
        }
    }

    #[test]
    fn duplicates_and_coincident_points() {
        let a = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let b = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let r = emd(&a, &b, EmdCost::Euclidean).unwrap();
        assert!((r.mean_cost - 1.0 / 3.0).abs() < 1e-6, "{r:?}");
        let same = [[2.0, 2.0, 2.0]; 4];
        assert_eq!(
            emd(&same, &same, EmdCost::Euclidean).unwrap().mean_cost,
            0.0
        );
    }

    #[test]
    fn size_errors() {
        let a = vec![[0.0f32; 3]; EMD_MAX_POINTS + 1];
        assert_eq!(
            emd(&a, &a, EmdCost::Euclidean),
            Err(MetricsError::TooLarge {
                got: EMD_MAX_POINTS + 1,
                max: EMD_MAX_POINTS
            })
        );
        assert!(matches!(
            emd(&a[..3], &a[..2], EmdCost::Euclidean),
            Err(MetricsError::SizeMismatch { pred: 3, gt: 2 })
        ));
        let huge = [[1e30, 0.0, 0.0], [-1e30, 0.0, 0.0]];
        assert_eq!(
            emd(&huge, &huge, EmdCost::Euclidean),
            Err(MetricsError::CostOverflow)
        );
        assert!(matches!(
            emd(&[], &[], EmdCost::Euclidean),
            Err(MetricsError::Cloud { .. })
        ));
    }
}
