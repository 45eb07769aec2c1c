//! Scoring a prediction against its target in both frames of the evaluation — the scan's
//! normalised frame (what the service sees) and the complete part's unit sphere (PF-Net's) —
//! and the per-family rows with standard errors.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::TrainError;
use aranet_geometry::cloud::Point;
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::metrics::NearestDistances;

/// F-score thresholds of every table, in the frame's units (the unit sphere's radius is 1).
pub const F_THRESHOLDS: [f64; 3] = [0.01, 0.02, 0.05];

/// The two normalisations a prediction is scored in.
#[derive(Debug, Clone, Copy)]
pub struct Frames {
    /// Fitted to the scan (the frame the model predicts in).
    pub scan: Transform,
    /// Fitted to the complete part.
    pub part: Transform,
}

impl Frames {
    /// Scores `predicted` (in the scan's normalised frame) against `target` (in the caller's
    /// units) in both frames.
    pub fn score(&self, predicted: &[Point], target: &[Point]) -> Result<[Sample; 2], TrainError> {
        let in_scan: Vec<Point> = target.iter().map(|&p| self.scan.apply(p)).collect();
        let to_part = |p: Point| self.part.apply(self.scan.invert(p));
        let pred_part: Vec<Point> = predicted.iter().map(|&p| to_part(p)).collect();
        let in_part: Vec<Point> = target.iter().map(|&p| self.part.apply(p)).collect();
        Ok([
            Sample::score(predicted, &in_scan)?,
            Sample::score(&pred_part, &in_part)?,
        ])
    }
}

/// One prediction's scores in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Mean over the target of the squared distance to the nearest predicted point.
    pub gt_to_pre: f64,
    /// Mean over the prediction of the squared distance to the nearest target point.
    pub pre_to_gt: f64,
    /// F-score at each of [`F_THRESHOLDS`].
    pub f_score: [f64; 3],
}

impl Sample {
    /// Scores `predicted` against `target`, both in one frame.
    pub fn score(predicted: &[Point], target: &[Point]) -> Result<Self, TrainError> {
        let d = NearestDistances::compute(predicted, target)?;
        Ok(Self {
            gt_to_pre: d.gt_to_pre(),
            pre_to_gt: d.pre_to_gt(),
            f_score: F_THRESHOLDS.map(|t| d.f_score(t).f),
        })
    }
}

/// Standard error of the mean of `xs` (sample standard deviation / √n; 0 below 2 values).
pub(super) fn standard_error(xs: &[f64]) -> f64 {
    let sum: f64 = xs.iter().sum();
    let sq: f64 = xs.iter().map(|x| x * x).sum();
    sem(xs.len(), sum, sq)
}

/// Standard error of a mean from `n` values' sum and sum of squares; 0 below 2 values.
fn sem(n: usize, sum: f64, sq: f64) -> f64 {
    if n < 2 {
        return 0.0;
    }
    let n = n as f64;
    let mean = sum / n;
    ((sq - n * mean * mean).max(0.0) / (n - 1.0) / n).sqrt()
}

/// Sums of one frame's samples (for means and standard errors).
#[derive(Debug, Clone, Default)]
struct Moments {
    n: usize,
    g2p: f64,
    g2p_sq: f64,
    p2g: f64,
    p2g_sq: f64,
    f: [f64; 3],
}

impl Moments {
    fn add(&mut self, s: &Sample) {
        self.n += 1;
        self.g2p += s.gt_to_pre;
        self.g2p_sq += s.gt_to_pre * s.gt_to_pre;
        self.p2g += s.pre_to_gt;
        self.p2g_sq += s.pre_to_gt * s.pre_to_gt;
        for (a, b) in self.f.iter_mut().zip(s.f_score) {
            *a += b;
        }
    }

    fn merge(&mut self, o: &Moments) {
        self.n += o.n;
        self.g2p += o.g2p;
        self.g2p_sq += o.g2p_sq;
        self.p2g += o.p2g;
        self.p2g_sq += o.p2g_sq;
        for (a, b) in self.f.iter_mut().zip(o.f) {
            *a += b;
        }
    }

    fn scores(&self) -> FrameScores {
        let n = self.n.max(1) as f64;
        let sem = |sum: f64, sq: f64| sem(self.n, sum, sq);
        FrameScores {
            gt_to_pre_x1000: 1e3 * self.g2p / n,
            gt_to_pre_sem_x1000: 1e3 * sem(self.g2p, self.g2p_sq),
            pre_to_gt_x1000: 1e3 * self.p2g / n,
            pre_to_gt_sem_x1000: 1e3 * sem(self.p2g, self.p2g_sq),
            f_score: self.f.map(|f| f / n),
        }
    }
}

