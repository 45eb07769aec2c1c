//! Calibration of the reference-free signals to an expected Gt→Pre (docs/api.md, D-train-6
//! `expected_gt_to_pre`): a log-linear least-squares map
//! `ln(Gt→Pre + ε) ≈ intercept + Σ wᵢ·signalᵢ` over the four [`FreeSignals`], fitted on
//! held-out completions whose true Gt→Pre is known, with an interval from the empirical
//! quantiles of the fit's residuals. The offset ε = [`LOG_OFFSET`] keeps scans with nothing
//! missing (Gt→Pre exactly 0) from dominating the fit in log space. A model without a fitted
//! map answers its constant held-out interval.
//!
//! The fit standardises the signals and adds a small ridge term, so a signal that is constant
//! on the fitting set (or collinear with another) gets weight zero instead of blowing up.
//!
//! A model with latent heads carries a [`LatentMap`] as well: the same log-linear form with the
//! latent's own term ([`LatentTerms`]) added, and a second map of the same kind whose value is
//! a failure score, ln of the answer's missing-region Chamfer over that of the scan's own
//! points, turned into a probability by its out-of-fold residuals (D-train-27). Both are
//! fitted by `aranet calibrate --answers`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::completer::LatentTerms;
use aranet_geometry::metrics::quality::FreeSignals;

/// Ridge penalty on the standardised weights (relative to the sample count).
const RIDGE: f64 = 1e-3;
/// Quantiles of the interval.
const INTERVAL: (f64, f64) = (0.1, 0.9);
/// ε of the log-linear map: Gt→Pre is fitted as ln(Gt→Pre + ε). 1e-5 in normalised units² is
/// an RMS gap of 0.003 of the scan's radius, well under the point spacing of a 2048-point
/// scan (≈ 0.05): below it a completion counts as exact.
pub const LOG_OFFSET: f64 = 1e-5;
/// Signals the map reads (the order of [`signal_vector`]).
const SIGNALS: usize = 4;

/// Why a calibration cannot be fitted.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrationError {
    /// Fewer held-out completions than the map has terms.
    #[error("a calibration needs at least {need} held-out completions, got {got}")]
    TooFew {
        /// Completions needed.
        need: usize,
        /// Completions given.
        got: usize,
    },
    /// A signal or a Gt→Pre that is NaN or infinite.
    #[error("held-out completion {0} has a non-finite signal or Gt→Pre")]
    NonFinite(usize),
}

/// A calibrated expectation: central value and interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Expected {
    /// Central estimate.
    pub value: f64,
    /// Lower end of the interval.
    pub low: f64,
    /// Upper end of the interval.
    pub high: f64,
}

impl Expected {
    /// Whether `x` lies in `[low, high]`.
    pub fn covers(&self, x: f64) -> bool {
        self.low <= x && x <= self.high
    }
}

/// The fitted log-linear map from the signals to Gt→Pre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SignalMap {
    /// Intercept of ln Gt→Pre.
    pub intercept: f64,
    /// Weight of `seam_gap`.
    pub seam_gap: f64,
    /// Weight of `density_cv`.
    pub density_cv: f64,
    /// Weight of `missing_ratio_estimate`.
    pub missing_ratio_estimate: f64,
    /// Weight of `coarse_fine_consistency`.
    pub coarse_fine_consistency: f64,
    /// Lower residual quantile (ln(actual + ε) − fitted) on the fitting set.
    pub residual_low: f64,
    /// Upper residual quantile on the fitting set.
    pub residual_high: f64,
}

impl SignalMap {
    fn weights(&self) -> [f64; SIGNALS] {
        [
            self.seam_gap,
            self.density_cv,
            self.missing_ratio_estimate,
            self.coarse_fine_consistency,
        ]
    }

    /// The map's value for the signals `s`.
    pub fn log_value(&self, s: &FreeSignals) -> f64 {
        let x = signal_vector(s);
        self.intercept
            + self
                .weights()
                .iter()
                .zip(x)
                .map(|(w, x)| w * x)
                .sum::<f64>()
    }
}

/// Held-out calibration of a model's Gt→Pre (normalised units), reported as
/// `expected_gt_to_pre` in every answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// Median Gt→Pre on the held-out set.
    pub gt_to_pre: f64,
    /// Lower end of the interval (e.g. 10th percentile).
    pub gt_to_pre_low: f64,
    /// Upper end of the interval (e.g. 90th percentile).
    pub gt_to_pre_high: f64,
    /// Held-out clouds it was measured on.
    #[serde(default)]
    pub samples: usize,
    /// The map from the answer's signals; without it every answer gets the interval above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal_map: Option<SignalMap>,
    /// The maps that also read the latent; used where the answer carries latent terms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_map: Option<LatentMap>,
}

