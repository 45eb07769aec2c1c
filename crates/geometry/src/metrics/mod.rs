//! Completion quality against a reference cloud (docs/metrics.md): PF-Net's Gt→Pre and Pre→Gt,
//! Chamfer L1/L2, F-score@τ, Hausdorff and the Earth Mover's Distance.
//!
//! On a prediction P and a ground truth G, with d(x, Y) = min_{y∈Y} ‖x−y‖:
//! - `gt_to_pre` = mean_{g∈G} d(g, P)², `pre_to_gt` = mean_{p∈P} d(p, G)² (squared, as
//!   PF-Net's `show_CD`; its tables print these ×1000);
//! - `chamfer_l2` = gt_to_pre + pre_to_gt; `chamfer_l1` = (mean_P d + mean_G d) / 2 (PCN's);
//! - F-score@τ: precision = share of P with d(p, G) < τ, recall = share of G with d(g, P) < τ,
//!   F = 2PR/(P+R), 0 when both are 0;
//! - Hausdorff = max(max_P d(p, G), max_G d(g, P));
//! - EMD = min over bijections σ: P→G of mean ‖p − σ(p)‖ (see [`emd`]).
//!
//! Every nearest-distance metric comes from one two-way pass, [`NearestDistances`]; means
//! accumulate in f64. Definitions and measured performance: `docs/metrics.md`.

mod emd;
pub mod quality;

pub use emd::{EMD_MAX_POINTS, EMD_REL_TOLERANCE, EmdCost, EmdResult, emd};

use std::fmt;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cloud::Point;
use crate::cloud::knn::{self, KnnError};

/// Which of the two clouds a metric error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The predicted (completed) cloud P.
    Prediction,
    /// The ground-truth (reference) cloud G.
    GroundTruth,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Role::Prediction => "predicted",
            Role::GroundTruth => "ground-truth",
        })
    }
}

/// Inputs a metric cannot be computed on.
#[derive(Debug, Error, PartialEq)]
pub enum MetricsError {
    /// A cloud is empty, has a non-finite coordinate, or is too large to index.
    #[error("{role} cloud: {source}")]
    Cloud {
        /// The offending cloud.
        role: Role,
        /// What is wrong with it.
        source: KnnError,
    },
    /// EMD is a bijection, so it needs clouds of equal size.
    #[error("EMD needs equal sizes, got {pred} predicted and {gt} ground-truth points")]
    SizeMismatch {
        /// Points in the prediction.
        pred: usize,
        /// Points in the ground truth.
        gt: usize,
    },
    /// EMD holds an n×n cost matrix, so n is capped at [`EMD_MAX_POINTS`].
    #[error("EMD is limited to {max} points per cloud, got {got}")]
    TooLarge {
        /// Points per cloud asked for.
        got: usize,
        /// The limit.
        max: usize,
    },
    /// Coordinates so large that squared distances overflow f32 (rescale the clouds first).
    #[error("EMD costs overflow f32: coordinates too large, rescale the clouds")]
    CostOverflow,
    /// The F-score threshold τ must be finite and positive.
    #[error("F-score threshold must be finite and > 0, got {0}")]
    InvalidThreshold(f64),
}

/// Checks one cloud, naming it in the error.
fn check(points: &[Point], role: Role) -> Result<(), MetricsError> {
    knn::check_points(points).map_err(|source| MetricsError::Cloud { role, source })
}

/// The reference-based quality block of a response (docs/api.md), in the clouds' units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReferenceMetrics {
    /// mean over G of the squared distance to the nearest point of P.
    pub gt_to_pre: f64,
    /// mean over P of the squared distance to the nearest point of G.
    pub pre_to_gt: f64,
    /// `gt_to_pre + pre_to_gt`.
    pub chamfer_l2: f64,
    /// Mean of the two directed mean (unsquared) nearest distances, halved (PCN's CD-L1).
    pub chamfer_l1: f64,
    /// F-score at the threshold the metrics were asked with.
    pub f_score: f64,
    /// Symmetric Hausdorff distance.
    pub hausdorff: f64,
    /// Euclidean-cost EMD, present only when asked for (it costs O(n²) memory and more time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub emd: Option<f64>,
}

