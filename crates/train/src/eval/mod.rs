//! `aranet eval`: scores a model directory on generated test parts (`stream`), an `aranet synth`
//! test split or ShapeNet-Part, and writes `report.json`, `report.md` and PNG figures.
//!
//! * **Tables** (per part family, or ShapeNet category; [`score`]): the final level against its
//!   target (the missing region for missing-region models, the complete cloud for complete
//!   models), Gt→Pre and Pre→Gt ×1000 (squared distances, PF-Net's `show_CD`) with standard
//!   errors and F-score at 0.01 / 0.02 / 0.05, each in the scan's normalised frame and in the
//!   complete part's unit sphere. On generated parts ([`stream`]): PF-Net's protocol at 25 %
//!   and 50 % and the training mix of corruptions. Samples whose missing region has fewer
//!   than [`MIN_MISSING`] points are left out of a missing-region model's table.
//! * **Resilience**: test parts stratified over the families, corrupted afresh by
//!   [`ResilienceKind`] at missing ratios 10–50 %, completed end to end; the completed cloud
//!   (observed ∪ predicted, what the service answers) is scored against the complete cloud
//!   (Chamfer-L2 = Gt→Pre + Pre→Gt), beside the floor an oracle gets (observed ∪ the true
//!   missing points).
//! * **Criteria** (the paper's, made precise in docs/training.md): CD < 0.01 at 30–50 %,
//!   end-to-end p95 latency < 250 ms, degradation above the floor < 15 % across occlusion,
//!   noise and sparsity.

pub mod cases;
pub mod real;
pub mod score;
pub mod stream;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use aranet_core::calibration::Calibration;
use aranet_core::pipeline::{
    Filters, InputSpec, Quality, Sampling, answer_geometry, finish, prepare, pyramid,
    served_prediction,
};
use aranet_core::{Arch, InputMode, OutputKind, PoseFrame, PoseHint};
use aranet_geometry::cloud::answer::AnswerGeometry;

use self::score::{
    Accumulator, F_THRESHOLDS, FamilyRow, FrameScores, Frames, IntervalSample, Millimetres, Scored,
};
use super::data::{MIN_MISSING, SplitName, SynthDataset, fps};
use super::plot::{Labels, Series, chart};
use super::{TrainError, io_err};
use aranet_core::{Completer, MultiScaleCloud};
use aranet_geometry::cloud::crop::{PFNET_VIEWPOINTS, viewpoint_crop};
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::io::ReadLimits;
use aranet_geometry::io::datasets::Split;
use aranet_geometry::io::datasets::shapenet_part::ShapeNetPart;
use aranet_geometry::metrics::{MetricOptions, NearestDistances, reference_metrics};
use aranet_geometry::synth::corrupt::{Corrupted, Corruption};
use aranet_geometry::synth::parts::PartFamily;
use aranet_geometry::synth::preview::{Image, Layer, View, colors, render};
use aranet_models::package::ModelPackage;

/// Missing ratios of the resilience table.
pub const RATIOS: [f64; 5] = [0.1, 0.2, 0.3, 0.4, 0.5];
/// Chamfer-L2 bound of the first criterion (normalised units) …
pub const CD_LIMIT: f64 = 0.01;
/// … end-to-end latency bound in ms …
pub const LATENCY_LIMIT_MS: f64 = 250.0;
/// … and bound on the relative spread across occlusion, noise and sparsity.
pub const DEGRADATION_LIMIT: f64 = 0.15;

/// The corruption patterns of the resilience table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ResilienceKind {
    /// Fixture boxes, their size searched until the removed share is near the target.
    Occlusion,
    /// PF-Net viewpoint crop of the target ratio, then vibration jitter σ = 0.01.
    Noise,
    /// Uniform drop-out of exactly the target ratio.
    Sparsity,
    /// Viewpoint crop of the target ratio, then welding spatter at severity 0.5.
    Spatter,
    /// Fixture occlusion as above, then jitter σ = 0.01 and spatter at severity 0.5.
    Combined,
}

impl ResilienceKind {
    /// Every kind, in table order.
    pub const ALL: [ResilienceKind; 5] = [
        ResilienceKind::Occlusion,
        ResilienceKind::Noise,
        ResilienceKind::Sparsity,
        ResilienceKind::Spatter,
        ResilienceKind::Combined,
    ];

    /// The table name.
    pub fn name(self) -> &'static str {
        match self {
            ResilienceKind::Occlusion => "occlusion",
            ResilienceKind::Noise => "noise",
            ResilienceKind::Sparsity => "sparsity",
            ResilienceKind::Spatter => "spatter",
            ResilienceKind::Combined => "combined",
        }
    }
}

const JITTER: Corruption = Corruption::VibrationJitter { sigma: 0.01 };
const SPATTER: Corruption = Corruption::WeldingSpatter {
    clusters: 3,
    points: 10,
    offset: 0.06,
};

/// Fixture occlusion whose removed share is closest to `ratio` among a bisection over the
/// box half-extent (four boxes, 14 halvings, the same random box centres every try).
fn occlusion_for(cloud: &PointCloud, ratio: f64, seed: u64) -> Result<Corruption, TrainError> {
    let (mut lo, mut hi) = (0.0f64, 1.5f64);
    let mut best = (f64::INFINITY, 0.0);
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        let c = Corruption::FixtureOcclusion {
            boxes: 4,
            half_extent: mid,
        };
        let got = c
            .apply(cloud, &mut ChaCha8Rng::seed_from_u64(seed))?
            .missing_ratio;
        if (got - ratio).abs() < best.0 {
            best = ((got - ratio).abs(), mid);
        }
        if got < ratio {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(Corruption::FixtureOcclusion {
        boxes: 4,
        half_extent: best.1,
    })
}

/// Part `index` of a resilience table corrupted by `kind` at missing ratio `ratio`; the cell's
/// seed is `base_seed ^ (index << 16) ^ percent`, so every cell of every part is reproducible.
pub fn resilience_scan(
    kind: ResilienceKind,
    ratio: f64,
    cloud: &PointCloud,
    index: usize,
    base_seed: u64,
) -> Result<Corrupted, TrainError> {
    let seed = base_seed ^ ((index as u64) << 16) ^ ((ratio * 100.0) as u64);
    let corruption = resilience_corruption(kind, ratio, cloud, index, seed)?;
    Ok(corruption.apply(cloud, &mut ChaCha8Rng::seed_from_u64(seed))?)
}

/// The corruption of `kind` at missing ratio `ratio` for `cloud` (sample `index`).
fn resilience_corruption(
    kind: ResilienceKind,
    ratio: f64,
    cloud: &PointCloud,
    index: usize,
    seed: u64,
) -> Result<Corruption, TrainError> {
    let crop = Corruption::ViewpointCrop {
        viewpoint: index % PFNET_VIEWPOINTS.len(),
        ratio,
    };
    Ok(match kind {
        ResilienceKind::Occlusion => occlusion_for(cloud, ratio, seed)?,
        ResilienceKind::Noise => Corruption::Combined {
            steps: vec![crop, JITTER],
        },
        ResilienceKind::Sparsity => Corruption::Sparsity { keep: 1.0 - ratio },
        ResilienceKind::Spatter => Corruption::Combined {
            steps: vec![crop, SPATTER],
        },
        ResilienceKind::Combined => Corruption::Combined {
            steps: vec![occlusion_for(cloud, ratio, seed)?, JITTER, SPATTER],
        },
    })
}

/// What to evaluate and how much.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Test parts corrupted per resilience cell (0 skips the table).
    pub resilience_samples: usize,
    /// Test samples of Table 1 at most.
    pub max_samples: usize,
    /// Seed of the resilience corruptions.
    pub seed: u64,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            resilience_samples: 16,
            max_samples: usize::MAX,
            seed: 0,
        }
    }
}

