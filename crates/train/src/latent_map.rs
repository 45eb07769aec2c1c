//! Fitting the calibration's latent map and the model's latent heads on evaluation answers
//! (`aranet calibrate --answers`, D-train-27).
//!
//! Two ridge regressions share one design: the answer's unit-length fused latent and its four
//! reference-free signals, each column standardised, and an unpenalised intercept. One is
//! fitted to ln(Gt→Pre + ε) of the completed cloud, the other to the failure score
//! ln((answer + ε) / (copy + ε)) of the part-frame missing-region Chamfer (Gt→Pre + Pre→Gt) of
//! the answer and of the copied scan, positive where the completion is worse than copying.
//! Each penalty is chosen on K folds of the fitting answers (folds by the answer's place in its
//! table, so one scan's answers under several protocols share a fold): the lowest out-of-fold
//! squared error for Gt→Pre, the highest out-of-fold AUROC for the failure score. The
//! interval's quantiles and the failure probability read the out-of-fold residuals at the chosen
//! penalty, so they hold on answers the fit did not see.

use aranet_core::calibration::{LOG_OFFSET, LatentMap, SignalMap, log_gt, quantile};
use aranet_geometry::metrics::quality::FreeSignals;
use aranet_models::LatentHeads;

use super::TrainError;

/// Folds of the penalty's choice.
pub const FOLDS: usize = 5;
/// Ridge penalties tried, relative to the training answers' count.
const PENALTIES: [f64; 6] = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0];
/// The interval's residual quantiles (as the signal map's).
const INTERVAL: (f64, f64) = (0.1, 0.9);
/// Evenly spaced quantiles of the failure score's residuals kept in the map.
const FAILURE_QUANTILES: usize = 21;
/// The signals' columns after the latent's.
const SIGNALS: usize = 4;

/// One fitting answer: its latent, signals, targets and fold.
#[derive(Debug, Clone)]
pub struct LatentSample {
    /// The fused latent (any length; scaled to unit length here).
    pub latent: Vec<f32>,
    /// The answer's reference-free signals.
    pub signals: FreeSignals,
    /// Gt→Pre of the completed cloud, normalised units.
    pub gt_to_pre: f64,
    /// Part-frame missing-region Chamfer (Gt→Pre + Pre→Gt) of the answer.
    pub answer: f64,
    /// The same of the copied scan.
    pub copy: f64,
    /// Its fold, 0..[`FOLDS`].
    pub fold: usize,
}

impl LatentSample {
    /// Whether the completion is worse than copying the scan.
    pub fn worse_than_copy(&self) -> bool {
        self.answer > self.copy
    }

    fn failure(&self) -> f64 {
        ((self.answer.max(0.0) + LOG_OFFSET) / (self.copy.max(0.0) + LOG_OFFSET)).ln()
    }
}

/// The fitted heads and map, with what the folds said of them.
#[derive(Debug, Clone)]
pub struct LatentFit {
    /// The heads the completer carries.
    pub heads: LatentHeads,
    /// The calibration's latent map.
    pub map: LatentMap,
    /// The chosen penalties (Gt→Pre, failure).
    pub penalties: (f64, f64),
    /// Out-of-fold expected Gt→Pre of every sample at the chosen penalty, in the samples'
    /// order: (value, low, high).
    pub out_of_fold: Vec<(f64, f64, f64)>,
    /// Out-of-fold failure probability of every sample.
    pub out_of_fold_risk: Vec<f64>,
}

