//! Scoring a prediction against its target in both frames of the evaluation — the scan's
//! normalised frame (what the service sees) and the complete part's unit sphere (PF-Net's) —
//! in millimetres at the part's size against the dense missing surface, with whether the
//! answer's `expected_gt_to_pre` interval held, and the per-family rows with standard errors.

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

/// One prediction's distances to the true missing surface, in mm at the part's size (not
/// squared): each predicted point's to the surface and each surface sample's to the prediction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Millimetres {
    /// Per predicted point: distance to the nearest sample of the missing surface.
    pub pred_to_surface: Vec<f32>,
    /// Per sample of the missing surface: distance to the nearest predicted point.
    pub surface_to_pred: Vec<f32>,
    /// Per true missing point: distance to the nearest surface sample (the resolution floor
    /// of the dense truth: what a perfect prediction scores).
    pub floor: Vec<f32>,
}

impl Millimetres {
    /// Measures `predicted` against `surface` (dense samples of the missing surface), with the
    /// true `missing` points for the floor; all in mm.
    pub fn measure(
        predicted: &[Point],
        surface: &[Point],
        missing: &[Point],
    ) -> Result<Self, TrainError> {
        let d = NearestDistances::compute(predicted, surface)?;
        let root = |v: Vec<f32>| v.into_iter().map(f32::sqrt).collect::<Vec<_>>();
        let floor = NearestDistances::compute(missing, surface)?.pred_to_gt;
        Ok(Self {
            pred_to_surface: root(d.pred_to_gt),
            surface_to_pred: root(d.gt_to_pred),
            floor: root(floor),
        })
    }
}

/// Whether an answer's `expected_gt_to_pre` interval held the answer's true Gt→Pre (the
/// answer against the complete part in the scan's frame, what the calibration is fitted to).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalSample {
    /// The truth lay in `[low, high]`.
    pub holds: bool,
    /// `high − low`.
    pub width: f64,
}

/// Everything one answer is scored by.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    /// Scan frame, part frame.
    pub frames: [Sample; 2],
    /// In mm against the dense missing surface, where the part's surface is known.
    pub mm: Option<Millimetres>,
    /// The quality interval, where the model is calibrated.
    pub interval: Option<IntervalSample>,
}

impl From<[Sample; 2]> for Scored {
    fn from(frames: [Sample; 2]) -> Self {
        Self {
            frames,
            mm: None,
            interval: None,
        }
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
    /// In mm at the part's size, where the part's surface is known.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mm: Option<MillimetreScores>,
    /// The quality interval, where the model is calibrated.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interval: Option<IntervalScores>,
}

/// Distances in mm, pooled over a family's answers.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct MillimetreScores {
    /// Predicted points measured.
    pub points: usize,
    /// RMS distance of the predicted points to the missing surface.
    pub pred_to_surface_rms: f64,
    /// Its 95th percentile.
    pub pred_to_surface_p95: f64,
    /// RMS distance of the missing surface to the prediction.
    pub surface_to_pred_rms: f64,
    /// Its 95th percentile.
    pub surface_to_pred_p95: f64,
    /// RMS distance of the true missing points to the dense surface (what a perfect
    /// prediction scores: the truth's resolution).
    pub floor_rms: f64,
}

impl MillimetreScores {
    fn of(pred: &mut [f32], surface: &mut [f32], floor: &[f32]) -> Self {
        Self {
            points: pred.len(),
            pred_to_surface_rms: rms(pred),
            pred_to_surface_p95: percentile(pred, 0.95),
            surface_to_pred_rms: rms(surface),
            surface_to_pred_p95: percentile(surface, 0.95),
            floor_rms: rms(floor),
        }
    }
}

/// How often a family's quality intervals held the truth, and how wide they were.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct IntervalScores {
    /// Answers with an interval.
    pub answers: usize,
    /// Share of them whose interval held the truth.
    pub coverage: f64,
    /// Median width ×1000 (normalised units², as Gt→Pre).
    pub median_width_x1000: f64,
}

