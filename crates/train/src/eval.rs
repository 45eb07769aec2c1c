//! `aranet eval`: scores a model directory on an `aranet synth` test split or on ShapeNet-Part,
//! and writes `report.json`, `report.md` and PNG figures.
//!
//! * **Table 1** (per part family, or ShapeNet category): the final level against its target
//!   (the missing region for missing-region models, the complete cloud for complete models),
//!   Gt→Pre and Pre→Gt ×1000 (squared distances, PF-Net's `show_CD`) and F-score@0.01, in the
//!   normalised frame of the input scan. Samples whose missing region has fewer than
//!   [`MIN_MISSING`] points (jitter, spatter) are left out of a missing-region model's table.
//! * **Resilience** (synthetic only): each of the first `resilience_samples` test parts is
//!   corrupted afresh by [`ResilienceKind`] at missing ratios 10–50 %, completed end to end, and
//!   the completed cloud (observed ∪ predicted, what the service answers) is scored against the
//!   complete cloud: Chamfer-L2 = Gt→Pre + Pre→Gt.
//! * **Criteria** (the paper's, made precise in docs/training.md): CD < 0.01 at 30–50 %,
//!   end-to-end p95 latency < 250 ms, degradation < 15 % across occlusion, noise and sparsity.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use aranet_core::pipeline::{InputSpec, Sampling, prepare, pyramid};
use aranet_core::{Arch, InputMode, OutputKind};

use super::data::{MIN_MISSING, SplitName, SynthDataset, fps};
use super::plot::{Series, chart};
use super::{TrainError, io_err};
use aranet_core::{Completer, MultiScaleCloud};
use aranet_geometry::cloud::crop::{PFNET_VIEWPOINTS, viewpoint_crop};
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::cloud::{Point, PointCloud};
use aranet_geometry::io::ReadLimits;
use aranet_geometry::io::datasets::Split;
use aranet_geometry::io::datasets::shapenet_part::ShapeNetPart;
use aranet_geometry::metrics::{MetricOptions, ReferenceMetrics, reference_metrics};
use aranet_geometry::synth::corrupt::{Corrupted, Corruption};
use aranet_geometry::synth::preview::{Layer, View, colors, render};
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

/// One row of Table 1.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct FamilyRow {
    /// Part family (or ShapeNet category); `all` for the mean over every sample.
    pub family: String,
    /// Samples scored.
    pub samples: usize,
    /// Mean Gt→Pre ×1000.
    pub gt_to_pre_x1000: f64,
    /// Standard error of that mean ×1000 (sample standard deviation / √n; 0 below 2 samples).
    pub gt_to_pre_sem_x1000: f64,
    /// Mean Pre→Gt ×1000.
    pub pre_to_gt_x1000: f64,
    /// Mean F-score at τ = 0.01.
    pub f_score: f64,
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
/// back to mm), in ms.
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
    /// Table 1 rows, then `all`.
    pub table: Vec<FamilyRow>,
    /// Samples left out of the table (too few missing points).
    pub skipped: usize,
    /// Resilience cells, kind-major.
    pub resilience: Vec<ResilienceCell>,
    /// Latency.
    pub latency: Latency,
    /// The criteria (empty without a resilience table).
    pub criteria: Vec<Criterion>,
}

/// A loaded model and what it predicts.
struct Model {
    completer: std::sync::Arc<dyn Completer>,
    output: OutputKind,
    input_mode: InputMode,
}

impl Model {
    /// Completes one scan in mm; returns the normalised observed and predicted points, the
    /// transform and the wall time.
    fn complete(&self, partial: &[Point]) -> Result<Completion, TrainError> {
        let t0 = Instant::now();
        let prepared = prepare(partial, &self.spec(), Sampling::Fps, 0)?;
        let transform = prepared.transform;
        // Every point sent, as the service's answer holds them.
        let observed: Vec<Point> = partial.iter().map(|&p| transform.apply(p)).collect();
        let predicted = self.run(prepared.input.scales)?;
        // The way back to the caller's units is part of the end-to-end time.
        let mm: Vec<Point> = predicted.iter().map(|&p| transform.invert(p)).collect();
        std::hint::black_box(mm);
        Ok(Completion {
            transform,
            observed,
            predicted,
            ms: t0.elapsed().as_secs_f64() * 1e3,
        })
    }