/// The calibration's maps with the latent's terms ([`LatentTerms`]) added to the signals'.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentMap {
    /// ln(Gt→Pre + ε) minus the latent's term, from the signals, with its out-of-fold residual
    /// quantiles.
    pub gt_to_pre: SignalMap,
    /// The failure score minus the latent's term, from the signals.
    pub failure: SignalMap,
    /// Out-of-fold residuals of the failure score at evenly spaced quantiles (0 to 1),
    /// ascending: their distribution turns a score into a probability.
    pub failure_residuals: Vec<f64>,
}

impl LatentMap {
    /// The probability that the answer's predicted points lie farther from the part than the
    /// scan's own points would: the share of residuals `r` with `score + r > 0`.
    fn failure_risk(&self, signals: &FreeSignals, latent: &LatentTerms) -> f64 {
        self.risk_of_score(self.failure.log_value(signals) + f64::from(latent.failure))
    }

    /// The probability that a failure score of `score` hides a failure (a true score above 0).
    pub fn risk_of_score(&self, score: f64) -> f64 {
        1.0 - cdf(&self.failure_residuals, -score)
    }
}

/// The distribution function at `x` of the distribution whose evenly spaced quantiles are
/// `q` (ascending), interpolated linearly between them; 0.5 for an empty `q`.
fn cdf(q: &[f64], x: f64) -> f64 {
    let (Some(&first), Some(&last)) = (q.first(), q.last()) else {
        return 0.5;
    };
    if q.len() == 1 {
        return if x < first { 0.0 } else { 1.0 };
    }
    if x <= first {
        return 0.0;
    }
    if x >= last {
        return 1.0;
    }
    let i = q.partition_point(|&v| v <= x).clamp(1, q.len() - 1);
    let (lo, hi) = (q[i - 1], q[i]);
    let within = if hi > lo { (x - lo) / (hi - lo) } else { 1.0 };
    ((i - 1) as f64 + within) / (q.len() - 1) as f64
}

impl Calibration {
    /// Fits the map and the constant interval on held-out `(signals, true Gt→Pre)` pairs.
    pub fn fit(held_out: &[(FreeSignals, f64)]) -> Result<Self, CalibrationError> {
        let need = SIGNALS + 2;
        if held_out.len() < need {
            return Err(CalibrationError::TooFew {
                need,
                got: held_out.len(),
            });
        }
        if let Some(i) = held_out
            .iter()
            .position(|(s, g)| !g.is_finite() || !signal_vector(s).iter().all(|v| v.is_finite()))
        {
            return Err(CalibrationError::NonFinite(i));
        }
        let targets: Vec<f64> = held_out.iter().map(|(_, g)| log_gt(*g)).collect();
        let rows: Vec<[f64; SIGNALS]> = held_out.iter().map(|(s, _)| signal_vector(s)).collect();
        let (intercept, weights) = ridge_fit(&rows, &targets);
        let mut map = SignalMap {
            intercept,
            seam_gap: weights[0],
            density_cv: weights[1],
            missing_ratio_estimate: weights[2],
            coarse_fine_consistency: weights[3],
            residual_low: 0.0,
            residual_high: 0.0,
        };
        let mut residuals: Vec<f64> = held_out
            .iter()
            .zip(&targets)
            .map(|((s, _), t)| t - map.log_value(s))
            .collect();
        map.residual_low = quantile(&mut residuals, INTERVAL.0);
        map.residual_high = quantile(&mut residuals, INTERVAL.1);
        let mut values: Vec<f64> = held_out.iter().map(|(_, g)| *g).collect();
        Ok(Self {
            gt_to_pre: quantile(&mut values, 0.5),
            gt_to_pre_low: quantile(&mut values, INTERVAL.0),
            gt_to_pre_high: quantile(&mut values, INTERVAL.1),
            samples: held_out.len(),
            signal_map: Some(map),
            latent_map: None,
        })
    }

    /// The expected Gt→Pre of an answer with these signals and, where the model has latent
    /// heads, the latent's terms (the latent map when the calibration has one).
    pub fn expect(&self, signals: &FreeSignals, latent: Option<&LatentTerms>) -> Expected {
        let (map, term) = match (&self.latent_map, latent) {
            (Some(m), Some(t)) => (&m.gt_to_pre, f64::from(t.gt_to_pre)),
            _ => match &self.signal_map {
                Some(map) => (map, 0.0),
                None => return self.constant(),
            },
        };
        let centre = map.log_value(signals) + term;
        let back = |t: f64| (t.exp() - LOG_OFFSET).max(0.0);
        Expected {
            value: back(centre),
            low: back(centre + map.residual_low),
            high: back(centre + map.residual_high),
        }
    }