/// One table: its rows and what it measures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Table {
    /// Short name (`pfnet_25`, `pfnet_50`, `mixed`, `test`).
    pub name: String,
    /// What the scans are and what is scored.
    pub caption: String,
    /// One row per family, then `all`.
    pub rows: Vec<FamilyRow>,
    /// The copy-observed baseline on the same scans: [`COPY_OBSERVED_POINTS`] random scan
    /// points as the prediction, one row per family, then `all`.
    pub baseline: Vec<FamilyRow>,
    /// Width ×1000 of the model's constant interval (what an uncalibrated answer carries),
    /// beside the rows' median widths.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constant_width_x1000: Option<f64>,
    /// Samples left out (too few missing points).
    pub skipped: usize,
    /// How well the answers' familiarity tells the completions worse than copying the scan,
    /// where the model carries a familiarity reference (the score ranked: 1 − familiarity).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub familiarity: Option<FailureSignal>,
    /// How well the answers' `failure_risk` tells them, where the model carries a latent map.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure_risk: Option<FailureSignal>,
    /// Every answer of the table (`aranet eval --answers`; not in the report).
    #[serde(skip)]
    pub answers: Vec<AnswerRecord>,
}

/// A quality signal of a table's answers against whether each completion is worse than copying
/// the scan (its part-frame Gt→Pre + Pre→Gt above the copy-observed baseline's on the same
/// scan).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FailureSignal {
    /// Answers scored.
    pub answers: usize,
    /// Of them, completions worse than copying the scan.
    pub worse_than_copy: usize,
    /// Mean of the signal over the answers.
    pub mean: f64,
    /// Area under the ROC curve of the ranked score for "worse than copying" (NaN without both
    /// kinds of answer).
    pub auroc: f64,
}

impl FailureSignal {
    /// The signal `value` reads of each answer that carries it, ranked as `score(value)`
    /// (higher: more likely worse than copying); `None` when no answer carries it.
    fn of(
        answers: &[AnswerRecord],
        value: impl Fn(&AnswerRecord) -> Option<f32>,
        score: impl Fn(f32) -> f32,
    ) -> Option<Self> {
        let read: Vec<(f32, bool)> = answers
            .iter()
            .filter_map(|a| Some((value(a)?, a.worse_than_copy())))
            .collect();
        let ranked: Vec<(f32, bool)> = read.iter().map(|&(v, w)| (score(v), w)).collect();
        (!read.is_empty()).then(|| Self {
            answers: read.len(),
            worse_than_copy: read.iter().filter(|r| r.1).count(),
            mean: read.iter().map(|r| f64::from(r.0)).sum::<f64>() / read.len() as f64,
            auroc: crate::hole_gate::auc(&ranked),
        })
    }
}

/// One answer of a table as `aranet eval --answers` writes it: what the service said of it and
/// how it scored, the data a calibration or a failure signal is fitted on.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct AnswerRecord {
    /// The table's name.
    pub table: String,
    /// The scan's family (or source) label.
    pub family: String,
    /// The answer's quality block, normalised units.
    pub quality: Quality,
    /// The answer's part-frame Gt→Pre and Pre→Gt against the target.
    pub answer: [f64; 2],
    /// The copy-observed baseline's on the same scan.
    pub copy: [f64; 2],
    /// Gt→Pre of the completed cloud against the whole part in the scan's frame (what
    /// `expected_gt_to_pre` estimates).
    pub completed_gt_to_pre: f64,
    /// Mean distance of the network's predicted points to the model input, normalised.
    pub reach: f64,
    /// The scan's fused latent, where the model has one (what latent heads are fitted on).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub latent: Vec<f32>,
}

impl AnswerRecord {
    /// Whether the completion is worse than copying the scan: its part-frame Gt→Pre + Pre→Gt
    /// above the copy-observed baseline's.
    pub fn worse_than_copy(&self) -> bool {
        self.answer[0] + self.answer[1] > self.copy[0] + self.copy[1]
    }
}

/// A table being filled: the answers' and the baseline's rows, the samples left out and the
/// completions' times.
#[derive(Default)]
struct TableBuilder {
    model: Accumulator,
    baseline: Accumulator,
    skipped: usize,
    answers: Vec<AnswerRecord>,
}

impl TableBuilder {
    /// Adds one scored scan of `family` (a skipped one when `None`), its time to `times`;
    /// gives the completion back.
    fn add(
        &mut self,
        family: &str,
        scored: Option<ScoredScan>,
        times: &mut Vec<f64>,
    ) -> Option<ScanCompletion> {
        let Some(s) = scored else {
            self.skipped += 1;
            return None;
        };
        times.push(s.completion.ms);
        let part = |x: &Scored| [x.frames[1].gt_to_pre, x.frames[1].pre_to_gt];
        let reach = s.completion.answer.predicted_to_scan_sq();
        self.answers.push(AnswerRecord {
            table: String::new(),
            family: family.to_string(),
            quality: s.completion.quality.clone(),
            answer: part(&s.model),
            copy: part(&s.baseline),
            completed_gt_to_pre: s.completed_gt_to_pre,
            reach: reach.iter().map(|&d| f64::from(d).sqrt()).sum::<f64>()
                / reach.len().max(1) as f64,
            latent: s.completion.latent.clone().unwrap_or_default(),
        });
        self.model.add(family, &s.model);
        self.baseline.add(family, &s.baseline);
        Some(s.completion)
    }

