//! `aranet fit-gate`: fits a missing-region model's hole gate ([`HoleGate`]) on generated scans
//! and chooses its threshold on val.
//!
//! A scan is labelled *holed* when it lost a localised region (PF-Net and random crops of
//! 10–50 %, fixture and self-occlusion removing ≥ 5 % of the part) and *complete* when nothing
//! is missing (the part itself, with the mix's input noise on some); scattered removals and
//! occlusions under 5 % are left out (either answer is right for them). A quarter of the scans
//! each: complete, PF-Net crops, occlusions, and samples of the default mix. Half the parts are
//! sampled at 2,048 points (PF-Net's protocol: a crop has fewer points than the model reads)
//! and half at 4,096 (a scanner's density: every scan has more), so the point count cannot tell
//! the classes apart. The gate is a logistic regression on the standardised latent, the share
//! of the prediction that lies on the observed surface (at [`SURFACE_SHARE_K`]) and the share
//! of the scan the prediction covers (at [`COVERAGE_K`]) ([`GateTerms`]; `--no-coverage` leaves
//! the second out, `--latent-only` both), the standardisation folded into its weights
//! (docs/decisions.md, D-train-19, D-train-21). Its threshold is the largest that raises the mean
//! Gt→Pre of the val scans with a hole (a gated one scored on the scan alone) by at most
//! [`GT_TO_PRE_SLACK`]: the gate may drop a prediction only where losing it costs little
//! (docs/decisions.md, D-train-15).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::TrainError;
use aranet_core::pipeline::{
    GateShares, GateTerm, GateTerms, InputSpec, Prepared, Sampling, prepare,
};
use aranet_core::{InputMode, MultiScaleCloud, PoseHint};
use aranet_geometry::cloud::Point;
use aranet_geometry::cloud::answer::AnswerGeometry;
use aranet_geometry::metrics::NearestDistances;
use aranet_geometry::synth::stream::{CorruptionMix, Hole, HoleShare, SampleStream, StreamSplit};
use aranet_models::package::{HoleGateEntry, Manifest};
use aranet_models::{BackendDevice, GeneratorCompleter, HoleGate, load_weights};

/// The gate file written beside the weights.
pub const GATE_FILE: &str = "hole-gate.toml";

/// How much the gate may raise the mean Gt→Pre of val scans with a hole (a gated answer is the
/// scan alone): the chosen threshold is the largest that stays within this share.
pub const GT_TO_PRE_SLACK: f64 = 0.05;

/// Spacing factor of the surface share a fitted gate reads (chosen on val in session 24: of
/// 1, 1.5, 2 and 3, 3 separated complete from holed scans best beside the latent).
pub const SURFACE_SHARE_K: f32 = 3.0;

/// Spacing factor of the coverage a fitted gate reads: the prediction has a quarter of the
/// scan's points, so about twice its spacing, and 4 × the scan's spacing reaches an observed
/// point between two predicted ones (D-train-21).
pub const COVERAGE_K: f32 = 4.0;

/// Thresholds of the report's sweep.
const SWEEP: [f32; 8] = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5];

/// Part densities the scans are drawn at (points per complete part).
const DENSITIES: [usize; 2] = [2048, 4096];

/// Scans per inference batch.
const BATCH: usize = 16;

/// L2 penalty of the logistic regression (on standardised features, per sample).
const L2: f64 = 1e-3;

/// Gradient steps of the fit.
const STEPS: usize = 600;

/// What a fit is asked to do.
#[derive(Debug, Clone)]
pub struct GateOptions {
    /// Training scans (val gets a quarter as many).
    pub samples: usize,
    /// Seed of the generated parts.
    pub seed: u64,
    /// Store the gate and its threshold in the model directory.
    pub write: bool,
    /// Fit a new gate; otherwise keep the model's own and choose only its threshold.
    pub refit: bool,
    /// Fit the surface share's weight beside the latent's (a refit only).
    pub surface_share: bool,
    /// Fit the coverage's weight beside the latent's (a refit only).
    pub coverage: bool,
}

/// The kind of scan a sample is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScanKind {
    /// The complete part.
    Complete,
    /// A PF-Net crop of 10–50 %.
    PfnetCrop,
    /// A fixture or self-occlusion (its hole kind).
    Occlusion(Hole),
    /// A sample of the training stream's mix (its hole kind).
    Mix(Hole),
}

