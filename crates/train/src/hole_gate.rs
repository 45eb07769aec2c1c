//! `aranet fit-gate`: fits a missing-region model's hole gate ([`HoleGate`]) on generated scans
//! and chooses its threshold on val.
//!
//! A scan is labelled *holed* when it lost a localised region (PF-Net and random crops of
//! 10–50 %, fixture and self-occlusion removing ≥ 5 % of the part) and *complete* when nothing
//! is missing; scattered removals and occlusions under 5 % are left out (either answer is
//! right for them). Half the parts are sampled at 2,048 points (PF-Net's protocol: a crop has
//! fewer points than the model reads) and half at 4,096 (a scanner's density: every scan has
//! more), so the point count cannot tell the classes apart. The gate is a logistic regression
//! on the standardised latent, the standardisation folded into its weights. Its threshold is the
//! val crops' [`CROP_GATE_SHARE`] quantile: the gate may drop the prediction of that share of
//! real crops and no more (docs/decisions.md, D-train-15).

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::TrainError;
use aranet_core::pipeline::{InputSpec, Sampling, prepare};
use aranet_core::{InputMode, MultiScaleCloud};
use aranet_geometry::synth::stream::{Hole, SampleStream, StreamSplit};
use aranet_models::package::{HoleGateEntry, Manifest};
use aranet_models::{BackendDevice, GeneratorCompleter, HoleGate, load_weights};

/// The gate file written beside the weights.
pub const GATE_FILE: &str = "hole-gate.toml";

/// Share of val PF-Net crops whose prediction the chosen threshold may drop.
pub const CROP_GATE_SHARE: f64 = 0.01;

/// Smallest missing share of an occlusion that counts as a hole.
const MIN_HOLE_SHARE: f64 = 0.05;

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
}

/// The kind of scan a sample is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScanKind {
    /// The complete part.
    Complete,
    /// A PF-Net crop of 10–50 %.
    PfnetCrop,
    /// A sample of the training stream's mix (its hole kind).
    Mix(Hole),
}

/// One labelled scan's latent.
struct Labelled {
    kind: ScanKind,
    holed: bool,
    latent: Vec<f32>,
}

/// Share of the val scans of one kind whose prediction the gate drops.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GatedShare {
    /// `complete`, `pfnet_crop`, or the mix's hole kind.
    pub kind: String,
    /// Scans of the kind.
    pub scans: usize,
    /// Share of them gated (prediction dropped).
    pub gated: f64,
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
    /// Val shares gated, per kind.
    pub val_gated: Vec<GatedShare>,
    /// Whether the gate was written into the model directory.
    pub written: bool,
}

impl GateReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "# Hole gate of {}\n\nFitted on {} labelled training scans; threshold {:.3} (the {:.0} % quantile of val PF-Net crops' probabilities); val AUC {:.4} on {} scans.\n\n| val scans | n | gated (prediction dropped) |\n|---|---:|---:|\n",
            self.model.display(),
            self.train_scans,
            self.threshold,
            100.0 * CROP_GATE_SHARE,
            self.val_auc,
            self.val_scans
        );
        for g in &self.val_gated {
            s += &format!("| {} | {} | {:.3} |\n", g.kind, g.scans, g.gated);
        }
        s
    }
}

fn kind_name(kind: ScanKind) -> String {
    match kind {
        ScanKind::Complete => "complete".into(),
        ScanKind::PfnetCrop => "pfnet_crop".into(),
        ScanKind::Mix(h) => format!("mix: {}", h.name()),
    }
}

/// A scan's kind, whether it is holed, and its points.
type LabelledScan = (ScanKind, bool, Vec<[f32; 3]>);