impl ReferenceMetrics {
    /// The same metrics in units `scale` times larger (e.g. normalised → millimetres with the
    /// normalisation's scale): squared terms scale by `scale²`, distances by `scale`; the
    /// F-score is unchanged (its τ is taken to scale with the clouds).
    pub fn rescaled(&self, scale: f64) -> Self {
        let s2 = scale * scale;
        Self {
            gt_to_pre: self.gt_to_pre * s2,
            pre_to_gt: self.pre_to_gt * s2,
            chamfer_l2: self.chamfer_l2 * s2,
            chamfer_l1: self.chamfer_l1 * scale,
            f_score: self.f_score,
            hausdorff: self.hausdorff * scale,
            emd: self.emd.map(|e| e * scale),
        }
    }
}

/// What [`reference_metrics`] computes beyond the nearest-distance metrics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricOptions {
    /// F-score threshold τ in the clouds' units (default 0.01: 1 % of the unit sphere's radius).
    pub f_score_threshold: f64,
    /// Also compute the Euclidean EMD (needs equal sizes ≤ [`EMD_MAX_POINTS`]).
    pub emd: bool,
}

impl Default for MetricOptions {
    fn default() -> Self {
        Self {
            f_score_threshold: 0.01,
            emd: false,
        }
    }
}

/// Precision, recall and their harmonic mean at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FScore {
    /// Share of P within τ of G.
    pub precision: f64,
    /// Share of G within τ of P.
    pub recall: f64,
    /// 2PR/(P+R), 0 when both are 0.
    pub f: f64,
}

/// Squared nearest distances in both directions between a prediction and a ground truth:
/// the single pass every Chamfer-type metric is computed from.
#[derive(Debug, Clone, PartialEq)]
pub struct NearestDistances {
    /// For each predicted point, squared distance to the nearest ground-truth point.
    pub pred_to_gt: Vec<f32>,
    /// For each ground-truth point, squared distance to the nearest predicted point.
    pub gt_to_pred: Vec<f32>,
}

impl NearestDistances {
    /// Runs the two-way nearest pass; fails on an empty or non-finite cloud.
    pub fn compute(pred: &[Point], gt: &[Point]) -> Result<Self, MetricsError> {
        check(pred, Role::Prediction)?;
        check(gt, Role::GroundTruth)?;
        // Both clouds are checked, so what remains is the size limit of the tree index.
        let (pred_to_gt, gt_to_pred) =
            knn::mutual_nearest_dist_sq(pred, gt).map_err(|source| MetricsError::Cloud {
                role: if pred.len() >= gt.len() {
                    Role::Prediction
                } else {
                    Role::GroundTruth
                },
                source,
            })?;
        Ok(Self {
            pred_to_gt,
            gt_to_pred,
        })
    }

    /// PF-Net's Gt→Pre: mean squared distance from G to P.
    pub fn gt_to_pre(&self) -> f64 {
        mean(self.gt_to_pred.iter().map(|&d| f64::from(d)))
    }

    /// PF-Net's Pre→Gt: mean squared distance from P to G.
    pub fn pre_to_gt(&self) -> f64 {
        mean(self.pred_to_gt.iter().map(|&d| f64::from(d)))
    }

    /// Chamfer L2: `gt_to_pre + pre_to_gt`.
    pub fn chamfer_l2(&self) -> f64 {
        self.gt_to_pre() + self.pre_to_gt()
    }

    /// Chamfer L1 (PCN): mean of the two directed mean Euclidean nearest distances.
    pub fn chamfer_l1(&self) -> f64 {
        let dir = |v: &[f32]| mean(v.iter().map(|&d| f64::from(d).sqrt()));
        (dir(&self.pred_to_gt) + dir(&self.gt_to_pred)) / 2.0
    }