    /// The table, named and captioned, for `model`.
    fn finish(mut self, name: String, caption: String, model: &Model) -> Table {
        for a in &mut self.answers {
            a.table.clone_from(&name);
        }
        Table {
            name,
            caption,
            rows: self.model.rows(),
            baseline: self.baseline.rows(),
            constant_width_x1000: model.calibration.as_ref().map(|c| {
                let e = c.constant();
                1e3 * (e.high - e.low)
            }),
            skipped: self.skipped,
            familiarity: FailureSignal::of(&self.answers, |a| a.quality.familiarity, |f| 1.0 - f),
            failure_risk: FailureSignal::of(&self.answers, |a| a.quality.failure_risk, |r| r),
            answers: self.answers,
        }
    }
}

/// One cell of the resilience table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ResilienceCell {
    /// Corruption pattern.
    pub kind: ResilienceKind,
    /// Target missing ratio.
    pub ratio: f64,
    /// Mean missing ratio the corruptions achieved.
    pub achieved_ratio: f64,
    /// Parts scored.
    pub samples: usize,
    /// Mean Chamfer-L2 (Gt→Pre + Pre→Gt) of the completed cloud against the complete one.
    pub chamfer_l2: f64,
    /// The same for the oracle's completion (observed ∪ the true missing points): the floor
    /// the scan's own noise and outliers leave.
    pub floor_chamfer_l2: f64,
    /// Mean F-score@0.01 of the completed cloud.
    pub f_score: f64,
}

/// One of the paper's criteria.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Criterion {
    /// Short name.
    pub name: String,
    /// What was measured against what.
    pub definition: String,
    /// The measured value (`null` when it could not be measured).
    pub value: Option<f64>,
    /// The bound.
    pub limit: f64,
    /// `value < limit`.
    pub pass: bool,
}

/// End-to-end latency of single-scan completions (normalise, FPS pyramid, forward at B = 1,
/// the service's post-processing and the way back to mm), in ms.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct Latency {
    /// Scans timed.
    pub samples: usize,
    /// Median.
    pub median_ms: f64,
    /// 95th percentile.
    pub p95_ms: f64,
}

/// The whole evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// Model name, architecture and directory.
    pub model: String,
    /// Architecture.
    pub arch: Arch,
    /// `synthetic` or `shapenet-part`, and its path.
    pub dataset: String,
    /// The tables (Table 1 first).
    pub tables: Vec<Table>,
    /// Resilience cells, kind-major.
    pub resilience: Vec<ResilienceCell>,
    /// Latency.
    pub latency: Latency,
    /// The criteria (empty without a resilience table).
    pub criteria: Vec<Criterion>,
    /// The surface filter at each factor tried (generated parts only).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub surface: Vec<stream::SurfaceRow>,
}

/// A loaded model and what it predicts.
struct Model {
    completer: std::sync::Arc<dyn Completer>,
    output: OutputKind,
    input_mode: InputMode,
    pose_frame: PoseFrame,
    /// The model's default filters (what the service applies).
    filters: Filters,
    /// Its calibration of `expected_gt_to_pre`, if any.
    calibration: Option<Calibration>,
}

/// Predicted points of the copy-observed baseline: the scan's own points as the "prediction".
pub const COPY_OBSERVED_POINTS: usize = 512;

/// One test scan and its truth, in the caller's units (mm for generated parts).
pub struct TestScan<'a> {
    /// What is sent.
    pub partial: &'a [Point],
    /// The complete part.
    pub complete: &'a [Point],
    /// The true missing points.
    pub missing: &'a [Point],
    /// Dense samples of the target's surface (the missing surface for a missing-region model,
    /// the whole part for a complete model), where it is known: the millimetres' truth.
    pub surface: Option<&'a [Point]>,
    /// What the model is told of the scan's pose.
    pub hint: PoseHint,
    /// Seeds the baseline's choice of scan points.
    pub index: u64,
}

/// What one test scan gives: the completion, its scores and the copy-observed baseline's.
pub struct ScoredScan {
    /// The completion.
    pub completion: ScanCompletion,
    /// The answer's scores.
    pub model: Scored,
    /// [`COPY_OBSERVED_POINTS`] random scan points scored as the prediction.
    pub baseline: Scored,
    /// Gt→Pre of the completed cloud (scan and answer) against the whole part in the scan's
    /// frame: what the answer's `expected_gt_to_pre` estimates.
    pub completed_gt_to_pre: f64,
}

impl Model {
    /// Completes one scan in mm as the service does (its `finish`: the hole gate and the
    /// surface filter at the model's defaults, the way back, the quality block with the
    /// model's calibration); returns the normalised observed points, the raw prediction and
    /// what the answer kept of it, the transform, the expected Gt→Pre and the wall time.
    fn complete(&self, partial: &[Point], hint: PoseHint) -> Result<ScanCompletion, TrainError> {
        let t0 = Instant::now();
        let mut prepared = prepare(partial, &self.spec(), hint, Sampling::Fps, 0)?;
        let input = prepared.take_input();
        let prediction = self
            .completer
            .complete(std::slice::from_ref(&input))?
            .into_items(1)?
            .pop()
            .ok_or_else(|| TrainError::Data("the model returned no cloud".into()))?;
        let answer = answer_geometry(&prepared, &prediction)?;
        let done = finish(
            partial,
            &prepared,
            &prediction,
            &answer,
            None,
            self.calibration.as_ref(),
            self.filters,
        )?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let transform = prepared.transform;
        let norm = |v: &[Point]| v.iter().map(|&p| transform.apply(p)).collect::<Vec<_>>();
        Ok(ScanCompletion {
            transform,
            // Every point sent, as the service's answer holds them.
            observed: norm(partial),
            served: norm(&done.predicted),
            gated: done.quality.hole.dropped > 0,
            answer,
            quality: done.quality,
            latent: prediction.latent,
            ms,
        })
    }

    /// Completes the scan and scores it ([`score_completion`]); `None` when a missing-region
    /// model's target has fewer than [`MIN_MISSING`] points.
    fn score(&self, scan: &TestScan) -> Result<Option<ScoredScan>, TrainError> {
        if self.output == OutputKind::MissingRegion && scan.missing.len() < MIN_MISSING {
            return Ok(None);
        }
        let c = self.complete(scan.partial, scan.hint)?;
        score_completion(c, scan, self.output).map(Some)
    }

    /// What the model reads.
    fn spec(&self) -> InputSpec {
        InputSpec {
            scales: self.completer.input_scales().to_vec(),
            input_mode: self.input_mode,
            pose_frame: self.pose_frame,
        }
    }