/// The scan of sample `index` of `split` and its label; `None` for scans left out.
fn labelled_scan(
    streams: &[SampleStream],
    split: StreamSplit,
    index: u64,
) -> Result<Option<LabelledScan>, TrainError> {
    let synth = |e: aranet_geometry::synth::SynthError| TrainError::Data(e.to_string());
    // Kinds and densities change every 8 samples, so every family meets every kind.
    let stream = &streams[((index / 8) % streams.len() as u64) as usize];
    Ok(match (index / 16) % 4 {
        0 => {
            let s = stream.pfnet_crop(split, index, 0.25).map_err(synth)?;
            Some((ScanKind::Complete, false, s.complete.points))
        }
        1 | 2 => {
            let ratio = 0.1 + 0.4 * ((index.wrapping_mul(7919)) % 1000) as f64 / 1000.0;
            let s = stream.pfnet_crop(split, index, ratio).map_err(synth)?;
            Some((ScanKind::PfnetCrop, true, s.partial.points))
        }
        _ => {
            let s = stream.sample(split, 0, index).map_err(synth)?;
            let share = s.missing.len() as f64 / s.complete.len().max(1) as f64;
            let holed = match s.hole {
                Hole::Whole => Some(false),
                Hole::Scattered => None,
                Hole::FixtureOcclusion | Hole::SelfOcclusion if share < MIN_HOLE_SHARE => None,
                _ => Some(true),
            };
            holed.map(|h| (ScanKind::Mix(s.hole), h, s.partial.points))
        }
    })
}