    /// Precision, recall and F at threshold `tau` (strict: a point counts when d < τ).
    pub fn f_score(&self, tau: f64) -> FScore {
        let share = |v: &[f32]| {
            let hits = v.iter().filter(|&&d| f64::from(d).sqrt() < tau).count();
            hits as f64 / v.len() as f64
        };
        let (precision, recall) = (share(&self.pred_to_gt), share(&self.gt_to_pred));
        let f = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            0.0
        };
        FScore {
            precision,
            recall,
            f,
        }
    }

    /// Symmetric Hausdorff distance: the largest nearest distance in either direction.
    pub fn hausdorff(&self) -> f64 {
        let max = self
            .pred_to_gt
            .iter()
            .chain(&self.gt_to_pred)
            .fold(0.0f32, |m, &d| m.max(d));
        f64::from(max).sqrt()
    }

    /// Every nearest-distance metric at F-score threshold `tau`, EMD left out.
    pub fn metrics(&self, tau: f64) -> ReferenceMetrics {
        let (gt_to_pre, pre_to_gt) = (self.gt_to_pre(), self.pre_to_gt());
        ReferenceMetrics {
            gt_to_pre,
            pre_to_gt,
            chamfer_l2: gt_to_pre + pre_to_gt,
            chamfer_l1: self.chamfer_l1(),
            f_score: self.f_score(tau).f,
            hausdorff: self.hausdorff(),
            emd: None,
        }
    }
}

/// All reference metrics of prediction `pred` against ground truth `gt` from one two-way
/// nearest pass, plus the Euclidean EMD when `options.emd` is set.
pub fn reference_metrics(
    pred: &[Point],
    gt: &[Point],
    options: &MetricOptions,
) -> Result<ReferenceMetrics, MetricsError> {
    let tau = options.f_score_threshold;
    if !(tau.is_finite() && tau > 0.0) {
        return Err(MetricsError::InvalidThreshold(tau));
    }
    let mut m = NearestDistances::compute(pred, gt)?.metrics(tau);
    if options.emd {
        m.emd = Some(emd(pred, gt, EmdCost::Euclidean)?.mean_cost);
    }
    Ok(m)
}