/// One labelled scan's latent.
struct Labelled {
    kind: ScanKind,
    holed: bool,
    latent: Vec<f32>,
    /// Holed scans: Gt→Pre of the lost points against scan ∪ prediction, and the scan alone.
    gt_to_pre: Option<[f64; 2]>,
    /// The prediction's shares at [`SURFACE_SHARE_K`] and [`COVERAGE_K`], or at a kept
    /// gate's own factors ([`GateTerms::shares`]).
    shares: GateShares,
}

/// Share of the val scans of one kind whose prediction the gate drops.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GatedShare {
    /// `complete`, `pfnet_crop`, or the hole kind of an occlusion or mix sample.
    pub kind: String,
    /// Scans of the kind.
    pub scans: usize,
    /// Share of them gated (prediction dropped) at the chosen threshold.
    pub gated: f64,
    /// Share gated at each threshold of the sweep (the report's `sweep`).
    pub sweep: Vec<f64>,
}

/// What `aranet fit-gate` measured.
#[derive(Debug, Clone, Serialize)]
pub struct GateReport {
    /// The model directory.
    pub model: PathBuf,
    /// Training scans used (labelled).
    pub train_scans: usize,
    /// Val scans used (labelled).
    pub val_scans: usize,
    /// The chosen threshold.
    pub threshold: f32,
    /// Area under the ROC curve on val (holed vs complete).
    pub val_auc: f64,
    /// The gate's surface term (`None`: not read).
    pub surface: Option<GateTerm>,
    /// The gate's coverage term (`None`: not read).
    pub coverage: Option<GateTerm>,
    /// Val shares gated, per kind.
    pub val_gated: Vec<GatedShare>,
    /// The thresholds of each kind's `sweep`.
    pub sweep: Vec<f32>,
    /// Mean Gt→Pre ×1000 of the val scans with a hole (scan's frame), nothing gated.
    pub holed_gt_to_pre_ungated: f64,
    /// The same with the gate at the threshold (a gated scan scored on the scan itself).
    pub holed_gt_to_pre: f64,
    /// The same at each threshold of the sweep.
    pub holed_gt_to_pre_sweep: Vec<f64>,
    /// Whether the gate was written into the model directory.
    pub written: bool,
}

impl GateReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Hole gate of {}\n\nFitted on {} labelled training scans, {}; threshold {:.3} (the largest that raises the val holed scans' mean Gt→Pre by at most {:.0} %: {:.2} → {:.2} ×10⁻³, scan frame); val AUC {:.4} on {} scans. Share of each kind of val scan whose prediction is dropped, at the threshold and at each threshold of the sweep, and the holed scans' mean Gt→Pre:\n\n| val scans | n | at {:.3} |",
            self.model.display(),
            self.train_scans,
            {
                let mut reads = vec!["on the latent".to_string()];
                if let Some(t) = self.surface {
                    reads.push(format!(
                        "the share of the prediction within {} × the scan's spacing of it (weight {:.3})",
                        t.k, t.weight
                    ));
                }
                if let Some(t) = self.coverage {
                    reads.push(format!(
                        "the share of the scan within {} × its spacing of the prediction (weight {:.3})",
                        t.k, t.weight
                    ));
                }
                reads.join(", ")
            },
            self.threshold,
            100.0 * GT_TO_PRE_SLACK,
            self.holed_gt_to_pre_ungated,
            self.holed_gt_to_pre,
            self.val_auc,
            self.val_scans,
            self.threshold
        );
        for t in &self.sweep {
            s += &format!(" {t} |");
        }
        s += &format!("\n|---|---:|---:|{}\n", "---:|".repeat(self.sweep.len()));
        for g in &self.val_gated {
            s += &format!("| {} | {} | {:.3} |", g.kind, g.scans, g.gated);
            for x in &g.sweep {
                s += &format!(" {x:.3} |");
            }
            s += "\n";
        }
        s += &format!(
            "| holed: Gt→Pre ×1000 (ungated {:.2}) | | {:.2} |",
            self.holed_gt_to_pre_ungated, self.holed_gt_to_pre
        );
        for x in &self.holed_gt_to_pre_sweep {
            s += &format!(" {x:.2} |");
        }
        s + "\n"
    }
}