/// Fits both heads on `samples` (at least 2 per fold and more than the signals' count).
pub fn fit(samples: &[LatentSample]) -> Result<LatentFit, TrainError> {
    let dim = samples.first().map_or(0, |s| s.latent.len());
    if samples.len() < 2 * FOLDS + SIGNALS
        || dim == 0
        || samples.iter().any(|s| s.latent.len() != dim)
    {
        return Err(TrainError::Data(format!(
            "a latent map needs at least {} answers carrying latents of one length, got {}",
            2 * FOLDS + SIGNALS,
            samples.len()
        )));
    }
    let design = Design::new(samples)?;
    let targets = [
        samples
            .iter()
            .map(|s| log_gt(s.gt_to_pre))
            .collect::<Vec<_>>(),
        samples.iter().map(LatentSample::failure).collect(),
    ];
    if let Some(i) = targets
        .iter()
        .flat_map(|t| t.iter().enumerate())
        .find(|(_, v)| !v.is_finite())
        .map(|(i, _)| i)
    {
        return Err(TrainError::Data(format!(
            "answer {i} has a non-finite Gt→Pre or Chamfer"
        )));
    }
    let folds: Vec<usize> = samples.iter().map(|s| s.fold % FOLDS).collect();
    let worse: Vec<bool> = samples.iter().map(LatentSample::worse_than_copy).collect();
    let grams = design.fold_grams(&folds, &targets);
    let complements = grams.complements();
    // Out-of-fold predictions of both targets at every penalty.
    let out_of_fold: Vec<[Vec<f64>; 2]> = PENALTIES
        .iter()
        .map(|&lambda| design.out_of_fold(&complements, &folds, lambda))
        .collect::<Result<_, _>>()?;
    let mse = |k: usize| {
        let [g, _] = &out_of_fold[k];
        g.iter()
            .zip(&targets[0])
            .map(|(p, t)| (t - p).powi(2))
            .sum::<f64>()
    };
    let auroc = |k: usize| {
        let [_, f] = &out_of_fold[k];
        let ranked: Vec<(f32, bool)> = f.iter().zip(&worse).map(|(&p, &w)| (p as f32, w)).collect();
        let a = crate::hole_gate::auc(&ranked);
        if a.is_nan() { 0.5 } else { a }
    };
    let best_gt = (0..PENALTIES.len())
        .min_by(|&a, &b| mse(a).total_cmp(&mse(b)))
        .unwrap_or(0);
    // The highest AUROC; on a tie the stronger penalty.
    let best_failure = (0..PENALTIES.len())
        .max_by(|&a, &b| auroc(a).total_cmp(&auroc(b)).then(a.cmp(&b)))
        .unwrap_or(0);
    let residuals = |k: usize, head: usize| -> Vec<f64> {
        targets[head]
            .iter()
            .zip(&out_of_fold[k][head])
            .map(|(t, p)| t - p)
            .collect()
    };
    let mut gt_residuals = residuals(best_gt, 0);
    let (low, high) = (
        quantile(&mut gt_residuals, INTERVAL.0),
        quantile(&mut gt_residuals, INTERVAL.1),
    );
    let mut failure_residuals = residuals(best_failure, 1);
    let failure_quantiles: Vec<f64> = (0..FAILURE_QUANTILES)
        .map(|i| {
            quantile(
                &mut failure_residuals,
                i as f64 / (FAILURE_QUANTILES - 1) as f64,
            )
        })
        .collect();
    let all = grams.total();
    let gt = design.raw(&all.solve(PENALTIES[best_gt], 0)?);
    let failure = design.raw(&all.solve(PENALTIES[best_failure], 1)?);
    let map = LatentMap {
        gt_to_pre: gt.signal_map(low, high),
        failure: failure.signal_map(failure_quantiles[2], failure_quantiles[18]),
        failure_residuals: failure_quantiles,
    };
    let heads = LatentHeads::new(gt.latent, failure.latent)?;
    let back = |t: f64| (t.exp() - LOG_OFFSET).max(0.0);
    let oof_gt = &out_of_fold[best_gt][0];
    let oof_failure = &out_of_fold[best_failure][1];
    Ok(LatentFit {
        out_of_fold: oof_gt
            .iter()
            .map(|&c| {
                (
                    back(c),
                    back(c + map.gt_to_pre.residual_low),
                    back(c + map.gt_to_pre.residual_high),
                )
            })
            .collect(),
        out_of_fold_risk: oof_failure
            .iter()
            .map(|&score| map.risk_of_score(score))
            .collect(),
        penalties: (PENALTIES[best_gt], PENALTIES[best_failure]),
        heads,
        map,
    })
}

/// The standardised design: one row per sample, the latent's columns, the signals', then 1.
struct Design {
    /// Latent channels.
    dim: usize,
    /// Row-major, `columns()` per row.
    rows: Vec<f64>,
    /// Column means and standard deviations (0: a constant column, left at zero).
    mean: Vec<f64>,
    sd: Vec<f64>,
}