    /// What the model reads.
    fn spec(&self) -> InputSpec {
        InputSpec {
            scales: self.completer.input_scales().to_vec(),
            input_mode: self.input_mode,
        }
    }

    fn run(&self, scales: Vec<Vec<Point>>) -> Result<Vec<Point>, TrainError> {
        let out = self.completer.complete(&[MultiScaleCloud { scales }])?;
        out.fine
            .into_iter()
            .next()
            .ok_or_else(|| TrainError::Data("the model returned no cloud".into()))
    }
}

struct Completion {
    transform: Transform,
    observed: Vec<Point>,
    predicted: Vec<Point>,
    ms: f64,
}

#[derive(Default)]
struct Acc {
    n: usize,
    g2p: f64,
    g2p_sq: f64,
    p2g: f64,
    f: f64,
}

impl Acc {
    fn add(&mut self, m: &ReferenceMetrics) {
        self.n += 1;
        self.g2p += m.gt_to_pre;
        self.g2p_sq += m.gt_to_pre * m.gt_to_pre;
        self.p2g += m.pre_to_gt;
        self.f += m.f_score;
    }

    fn merge(&mut self, other: &Acc) {
        self.n += other.n;
        self.g2p += other.g2p;
        self.g2p_sq += other.g2p_sq;
        self.p2g += other.p2g;
        self.f += other.f;
    }

    fn row(&self, family: &str) -> FamilyRow {
        let n = self.n.max(1) as f64;
        let mean = self.g2p / n;
        let sem = if self.n > 1 {
            ((self.g2p_sq - n * mean * mean).max(0.0) / (n - 1.0) / n).sqrt()
        } else {
            0.0
        };
        FamilyRow {
            family: family.to_string(),
            samples: self.n,
            gt_to_pre_x1000: 1e3 * mean,
            gt_to_pre_sem_x1000: 1e3 * sem,
            pre_to_gt_x1000: 1e3 * self.p2g / n,
            f_score: self.f / n,
        }
    }
}

fn rows(acc: &BTreeMap<String, Acc>) -> Vec<FamilyRow> {
    let mut all = Acc::default();
    let mut out: Vec<FamilyRow> = acc
        .iter()
        .map(|(k, a)| {
            all.merge(a);
            a.row(k)
        })
        .collect();
    out.push(all.row("all"));
    out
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
    Ok((
        Model {
            completer: pkg.completer,
            output: pkg.manifest.output_mode,
            input_mode: pkg.manifest.input_mode,
        },
        name,
        arch,
    ))
}