fn kind_name(kind: ScanKind) -> String {
    match kind {
        ScanKind::Complete => "complete".into(),
        ScanKind::PfnetCrop => "pfnet_crop".into(),
        ScanKind::Occlusion(h) => h.name().into(),
        ScanKind::Mix(h) => format!("mix: {}", h.name()),
    }
}

/// The streams scans are drawn from, one per density: the default mix, occlusions alone, and
/// complete parts with the mix's input noise.
struct Streams {
    mix: Vec<SampleStream>,
    occlusion: Vec<SampleStream>,
    complete: Vec<SampleStream>,
}

impl Streams {
    fn new(seed: u64) -> Self {
        let with = |holes: &[(Hole, f64)]| -> Vec<SampleStream> {
            DENSITIES
                .iter()
                .map(|&points| SampleStream {
                    mix: CorruptionMix {
                        holes: holes
                            .iter()
                            .map(|&(hole, share)| HoleShare { hole, share })
                            .collect(),
                        ..CorruptionMix::default()
                    },
                    ..SampleStream::new(seed, points)
                })
                .collect()
        };
        Self {
            mix: DENSITIES
                .iter()
                .map(|&points| SampleStream::new(seed, points))
                .collect(),
            occlusion: with(&[(Hole::FixtureOcclusion, 0.5), (Hole::SelfOcclusion, 0.5)]),
            complete: with(&[(Hole::Whole, 1.0)]),
        }
    }
}

/// A generated scan, its label and what it lost.
struct Scan {
    kind: ScanKind,
    holed: bool,
    points: Vec<Point>,
    missing: Vec<Point>,
}

/// The scan of sample `index` of `split` and its label; `None` for scans left out.
fn labelled_scan(
    streams: &Streams,
    split: StreamSplit,
    index: u64,
) -> Result<Option<Scan>, TrainError> {
    let synth = |e: aranet_geometry::synth::SynthError| TrainError::Data(e.to_string());
    // Kinds and densities change every 8 samples, so every family meets every kind.
    let density = ((index / 8) % DENSITIES.len() as u64) as usize;
    let kind = (index / 16) % 4;
    if kind == 1 {
        let ratio = 0.1 + 0.4 * ((index.wrapping_mul(7919)) % 1000) as f64 / 1000.0;
        let s = streams.mix[density]
            .pfnet_crop(split, index, ratio)
            .map_err(synth)?;
        return Ok(Some(Scan {
            kind: ScanKind::PfnetCrop,
            holed: true,
            points: s.partial.points,
            missing: s.missing.points,
        }));
    }
    let stream = match kind {
        0 => &streams.complete[density],
        2 => &streams.occlusion[density],
        _ => &streams.mix[density],
    };
    let s = stream.sample(split, 0, index).map_err(synth)?;
    let holed = s.holed();
    let kind = match (kind, s.hole) {
        (_, Hole::Whole) => ScanKind::Complete,
        (2, hole) => ScanKind::Occlusion(hole),
        (_, hole) => ScanKind::Mix(hole),
    };
    Ok(holed.map(|holed| Scan {
        kind,
        holed,
        points: s.partial.points,
        missing: s.missing.points,
    }))
}