    /// The prediction and the hole gate's probability, where the model has a gate.
    fn run(&self, scales: Vec<Vec<Point>>) -> Result<(Vec<Point>, Option<f32>), TrainError> {
        let out = self.completer.complete(&[MultiScaleCloud { scales }])?;
        let hole = out.hole_probability.and_then(|p| p.first().copied());
        let fine = out
            .fine
            .into_iter()
            .next()
            .ok_or_else(|| TrainError::Data("the model returned no cloud".into()))?;
        Ok((fine, hole))
    }
}

/// One scan completed: the scan's frame, its points and the prediction in that frame.
pub struct ScanCompletion {
    /// The normalisation fitted to the scan.
    pub transform: Transform,
    /// Every point sent, normalised.
    pub observed: Vec<Point>,
    /// The model input against the network's whole prediction, normalised: what the gate and
    /// the surface filter read.
    pub answer: AnswerGeometry,
    /// What the answer kept of it (after the hole gate and the surface filter), normalised.
    pub served: Vec<Point>,
    /// Whether the hole gate dropped the prediction (the answer adds no point).
    pub gated: bool,
    /// The answer's quality block (its signals, `expected_gt_to_pre`, familiarity).
    pub quality: Quality,
    /// The scan's fused latent, where the model has one.
    pub latent: Option<Vec<f32>>,
    /// Wall time of the completion, ms.
    pub ms: f64,
}

/// Scores a completion of `scan` and the copy-observed baseline against the target of a model
/// that predicts `output` (the missing region or the complete part), in both frames, in mm
/// against the target's dense surface where the scan has one, and the answer's quality interval
/// against its true Gt→Pre where it carries one.
pub fn score_completion(
    c: ScanCompletion,
    scan: &TestScan,
    output: OutputKind,
) -> Result<ScoredScan, TrainError> {
    let target = match output {
        OutputKind::MissingRegion => scan.missing,
        OutputKind::Complete => scan.complete,
    };
    let frames = Frames {
        scan: c.transform,
        part: Transform::fit(scan.complete)?,
    };
    let judge = |predicted: &[Point]| -> Result<Scored, TrainError> {
        let mm = match scan.surface {
            Some(surface) => {
                let in_mm: Vec<Point> = predicted.iter().map(|&p| c.transform.invert(p)).collect();
                Some(Millimetres::measure(&in_mm, surface, target)?)
            }
            None => None,
        };
        Ok(Scored {
            frames: frames.score(predicted, target)?,
            mm,
            interval: None,
        })
    };
    // The answer's predicted points; an answer that adds none has the scan stand in.
    let answered = if c.served.is_empty() {
        &c.observed
    } else {
        &c.served
    };
    let mut model = judge(answered)?;
    // What `expected_gt_to_pre` estimates: the completed cloud against the whole part, in the
    // scan's frame.
    let truth: Vec<Point> = scan
        .complete
        .iter()
        .map(|&p| c.transform.apply(p))
        .collect();
    let completed_gt_to_pre =
        NearestDistances::compute(&union(&c.observed, &c.served), &truth)?.gt_to_pre();
    if let Some(expected) = c.quality.expected_gt_to_pre {
        model.interval = Some(IntervalSample {
            holds: expected.covers(completed_gt_to_pre),
            width: expected.high - expected.low,
        });
    }
    let baseline = judge(&copy_observed(&c.observed, scan.index))?;
    Ok(ScoredScan {
        completion: c,
        model,
        baseline,
        completed_gt_to_pre,
    })
}

/// [`COPY_OBSERVED_POINTS`] points of `observed` drawn without replacement (all of them when
/// it has fewer), seeded by `index`.
fn copy_observed(observed: &[Point], index: u64) -> Vec<Point> {
    let mut rng = ChaCha8Rng::seed_from_u64(0xc0b1 ^ index);
    rand::seq::index::sample(
        &mut rng,
        observed.len(),
        COPY_OBSERVED_POINTS.min(observed.len()),
    )
    .into_iter()
    .map(|i| observed[i])
    .collect()
}

impl ScanCompletion {
    /// An oracle's completion of `partial` (normalised by `transform`): the true `missing`
    /// points as the answer, with a bare quality block.
    #[cfg(test)]
    pub(crate) fn oracle(
        transform: Transform,
        partial: &[Point],
        missing: &[Point],
        ms: f64,
    ) -> Self {
        use aranet_core::pipeline::{HoleGate, SurfaceFilter};
        use aranet_geometry::metrics::quality::FreeSignals;
        let norm = |v: &[Point]| v.iter().map(|&p| transform.apply(p)).collect::<Vec<_>>();
        let (observed, served) = (norm(partial), norm(missing));
        ScanCompletion {
            transform,
            answer: AnswerGeometry::new(&observed, &served).unwrap(),
            observed,
            quality: Quality {
                basis: aranet_core::pipeline::QualityBasis::ReferenceFree,
                reference: None,
                signals: FreeSignals {
                    seam_gap: 0.0,
                    density_cv: 0.0,
                    missing_ratio_estimate: 0.0,
                    coarse_fine_consistency: 0.0,
                },
                plausibility: None,
                expected_gt_to_pre: None,
                surface: SurfaceFilter {
                    k: 0.0,
                    kept: served.len(),
                    dropped: 0,
                },
                hole: HoleGate {
                    probability: None,
                    threshold: 0.0,
                    dropped: 0,
                },
                familiarity: None,
                strays: None,
                failure_risk: None,
            },
            served,
            gated: false,
            latent: None,
            ms,
        }
    }

    /// What the answer would keep of the prediction with the surface filter at factor `k`
    /// (the service's [`served_prediction`]), normalised.
    pub fn served_at(&self, k: f32) -> Vec<Point> {
        let strays = self.quality.strays.map_or(0.0, |s| s.factor);
        served_prediction(&self.answer, self.gated, k, strays).points
    }
}

fn latency(mut ms: Vec<f64>) -> Latency {
    if ms.is_empty() {
        return Latency::default();
    }
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
    Latency {
        samples: ms.len(),
        median_ms: q(0.5),
        p95_ms: q(0.95),
    }
}

fn load_model(dir: &Path) -> Result<(Model, String, Arch), TrainError> {
    let pkg = ModelPackage::load(dir, &Device::flex())?;
    let name = format!("{} ({})", pkg.manifest.name, dir.display());
    let arch = pkg.manifest.arch;
    let card = pkg.card()?;
    Ok((
        Model {
            completer: pkg.completer,
            output: pkg.manifest.output_mode,
            input_mode: pkg.manifest.input_mode,
            pose_frame: pkg.manifest.pose_frame,
            filters: Filters {
                surface_k: card.surface_k,
                stray_factor: card.stray_factor,
                hole_threshold: card.hole_threshold,
                hole_terms: card.hole_terms,
            },
            calibration: card.calibration,
        },
        name,
        arch,
    ))
}