/// The latents of `n` labelled scans of `split`.
fn latents(
    completer: &GeneratorCompleter,
    spec: &InputSpec,
    streams: &[SampleStream],
    split: StreamSplit,
    n: usize,
) -> Result<Vec<Labelled>, TrainError> {
    let scans: Vec<(ScanKind, bool, MultiScaleCloud)> = (0..n as u64)
        .into_par_iter()
        .map(|i| -> Result<_, TrainError> {
            Ok(match labelled_scan(streams, split, i)? {
                Some((kind, holed, points)) => {
                    let p = prepare(&points, spec, Sampling::Fps, 0)
                        .map_err(|e| TrainError::Data(e.to_string()))?;
                    Some((kind, holed, p.input))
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
        let batch: Vec<MultiScaleCloud> = chunk.iter().map(|c| c.2.clone()).collect();
        for ((kind, holed, _), latent) in chunk.iter().zip(completer.latents(&batch)?) {
            out.push(Labelled {
                kind: *kind,
                holed: *holed,
                latent,
            });
        }
    }
    Ok(out)
}

/// Logistic regression on standardised features, classes weighted equally; returns the gate
/// with the standardisation folded in.
fn fit_logistic(data: &[Labelled]) -> Result<HoleGate, TrainError> {
    let d = data.first().map_or(0, |l| l.latent.len());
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
        for (m, &x) in mean.iter_mut().zip(&l.latent) {
            *m += f64::from(x) / n;
        }
    }
    for l in data {
        for ((s, &m), &x) in sd.iter_mut().zip(&mean).zip(&l.latent) {
            *s += (f64::from(x) - m).powi(2) / n;
        }
    }
    let sd: Vec<f64> = sd.into_iter().map(|v| v.sqrt().max(1e-6)).collect();
    let rows: Vec<Vec<f64>> = data
        .iter()
        .map(|l| {
            l.latent
                .iter()
                .zip(&mean)
                .zip(&sd)
                .map(|((&x, m), s)| (f64::from(x) - m) / s)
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
    let weights: Vec<f32> = w.iter().zip(&sd).map(|(w, s)| (w / s) as f32).collect();
    let bias = b - w
        .iter()
        .zip(&mean)
        .zip(&sd)
        .map(|((w, m), s)| w * m / s)
        .sum::<f64>();
    Ok(HoleGate {
        fitted_on: String::new(),
        bias: bias as f32,
        weights,
    })
}

/// Area under the ROC curve of `scores` for `labels` (ties count half).
fn auc(scores: &[(f32, bool)]) -> f64 {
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

/// Fits the gate of the model in `model_dir`, chooses its threshold on val, and with
/// `options.write` stores both in the directory ([`GATE_FILE`], `[hole_gate]` of model.toml).
pub fn fit_hole_gate(model_dir: &Path, options: &GateOptions) -> Result<GateReport, TrainError> {
    let mut manifest = Manifest::read(model_dir)?;
    let config = manifest.generator_config()?.ok_or_else(|| {
        TrainError::Config("the hole gate reads a PF-Net/ARaNet generator's latent".into())
    })?;
    let device = manifest.backend.device();
    let generator = load_weights(config.init(&device)?, &model_dir.join(&manifest.weights))?;
    let completer = GeneratorCompleter::new(generator, &config, None, device);
    let spec = InputSpec {
        scales: config.point_scales.clone(),
        input_mode: manifest.input_mode,
    };
    if spec.input_mode != InputMode::Resample {
        return Err(TrainError::Config(
            "the hole gate is fitted for models that resample small scans".into(),
        ));
    }
    let streams: Vec<SampleStream> = DENSITIES
        .iter()
        .map(|&points| SampleStream::new(options.seed, points))
        .collect();
    let train = latents(
        &completer,
        &spec,
        &streams,
        StreamSplit::Train,
        options.samples,
    )?;
    let val = latents(
        &completer,
        &spec,
        &streams,
        StreamSplit::Val,
        (options.samples / 4).max(64),
    )?;
    let mut gate = fit_logistic(&train)?;
    let scored: Vec<(ScanKind, f32, bool)> = val
        .iter()
        .map(|l| Ok((l.kind, gate.probability(&l.latent)?, l.holed)))
        .collect::<Result<_, TrainError>>()?;
    let mut crops: Vec<f32> = scored
        .iter()
        .filter(|s| s.0 == ScanKind::PfnetCrop)
        .map(|s| s.1)
        .collect();
    crops.sort_by(f32::total_cmp);
    let threshold = crops
        .get(((crops.len() as f64) * CROP_GATE_SHARE).floor() as usize)
        .copied()
        .ok_or_else(|| TrainError::Data("no val crops to choose a threshold on".into()))?;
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
            GatedShare {
                kind: kind_name(k),
                scans: of.len(),
                gated: of.iter().filter(|&&p| p < threshold).count() as f64
                    / of.len().max(1) as f64,
            }
        })
        .collect();
    let val_auc = auc(&scored.iter().map(|s| (s.1, s.2)).collect::<Vec<_>>());
    gate.fitted_on = format!(
        "aranet fit-gate: {} train scans of seed {} at {DENSITIES:?} points per part; threshold {threshold} (val AUC {val_auc:.4})",
        train.len(),
        options.seed
    );
    if options.write {
        gate.write(&model_dir.join(GATE_FILE))?;
        manifest.hole_gate = Some(HoleGateEntry {
            file: PathBuf::from(GATE_FILE),
            threshold,
        });
        manifest.write(model_dir)?;
    }
    Ok(GateReport {
        model: model_dir.to_path_buf(),
        train_scans: train.len(),
        val_scans: val.len(),
        threshold,
        val_auc,
        val_gated,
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
        let gate = fit_logistic(&data).unwrap();
        for l in &data {
            let p = gate.probability(&l.latent).unwrap();
            assert_eq!(p > 0.5, l.holed, "{:?} → {p}", l.latent);
        }
        let scored: Vec<(f32, bool)> = data
            .iter()
            .map(|l| (gate.probability(&l.latent).unwrap(), l.holed))
            .collect();
        assert_eq!(auc(&scored), 1.0);
        assert!(fit_logistic(&data[..1]).is_err());
    }

    #[test]
    fn auc_counts_ties_half() {
        assert_eq!(auc(&[(0.5, true), (0.5, false)]), 0.5);
        assert_eq!(auc(&[(0.9, true), (0.1, false), (0.2, true)]), 1.0);
        assert_eq!(auc(&[(0.1, true), (0.9, false)]), 0.0);
    }
}