/// The latents of `n` labelled scans of `split` and their predictions' shares at the factors
/// of `measured` (its weights unused); for holed ones also the Gt→Pre of the lost points
/// against the answer (scan and prediction) and against the scan alone (what a gated answer
/// leaves).
fn latents(
    completer: &GeneratorCompleter,
    spec: &InputSpec,
    streams: &Streams,
    split: StreamSplit,
    n: usize,
    measured: &GateTerms,
) -> Result<Vec<Labelled>, TrainError> {
    let scans: Vec<(Scan, Prepared)> = (0..n as u64)
        .into_par_iter()
        .map(|i| -> Result<_, TrainError> {
            Ok(match labelled_scan(streams, split, i)? {
                Some(scan) => {
                    let p = prepare(&scan.points, spec, PoseHint::None, Sampling::Fps, 0)
                        .map_err(|e| TrainError::Data(e.to_string()))?;
                    Some((scan, p))
                }
                None => None,
            })
        })
        .collect::<Result<Vec<_>, _>>()?
        .into_iter()
        .flatten()
        .collect();
    let mut out = Vec::with_capacity(scans.len());
    for chunk in scans.chunks(BATCH) {
        let batch: Vec<MultiScaleCloud> = chunk.iter().map(|c| c.1.input.clone()).collect();
        let encoded = completer.encode_and_predict(&batch)?;
        let scored: Vec<Labelled> = chunk
            .par_iter()
            .zip(encoded)
            .map(
                |((scan, p), (latent, predicted))| -> Result<_, TrainError> {
                    let gt_to_pre = if scan.holed {
                        let cut: Vec<Point> =
                            scan.missing.iter().map(|&q| p.transform.apply(q)).collect();
                        // What the answer holds: the scan and the prediction, or the scan alone.
                        let answer: Vec<Point> =
                            p.observed.iter().chain(&predicted).copied().collect();
                        Some([
                            NearestDistances::compute(&answer, &cut)?.gt_to_pre(),
                            NearestDistances::compute(&p.observed, &cut)?.gt_to_pre(),
                        ])
                    } else {
                        None
                    };
                    let answer = AnswerGeometry::new(&p.observed, &predicted)
                        .map_err(|e| TrainError::Data(e.to_string()))?;
                    Ok(Labelled {
                        kind: scan.kind,
                        holed: scan.holed,
                        latent,
                        gt_to_pre,
                        shares: measured.shares(&answer),
                    })
                },
            )
            .collect::<Result<_, _>>()?;
        out.extend(scored);
    }
    Ok(out)
}

/// The features a gate is fitted on: the latent, then the shares `terms` reads.
fn features<'a>(l: &'a Labelled, terms: &GateTerms) -> impl Iterator<Item = f32> + 'a {
    l.latent
        .iter()
        .copied()
        .chain(terms.surface.map(|_| l.shares.surface))
        .chain(terms.coverage.map(|_| l.shares.coverage))
}

/// Logistic regression on standardised features (the latent, and the shares `terms` reads at
/// their factors), classes weighted equally; returns the latent gate with the standardisation
/// folded in, and the terms with their fitted weights.
fn fit_logistic(data: &[Labelled], terms: GateTerms) -> Result<(HoleGate, GateTerms), TrainError> {
    let d = data.first().map_or(0, |l| features(l, &terms).count());
    let positives = data.iter().filter(|l| l.holed).count();
    if d == 0 || positives == 0 || positives == data.len() {
        return Err(TrainError::Data(
            "the hole gate needs holed and complete scans".into(),
        ));
    }
    let n = data.len() as f64;
    let mut mean = vec![0.0f64; d];
    let mut sd = vec![0.0f64; d];
    for l in data {
        for (m, x) in mean.iter_mut().zip(features(l, &terms)) {
            *m += f64::from(x) / n;
        }
    }
    for l in data {
        for ((s, &m), x) in sd.iter_mut().zip(&mean).zip(features(l, &terms)) {
            *s += (f64::from(x) - m).powi(2) / n;
        }
    }
    let sd: Vec<f64> = sd.into_iter().map(|v| v.sqrt().max(1e-6)).collect();
    let rows: Vec<Vec<f64>> = data
        .iter()
        .map(|l| {
            features(l, &terms)
                .zip(&mean)
                .zip(&sd)
                .map(|((x, m), s)| (f64::from(x) - m) / s)
                .collect()
        })
        .collect();
    let weight_of = |holed: bool| {
        let count = if holed {
            positives
        } else {
            data.len() - positives
        };
        0.5 * n / count as f64
    };
    // Adam on the mean weighted log-loss plus L2.
    let (mut w, mut b) = (vec![0.0f64; d], 0.0f64);
    let (mut m1, mut v1) = (vec![0.0f64; d + 1], vec![0.0f64; d + 1]);
    let (lr, beta1, beta2) = (0.02, 0.9, 0.999);
    for step in 1..=STEPS {
        let grads: Vec<f64> = rows
            .par_iter()
            .zip(data)
            .map(|(x, l)| {
                let z = b + x.iter().zip(&w).map(|(a, c)| a * c).sum::<f64>();
                let p = 1.0 / (1.0 + (-z).exp());
                let r = weight_of(l.holed) * (p - f64::from(u8::from(l.holed))) / n;
                let mut g: Vec<f64> = x.iter().map(|a| a * r).collect();
                g.push(r);
                g
            })
            .reduce(
                || vec![0.0; d + 1],
                |mut a, g| {
                    a.iter_mut().zip(g).for_each(|(x, y)| *x += y);
                    a
                },
            );
        let t = step as i32;
        for j in 0..=d {
            let g = grads[j] + if j < d { L2 * w[j] } else { 0.0 };
            m1[j] = beta1 * m1[j] + (1.0 - beta1) * g;
            v1[j] = beta2 * v1[j] + (1.0 - beta2) * g * g;
            let update = lr * (m1[j] / (1.0 - beta1.powi(t)))
                / ((v1[j] / (1.0 - beta2.powi(t))).sqrt() + 1e-8);
            if j < d {
                w[j] -= update;
            } else {
                b -= update;
            }
        }
    }
    let mut weights: Vec<f32> = w.iter().zip(&sd).map(|(w, s)| (w / s) as f32).collect();
    let bias = b - w
        .iter()
        .zip(&mean)
        .zip(&sd)
        .map(|((w, m), s)| w * m / s)
        .sum::<f64>();
    // The terms' weights follow the latent's, in `features`' order.
    let mut weight = |t: GateTerm| GateTerm {
        weight: weights.pop().unwrap_or(0.0),
        ..t
    };
    let coverage = terms.coverage.map(&mut weight);
    let surface = terms.surface.map(&mut weight);
    let gate = HoleGate {
        fitted_on: String::new(),
        bias: bias as f32,
        weights,
    };
    Ok((gate, GateTerms { surface, coverage }))
}