fn union(a: &[Point], b: &[Point]) -> Vec<Point> {
    a.iter().chain(b).copied().collect()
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
    let opts = MetricOptions::default();
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
    let mut times = Vec::new();
    let mut skipped = 0;
    let mut completes: Vec<(String, Vec<Point>)> = Vec::new();
    let mut pictured = std::collections::BTreeSet::new();
    for id in ids.iter().take(options.max_samples) {
        let s = dataset.load(id)?;
        if completes.len() < options.resilience_samples {
            completes.push((s.family.clone(), s.complete.clone()));
        }
        if model.output == OutputKind::MissingRegion && s.missing.len() < MIN_MISSING {
            skipped += 1;
            continue;
        }
        let c = model.complete(&s.partial)?;
        times.push(c.ms);
        let norm = |v: &[Point]| v.iter().map(|&p| c.transform.apply(p)).collect::<Vec<_>>();
        let target = match model.output {
            OutputKind::MissingRegion => norm(&s.missing),
            OutputKind::Complete => norm(&s.complete),
        };
        acc.entry(s.family.clone())
            .or_default()
            .add(&reference_metrics(&c.predicted, &target, &opts)?);
        if let Some(dir) = figures
            && pictured.insert(s.family.clone())
        {
            side_by_side(
                &c,
                &norm(&s.complete),
                &dir.join(format!("{}.png", s.family)),
            )?;
        }
    }
    let mut resilience = Vec::new();
    for kind in ResilienceKind::ALL {
        for ratio in RATIOS {
            let mut cell = ResilienceCell {
                kind,
                ratio,
                achieved_ratio: 0.0,
                samples: 0,
                chamfer_l2: 0.0,
                f_score: 0.0,
            };
            for (i, (_, complete)) in completes.iter().enumerate() {
                let cloud = PointCloud::from_points(complete.clone());
                let corrupted = resilience_scan(kind, ratio, &cloud, i, options.seed)?;
                let c = model.complete(&corrupted.partial.points)?;
                times.push(c.ms);
                let gt: Vec<Point> = complete.iter().map(|&p| c.transform.apply(p)).collect();
                let m = reference_metrics(&union(&c.observed, &c.predicted), &gt, &opts)?;
                cell.samples += 1;
                cell.achieved_ratio += corrupted.missing_ratio;
                cell.chamfer_l2 += m.chamfer_l2;
                cell.f_score += m.f_score;
            }
            if cell.samples > 0 {
                let n = cell.samples as f64;
                cell.achieved_ratio /= n;
                cell.chamfer_l2 /= n;
                cell.f_score /= n;
                resilience.push(cell);
            }
        }
    }
    let latency = latency(times);
    let criteria = if resilience.is_empty() {
        Vec::new()
    } else {
        criteria(&resilience, &latency)
    };
    if let Some(dir) = figures
        && !resilience.is_empty()
    {
        error_vs_ratio(&resilience, &dir.join("error_vs_missing_ratio.png"))?;
    }
    Ok(Report {
        model: name,
        arch,
        dataset: format!("synthetic ({})", data.display()),
        table: rows(&acc),
        skipped,
        resilience,
        latency,
        criteria,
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
        let v: Vec<f64> = cells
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
            .map(|c| c.chamfer_l2)
            .collect();
        if v.len() == 3 {
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
            let s = if lo > 0.0 {
                hi / lo - 1.0
            } else {
                f64::INFINITY
            };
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
            "p95 end-to-end time of one scan (normalise, FPS pyramid, forward at B = 1, back to mm) on this CPU, ms",
            (latency.samples > 0).then_some(latency.p95_ms),
            LATENCY_LIMIT_MS,
        ),
        crit(
            "degradation",
            "largest relative spread max/min − 1 of mean Chamfer-L2 across occlusion, noise and sparsity at the same missing ratio (10–50 %)",
            spread,
            DEGRADATION_LIMIT,
        ),
    ]
}

/// Evaluates on a ShapeNet-Part tree with PF-Net's protocol: each test shape resampled to the
/// model's input size by FPS and normalised (PF-Net's `pc_normalize` of the whole shape), the
/// quarter nearest to one of the five viewpoints (cycled) cropped away (512 of 2048), the
/// rest fed to the model (zero-filled or FPS-resampled as the model's `input_mode` says),
/// and the prediction scored against the cropped region.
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
    let opts = MetricOptions::default();
    let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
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
        let predicted = model.run(input.input.scales)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        let target = match model.output {
            OutputKind::MissingRegion => &crop.missing.points,
            OutputKind::Complete => &norm.points,
        };
        acc.entry(sample.category.clone())
            .or_default()
            .add(&reference_metrics(&predicted, target, &opts)?);
    }
    Ok(Report {
        model: name,
        arch,
        dataset: format!("shapenet-part ({})", root.display()),
        table: rows(&acc),
        skipped: 0,
        resilience: Vec::new(),
        latency: latency(times),
        criteria: Vec::new(),
    })
}