    /// The probability that the answer is worse than copying the scan ([`LatentMap`]); `None`
    /// without a latent map or latent terms.
    pub fn failure_risk(&self, signals: &FreeSignals, latent: Option<&LatentTerms>) -> Option<f64> {
        Some(self.latent_map.as_ref()?.failure_risk(signals, latent?))
    }

    /// The constant held-out interval (what a model without a signal map answers).
    pub fn constant(&self) -> Expected {
        Expected {
            value: self.gt_to_pre,
            low: self.gt_to_pre_low,
            high: self.gt_to_pre_high,
        }
    }
}

/// ln(Gt→Pre + ε), the quantity the map is fitted to (negative Gt→Pre counts as 0).
pub fn log_gt(gt_to_pre: f64) -> f64 {
    (gt_to_pre.max(0.0) + LOG_OFFSET).ln()
}

/// The signals in the map's order.
fn signal_vector(s: &FreeSignals) -> [f64; SIGNALS] {
    [
        s.seam_gap,
        s.density_cv,
        s.missing_ratio_estimate,
        s.coarse_fine_consistency,
    ]
}

/// The `q` quantile (linear interpolation) of `v`, which it sorts; 0 for an empty `v`.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let pos = (v.len() - 1) as f64 * q;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
}

/// Ridge regression on standardised columns, returned in raw units: (intercept, weights).
fn ridge_fit(rows: &[[f64; SIGNALS]], y: &[f64]) -> (f64, [f64; SIGNALS]) {
    let n = rows.len() as f64;
    let mut mean = [0.0; SIGNALS];
    for r in rows {
        for (m, x) in mean.iter_mut().zip(r) {
            *m += x / n;
        }
    }
    let mut sd = [0.0; SIGNALS];
    for r in rows {
        for j in 0..SIGNALS {
            sd[j] += (r[j] - mean[j]).powi(2) / n;
        }
    }
    let sd = sd.map(|v| if v > 1e-24 { v.sqrt() } else { 0.0 });
    let y_mean = y.iter().sum::<f64>() / n;
    // Normal equations (ZᵀZ + λnI) w = Zᵀ(y − ȳ) on the standardised columns Z; a constant
    // column is all zeros, so the ridge term alone pins its weight to 0.
    let mut a = [[0.0; SIGNALS]; SIGNALS];
    let mut b = [0.0; SIGNALS];
    for (r, &t) in rows.iter().zip(y) {
        let z: [f64; SIGNALS] = std::array::from_fn(|j| {
            if sd[j] > 0.0 {
                (r[j] - mean[j]) / sd[j]
            } else {
                0.0
            }
        });
        for i in 0..SIGNALS {
            b[i] += z[i] * (t - y_mean);
            for j in 0..SIGNALS {
                a[i][j] += z[i] * z[j];
            }
        }
    }
    for (i, row) in a.iter_mut().enumerate() {
        row[i] += RIDGE * n;
    }
    let w_std = solve(a, b);
    let weights: [f64; SIGNALS] =
        std::array::from_fn(|j| if sd[j] > 0.0 { w_std[j] / sd[j] } else { 0.0 });
    let intercept = y_mean - (0..SIGNALS).map(|j| weights[j] * mean[j]).sum::<f64>();
    (intercept, weights)
}