fn union(a: &[Point], b: &[Point]) -> Vec<Point> {
    a.iter().chain(b).copied().collect()
}

/// The first `per_family` entries of each family, interleaved family by family (so that a
/// resilience table covers every family a test split holds).
fn stratified<T: Clone>(items: &[(String, T)], per_family: usize) -> Vec<(String, T)> {
    let mut by_family: BTreeMap<&str, Vec<&T>> = BTreeMap::new();
    for (family, item) in items {
        let v = by_family.entry(family).or_default();
        if v.len() < per_family {
            v.push(item);
        }
    }
    (0..per_family)
        .flat_map(|k| {
            by_family
                .iter()
                .filter_map(move |(f, v)| v.get(k).map(|&t| (f.to_string(), t.clone())))
        })
        .collect()
}

/// The resilience table: each complete part (caller's units) corrupted by every kind at every
/// ratio and completed by `complete`; the completed cloud and the oracle's (observed ∪ the
/// true missing points) scored against the complete part in the scan's frame.
pub fn resilience(
    parts: &[Vec<Point>],
    seed: u64,
    times: &mut Vec<f64>,
    mut complete: impl FnMut(&Corrupted) -> Result<ScanCompletion, TrainError>,
) -> Result<Vec<ResilienceCell>, TrainError> {
    let opts = MetricOptions::default();
    let mut cells = Vec::new();
    for kind in ResilienceKind::ALL {
        for ratio in RATIOS {
            let mut cell = ResilienceCell {
                kind,
                ratio,
                achieved_ratio: 0.0,
                samples: 0,
                chamfer_l2: 0.0,
                floor_chamfer_l2: 0.0,
                f_score: 0.0,
            };
            for (i, part) in parts.iter().enumerate() {
                let cloud = PointCloud::from_points(part.clone());
                let corrupted = resilience_scan(kind, ratio, &cloud, i, seed)?;
                let c = complete(&corrupted)?;
                times.push(c.ms);
                let norm =
                    |v: &[Point]| v.iter().map(|&p| c.transform.apply(p)).collect::<Vec<_>>();
                let gt = norm(part);
                let m = reference_metrics(&union(&c.observed, &c.served), &gt, &opts)?;
                let oracle = union(&c.observed, &norm(&corrupted.missing.points));
                cell.floor_chamfer_l2 += reference_metrics(&oracle, &gt, &opts)?.chamfer_l2;
                cell.samples += 1;
                cell.achieved_ratio += corrupted.missing_ratio;
                cell.chamfer_l2 += m.chamfer_l2;
                cell.f_score += m.f_score;
            }
            if cell.samples > 0 {
                let n = cell.samples as f64;
                cell.achieved_ratio /= n;
                cell.chamfer_l2 /= n;
                cell.floor_chamfer_l2 /= n;
                cell.f_score /= n;
                cells.push(cell);
            }
        }
    }
    Ok(cells)
}

/// The resilience cells, their criteria and their figure, as every dataset's report has them.
fn resilience_report(
    cells: Vec<ResilienceCell>,
    times: Vec<f64>,
    figures: Option<&Path>,
) -> Result<(Vec<ResilienceCell>, Latency, Vec<Criterion>), TrainError> {
    let latency = latency(times);
    if cells.is_empty() {
        return Ok((cells, latency, Vec::new()));
    }
    if let Some(dir) = figures {
        error_vs_ratio(&cells, &dir.join("error_vs_missing_ratio.png"))?;
    }
    let criteria = criteria(&cells, &latency);
    Ok((cells, latency, criteria))
}

/// Evaluates the model in `model_dir` on the synthetic dataset at `data` (test split),
/// writing PNG figures into `figures` when given.
pub fn evaluate_synth(
    model_dir: &Path,
    data: &Path,
    options: &EvalOptions,
    figures: Option<&Path>,
) -> Result<Report, TrainError> {
    let (model, name, arch) = load_model(model_dir)?;
    let dataset = SynthDataset::open(data)?;
    let ids = dataset.split(SplitName::Test);
    if ids.is_empty() {
        return Err(TrainError::Data(format!(
            "{}: the test split is empty",
            data.display()
        )));
    }
    let mut table = TableBuilder::default();
    let mut times = Vec::new();
    let mut completes: Vec<(String, Vec<Point>)> = Vec::new();
    let mut pictured = std::collections::BTreeSet::new();
    for (index, id) in (0..).zip(ids.iter().take(options.max_samples)) {
        let s = dataset.load(id)?;
        completes.push((s.family.clone(), s.complete.clone()));
        let scan = TestScan {
            partial: &s.partial,
            complete: &s.complete,
            missing: &s.missing,
            surface: None,
            hint: PoseHint::None,
            index,
        };
        let Some(c) = table.add(&s.family, model.score(&scan)?, &mut times) else {
            continue;
        };
        if let Some(dir) = figures
            && pictured.insert(s.family.clone())
        {
            let title = format!("{}: a held-out scan and its completion", s.family);
            side_by_side(
                &c,
                &s.complete,
                &title,
                &dir.join(format!("{}.png", s.family)),
            )?;
        }
    }
    let per_family = options.resilience_samples.div_ceil(PartFamily::ALL.len());
    let parts: Vec<Vec<Point>> = stratified(&completes, per_family)
        .into_iter()
        .take(options.resilience_samples)
        .map(|(_, p)| p)
        .collect();
    let cells = resilience(&parts, options.seed, &mut times, |c| {
        model.complete(&c.partial.points, PoseHint::None)
    })?;
    let (resilience, latency, criteria) = resilience_report(cells, times, figures)?;
    Ok(Report {
        model: name,
        arch,
        dataset: format!("synthetic ({})", data.display()),
        tables: vec![table.finish(
            "test".into(),
            "the dataset's test split with its stored corruptions".into(),
            &model,
        )],
        resilience,
        latency,
        criteria,
        surface: Vec::new(),
    })
}