/// partial | predicted over partial | ground truth, one shared framing.
fn side_by_side(c: &Completion, complete: &[Point], path: &Path) -> Result<(), TrainError> {
    let partial = PointCloud::from_points(c.observed.clone());
    let predicted = PointCloud::from_points(c.predicted.clone());
    let gt = PointCloud::from_points(complete.to_vec());
    let layer = |cloud, color| Layer { cloud, color };
    let image = render(
        &[
            vec![layer(&partial, colors::PARTIAL)],
            vec![
                layer(&partial, colors::CONTEXT),
                layer(&predicted, colors::MISSING),
            ],
            vec![layer(&gt, colors::COMPLETE)],
        ],
        256,
        View::default(),
    );
    Ok(image.write_png(path)?)
}

/// Mean Chamfer-L2 against missing ratio, one series per corruption pattern.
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
        })
        .collect();
    chart(&series, path)
}

impl Report {
    /// The report as Markdown: Table 1, the resilience table, latency and the criteria.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Evaluation of {}\n\nArchitecture `{}`, dataset {}.\n\n",
            self.model, self.arch, self.dataset
        );
        s += "## Table 1: prediction against its target (normalised units)\n\n";
        s += "| family | samples | Gt→Pre ×1000 | ± s.e. | Pre→Gt ×1000 | F-score@0.01 |\n|---|---:|---:|---:|---:|---:|\n";
        for r in &self.table {
            s += &format!(
                "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                r.family,
                r.samples,
                r.gt_to_pre_x1000,
                r.gt_to_pre_sem_x1000,
                r.pre_to_gt_x1000,
                r.f_score
            );
        }
        if self.skipped > 0 {
            s += &format!(
                "\n{} samples with fewer than {MIN_MISSING} missing points (jitter, spatter) are not in this table.\n",
                self.skipped
            );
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
                                " {:.5} ({:.0} %) |",
                                c.chamfer_l2,
                                100.0 * c.achieved_ratio
                            )
                        }
                        None => s += " – |",
                    }
                }
                s += "\n";
            }
            s += "\nIn brackets: the missing ratio the corruptions achieved.\n";
        }
        s += &format!(
            "\n## Latency\n\n{} scans, median {:.1} ms, p95 {:.1} ms (end to end, B = 1).\n",
            self.latency.samples, self.latency.median_ms, self.latency.p95_ms
        );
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

    #[test]
    fn table_rows_carry_the_standard_error_of_the_mean() {
        let metric = |g: f64| ReferenceMetrics {
            gt_to_pre: g,
            pre_to_gt: 0.0,
            chamfer_l2: g,
            chamfer_l1: 0.0,
            f_score: 0.5,
            hausdorff: 0.0,
            emd: None,
        };
        let mut acc: BTreeMap<String, Acc> = BTreeMap::new();
        for g in [0.001, 0.003] {
            acc.entry("a".into()).or_default().add(&metric(g));
        }
        acc.entry("b".into()).or_default().add(&metric(0.005));
        let table = rows(&acc);
        // a: mean 2, sample sd √2, s.e. 1 (×1000); b: one sample, no spread.
        assert!((table[0].gt_to_pre_x1000 - 2.0).abs() < 1e-9);
        assert!((table[0].gt_to_pre_sem_x1000 - 1.0).abs() < 1e-9);
        assert_eq!(table[1].gt_to_pre_sem_x1000, 0.0);
        // all: 1, 3, 5 → mean 3, sd 2, s.e. 2/√3.
        assert_eq!(table[2].family, "all");
        assert!((table[2].gt_to_pre_sem_x1000 - 2.0 / 3f64.sqrt()).abs() < 1e-9);
    }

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
        assert!((c[2].value.unwrap() - 0.1).abs() < 1e-9);
        assert!(c[2].pass);
    }
}