/// Area under the ROC curve of `scores` for `labels` (ties count half; NaN without both
/// classes).
pub(crate) fn auc(scores: &[(f32, bool)]) -> f64 {
    let pos: Vec<f32> = scores.iter().filter(|s| s.1).map(|s| s.0).collect();
    let neg: Vec<f32> = scores.iter().filter(|s| !s.1).map(|s| s.0).collect();
    if pos.is_empty() || neg.is_empty() {
        return f64::NAN;
    }
    let mut wins = 0.0;
    for p in &pos {
        for q in &neg {
            wins += match p.total_cmp(q) {
                std::cmp::Ordering::Greater => 1.0,
                std::cmp::Ordering::Equal => 0.5,
                std::cmp::Ordering::Less => 0.0,
            };
        }
    }
    wins / (pos.len() * neg.len()) as f64
}

/// A PF-Net/ARaNet model opened to read latents: its manifest, generator configuration,
/// completer (no gate, no familiarity) and what it reads.
pub(crate) struct LatentReader {
    pub(crate) manifest: Manifest,
    pub(crate) config: aranet_models::GeneratorConfig,
    pub(crate) completer: GeneratorCompleter,
    pub(crate) spec: InputSpec,
}

impl LatentReader {
    /// Opens the model in `model_dir` for `what` (named in the error for a PCN model).
    pub(crate) fn open(model_dir: &Path, what: &str) -> Result<Self, TrainError> {
        let manifest = Manifest::read(model_dir)?;
        let config = manifest.generator_config()?.ok_or_else(|| {
            TrainError::Config(format!("{what} reads a PF-Net/ARaNet generator's latent"))
        })?;
        let device = manifest.backend.device();
        let generator = load_weights(config.init(&device)?, &model_dir.join(&manifest.weights))?;
        let completer = GeneratorCompleter::new(generator, &config, None, device);
        let spec = InputSpec {
            scales: config.point_scales.clone(),
            input_mode: manifest.input_mode,
            pose_frame: manifest.pose_frame,
        };
        Ok(Self {
            manifest,
            config,
            completer,
            spec,
        })
    }
}