/// The paper's three criteria from the resilience cells and the latency.
pub fn criteria(cells: &[ResilienceCell], latency: &Latency) -> Vec<Criterion> {
    let high: Vec<f64> = cells
        .iter()
        .filter(|c| c.ratio >= 0.3 - 1e-9)
        .map(|c| c.chamfer_l2)
        .collect();
    let worst = high
        .iter()
        .copied()
        .fold(None, |m: Option<f64>, v| Some(m.map_or(v, |m| m.max(v))));
    let mut spread: Option<f64> = None;
    for ratio in RATIOS {
        let v: Vec<&ResilienceCell> = cells
            .iter()
            .filter(|c| {
                (c.ratio - ratio).abs() < 1e-9
                    && matches!(
                        c.kind,
                        ResilienceKind::Occlusion
                            | ResilienceKind::Noise
                            | ResilienceKind::Sparsity
                    )
            })
            .collect();
        if v.len() == 3 {
            let s = degradation(&v);
            spread = Some(spread.map_or(s, |m| m.max(s)));
        }
    }
    let crit = |name: &str, definition: &str, value: Option<f64>, limit: f64| Criterion {
        name: name.into(),
        definition: definition.into(),
        value,
        limit,
        pass: value.is_some_and(|v| v < limit),
    };
    vec![
        crit(
            "cd_at_30_50",
            "largest mean Chamfer-L2 (Gt→Pre + Pre→Gt, normalised) of the completed cloud over every corruption pattern at 30, 40 and 50 % missing",
            worst,
            CD_LIMIT,
        ),
        crit(
            "latency",
            "p95 end-to-end time of one scan (normalise, FPS pyramid, forward at B = 1, gate, surface filter, back to mm, quality block) on this CPU, ms",
            (latency.samples > 0).then_some(latency.p95_ms),
            LATENCY_LIMIT_MS,
        ),
        crit(
            "degradation",
            "largest spread (max − min) across occlusion, noise and sparsity of the Chamfer-L2 above the oracle's floor, over the mean Chamfer-L2 of the three, at the same missing ratio (10–50 %)",
            spread,
            DEGRADATION_LIMIT,
        ),
    ]
}

/// Spread of the cells' excess over their floors, relative to their mean Chamfer-L2 (0 when
/// every cell is perfect): `(max Eₖ − min Eₖ) / mean CDₖ`, `Eₖ = CDₖ − floorₖ` (docs/training.md).
fn degradation(cells: &[&ResilienceCell]) -> f64 {
    let excess: Vec<f64> = cells
        .iter()
        .map(|c| (c.chamfer_l2 - c.floor_chamfer_l2).max(0.0))
        .collect();
    let (lo, hi) = excess
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
    let mean = cells.iter().map(|c| c.chamfer_l2).sum::<f64>() / cells.len().max(1) as f64;
    if mean > 0.0 { (hi - lo) / mean } else { 0.0 }
}

/// Evaluates on a ShapeNet-Part tree with PF-Net's protocol: each test shape resampled to the
/// model's input size by FPS and normalised (PF-Net's `pc_normalize` of the whole shape), the
/// quarter nearest to one of the five viewpoints (cycled) cropped away (512 of 2048), the
/// rest fed to the model (zero-filled or FPS-resampled as the model's `input_mode` says),
/// and the prediction scored against the cropped region (both frames are the shape's).
pub fn evaluate_shapenet(
    model_dir: &Path,
    root: &Path,
    options: &EvalOptions,
) -> Result<Report, TrainError> {
    let (model, name, arch) = load_model(model_dir)?;
    let ds = ShapeNetPart::open(root)?;
    let samples = ds.samples(Split::Test)?;
    if samples.is_empty() {
        return Err(TrainError::Data(format!(
            "{}: the ShapeNet-Part test split is empty",
            root.display()
        )));
    }
    let spec = model.spec();
    let n = spec.scales[0];
    let frames = Frames {
        scan: Transform::IDENTITY,
        part: Transform::IDENTITY,
    };
    let mut acc = Accumulator::default();
    let mut times = Vec::new();
    for (i, sample) in samples.iter().enumerate().take(options.max_samples) {
        let cloud = ds.load(sample, &ReadLimits::default())?;
        let t0 = Instant::now();
        let points = fps(&cloud.points, n)?;
        let transform = Transform::fit(&points)?;
        let norm = PointCloud::from_points(points.iter().map(|&p| transform.apply(p)).collect());
        let crop = viewpoint_crop(&norm, PFNET_VIEWPOINTS[i % PFNET_VIEWPOINTS.len()], n / 4);
        // PF-Net's protocol: the scan stays in the complete shape's frame.
        let input = pyramid(crop.partial.points, &spec, Sampling::Fps, 0)?;
        let (predicted, _) = model.run(input.input.scales)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        let target = match model.output {
            OutputKind::MissingRegion => &crop.missing.points,
            OutputKind::Complete => &norm.points,
        };
        acc.add(&sample.category, &frames.score(&predicted, target)?.into());
    }
    Ok(Report {
        model: name,
        arch,
        dataset: format!("shapenet-part ({})", root.display()),
        tables: vec![Table {
            name: "pfnet_25".into(),
            caption: "PF-Net's protocol: a quarter cropped, the scan in the shape's frame".into(),
            rows: acc.rows(),
            baseline: Vec::new(),
            constant_width_x1000: None,
            skipped: 0,
            familiarity: None,
            failure_risk: None,
            answers: Vec::new(),
        }],
        resilience: Vec::new(),
        latency: latency(times),
        criteria: Vec::new(),
        surface: Vec::new(),
    })
}

/// Two views (rows) of partial | predicted over partial | ground truth, one framing per view,
/// under a header naming the figure, each panel and each colour.
fn side_by_side(
    c: &ScanCompletion,
    complete: &[Point],
    title: &str,
    path: &Path,
) -> Result<(), TrainError> {
    // In mm about the scan's centroid, so the axis key reads in the part's own size.
    let scale = c.transform.scale as f32;
    let mm = |v: &[Point]| v.iter().map(|p| p.map(|x| x * scale)).collect::<Vec<_>>();
    let norm = |v: &[Point]| v.iter().map(|&p| c.transform.apply(p)).collect::<Vec<_>>();
    let partial = PointCloud::from_points(mm(&c.observed));
    let predicted = PointCloud::from_points(mm(&c.served));
    let gt = PointCloud::from_points(mm(&norm(complete)));
    let layer = |cloud, color| Layer { cloud, color };
    let panels = [
        vec![layer(&partial, colors::PARTIAL)],
        vec![
            layer(&partial, colors::CONTEXT),
            layer(&predicted, colors::MISSING),
        ],
        vec![layer(&gt, colors::COMPLETE)],
    ];
    let views = FIGURE_VIEWS.map(|view| {
        let mut image = render(&panels, FIGURE_PANEL, view, "mm");
        let caption = format!(
            "view: azimuth {}°, elevation {}°",
            view.azimuth_deg, view.elevation_deg
        );
        image.text(6, 6, &caption, 1, [110, 110, 110]);
        image
    });
    let mut header = Image::filled(views[0].width, 44, [248; 3]);
    header.text(6, 4, title, 1, [40, 40, 40]);
    let captions = [
        ("scan (observed points)", colors::PARTIAL),
        ("prediction (red), scan (grey)", colors::MISSING),
        ("complete part (truth)", colors::COMPLETE),
    ];
    for (i, (caption, color)) in (0i64..).zip(captions) {
        let x = i * (i64::from(FIGURE_PANEL) + 4) + 6;
        header.text(x, 26, caption, 1, color);
    }
    let [first, second] = views;
    Ok(Image::stack(&[header, first, second]).write_png(path)?)
}