/// One head's weights in the raw units: over the unit latent, over the signals, intercept.
struct RawHead {
    latent: Vec<f32>,
    signals: [f64; SIGNALS],
    intercept: f64,
}

impl RawHead {
    fn signal_map(&self, residual_low: f64, residual_high: f64) -> SignalMap {
        let [
            seam_gap,
            density_cv,
            missing_ratio_estimate,
            coarse_fine_consistency,
        ] = self.signals;
        SignalMap {
            intercept: self.intercept,
            seam_gap,
            density_cv,
            missing_ratio_estimate,
            coarse_fine_consistency,
            residual_low,
            residual_high,
        }
    }
}

impl Design {
    fn new(samples: &[LatentSample]) -> Result<Self, TrainError> {
        let dim = samples[0].latent.len();
        let columns = dim + SIGNALS + 1;
        let mut rows = Vec::with_capacity(samples.len() * columns);
        for (i, s) in samples.iter().enumerate() {
            let norm = s
                .latent
                .iter()
                .map(|&v| f64::from(v).powi(2))
                .sum::<f64>()
                .sqrt();
            let signals = [
                s.signals.seam_gap,
                s.signals.density_cv,
                s.signals.missing_ratio_estimate,
                s.signals.coarse_fine_consistency,
            ];
            if !(norm > 0.0 && norm.is_finite() && signals.iter().all(|v| v.is_finite())) {
                return Err(TrainError::Data(format!(
                    "answer {i} has a zero or non-finite latent or signal"
                )));
            }
            rows.extend(s.latent.iter().map(|&v| f64::from(v) / norm));
            rows.extend(signals);
            rows.push(1.0);
        }
        let n = samples.len() as f64;
        let mut mean = vec![0.0; columns];
        for r in rows.chunks_exact(columns) {
            for (m, x) in mean.iter_mut().zip(r) {
                *m += x / n;
            }
        }
        let mut sd = vec![0.0; columns];
        for r in rows.chunks_exact(columns) {
            for ((v, x), m) in sd.iter_mut().zip(r).zip(&mean) {
                *v += (x - m).powi(2) / n;
            }
        }
        let sd: Vec<f64> = sd
            .iter()
            .map(|&v| if v > 1e-24 { v.sqrt() } else { 0.0 })
            .collect();
        // The intercept's column stays 1.
        let (mut mean, mut sd) = (mean, sd);
        mean[columns - 1] = 0.0;
        sd[columns - 1] = 1.0;
        for r in rows.chunks_exact_mut(columns) {
            for ((x, m), s) in r.iter_mut().zip(&mean).zip(&sd) {
                *x = if *s > 0.0 { (*x - m) / s } else { 0.0 };
            }
        }
        Ok(Self {
            dim,
            rows,
            mean,
            sd,
        })
    }

    fn columns(&self) -> usize {
        self.dim + SIGNALS + 1
    }

    /// Each fold's Gram matrix (upper triangle) and right-hand sides of both targets.
    fn fold_grams(&self, folds: &[usize], targets: &[Vec<f64>; 2]) -> FoldGrams {
        let p = self.columns();
        let mut grams: Vec<Normal> = (0..FOLDS).map(|_| Normal::zeros(p)).collect();
        for (i, z) in self.rows.chunks_exact(p).enumerate() {
            let g = &mut grams[folds[i]];
            g.count += 1;
            for a in 0..p {
                let za = z[a];
                if za == 0.0 {
                    continue;
                }
                for (x, zb) in g.gram[a * p + a..(a + 1) * p].iter_mut().zip(&z[a..]) {
                    *x += za * zb;
                }
                g.rhs[0][a] += za * targets[0][i];
                g.rhs[1][a] += za * targets[1][i];
            }
        }
        FoldGrams { folds: grams }
    }