/// Mean of a non-empty sequence, accumulated in f64.
fn mean(values: impl ExactSizeIterator<Item = f64>) -> f64 {
    let n = values.len();
    values.sum::<f64>() / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::CloudError;

    fn grid(n: usize) -> Vec<Point> {
        let mut v = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    v.push([i as f32, j as f32, k as f32]);
                }
            }
        }
        v
    }

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-30)
    }

    #[test]
    fn identical_clouds_score_zero_and_perfect() {
        let g = grid(5);
        let opts = MetricOptions {
            emd: true,
            ..MetricOptions::default()
        };
        let m = reference_metrics(&g, &g, &opts).unwrap();
        assert_eq!(
            m,
            ReferenceMetrics {
                gt_to_pre: 0.0,
                pre_to_gt: 0.0,
                chamfer_l2: 0.0,
                chamfer_l1: 0.0,
                f_score: 1.0,
                hausdorff: 0.0,
                emd: Some(0.0),
            }
        );
    }

    #[test]
    fn translation_by_d_gives_d_everywhere() {
        let pred = grid(4);
        let d = 0.1f32;
        let gt: Vec<Point> = pred.iter().map(|p| [p[0] + d, p[1], p[2]]).collect();
        let opts = MetricOptions {
            f_score_threshold: 0.2,
            emd: true,
        };
        let m = reference_metrics(&pred, &gt, &opts).unwrap();
        // Each x + 0.1 is rounded in f32: allow that rounding, not more.
        let d = f64::from(d);
        assert!(close(m.gt_to_pre, d * d, 1e-5), "{m:?}");
        assert!(close(m.pre_to_gt, d * d, 1e-5), "{m:?}");
        assert!(close(m.chamfer_l2, 2.0 * d * d, 1e-5), "{m:?}");
        assert!(close(m.chamfer_l1, d, 1e-5), "{m:?}");
        assert!(close(m.hausdorff, d, 1e-5), "{m:?}");
        assert!(close(m.emd.unwrap(), d, 1e-4), "{m:?}");
        assert_eq!(m.f_score, 1.0);
        let nd = NearestDistances::compute(&pred, &gt).unwrap();
        assert_eq!(nd.f_score(0.05).f, 0.0);
    }

    #[test]
    fn one_point_each() {
        let m = reference_metrics(
            &[[0.0, 0.0, 0.0]],
            &[[3.0, 4.0, 0.0]],
            &MetricOptions {
                f_score_threshold: 6.0,
                emd: true,
            },
        )
        .unwrap();
        assert_eq!((m.gt_to_pre, m.pre_to_gt, m.chamfer_l2), (25.0, 25.0, 50.0));
        assert_eq!((m.chamfer_l1, m.hausdorff, m.emd), (5.0, 5.0, Some(5.0)));
        assert_eq!(m.f_score, 1.0);
    }

    #[test]
    fn asymmetric_directions_and_f_score() {
        // P = {0, 10}, G = {0}: P→G sees the outlier, G→P does not.
        let pred = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]];
        let gt = [[0.0, 0.0, 0.0]];
        let nd = NearestDistances::compute(&pred, &gt).unwrap();
        assert_eq!((nd.pre_to_gt(), nd.gt_to_pre()), (50.0, 0.0));
        assert_eq!(nd.chamfer_l1(), 2.5);
        assert_eq!(nd.hausdorff(), 10.0);
        let f = nd.f_score(1.0);
        assert_eq!((f.precision, f.recall), (0.5, 1.0));
        assert!(close(f.f, 2.0 / 3.0, 1e-12));
    }

    #[test]
    fn bad_inputs_are_errors() {
        let ok = [[0.0f32; 3]];
        let opts = MetricOptions::default();
        let empty = MetricsError::Cloud {
            role: Role::GroundTruth,
            source: KnnError::Cloud(CloudError::Empty),
        };
        assert_eq!(reference_metrics(&ok, &[], &opts), Err(empty));
        let nan = [[0.0, 0.0, 0.0], [0.0, f32::NAN, 0.0]];
        assert_eq!(
            reference_metrics(&nan, &ok, &opts),
            Err(MetricsError::Cloud {
                role: Role::Prediction,
                source: KnnError::Cloud(CloudError::NonFinite { index: 1 }),
            })
        );
        let inf = [[f32::INFINITY, 0.0, 0.0]];
        assert!(reference_metrics(&ok, &inf, &opts).is_err());
        let bad_tau = MetricOptions {
            f_score_threshold: f64::NAN,
            emd: false,
        };
        assert!(matches!(
            reference_metrics(&ok, &ok, &bad_tau),
            Err(MetricsError::InvalidThreshold(_))
        ));
        let emd_opts = MetricOptions { emd: true, ..opts };
        assert_eq!(
            reference_metrics(&ok, &[[0.0; 3], [1.0; 3]], &emd_opts),
            Err(MetricsError::SizeMismatch { pred: 1, gt: 2 })
        );
    }

    #[test]
    fn serialises_without_emd_unless_computed() {
        let g = grid(2);
        let m = reference_metrics(&g, &g, &MetricOptions::default()).unwrap();
        let json = serde_json::to_value(m).unwrap();
        assert!(json.get("emd").is_none());
        assert_eq!(json["f_score"], 1.0);
        let back: ReferenceMetrics = serde_json::from_value(json).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn rescaling_follows_units() {
        let m = reference_metrics(
            &[[0.0; 3]],
            &[[1.0, 0.0, 0.0]],
            &MetricOptions {
                f_score_threshold: 0.5,
                emd: true,
            },
        )
        .unwrap()
        .rescaled(10.0);
        assert_eq!(
            (m.gt_to_pre, m.chamfer_l2, m.chamfer_l1),
            (100.0, 200.0, 10.0)
        );
        assert_eq!((m.hausdorff, m.emd, m.f_score), (10.0, Some(10.0), 0.0));
    }
}