/// Solves the symmetric positive definite system `a x = b` (Gaussian elimination with
/// partial pivoting; the ridge term keeps it well conditioned).
fn solve(mut a: [[f64; SIGNALS]; SIGNALS], mut b: [f64; SIGNALS]) -> [f64; SIGNALS] {
    for col in 0..SIGNALS {
        let pivot = (col..SIGNALS)
            .max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))
            .unwrap_or(col);
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (pivot_row, pivot_b) = (a[col], b[col]);
        for row in col + 1..SIGNALS {
            let f = a[row][col] / pivot_row[col];
            for (x, p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *x -= f * p;
            }
            b[row] -= f * pivot_b;
        }
    }
    let mut x = [0.0; SIGNALS];
    for row in (0..SIGNALS).rev() {
        let tail: f64 = (row + 1..SIGNALS).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - tail) / a[row][row];
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    fn signals(seam: f64, cv: f64, missing: f64, consistency: f64) -> FreeSignals {
        FreeSignals {
            seam_gap: seam,
            density_cv: cv,
            missing_ratio_estimate: missing,
            coarse_fine_consistency: consistency,
        }
    }

    /// Held-out pairs whose ln Gt→Pre is exactly linear in the seam gap and the missing share.
    fn linear_set() -> Vec<(FreeSignals, f64)> {
        (0..40)
            .map(|i| {
                let seam = 0.01 + 0.002 * (i % 7) as f64;
                let missing = 0.1 + 0.01 * (i % 11) as f64;
                let s = signals(seam, 0.3, missing, 0.001 * (i % 3) as f64);
                (s, (-6.0 + 40.0 * seam + 3.0 * missing).exp() - LOG_OFFSET)
            })
            .collect()
    }

    #[test]
    fn recovers_a_log_linear_law() {
        let set = linear_set();
        let c = Calibration::fit(&set).unwrap();
        let map = c.signal_map.as_ref().unwrap();
        assert!((map.seam_gap - 40.0).abs() < 1.0, "{map:?}");
        assert!((map.missing_ratio_estimate - 3.0).abs() < 0.2, "{map:?}");
        assert_eq!(map.density_cv, 0.0, "a constant signal gets no weight");
        for (s, g) in &set {
            let e = c.expect(s, None);
            assert!((e.value / g - 1.0).abs() < 0.05, "{e:?} vs {g}");
            assert!(e.low <= e.value && e.value <= e.high);
        }
    }

    #[test]
    fn interval_covers_about_eighty_percent_of_noisy_data() {
        let mut set = linear_set();
        for (i, (_, g)) in set.iter_mut().enumerate() {
            // Deterministic ±30 % multiplicative noise.
            *g *= 1.0 + 0.3 * ((i as f64 * 2.399).sin());
        }
        let c = Calibration::fit(&set).unwrap();
        let covered = set
            .iter()
            .filter(|(s, g)| c.expect(s, None).covers(*g))
            .count();
        assert!((28..=36).contains(&covered), "{covered} of 40");
        let constant = c.constant();
        assert!(constant.low < constant.value && constant.value < constant.high);
    }

    #[test]
    fn refuses_too_few_and_non_finite() {
        let set = linear_set();
        assert_eq!(
            Calibration::fit(&set[..3]),
            Err(CalibrationError::TooFew { need: 6, got: 3 })
        );
        let mut bad = set.clone();
        bad[5].1 = f64::NAN;
        assert_eq!(Calibration::fit(&bad), Err(CalibrationError::NonFinite(5)));
    }

    #[test]
    fn without_a_map_the_constant_interval_is_answered() {
        let c = Calibration {
            gt_to_pre: 0.002,
            gt_to_pre_low: 0.001,
            gt_to_pre_high: 0.004,
            samples: 10,
            signal_map: None,
            latent_map: None,
        };
        assert_eq!(c.expect(&signals(1.0, 1.0, 1.0, 1.0), None), c.constant());
    }

    #[test]
    fn the_latent_map_adds_the_latent_terms_and_turns_the_failure_score_into_a_probability() {
        let mut c = Calibration::fit(&linear_set()).unwrap();
        let s = signals(0.02, 0.3, 0.15, 0.0);
        let flat = |intercept| SignalMap {
            intercept,
            seam_gap: 0.0,
            density_cv: 0.0,
            missing_ratio_estimate: 0.0,
            coarse_fine_consistency: 0.0,
            residual_low: -0.5,
            residual_high: 0.5,
        };
        let terms = LatentTerms {
            gt_to_pre: -1.0,
            failure: 0.25,
        };
        assert_eq!(c.failure_risk(&s, Some(&terms)), None);
        let by_signals = c.expect(&s, Some(&terms));
        c.latent_map = Some(LatentMap {
            gt_to_pre: flat(-5.0),
            failure: flat(-0.5),
            // Residuals evenly spread over [-1, 1].
            failure_residuals: (0..=20).map(|i| -1.0 + 0.1 * f64::from(i)).collect(),
        });
        // Without latent terms the signal map answers.
        assert_eq!(c.expect(&s, None), by_signals);
        assert_eq!(c.failure_risk(&s, None), None);
        let e = c.expect(&s, Some(&terms));
        assert!(
            (e.value - ((-6.0f64).exp() - LOG_OFFSET)).abs() < 1e-9,
            "{e:?}"
        );
        assert!(
            (e.high - ((-5.5f64).exp() - LOG_OFFSET)).abs() < 1e-9,
            "{e:?}"
        );
        // Score −0.25: P(−0.25 + r > 0) = P(r > 0.25) = 0.375.
        let risk = c.failure_risk(&s, Some(&terms)).unwrap();
        assert!((risk - 0.375).abs() < 1e-9, "{risk}");
        let sure = LatentTerms {
            gt_to_pre: 0.0,
            failure: 5.0,
        };
        assert_eq!(c.failure_risk(&s, Some(&sure)), Some(1.0));
        assert_eq!(cdf(&[], 0.0), 0.5);
        assert_eq!(cdf(&[1.0], 0.5), 0.0);
        assert_eq!(cdf(&[0.0, 1.0, 1.0, 2.0], 1.0), 2.0 / 3.0);
    }
}