/// Fits the gate of the model in `model_dir`, chooses its threshold on val, and with
/// `options.write` stores both in the directory ([`GATE_FILE`], `[hole_gate]` of model.toml).
pub fn fit_hole_gate(model_dir: &Path, options: &GateOptions) -> Result<GateReport, TrainError> {
    let LatentReader {
        mut manifest,
        config,
        completer,
        spec,
    } = LatentReader::open(model_dir, "the hole gate")?;
    if spec.input_mode != InputMode::Resample {
        return Err(TrainError::Config(
            "the hole gate is fitted for models that resample small scans".into(),
        ));
    }
    let streams = Streams::new(options.seed);
    // A refit reads the share at our factor; a kept gate at its own.
    let kept = match (&manifest.hole_gate, options.refit) {
        (_, true) => None,
        (Some(entry), false) => Some(entry.clone()),
        (None, false) => {
            return Err(TrainError::Config(format!(
                "{} has no hole gate to keep",
                model_dir.display()
            )));
        }
    };
    // A refit measures every share at our factors and reads those asked for.
    let term = |k| GateTerm { k, weight: 0.0 };
    let measured = kept.as_ref().map_or(
        GateTerms {
            surface: Some(term(SURFACE_SHARE_K)),
            coverage: Some(term(COVERAGE_K)),
        },
        HoleGateEntry::terms,
    );
    let read = GateTerms {
        surface: measured.surface.filter(|_| options.surface_share),
        coverage: measured.coverage.filter(|_| options.coverage),
    };
    let scans = |split, n| latents(&completer, &spec, &streams, split, n, &measured);
    let train = if options.refit {
        scans(StreamSplit::Train, options.samples)?
    } else {
        Vec::new()
    };
    let val = scans(StreamSplit::Val, (options.samples / 4).max(64))?;
    let (mut gate, terms) = match &kept {
        None => fit_logistic(&train, read)?,
        Some(entry) => (entry.load(model_dir, config.latent_dim())?, entry.terms()),
    };
    // The probability the service computes (`aranet_core::pipeline::hole_probability`).
    let scored: Vec<(ScanKind, f32, bool)> = val
        .iter()
        .map(|l| {
            let p = gate.probability(&l.latent)?;
            let p = terms.apply(p, l.shares);
            Ok((l.kind, p, l.holed))
        })
        .collect::<Result<_, TrainError>>()?;
    // Mean Gt→Pre ×1000 of the holed val scans as served at threshold `t`.
    let holed: Vec<(f32, [f64; 2])> = scored
        .iter()
        .zip(&val)
        .filter_map(|(s, l)| l.gt_to_pre.map(|g| (s.1, g)))
        .collect();
    if holed.is_empty() {
        return Err(TrainError::Data(
            "no holed val scans to choose a threshold on".into(),
        ));
    }
    let served = |t: f32| {
        1e3 * holed
            .iter()
            .map(|(p, g)| if *p < t { g[1] } else { g[0] })
            .sum::<f64>()
            / holed.len() as f64
    };
    let ungated = served(0.0);
    // The largest threshold within the slack.
    let threshold = scored
        .iter()
        .map(|s| s.1)
        .filter(|&t| served(t) <= (1.0 + GT_TO_PRE_SLACK) * ungated)
        .fold(0.0f32, f32::max);
    let mut kinds: Vec<ScanKind> = Vec::new();
    for s in &scored {
        if !kinds.contains(&s.0) {
            kinds.push(s.0);
        }
    }
    let val_gated = kinds
        .iter()
        .map(|&k| {
            let of: Vec<f32> = scored.iter().filter(|s| s.0 == k).map(|s| s.1).collect();
            let share =
                |t: f32| of.iter().filter(|&&p| p < t).count() as f64 / of.len().max(1) as f64;
            GatedShare {
                kind: kind_name(k),
                scans: of.len(),
                gated: share(threshold),
                sweep: SWEEP.iter().map(|&t| share(t)).collect(),
            }
        })
        .collect();
    let val_auc = auc(&scored.iter().map(|s| (s.1, s.2)).collect::<Vec<_>>());
    if options.refit {
        gate.fitted_on = format!(
            "aranet fit-gate: {} train scans of seed {} at {DENSITIES:?} points per part; threshold {threshold} (val AUC {val_auc:.4})",
            train.len(),
            options.seed
        );
    }
    if options.write {
        gate.write(&model_dir.join(GATE_FILE))?;
        manifest.hole_gate = Some(HoleGateEntry {
            file: PathBuf::from(GATE_FILE),
            threshold,
            surface: terms.surface,
            coverage: terms.coverage,
        });
        manifest.write(model_dir)?;
    }
    Ok(GateReport {
        model: model_dir.to_path_buf(),
        train_scans: train.len(),
        val_scans: val.len(),
        threshold,
        val_auc,
        surface: terms.surface,
        coverage: terms.coverage,
        val_gated,
        sweep: SWEEP.to_vec(),
        holed_gt_to_pre_ungated: ungated,
        holed_gt_to_pre: served(threshold),
        holed_gt_to_pre_sweep: SWEEP.iter().map(|&t| served(t)).collect(),
        written: options.write,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labelled(holed: bool, latent: Vec<f32>) -> Labelled {
        Labelled {
            kind: if holed {
                ScanKind::PfnetCrop
            } else {
                ScanKind::Complete
            },
            holed,
            latent,
            gt_to_pre: None,
            shares: GateShares::default(),
        }
    }

    #[test]
    fn the_logistic_fit_separates_separable_classes_in_the_raw_units() {
        // Holed scans have a large first channel, on a different scale from the second.
        let data: Vec<Labelled> = (0..200)
            .map(|i| {
                let holed = i % 3 != 0;
                let x = if holed { 50.0 } else { 40.0 } + (i % 7) as f32;
                labelled(holed, vec![x, 1e-3 * (i % 5) as f32])
            })
            .collect();
        let (gate, terms) = fit_logistic(&data, GateTerms::default()).unwrap();
        assert!(terms.is_empty());
        for l in &data {
            let p = gate.probability(&l.latent).unwrap();
            assert_eq!(p > 0.5, l.holed, "{:?} → {p}", l.latent);
        }
        let scored: Vec<(f32, bool)> = data
            .iter()
            .map(|l| (gate.probability(&l.latent).unwrap(), l.holed))
            .collect();
        assert_eq!(auc(&scored), 1.0);
        assert!(fit_logistic(&data[..1], GateTerms::default()).is_err());
    }

    #[test]
    fn each_share_gets_its_own_weight_and_the_served_probability_equals_the_fit() {
        // The latent says nothing; complete scans' predictions lie on their surface and cover
        // it, on scales apart.
        let data: Vec<Labelled> = (0..300)
            .map(|i| {
                let holed = i % 2 == 0;
                let mut l = labelled(holed, vec![(i % 11) as f32, 1.0 + (i % 3) as f32]);
                l.shares = GateShares {
                    surface: if holed { 0.1 } else { 0.8 } + 0.01 * (i % 9) as f32,
                    coverage: if holed { 0.2 } else { 0.9 } - 0.02 * (i % 5) as f32,
                };
                l
            })
            .collect();
        let measured = |k| Some(GateTerm { k, weight: 0.0 });
        let (gate, terms) = fit_logistic(
            &data,
            GateTerms {
                surface: measured(SURFACE_SHARE_K),
                coverage: measured(COVERAGE_K),
            },
        )
        .unwrap();
        let (surface, coverage) = (terms.surface.unwrap(), terms.coverage.unwrap());
        assert_eq!((surface.k, coverage.k), (SURFACE_SHARE_K, COVERAGE_K));
        assert!(surface.weight < 0.0 && coverage.weight < 0.0, "{terms:?}");
        assert_eq!(gate.weights.len(), 2);
        for l in &data {
            let p = terms.apply(gate.probability(&l.latent).unwrap(), l.shares);
            assert_eq!(p > 0.5, l.holed, "{:?} → {p}", l.shares);
            // The latent and shares as one logistic (what the fit minimised).
            let z = gate.bias
                + gate.weights[0] * l.latent[0]
                + gate.weights[1] * l.latent[1]
                + surface.weight * l.shares.surface
                + coverage.weight * l.shares.coverage;
            assert!((p - 1.0 / (1.0 + (-z).exp())).abs() < 1e-4, "{p} {z}");
        }
        // One share alone gets the one weight.
        let (_, one) = fit_logistic(
            &data,
            GateTerms {
                surface: None,
                coverage: measured(COVERAGE_K),
            },
        )
        .unwrap();
        assert!(
            one.surface.is_none() && one.coverage.unwrap().weight < 0.0,
            "{one:?}"
        );
    }

    #[test]
    fn auc_counts_ties_half() {
        assert_eq!(auc(&[(0.5, true), (0.5, false)]), 0.5);
        assert_eq!(auc(&[(0.9, true), (0.1, false), (0.2, true)]), 1.0);
        assert_eq!(auc(&[(0.1, true), (0.9, false)]), 0.0);
    }
}