/// Pixels per panel side of a figure.
const FIGURE_PANEL: u32 = 256;

/// The two viewpoints of every figure: the default and one from the opposite side, below.
const FIGURE_VIEWS: [View; 2] = [
    View {
        azimuth_deg: -65.0,
        elevation_deg: 32.0,
    },
    View {
        azimuth_deg: 115.0,
        elevation_deg: -20.0,
    },
];

fn error_vs_ratio(cells: &[ResilienceCell], path: &Path) -> Result<(), TrainError> {
    let palette = [
        [30, 80, 200],
        [215, 50, 35],
        [40, 150, 60],
        [245, 150, 0],
        [120, 60, 170],
    ];
    let series: Vec<Series> = ResilienceKind::ALL
        .iter()
        .zip(palette)
        .map(|(&k, color)| Series {
            points: cells
                .iter()
                .filter(|c| c.kind == k)
                .map(|c| (c.ratio, c.chamfer_l2))
                .collect(),
            color,
            lines: true,
            label: k.name().into(),
        })
        .collect();
    let labels = Labels {
        title: "Completed cloud against the complete part, per corruption pattern",
        x: "share of the part missing",
        y: "Chamfer-L2 (Gt->Pre + Pre->Gt), log scale",
    };
    chart(&series, &labels, path)
}

impl Table {
    /// The table as Markdown, one block per frame.
    fn markdown(&self) -> String {
        let mut s = format!("## Table `{}`: {}\n\n", self.name, self.caption);
        type Pick = fn(&FamilyRow) -> &FrameScores;
        let frames: [(&str, Pick); 2] = [
            ("the scan's normalised frame", |r| &r.scan),
            ("the complete part's unit sphere", |r| &r.part),
        ];
        for (frame, pick) in frames {
            s += &format!("In {frame}:\n\n| family | samples | Gt→Pre ×1000 | Pre→Gt ×1000 |");
            for t in F_THRESHOLDS {
                s += &format!(" F@{t} |");
            }
            s += "\n|---|---:|---:|---:|---:|---:|---:|\n";
            let baseline = self.baseline.last().map(|r| FamilyRow {
                family: format!("copy-observed, {}", r.family),
                ..r.clone()
            });
            for r in self.rows.iter().chain(&baseline) {
                let f = pick(r);
                s += &format!(
                    "| {} | {} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.3} | {:.3} | {:.3} |\n",
                    r.family,
                    r.samples,
                    f.gt_to_pre_x1000,
                    f.gt_to_pre_sem_x1000,
                    f.pre_to_gt_x1000,
                    f.pre_to_gt_sem_x1000,
                    f.f_score[0],
                    f.f_score[1],
                    f.f_score[2]
                );
            }
            s += "\n";
        }
        if self
            .rows
            .iter()
            .any(|r| r.mm.is_some() || r.interval.is_some())
        {
            s += &self.millimetre_markdown();
        }
        if let Some(f) = &self.familiarity {
            s += &format!(
                "Familiarity: mean {:.3} over {} answers; {} completions worse than copying the scan, told apart by 1 − familiarity with AUROC {:.3}.\n\n",
                f.mean, f.answers, f.worse_than_copy, f.auroc
            );
        }
        if let Some(f) = &self.failure_risk {
            s += &format!(
                "Failure risk: mean {:.3} over {} answers; {} completions worse than copying the scan, told apart by the risk with AUROC {:.3}.\n\n",
                f.mean, f.answers, f.worse_than_copy, f.auroc
            );
        }
        if self.skipped > 0 {
            s += &format!(
                "{} samples with fewer than {MIN_MISSING} missing points are not in this table.\n\n",
                self.skipped
            );
        }
        s
    }
}

impl Table {
    /// The millimetre and quality-interval block: per family (and the baseline's `all`), the
    /// predicted points' RMS and 95th-percentile distance to the missing surface, the surface's
    /// to the prediction, the truth's resolution floor, and how often the interval held.
    fn millimetre_markdown(&self) -> String {
        let mut s = String::from(
            "In millimetres at the part's size (predicted points against the dense missing surface, and back; floor: the true missing points' RMS distance to the dense truth), and the answer's `expected_gt_to_pre` interval against its true Gt→Pre:\n\n| family | pred→surface RMS mm | p95 mm | surface→pred RMS mm | p95 mm | floor mm | interval holds | median width ×1000 |\n|---|---:|---:|---:|---:|---:|---:|---:|\n",
        );
        let dash = || "–".to_string();
        let baseline = self.baseline.last().map(|r| FamilyRow {
            family: format!("copy-observed, {}", r.family),
            ..r.clone()
        });
        for r in self.rows.iter().chain(&baseline) {
            let mm = r.mm.as_ref().map_or_else(
                || ["–"; 5].join(" | "),
                |m| {
                    format!(
                        "{:.1} | {:.1} | {:.1} | {:.1} | {:.1}",
                        m.pred_to_surface_rms,
                        m.pred_to_surface_p95,
                        m.surface_to_pred_rms,
                        m.surface_to_pred_p95,
                        m.floor_rms
                    )
                },
            );
            let (holds, width) = r.interval.as_ref().map_or_else(
                || (dash(), dash()),
                |i| {
                    (
                        format!("{:.0} % of {}", 100.0 * i.coverage, i.answers),
                        format!("{:.3}", i.median_width_x1000),
                    )
                },
            );
            s += &format!("| {} | {mm} | {holds} | {width} |\n", r.family);
        }
        if let Some(w) = self.constant_width_x1000 {
            s += &format!("\nThe constant interval's width ×1000: {w:.3}.\n");
        }
        s + "\n"
    }
}