/// Root mean square of `v` (0 when empty).
fn rms(v: &[f32]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    (v.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>() / v.len() as f64).sqrt()
}

/// The `q` quantile of `v` by the nearest rank (0 when empty); sorts `v`.
fn percentile(v: &mut [f32], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_unstable_by(f32::total_cmp);
    f64::from(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// A family's pooled millimetre distances and intervals.
#[derive(Debug, Clone, Default)]
struct Pooled {
    pred: Vec<f32>,
    surface: Vec<f32>,
    floor: Vec<f32>,
    measured: usize,
    held: usize,
    widths: Vec<f32>,
}

impl Pooled {
    fn add(&mut self, s: &Scored) {
        if let Some(mm) = &s.mm {
            self.measured += 1;
            self.pred.extend_from_slice(&mm.pred_to_surface);
            self.surface.extend_from_slice(&mm.surface_to_pred);
            self.floor.extend_from_slice(&mm.floor);
        }
        if let Some(i) = s.interval {
            self.held += usize::from(i.holds);
            self.widths.push(i.width as f32);
        }
    }

    fn merge(&mut self, o: &Pooled) {
        self.pred.extend_from_slice(&o.pred);
        self.surface.extend_from_slice(&o.surface);
        self.floor.extend_from_slice(&o.floor);
        self.measured += o.measured;
        self.held += o.held;
        self.widths.extend_from_slice(&o.widths);
    }

    fn scores(&self) -> (Option<MillimetreScores>, Option<IntervalScores>) {
        let mm = (self.measured > 0).then(|| {
            MillimetreScores::of(
                &mut self.pred.clone(),
                &mut self.surface.clone(),
                &self.floor,
            )
        });
        let interval = (!self.widths.is_empty()).then(|| IntervalScores {
            answers: self.widths.len(),
            coverage: self.held as f64 / self.widths.len() as f64,
            median_width_x1000: 1e3 * percentile(&mut self.widths.clone(), 0.5),
        });
        (mm, interval)
    }
}

/// Per-family sums of both frames and the pooled millimetres and intervals, turned into rows
/// at the end.
#[derive(Debug, Default)]
pub struct Accumulator {
    families: BTreeMap<String, ([Moments; 2], Pooled)>,
}

impl Accumulator {
    /// Adds one answer of `family`.
    pub fn add(&mut self, family: &str, scored: &Scored) {
        let (m, pooled) = self.families.entry(family.to_string()).or_default();
        m[0].add(&scored.frames[0]);
        m[1].add(&scored.frames[1]);
        pooled.add(scored);
    }

    /// One row per family in name order, then `all`.
    pub fn rows(&self) -> Vec<FamilyRow> {
        let mut all = ([Moments::default(), Moments::default()], Pooled::default());
        let row = |family: &str, (m, pooled): &([Moments; 2], Pooled)| {
            let (mm, interval) = pooled.scores();
            FamilyRow {
                family: family.to_string(),
                samples: m[0].n,
                scan: m[0].scores(),
                part: m[1].scores(),
                mm,
                interval,
            }
        };
        let mut out: Vec<FamilyRow> = self
            .families
            .iter()
            .map(|(k, entry)| {
                all.0[0].merge(&entry.0[0]);
                all.0[1].merge(&entry.0[1]);
                all.1.merge(&entry.1);
                row(k, entry)
            })
            .collect();
        out.push(row("all", &all));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(g: f64) -> Scored {
        let s = Sample {
            gt_to_pre: g,
            pre_to_gt: 2.0 * g,
            f_score: [0.5, 0.6, 0.7],
        };
        [s, s].into()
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
                ..Transform::IDENTITY
            },
            part: Transform {
                centroid: [990.0, 0.0, 0.0],
                scale: 100.0,
                ..Transform::IDENTITY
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