/// Means of one frame over a family's samples.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FrameScores {
    /// Mean Gt→Pre ×1000 (squared distances, PF-Net's `show_CD`).
    pub gt_to_pre_x1000: f64,
    /// Standard error of that mean ×1000.
    pub gt_to_pre_sem_x1000: f64,
    /// Mean Pre→Gt ×1000.
    pub pre_to_gt_x1000: f64,
    /// Standard error of that mean ×1000.
    pub pre_to_gt_sem_x1000: f64,
    /// Mean F-score at each of [`F_THRESHOLDS`].
    pub f_score: [f64; 3],
}

/// One row of a table: a part family (or ShapeNet category), or `all`.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FamilyRow {
    /// Family, category or `all`.
    pub family: String,
    /// Samples scored.
    pub samples: usize,
    /// In the scan's normalised frame.
    pub scan: FrameScores,
    /// In the complete part's unit sphere.
    pub part: FrameScores,
}

/// Per-family sums of both frames, turned into rows at the end.
#[derive(Debug, Default)]
pub struct Accumulator {
    families: BTreeMap<String, [Moments; 2]>,
}

impl Accumulator {
    /// Adds one sample of `family` (scan frame, part frame).
    pub fn add(&mut self, family: &str, [scan, part]: &[Sample; 2]) {
        let m = self.families.entry(family.to_string()).or_default();
        m[0].add(scan);
        m[1].add(part);
    }

    /// One row per family in name order, then `all`.
    pub fn rows(&self) -> Vec<FamilyRow> {
        let mut all = [Moments::default(), Moments::default()];
        let row = |family: &str, m: &[Moments; 2]| FamilyRow {
            family: family.to_string(),
            samples: m[0].n,
            scan: m[0].scores(),
            part: m[1].scores(),
        };
        let mut out: Vec<FamilyRow> = self
            .families
            .iter()
            .map(|(k, m)| {
                all[0].merge(&m[0]);
                all[1].merge(&m[1]);
                row(k, m)
            })
            .collect();
        out.push(row("all", &all));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(g: f64) -> [Sample; 2] {
        let s = Sample {
            gt_to_pre: g,
            pre_to_gt: 2.0 * g,
            f_score: [0.5, 0.6, 0.7],
        };
        [s, s]
    }

    #[test]
    fn rows_carry_the_standard_error_of_the_mean() {
        let mut acc = Accumulator::default();
        for g in [0.001, 0.003] {
            acc.add("a", &sample(g));
        }
        acc.add("b", &sample(0.005));
        let table = acc.rows();
        // a: mean 2, sample sd √2, s.e. 1 (×1000); b: one sample, no spread.
        assert!((table[0].scan.gt_to_pre_x1000 - 2.0).abs() < 1e-9);
        assert!((table[0].scan.gt_to_pre_sem_x1000 - 1.0).abs() < 1e-9);
        assert!((table[0].part.pre_to_gt_sem_x1000 - 2.0).abs() < 1e-9);
        assert_eq!(table[1].scan.gt_to_pre_sem_x1000, 0.0);
        // all: 1, 3, 5 → mean 3, sd 2, s.e. 2/√3.
        assert_eq!(table[2].family, "all");
        assert_eq!(table[2].samples, 3);
        assert!((table[2].scan.gt_to_pre_sem_x1000 - 2.0 / 3f64.sqrt()).abs() < 1e-9);
        // Values 1, 3, 5: sample sd 2, over √3.
        assert!((standard_error(&[1.0, 3.0, 5.0]) - 2.0 / 3f64.sqrt()).abs() < 1e-12);
        assert_eq!(standard_error(&[4.0]), 0.0);
        assert!((table[2].scan.f_score[2] - 0.7).abs() < 1e-12);
    }

    #[test]
    fn the_part_frame_undoes_the_scan_frame() {
        // A target of two points 20 mm apart in a part of radius 100 mm; the scan's frame
        // has half the radius. The prediction misses one point by 0.8 mm in the caller's units.
        let frames = Frames {
            scan: Transform {
                centroid: [1000.0, 0.0, 0.0],
                scale: 50.0,
            },
            part: Transform {
                centroid: [990.0, 0.0, 0.0],
                scale: 100.0,
            },
        };
        let target = [[1000.0, 0.0, 0.0], [1020.0, 0.0, 0.0]];
        let predicted: Vec<Point> = [[1000.0, 0.0, 0.0], [1020.8, 0.0, 0.0]]
            .iter()
            .map(|&p| frames.scan.apply(p))
            .collect();
        let [scan, part] = frames.score(&predicted, &target).unwrap();
        // 0.8 mm is 0.016 of the scan's radius and 0.008 of the part's: squared, over 2.
        assert!(
            (scan.gt_to_pre - 0.016f64.powi(2) / 2.0).abs() < 1e-7,
            "{scan:?}"
        );
        assert!(
            (part.gt_to_pre - 0.008f64.powi(2) / 2.0).abs() < 1e-7,
            "{part:?}"
        );
        assert!((part.pre_to_gt - part.gt_to_pre).abs() < 1e-9);
        // At τ = 0.01 the missed point is within τ in the part's frame only.
        assert!(scan.f_score[0] < part.f_score[0]);
    }
}