impl Report {
    /// The report as Markdown: the tables (± one standard error), the resilience table,
    /// latency and the criteria.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Evaluation of {}\n\nArchitecture `{}`, dataset {}.\n\n",
            self.model, self.arch, self.dataset
        );
        for t in &self.tables {
            s += &t.markdown();
        }
        if !self.resilience.is_empty() {
            s += "\n## Resilience: completed cloud against the complete part, Chamfer-L2 (normalised)\n\n| pattern |";
            for r in RATIOS {
                s += &format!(" {:.0} % |", r * 100.0);
            }
            s += "\n|---|";
            s += &"---:|".repeat(RATIOS.len());
            s += "\n";
            for k in ResilienceKind::ALL {
                s += &format!("| {} |", k.name());
                for r in RATIOS {
                    match self
                        .resilience
                        .iter()
                        .find(|c| c.kind == k && (c.ratio - r).abs() < 1e-9)
                    {
                        Some(c) => {
                            s += &format!(
                                " {:.5} / {:.5} ({:.0} %) |",
                                c.chamfer_l2,
                                c.floor_chamfer_l2,
                                100.0 * c.achieved_ratio
                            )
                        }
                        None => s += " – |",
                    }
                }
                s += "\n";
            }
            s += "\nModel / oracle floor (observed ∪ the true missing points); in brackets: the missing ratio the corruptions achieved.\n";
        }
        s += &format!(
            "\n## Latency\n\n{} scans, median {:.1} ms, p95 {:.1} ms (end to end, B = 1).\n",
            self.latency.samples, self.latency.median_ms, self.latency.p95_ms
        );
        if !self.surface.is_empty() {
            s += &stream::surface_markdown(&self.surface);
        }
        if !self.criteria.is_empty() {
            s += "\n## The paper's criteria\n\n| criterion | measured | limit | result | definition |\n|---|---:|---:|---|---|\n";
            for c in &self.criteria {
                s += &format!(
                    "| {} | {} | {} | {} | {} |\n",
                    c.name,
                    c.value.map_or("–".into(), |v| format!("{v:.4}")),
                    c.limit,
                    if c.pass { "pass" } else { "fail" },
                    c.definition
                );
            }
        }
        s
    }

    /// Writes every table's answers to `path`, one JSON object per line; gives their count.
    pub fn write_answers(&self, path: &Path) -> Result<usize, TrainError> {
        let mut text = String::new();
        let answers = self.tables.iter().flat_map(|t| &t.answers);
        for a in answers.clone() {
            text.push_str(&serde_json::to_string(a).map_err(|e| TrainError::Data(e.to_string()))?);
            text.push('\n');
        }
        std::fs::write(path, text).map_err(|e| io_err(path, e))?;
        Ok(answers.count())
    }

    /// Writes `report.json` and `report.md` into `out`.
    pub fn write(&self, out: &Path) -> Result<(PathBuf, PathBuf), TrainError> {
        std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
        let json = out.join("report.json");
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| TrainError::Data(format!("report: {e}")))?;
        std::fs::write(&json, text).map_err(|e| io_err(&json, e))?;
        let md = out.join("report.md");
        std::fs::write(&md, self.markdown()).map_err(|e| io_err(&md, e))?;
        Ok((json, md))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aranet_geometry::synth::parts::sample_part;

    #[test]
    fn resilience_corruptions_hit_their_ratios() {
        let pts: Vec<Point> = (0..512)
            .map(|i| {
                let t = i as f32 * 0.618;
                let z = 1.0 - 2.0 * (i as f32 + 0.5) / 512.0;
                let r = (1.0 - z * z).sqrt();
                let a = t * std::f32::consts::TAU;
                [r * a.cos(), r * a.sin(), z]
            })
            .collect();
        let cloud = PointCloud::from_points(pts);
        for kind in ResilienceKind::ALL {
            for ratio in [0.1, 0.3, 0.5] {
                let c = resilience_corruption(kind, ratio, &cloud, 1, 7).unwrap();
                let got = c
                    .apply(&cloud, &mut ChaCha8Rng::seed_from_u64(7))
                    .unwrap()
                    .missing_ratio;
                assert!((got - ratio).abs() < 0.06, "{kind:?} {ratio}: {got}");
            }
        }
    }

    #[test]
    fn criteria_are_computed_as_documented() {
        let cell = |kind, ratio, cd| ResilienceCell {
            kind,
            ratio,
            achieved_ratio: ratio,
            samples: 1,
            chamfer_l2: cd,
            floor_chamfer_l2: if kind == ResilienceKind::Noise {
                0.0004
            } else {
                0.0
            },
            f_score: 0.5,
        };
        let mut cells = Vec::new();
        for r in RATIOS {
            cells.push(cell(ResilienceKind::Occlusion, r, 0.005));
            cells.push(cell(ResilienceKind::Noise, r, 0.0055));
            cells.push(cell(ResilienceKind::Sparsity, r, 0.0051));
            cells.push(cell(ResilienceKind::Spatter, r, 0.02));
        }
        let lat = Latency {
            samples: 3,
            median_ms: 10.0,
            p95_ms: 300.0,
        };
        let c = criteria(&cells, &lat);
        assert_eq!(c[0].value, Some(0.02));
        assert!(!c[0].pass);
        assert!(!c[1].pass);
        // Above the floors: 0.005, 0.0051, 0.0051; spread 0.0001 over the mean 0.0052.
        assert!((c[2].value.unwrap() - 0.0001 / 0.0052).abs() < 1e-9);
        assert!(c[2].pass);
    }

    #[test]
    fn an_oracle_completer_passes_every_criterion() {
        // Returns the true missing points: the completed cloud is the scan's own points plus
        // the hole, so what is left is the scan's noise and outliers — the floor.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let parts: Vec<Vec<Point>> = PartFamily::ALL
            .iter()
            .map(|&f| sample_part(f, 512, &mut rng).unwrap().cloud.points)
            .collect();
        let mut times = Vec::new();
        let cells = resilience(&parts, 0, &mut times, |c| {
            let t0 = Instant::now();
            let transform = Transform::fit(&c.partial.points)?;
            Ok(ScanCompletion::oracle(
                transform,
                &c.partial.points,
                &c.missing.points,
                t0.elapsed().as_secs_f64() * 1e3,
            ))
        })
        .unwrap();
        assert_eq!(cells.len(), ResilienceKind::ALL.len() * RATIOS.len());
        for c in &cells {
            assert!((c.chamfer_l2 - c.floor_chamfer_l2).abs() < 1e-12, "{c:?}");
        }
        // Noise leaves a floor: the old max/min spread would call the oracle degraded.
        assert!(
            cells
                .iter()
                .any(|c| c.kind == ResilienceKind::Noise && c.floor_chamfer_l2 > 0.0)
        );
        for c in criteria(&cells, &latency(times)) {
            assert!(c.pass, "{c:?}");
        }
    }
}