    /// Both targets predicted for every sample by the fit on the other folds
    /// (`complements[f]`: the normal equations of every fold but `f`).
    fn out_of_fold(
        &self,
        complements: &[Normal],
        folds: &[usize],
        lambda: f64,
    ) -> Result<[Vec<f64>; 2], TrainError> {
        let p = self.columns();
        let n = folds.len();
        let mut out = [vec![0.0; n], vec![0.0; n]];
        for (f, train) in complements.iter().enumerate() {
            if train.count == 0 || train.count == n {
                continue;
            }
            let factor = train.factor(lambda)?;
            let w = [factor.solve(&train.rhs[0]), factor.solve(&train.rhs[1])];
            for (i, z) in self.rows.chunks_exact(p).enumerate() {
                if folds[i] == f {
                    for (o, w) in out.iter_mut().zip(&w) {
                        o[i] = dot(z, w);
                    }
                }
            }
        }
        Ok(out)
    }

    /// Standardised weights back in raw units.
    fn raw(&self, w: &[f64]) -> RawHead {
        let p = self.columns();
        let c: Vec<f64> = (0..p)
            .map(|j| {
                if self.sd[j] > 0.0 {
                    w[j] / self.sd[j]
                } else {
                    0.0
                }
            })
            .collect();
        let intercept = w[p - 1] - (0..p - 1).map(|j| c[j] * self.mean[j]).sum::<f64>();
        RawHead {
            latent: c[..self.dim].iter().map(|&v| v as f32).collect(),
            signals: std::array::from_fn(|k| c[self.dim + k]),
            intercept,
        }
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Normal equations of a set of rows: ZᵀZ (upper triangle, row-major) and Zᵀy of both targets.
struct Normal {
    p: usize,
    count: usize,
    gram: Vec<f64>,
    rhs: [Vec<f64>; 2],
}

impl Normal {
    fn zeros(p: usize) -> Self {
        Self {
            p,
            count: 0,
            gram: vec![0.0; p * p],
            rhs: [vec![0.0; p], vec![0.0; p]],
        }
    }

    /// The Cholesky factor of ZᵀZ + λ·count·I (the intercept, the last column, unpenalised).
    fn factor(&self, lambda: f64) -> Result<Cholesky, TrainError> {
        let p = self.p;
        let ridge = lambda * self.count as f64;
        // Lower triangle, row-major: l[i][j] for j ≤ i, from the upper triangle of the Gram.
        let mut l = vec![0.0; p * p];
        for i in 0..p {
            for j in 0..=i {
                let mut a = self.gram[j * p + i];
                if i == j && i + 1 < p {
                    a += ridge;
                }
                a -= dot(&l[i * p..i * p + j], &l[j * p..j * p + j]);
                if i == j {
                    if a <= 0.0 {
                        return Err(TrainError::Data(
                            "the latent map's normal equations are singular".into(),
                        ));
                    }
                    l[i * p + i] = a.sqrt();
                } else {
                    l[i * p + j] = a / l[j * p + j];
                }
            }
        }
        Ok(Cholesky { p, l })
    }

    fn solve(&self, lambda: f64, head: usize) -> Result<Vec<f64>, TrainError> {
        Ok(self.factor(lambda)?.solve(&self.rhs[head]))
    }
}

/// Every fold's normal equations.
struct FoldGrams {
    folds: Vec<Normal>,
}

impl FoldGrams {
    /// The normal equations of every fold but `skip` (`FOLDS`: of all).
    fn without(&self, skip: usize) -> Normal {
        let p = self.folds[0].p;
        let mut sum = Normal::zeros(p);
        for (f, g) in self.folds.iter().enumerate() {
            if f == skip {
                continue;
            }
            sum.count += g.count;
            for (s, x) in sum.gram.iter_mut().zip(&g.gram) {
                *s += x;
            }
            for (s, r) in sum.rhs.iter_mut().zip(&g.rhs) {
                for (a, b) in s.iter_mut().zip(r) {
                    *a += b;
                }
            }
        }
        sum
    }

    fn total(&self) -> Normal {
        self.without(FOLDS)
    }

    /// For each fold, the normal equations of the others.
    fn complements(&self) -> Vec<Normal> {
        (0..FOLDS).map(|f| self.without(f)).collect()
    }
}

/// A lower-triangular Cholesky factor L (row-major) of a p × p matrix A = LLᵀ.
struct Cholesky {
    p: usize,
    l: Vec<f64>,
}

impl Cholesky {
    /// x with A x = b.
    fn solve(&self, b: &[f64]) -> Vec<f64> {
        let p = self.p;
        let mut y = vec![0.0; p];
        for i in 0..p {
            y[i] = (b[i] - dot(&self.l[i * p..i * p + i], &y[..i])) / self.l[i * p + i];
        }
        let mut x = vec![0.0; p];
        for i in (0..p).rev() {
            let tail: f64 = (i + 1..p).map(|k| self.l[k * p + i] * x[k]).sum();
            x[i] = (y[i] - tail) / self.l[i * p + i];
        }
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Samples whose ln Gt→Pre and failure score are linear in one channel of the unit
    /// latent, with deterministic noise.
    fn samples(n: usize) -> Vec<LatentSample> {
        (0..n)
            .map(|i| {
                let t = (i as f64 * 0.618).fract() * 2.0 - 1.0;
                let wobble = (i as f64 * 2.399).sin();
                let latent = vec![1.0, t as f32, 0.3 * wobble as f32, 0.0];
                // The law reads the unit latent's second channel.
                let u = t / (1.0 + t * t + 0.09 * wobble * wobble).sqrt();
                let gt = (-7.0 + 2.0 * u + 0.1 * wobble).exp();
                let copy = 0.01;
                let answer = copy * (1.5 * u + 0.2 * (i as f64 * 1.3).cos()).exp();
                LatentSample {
                    latent,
                    signals: FreeSignals {
                        seam_gap: 0.01,
                        density_cv: 0.3 + 0.01 * wobble,
                        missing_ratio_estimate: 0.2,
                        coarse_fine_consistency: 0.0,
                    },
                    gt_to_pre: gt,
                    answer,
                    copy,
                    fold: i,
                }
            })
            .collect()
    }

    #[test]
    fn the_heads_recover_a_latent_law_and_the_folds_hold_their_interval() {
        let set = samples(200);
        let fit = fit(&set).unwrap();
        // The interval holds about 80 % of the out-of-fold answers.
        let held = set
            .iter()
            .zip(&fit.out_of_fold)
            .filter(|(s, (_, lo, hi))| *lo <= s.gt_to_pre && s.gt_to_pre <= *hi)
            .count();
        assert!((150..=170).contains(&held), "{held} of 200");
        // The served map (heads + signals) predicts a fresh answer's Gt→Pre.
        let calibration = aranet_core::calibration::Calibration {
            gt_to_pre: 0.0,
            gt_to_pre_low: 0.0,
            gt_to_pre_high: 0.0,
            samples: 0,
            signal_map: None,
            latent_map: Some(fit.map.clone()),
        };
        for t in [-0.5f32, 0.7] {
            let terms = fit.heads.terms(&[1.0, t, 0.0, 0.0]).unwrap();
            let s = &set[0].signals;
            let e = calibration.expect(s, Some(&terms));
            // (1, t, 0, 0) scales to length 1 first.
            let unit_t = f64::from(t) / (1.0 + f64::from(t * t)).sqrt();
            let want = (-7.0 + 2.0 * unit_t).exp();
            assert!((e.value / want).ln().abs() < 0.35, "t {t}: {e:?} vs {want}");
            let risk = calibration.failure_risk(s, Some(&terms)).unwrap();
            assert!((0.0..=1.0).contains(&risk));
            assert_eq!(t > 0.0, risk > 0.5, "t {t}: risk {risk}");
        }
        // The failure score ranks the failures on the folds.
        let ranked: Vec<(f32, bool)> = fit
            .out_of_fold_risk
            .iter()
            .zip(&set)
            .map(|(&r, s)| (r as f32, s.worse_than_copy()))
            .collect();
        assert!(crate::hole_gate::auc(&ranked) > 0.9);
    }

    #[test]
    fn too_few_or_mixed_latents_are_refused() {
        assert!(fit(&samples(5)).is_err());
        let mut set = samples(40);
        set[3].latent.push(1.0);
        assert!(fit(&set).is_err());
        let mut set = samples(40);
        set[3].latent = vec![0.0; 4];
        assert!(fit(&set).is_err());
    }
}
