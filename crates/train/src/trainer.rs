//! `aranet train`: PF-Net's protocol for PF-Net / ARaNet generators (with the local
//! discriminator), PCN's for PCN, with checkpoints that resume exactly.
//!
//! Per step (generator): the discriminator is updated on real missing regions (label 1) and
//! detached predictions (label 0) with BCE-with-logits; then the generator on
//! `0.05 · BCE(D(fine), 1) + 0.95 · 100 · [CD(fine, T) + α₁ CD(coarse, FPS(T)) + α₂ CD(medium,
//! FPS(T))]` (+ `100 · w_emd · EMD(fine, T)` when asked), α from the run's [`Schedule`]. PCN:
//! `100 · [CD(coarse, T) + α CD(fine, T)]`, α from [`pcn_alpha`]. Adam(lr, β 0.9/0.999, ε 1e-5,
//! L2 weight decay) for both networks, the learning rate decayed by the [`Schedule`] per step.
//!
//! With `hole_weight > 0` a generator also trains a hole head: a linear layer on the fused
//! latent whose logit says whether the scan has a hole, its BCE over a stream's labelled
//! samples ([`aranet_geometry::synth::stream::StreamSample::holed`]) added to the generator
//! loss with that weight, so the encoder learns to tell a complete scan from a cropped one. The
//! head is written beside the weights as the model's hole gate (threshold 0; `aranet fit-gate
//! --threshold-only` chooses one).
//!
//! Data: a stored `aranet synth` dataset (the same samples every epoch), or a
//! [`SampleStream`] (`TrainConfig::stream`), whose sample `k` of epoch `e` is a fresh part
//! with a fresh corruption drawn from (stream seed, e, k).
//!
//! Determinism: weights are seeded ([`init_seeded`]); the order of a stored dataset's epoch `e`
//! is a ChaCha8 shuffle seeded from (seed, e); a stream's samples are functions of their
//! (epoch, index); FPS starts at index 0. Nothing else draws random numbers, so a checkpoint
//! (weights, Adam state with its step counters, epoch and batch position) is all a resumed run
//! needs to continue exactly.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Gradients, Tensor};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::adam::FusedAdam;
use super::data::{Batch, Item, Shapes, SplitName, SynthDataset, Target, prepare, prepare_stream};
use super::encoder::{TrainForward, forward_train};
use super::hole_gate::{GATE_FILE, auc};
use super::loss::{
    LOSS_SCALE, bce_with_logits, chamfer, emd_matched, masked_bce, pcn_alpha, reconstruction,
    scalar,
};
use super::plot::write_loss_curve;
use super::schedule::Schedule;
use super::{TrainError, io_err};
use aranet_core::{Arch, Backend, InputMode, OutputKind, PoseFrame, PoseHint};
use aranet_geometry::metrics::{MetricOptions, reference_metrics};
use aranet_geometry::synth::SynthError;
use aranet_geometry::synth::stream::{SampleStream, StreamSample, StreamSplit};
use aranet_models::package::{HoleGateEntry, Manifest};
use aranet_models::{
    ArchModules, DiscriminatorConfig, Generator, GeneratorConfig, HoleGate, LocalDiscriminator,
    OutputMode, Pcn, PcnConfig, init_seeded, load_weights, save_weights, tensor_to_clouds,
};

/// Shares of the points removed by the fixed PF-Net-protocol crops of a stream's val parts,
/// scored after every epoch (`val_pfnet_25`, `val_pfnet_50` in the log).
pub const VAL_CROP_RATIOS: [f64; 2] = [0.25, 0.5];

/// Weight of the adversarial term in the generator loss (PF-Net's `1 − wtl2`).
pub const ADVERSARIAL_WEIGHT: f64 = 0.05;

/// Everything that defines a training run; stored in the checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Architecture name (`aranet-compact`, `pfnet`, `pcn`, …).
    pub arch: Arch,
    /// Generator configuration (the architecture's preset unless overridden).
    pub generator: Option<GeneratorConfig>,
    /// PCN configuration (for `pcn`).
    pub pcn: Option<PcnConfig>,
    /// Epochs to train in total.
    pub epochs: usize,
    /// Batch size.
    pub batch: usize,
    /// Seed of the weights and the epoch orders.
    pub seed: u64,
    /// Initial learning rate (PF-Net: 1e-4).
    pub lr: f64,
    /// Adam's L2 weight decay (PF-Net: 1e-3).
    pub weight_decay: f64,
    /// Learning-rate decay and α stages as fractions of the total steps (PF-Net's by default).
    #[serde(default)]
    pub schedule: Schedule,
    /// Train the local discriminator and add the adversarial term (generators only).
    pub adversarial: bool,
    /// Weight of the optional EMD term on the final level (0 = off).
    pub emd_weight: f64,
    /// Validation samples scored per epoch (the first of the val split).
    pub val_samples: usize,
    /// What the final level predicts (PCN: always the complete shape).
    pub output: OutputKind,
    /// Points PCN reads per scan (generators read their configuration's finest scale).
    pub pcn_input_points: usize,
    /// Samples generated on the fly instead of a stored dataset (none: a dataset directory).
    #[serde(default)]
    pub stream: Option<SampleStream>,
    /// Training samples per epoch of a stream, each a fresh part.
    #[serde(default)]
    pub stream_epoch_samples: usize,
    /// Model directory whose weights start the run instead of a seeded initialisation (a
    /// shipped model continued on a new plan: fresh Adam state, step 0).
    #[serde(default)]
    pub init_from: Option<PathBuf>,
    /// Weight of the hole head's BCE in the generator loss (0 = no head).
    #[serde(default)]
    pub hole_weight: f64,
    /// The hole head's own initial learning rate (decayed by the same schedule): a fresh
    /// linear layer on a trained encoder learns at a rate that would unsettle the generator.
    #[serde(default = "default_hole_lr")]
    pub hole_lr: f64,
    /// The frame the model reads scans in (written into its manifest).
    #[serde(default)]
    pub pose_frame: PoseFrame,
}

/// The hole head's default learning rate.
fn default_hole_lr() -> f64 {
    1e-3
}

impl TrainConfig {
    /// PF-Net's protocol for `arch` with its preset configuration for `output`.
    pub fn new(arch: Arch, output: OutputKind) -> Result<Self, TrainError> {
        let output = if arch == Arch::Pcn {
            OutputKind::Complete
        } else {
            output
        };
        let (generator, pcn) = match arch {
            Arch::Pcn => (None, Some(PcnConfig::new())),
            Arch::PfNetDiscriminator => {
                return Err(TrainError::Config(
                    "the discriminator is trained alongside a generator, not alone".into(),
                ));
            }
            g => (g.generator_config(OutputMode::from(output)), None),
        };
        Ok(Self {
            arch,
            generator,
            pcn,
            epochs: 100,
            batch: 8,
            seed: 0,
            lr: 1e-4,
            weight_decay: 1e-3,
            schedule: Schedule::default(),
            adversarial: arch != Arch::Pcn,
            emd_weight: 0.0,
            val_samples: 64,
            output,
            pcn_input_points: PCN_INPUT_POINTS,
            stream: None,
            stream_epoch_samples: 0,
            init_from: None,
            hole_weight: 0.0,
            hole_lr: default_hole_lr(),
            pose_frame: PoseFrame::Scan,
        })
    }

    /// The architecture, checked.
    pub fn arch(&self) -> Result<Arch, TrainError> {
        Ok(self.arch)
    }

    /// Input and target sizes of the model.
    pub fn shapes(&self) -> Result<Shapes, TrainError> {
        if let Some(g) = &self.generator {
            g.validate()?;
            return Ok(Shapes {
                scales: g.point_scales.clone(),
                coarse: g.coarse_points,
                medium: Some(g.medium_points),
                fine: g.fine_points,
                target: match self.output {
                    OutputKind::MissingRegion => Target::MissingRegion,
                    OutputKind::Complete => Target::Complete,
                },
                pose_frame: self.pose_frame,
            });
        }
        let p = self
            .pcn
            .as_ref()
            .ok_or_else(|| TrainError::Config("no generator or PCN configuration".into()))?;
        Ok(Shapes {
            scales: vec![self.input_points()?],
            coarse: p.num_coarse,
            medium: None,
            // PCN's fine level (16 per coarse point) is scored against the complete cloud at
            // the input's size: targets are never up-sampled beyond it.
            fine: (p.num_coarse * p.grid_size * p.grid_size).min(self.input_points()?),
            target: Target::Complete,
            pose_frame: self.pose_frame,
        })
    }

    /// Points the model reads at its finest scale.
    fn input_points(&self) -> Result<usize, TrainError> {
        match &self.generator {
            Some(g) => Ok(g.point_scales[0]),
            None if self.pcn_input_points > 0 => Ok(self.pcn_input_points),
            None => Err(TrainError::Config(
                "PCN needs at least one input point".into(),
            )),
        }
    }

    fn check(&self) -> Result<(), TrainError> {
        self.arch()?;
        if self.batch == 0 || self.epochs == 0 {
            return Err(TrainError::Config("epochs and batch must be ≥ 1".into()));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(TrainError::Config(format!("bad learning rate {}", self.lr)));
        }
        self.schedule.check()?;
        if !(self.hole_weight >= 0.0 && self.hole_weight.is_finite()) {
            return Err(TrainError::Config(format!(
                "bad hole weight {}",
                self.hole_weight
            )));
        }
        if !(self.hole_lr > 0.0 && self.hole_lr.is_finite()) {
            return Err(TrainError::Config(format!(
                "bad hole-head learning rate {}",
                self.hole_lr
            )));
        }
        if self.hole_weight > 0.0 && (self.generator.is_none() || self.stream.is_none()) {
            return Err(TrainError::Config(
                "the hole head reads a PF-Net/ARaNet generator's latent and learns from a \
                 stream's labelled samples (--stream)"
                    .into(),
            ));
        }
        if let Some(stream) = &self.stream {
            stream.validate()?;
            if self.stream_epoch_samples < self.batch {
                return Err(TrainError::Config(
                    "a stream's epoch needs at least one batch of samples".into(),
                ));
            }
        }
        self.shapes().map(|_| ())
    }
}

/// Points PCN reads by default (the synthetic clouds' default size).
pub const PCN_INPUT_POINTS: usize = 2048;

/// Where a run stands; stored in the checkpoint.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
pub struct Progress {
    /// Current epoch (0-based); equals `epochs` when training is finished.
    pub epoch: usize,
    /// Batches of the current epoch already done.
    pub batch: usize,
    /// Optimiser steps done in total.
    pub step: u64,
}

#[derive(Debug, Serialize, Deserialize)]
struct CheckpointState {
    config: TrainConfig,
    progress: Progress,
    /// The data's identity: a dataset's SHA-256 or a stream's fingerprint.
    dataset_sha256: String,
    /// The epoch chosen so far (`OUT/best/`).
    #[serde(default)]
    best: Option<Best>,
}

/// The epoch whose model is in `OUT/best/`: the lowest selection Chamfer so far — the mean
/// Gt→Pre + Pre→Gt over a stream's fixed PF-Net-protocol val crops (25 % and 50 %), or over
/// the val split of a stored dataset.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Best {
    /// The epoch (0-based) at whose end the model was taken.
    pub epoch: usize,
    /// Steps done then.
    pub step: u64,
    /// Its selection Chamfer.
    pub chamfer: f64,
}

/// Losses of one step (unscaled Chamfer terms; `loss_g`, `loss_d` as optimised).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct StepLosses {
    /// The generator's (or PCN's) total loss.
    pub loss_g: f64,
    /// The discriminator's loss (0 without one).
    pub loss_d: f64,
    /// CD(fine, target), squared, unscaled.
    pub cd_fine: f64,
    /// CD(coarse, FPS target).
    pub cd_coarse: f64,
    /// CD(medium, FPS target) (0 for PCN).
    pub cd_medium: f64,
    /// BCE of D on the prediction, labelled real (0 without a discriminator).
    pub adversarial: f64,
    /// The EMD term, unscaled (0 when off).
    pub emd: f64,
    /// The hole head's BCE over the batch's labelled samples (0 without a head).
    pub hole: f64,
}

/// What the progress callback sees after each step.
#[derive(Debug, Clone, Copy)]
pub struct StepReport {
    /// Position after the step.
    pub progress: Progress,
    /// Batches per epoch.
    pub batches_per_epoch: usize,
    /// Total epochs.
    pub epochs: usize,
    /// The step's losses.
    pub losses: StepLosses,
    /// Learning rate of the step.
    pub lr: f64,
}

/// Validation of one epoch, on the first `val_samples` of the val split (normalised units).
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
pub struct Validation {
    /// Samples scored.
    pub samples: usize,
    /// Mean Gt→Pre of the final level against its target.
    pub gt_to_pre: f64,
    /// Mean Pre→Gt.
    pub pre_to_gt: f64,
    /// Mean F-score at 0.01.
    pub f_score: f64,
    /// The hole head's area under the ROC curve, holed against complete samples (with a head
    /// and both kinds among the samples).
    #[serde(default)]
    pub hole_auc: Option<f64>,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// Where it stopped.
    pub progress: Progress,
    /// True when stopped by the stop flag before the last epoch ended.
    pub interrupted: bool,
    /// Last epoch's validation, if any ran.
    pub validation: Option<Validation>,
}

/// The network being trained, on the autodiff device.
#[derive(Debug, Clone)]
enum Net {
    Generator(Box<Generator>),
    Pcn(Pcn),
    /// Held by the optimiser during a step.
    Taken,
}

/// A training run bound to its output directory.
pub struct Trainer {
    config: TrainConfig,
    shapes: Shapes,
    device: Device,
    out: PathBuf,
    net: Net,
    disc: Option<LocalDiscriminator>,
    /// The hole head (`hole_weight > 0`).
    hole_head: Option<Linear>,
    opt_g: ModuleOptimizer,
    opt_d: ModuleOptimizer,
    opt_h: ModuleOptimizer,
    progress: Progress,
    train: TrainSamples,
    val: Vec<Item>,
    /// A stream's fixed PF-Net-protocol crops of its val parts, per share removed.
    val_crops: Vec<(f64, Vec<Item>)>,
    /// The data's identity: a dataset's SHA-256 or a stream's fingerprint.
    data_id: String,
    /// The epoch chosen so far.
    best: Option<Best>,
}

/// Where the training batches come from.
enum TrainSamples {
    /// A dataset's train split, shuffled per epoch.
    Stored(Vec<Item>),
    /// A stream and its samples per epoch.
    Stream(Box<SampleStream>, usize),
}

/// The data a run reads: a stored dataset, or a stream (in the configuration).
enum RunData {
    Stored(SynthDataset),
    Stream(SampleStream),
}

impl RunData {
    /// The stream of `config`, else the dataset at `data`.
    fn open(config: &TrainConfig, data: Option<&Path>) -> Result<Self, TrainError> {
        match (&config.stream, data) {
            (Some(stream), _) => Ok(Self::Stream(stream.clone())),
            (None, Some(dir)) => Ok(Self::Stored(SynthDataset::open(dir)?)),
            (None, None) => Err(TrainError::Config(
                "a run needs a dataset directory or a sample stream".into(),
            )),
        }
    }

    fn id(&self) -> String {
        match self {
            Self::Stored(d) => d.sha256().to_string(),
            Self::Stream(s) => s.fingerprint(),
        }
    }
}

/// Files of a run's output directory.
pub mod files {
    /// Checkpoint directory.
    pub const CHECKPOINT: &str = "checkpoint";
    /// JSONL log of steps and epochs.
    pub const LOG: &str = "train_log.jsonl";
    /// Loss curve.
    pub const LOSS_PNG: &str = "loss.png";
    /// Discriminator weights beside the model's.
    pub const DISCRIMINATOR: &str = "discriminator.bpk";
    /// Generator weights (the model's).
    pub const WEIGHTS: &str = "weights.bpk";
    /// The chosen epoch's model directory (lowest selection Chamfer on val).
    pub const BEST: &str = "best";
    /// The hole head's weights in the checkpoint.
    pub const HOLE_HEAD: &str = "hole_head.bpk";
}

fn adam(config: &TrainConfig) -> ModuleOptimizer {
    FusedAdam {
        beta_1: 0.9,
        beta_2: 0.999,
        epsilon: 1e-5,
        weight_decay: config.weight_decay.max(0.0) as f32,
    }
    .init()
}

fn load_items(
    data: &SynthDataset,
    split: SplitName,
    shapes: &Shapes,
    limit: usize,
) -> Result<Vec<Item>, TrainError> {
    let mut items = Vec::new();
    for id in data.split(split) {
        if items.len() >= limit {
            break;
        }
        let s = data.load(id)?;
        if let Some(item) = prepare(&s.partial, &s.complete, &s.missing, PoseHint::None, shapes)? {
            items.push(item);
        }
    }
    Ok(items)
}

/// A fresh hole head on the generator's latent when `config` asks for one.
fn new_hole_head(config: &TrainConfig, device: &Device) -> Result<Option<Linear>, TrainError> {
    let Some(g) = config
        .generator
        .as_ref()
        .filter(|_| config.hole_weight > 0.0)
    else {
        return Ok(None);
    };
    let latent = g.latent_dim();
    Ok(Some(init_seeded(device, config.seed ^ 0x401e, |d| {
        Ok(LinearConfig::new(latent, 1).init(d))
    })?))
}

/// The hole head as the model's gate file.
fn head_gate(head: &Linear, step: u64) -> Result<HoleGate, TrainError> {
    let weights = head_values(head.weight.val().flatten(0, 1))?;
    let bias = match &head.bias {
        Some(b) => head_values(b.val())?.first().copied().unwrap_or(0.0),
        None => 0.0,
    };
    Ok(HoleGate {
        fitted_on: format!("aranet train: the hole head trained with the generator, step {step}"),
        bias,
        weights,
    })
}

/// The hole head's values (its weights, or its logits) on the host.
fn head_values(t: Tensor<1>) -> Result<Vec<f32>, TrainError> {
    t.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| TrainError::Config(format!("hole head: {e:?}")))
}

/// The order of epoch `epoch`'s samples.
fn epoch_order(seed: u64, epoch: usize, n: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    order.shuffle(&mut rng);
    order
}

impl Trainer {
    /// Starts a new run of `config` on its stream or else the dataset at `data`, writing into
    /// `out`, from the weights of `config.init_from` when it names a model directory.
    pub fn new(config: TrainConfig, data: Option<&Path>, out: &Path) -> Result<Self, TrainError> {
        config.check()?;
        let init = match &config.init_from {
            Some(dir) => {
                let manifest = Manifest::read(dir)?;
                if manifest.arch != config.arch {
                    return Err(TrainError::Config(format!(
                        "{} is a {} model, the run trains {}",
                        dir.display(),
                        manifest.arch.name(),
                        config.arch.name()
                    )));
                }
                Some(manifest)
            }
            None => None,
        };
        let dataset = RunData::open(&config, data)?;
        let device = Device::flex().autodiff();
        let seed = config.seed;
        let net = match (&config.generator, &config.pcn) {
            (Some(g), _) => Net::Generator(Box::new(init_seeded(&device, seed, |d| g.init(d))?)),
            (None, Some(p)) => Net::Pcn(init_seeded(&device, seed, |d| p.init(d))?),
            (None, None) => return Err(TrainError::Config("no model configuration".into())),
        };
        let mut disc = match (&net, config.adversarial) {
            (Net::Generator(_), true) => Some(init_seeded(&device, seed ^ 0x5eed, |d| {
                DiscriminatorConfig::new().init(d)
            })?),
            _ => None,
        };
        let hole_head = new_hole_head(&config, &device)?;
        let net = match (&config.init_from, init) {
            (Some(dir), Some(manifest)) => {
                if let (Some(d), Some(file)) = (disc.take(), &manifest.discriminator) {
                    disc = Some(load_weights(d, &dir.join(file))?);
                }
                let weights = dir.join(&manifest.weights);
                match net {
                    Net::Generator(g) => Net::Generator(Box::new(load_weights(*g, &weights)?)),
                    Net::Pcn(p) => Net::Pcn(load_weights(p, &weights)?),
                    Net::Taken => Net::Taken,
                }
            }
            _ => net,
        };
        Self::assemble(
            config,
            &dataset,
            out,
            (device, net, disc, hole_head),
            Progress::default(),
        )
    }

    /// The configuration of the run checkpointed in `out`.
    pub fn checkpointed_config(out: &Path) -> Result<TrainConfig, TrainError> {
        Ok(Self::checkpoint_state(out)?.config)
    }

    fn checkpoint_state(out: &Path) -> Result<CheckpointState, TrainError> {
        let state_path = out.join(files::CHECKPOINT).join("state.json");
        let text = std::fs::read(&state_path).map_err(|e| io_err(&state_path, e))?;
        serde_json::from_slice(&text)
            .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", state_path.display())))
    }

    /// Resumes the run checkpointed in `out` (its stored configuration, with `epochs` and the
    /// schedule replaced when given: a run re-planned on its validation curve) on its stream,
    /// or else the dataset at `data`.
    pub fn resume(
        data: Option<&Path>,
        out: &Path,
        epochs: Option<usize>,
        schedule: Option<Schedule>,
    ) -> Result<Self, TrainError> {
        let dir = out.join(files::CHECKPOINT);
        let mut state = Self::checkpoint_state(out)?;
        if let Some(e) = epochs {
            state.config.epochs = e;
        }
        if let Some(s) = schedule {
            state.config.schedule = s;
        }
        state.config.check()?;
        let dataset = RunData::open(&state.config, data)?;
        let device = Device::flex().autodiff();
        let config = state.config;
        let net = match (&config.generator, &config.pcn) {
            (Some(g), _) => Net::Generator(Box::new(load_weights(
                g.init(&device)?,
                &dir.join("net.bpk"),
            )?)),
            (None, Some(p)) => Net::Pcn(load_weights(p.init(&device)?, &dir.join("net.bpk"))?),
            (None, None) => return Err(TrainError::Config("no model configuration".into())),
        };
        let disc = match &net {
            Net::Generator(_) if config.adversarial => Some(load_weights(
                DiscriminatorConfig::new().init(&device)?,
                &dir.join("disc.bpk"),
            )?),
            _ => None,
        };
        let hole_head = match new_hole_head(&config, &device)? {
            Some(h) => Some(load_weights(h, &dir.join(files::HOLE_HEAD))?),
            None => None,
        };
        let mut trainer = Self::assemble(
            config,
            &dataset,
            out,
            (device, net, disc, hole_head),
            state.progress,
        )?;
        if trainer.data_id != state.dataset_sha256 {
            return Err(TrainError::Checkpoint(format!(
                "the checkpoint was trained on data {} but this is {}",
                state.dataset_sha256, trainer.data_id
            )));
        }
        trainer.best = state.best;
        let load_opt = |opt: ModuleOptimizer, name: &str| {
            let path = dir.join(name);
            opt.load(&path)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))
        };
        trainer.opt_g = load_opt(trainer.opt_g, "optim_g.bpk")?;
        if trainer.disc.is_some() {
            trainer.opt_d = load_opt(trainer.opt_d, "optim_d.bpk")?;
        }
        if trainer.hole_head.is_some() {
            trainer.opt_h = load_opt(trainer.opt_h, "optim_h.bpk")?;
        }
        trainer.trim_log()?;
        Ok(trainer)
    }

    fn assemble(
        config: TrainConfig,
        data: &RunData,
        out: &Path,
        (device, net, disc, hole_head): (Device, Net, Option<LocalDiscriminator>, Option<Linear>),
        progress: Progress,
    ) -> Result<Self, TrainError> {
        let shapes = config.shapes()?;
        let (train, val, val_crops) = match data {
            RunData::Stored(dataset) => {
                let train = load_items(dataset, SplitName::Train, &shapes, usize::MAX)?;
                if train.is_empty() {
                    return Err(TrainError::Data(
                        "the dataset's train split has no usable sample".into(),
                    ));
                }
                let val = load_items(dataset, SplitName::Val, &shapes, config.val_samples)?;
                (TrainSamples::Stored(train), val, Vec::new())
            }
            RunData::Stream(stream) => {
                // The first `val_samples` val parts: as the mix corrupts them, then cut by
                // PF-Net's protocol at each of `VAL_CROP_RATIOS`.
                let items = |draw: &(dyn Fn(u64) -> Result<StreamSample, SynthError> + Sync)| {
                    (0..config.val_samples as u64)
                        .into_par_iter()
                        .map(|i| prepare_stream(&draw(i)?, &shapes))
                        .collect::<Result<Vec<_>, TrainError>>()
                };
                let val = items(&|i| stream.sample(StreamSplit::Val, 0, i))?;
                let crops = VAL_CROP_RATIOS
                    .iter()
                    .map(|&r| Ok((r, items(&|i| stream.pfnet_crop(StreamSplit::Val, i, r))?)))
                    .collect::<Result<_, TrainError>>()?;
                let per_epoch = config.stream_epoch_samples;
                (
                    TrainSamples::Stream(Box::new(stream.clone()), per_epoch),
                    val,
                    crops,
                )
            }
        };
        std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
        Ok(Self {
            opt_g: adam(&config),
            opt_d: adam(&config),
            opt_h: adam(&config),
            hole_head,
            config,
            shapes,
            device,
            out: out.to_path_buf(),
            net,
            disc,
            progress,
            train,
            val,
            val_crops,
            data_id: data.id(),
            best: None,
        })
    }

    /// The run's configuration.
    pub fn config(&self) -> &TrainConfig {
        &self.config
    }

    /// Where the run stands.
    pub fn progress(&self) -> Progress {
        self.progress
    }

    /// Steps of the whole run: epochs × batches per epoch (the schedule's 100 %).
    pub fn total_steps(&self) -> u64 {
        (self.config.epochs * self.batches_per_epoch()) as u64
    }

    /// Batches per epoch: the train split (or a stream's samples per epoch) in whole batches
    /// (the last partial one is dropped, as batch norm needs ≥ 2 samples), or one batch of
    /// everything when it is smaller.
    pub fn batches_per_epoch(&self) -> usize {
        let samples = match &self.train {
            TrainSamples::Stored(items) => items.len(),
            TrainSamples::Stream(_, per_epoch) => *per_epoch,
        };
        (samples / self.config.batch).max(1)
    }

    /// The items of batch `batch` of epoch `epoch`: a slice of the epoch's shuffle of a
    /// stored split, or a stream's samples `batch·B … batch·B + B − 1`, generated in parallel.
    fn batch_items(&self, epoch: usize, batch: usize) -> Result<Vec<Item>, TrainError> {
        let b = self.config.batch;
        match &self.train {
            TrainSamples::Stored(items) => {
                let order = epoch_order(self.config.seed, epoch, items.len());
                let start = batch * b;
                let picked = &order[start..(start + b).min(order.len())];
                Ok(picked.iter().map(|&i| items[i].clone()).collect())
            }
            TrainSamples::Stream(stream, _) => (0..b)
                .into_par_iter()
                .map(|j| {
                    let index = (batch * b + j) as u64;
                    let sample = stream.sample(StreamSplit::Train, epoch as u64, index)?;
                    prepare_stream(&sample, &self.shapes)
                })
                .collect(),
        }
    }

    /// Trains until the last epoch ends or `stop` is raised (checked after every step),
    /// checkpointing after every epoch and on stop; `max_steps` ends the run early after that
    /// many steps of this call (for timing), also with a checkpoint.
    pub fn run(
        &mut self,
        stop: &Arc<AtomicBool>,
        max_steps: Option<u64>,
        mut report: impl FnMut(&StepReport),
    ) -> Result<Outcome, TrainError> {
        let mut log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.out.join(files::LOG))
            .map_err(|e| io_err(&self.out.join(files::LOG), e))?;
        let per_epoch = self.batches_per_epoch();
        let total = self.total_steps();
        let mut validation = None;
        let mut steps_here = 0u64;
        while self.progress.epoch < self.config.epochs {
            let epoch = self.progress.epoch;
            while self.progress.batch < per_epoch {
                let lr = self
                    .config
                    .schedule
                    .lr(self.config.lr, self.progress.step, total);
                let t0 = std::time::Instant::now();
                let items = self.batch_items(epoch, self.progress.batch)?;
                let data_ms = t0.elapsed().as_secs_f64() * 1e3;
                let losses = self.step(&items, lr)?;
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                self.progress.batch += 1;
                self.progress.step += 1;
                steps_here += 1;
                let line = serde_json::json!({
                    "type": "step", "epoch": epoch, "batch": self.progress.batch - 1,
                    "step": self.progress.step, "lr": lr, "ms": ms, "data_ms": data_ms,
                    "losses": losses,
                });
                writeln!(log, "{line}").map_err(|e| io_err(&self.out.join(files::LOG), e))?;
                report(&StepReport {
                    progress: self.progress,
                    batches_per_epoch: per_epoch,
                    epochs: self.config.epochs,
                    losses,
                    lr,
                });
                let limit = max_steps.is_some_and(|m| steps_here >= m);
                if (stop.load(Ordering::SeqCst) || limit) && self.progress.batch < per_epoch {
                    self.checkpoint()?;
                    return Ok(Outcome {
                        progress: self.progress,
                        interrupted: true,
                        validation,
                    });
                }
            }
            let v = self.validate()?;
            let mut line = serde_json::json!({"type": "epoch", "epoch": epoch, "step": self.progress.step, "val": v});
            let mut crops = Vec::new();
            for (ratio, items) in &self.val_crops {
                let c = self.score(items)?;
                line[format!("val_pfnet_{}", (ratio * 100.0).round())] =
                    serde_json::to_value(c).map_err(|e| TrainError::Data(e.to_string()))?;
                crops.push(c);
            }
            let chamfer = if crops.is_empty() {
                v.gt_to_pre + v.pre_to_gt
            } else {
                crops.iter().map(|c| c.gt_to_pre + c.pre_to_gt).sum::<f64>() / crops.len() as f64
            };
            let improved = self.best.is_none_or(|b| chamfer < b.chamfer);
            line["selection_chamfer"] = chamfer.into();
            line["best"] = improved.into();
            writeln!(log, "{line}").map_err(|e| io_err(&self.out.join(files::LOG), e))?;
            validation = Some(v);
            self.progress.epoch += 1;
            self.progress.batch = 0;
            if improved {
                self.best = Some(Best {
                    epoch,
                    step: self.progress.step,
                    chamfer,
                });
                self.write_best()?;
            }
            self.checkpoint()?;
            if stop.load(Ordering::SeqCst) || max_steps.is_some_and(|m| steps_here >= m) {
                return Ok(Outcome {
                    progress: self.progress,
                    interrupted: self.progress.epoch < self.config.epochs,
                    validation,
                });
            }
        }
        Ok(Outcome {
            progress: self.progress,
            interrupted: false,
            validation,
        })
    }

    fn step(&mut self, items: &[Item], lr: f64) -> Result<StepLosses, TrainError> {
        let batch = Batch::new(&items.iter().collect::<Vec<_>>(), &self.device);
        let mut l = StepLosses::default();
        // A generator's encoders run on the host (their gradients come from this tape).
        let mut tape = None;
        let loss = match &self.net {
            Net::Taken => return Err(TrainError::Config("the network is missing".into())),
            Net::Generator(g) => {
                let [s0, s1, s2] = three(batch.scales)?;
                let forward = forward_train(g, [s0, s1, s2])?;
                let out = &forward.out;
                let mut adversarial = None;
                if let Some(d) = self.disc.take() {
                    let real = bce_with_logits(d.forward(batch.fine.clone()), 1.0);
                    let fake = bce_with_logits(d.forward(out.fine.clone().detach()), 0.0);
                    let loss_d = real + fake;
                    l.loss_d = scalar(loss_d.clone())?;
                    let grads = GradientsParams::from_grads(loss_d.backward(), &d);
                    let d = self.opt_d.step(lr, d, grads);
                    adversarial = Some(bce_with_logits(d.forward(out.fine.clone()), 1.0));
                    self.disc = Some(d);
                }
                let medium = batch
                    .medium
                    .ok_or_else(|| TrainError::Config("no medium targets".into()))?;
                let terms = reconstruction(
                    out,
                    [batch.fine.clone(), batch.coarse, medium],
                    self.config
                        .schedule
                        .alphas(self.progress.step, self.total_steps()),
                );
                l.cd_fine = scalar(terms.fine)?;
                l.cd_coarse = scalar(terms.coarse)?;
                l.cd_medium = scalar(terms.medium)?;
                let mut rec = terms.loss;
                if self.config.emd_weight > 0.0 {
                    let e = emd_matched(out.fine.clone(), batch.fine)?;
                    l.emd = scalar(e.clone())?;
                    rec = rec + e * (self.config.emd_weight * LOSS_SCALE);
                }
                let mut loss = match adversarial {
                    Some(adv) => {
                        l.adversarial = scalar(adv.clone())?;
                        adv * ADVERSARIAL_WEIGHT + rec * (1.0 - ADVERSARIAL_WEIGHT)
                    }
                    None => rec,
                };
                if let Some(head) = &self.hole_head
                    && let Some(bce) = masked_bce(head.forward(out.latent.clone()), &batch.holed)
                {
                    l.hole = scalar(bce.clone())?;
                    loss = loss + bce * self.config.hole_weight;
                }
                tape = Some(forward);
                loss
            }
            Net::Pcn(p) => {
                let input = batch
                    .scales
                    .into_iter()
                    .next()
                    .ok_or_else(|| TrainError::Config("PCN needs one input scale".into()))?;
                let out = p.forward(input);
                let alpha = pcn_alpha(self.progress.step);
                let cd_c = chamfer(out.coarse, batch.coarse);
                let cd_f = chamfer(out.fine.clone(), batch.fine.clone());
                l.cd_coarse = scalar(cd_c.clone())?;
                l.cd_fine = scalar(cd_f.clone())?;
                let mut loss = (cd_c + cd_f * alpha) * LOSS_SCALE;
                if self.config.emd_weight > 0.0 {
                    let n = batch.fine.dims()[1];
                    let e = emd_matched(out.fine.narrow(1, 0, n), batch.fine)?;
                    l.emd = scalar(e.clone())?;
                    loss = loss + e * (self.config.emd_weight * LOSS_SCALE);
                }
                loss
            }
        };
        l.loss_g = scalar(loss.clone())?;
        if !l.loss_g.is_finite() {
            return Err(TrainError::Diverged(self.progress.step + 1));
        }
        let mut grads = loss.backward();
        if let Some(head) = self.hole_head.take() {
            let g = GradientsParams::from_module(&mut grads, &head);
            let head_lr = self.config.schedule.lr(
                self.config.hole_lr,
                self.progress.step,
                self.total_steps(),
            );
            self.hole_head = Some(self.opt_h.step(head_lr, head, g));
        }
        self.net = match std::mem::replace(&mut self.net, Net::Taken) {
            Net::Generator(g) => {
                let tape = tape.ok_or_else(|| TrainError::Config("no encoder tape".into()))?;
                let grads = generator_gradients(&g, &tape, grads)?;
                Net::Generator(Box::new(self.opt_g.step(lr, *g, grads)))
            }
            Net::Pcn(p) => {
                let grads = GradientsParams::from_grads(grads, &p);
                Net::Pcn(self.opt_g.step(lr, p, grads))
            }
            Net::Taken => return Err(TrainError::Config("the network is missing".into())),
        };
        Ok(l)
    }

    /// Scores the first `val_samples` of the val split with the inference-mode network.
    pub fn validate(&self) -> Result<Validation, TrainError> {
        self.score(&self.val)
    }

    /// Scores `items` with the inference-mode network.
    fn score(&self, items: &[Item]) -> Result<Validation, TrainError> {
        let mut v = Validation::default();
        let mut hole_scores: Vec<(f32, bool)> = Vec::new();
        for chunk in items.chunks(self.config.batch.max(1)) {
            let batch = Batch::new(
                &chunk.iter().collect::<Vec<_>>(),
                &self.device.clone().inner(),
            );
            let fine = match &self.net {
                Net::Taken => return Err(TrainError::Config("the network is missing".into())),
                Net::Generator(g) => {
                    let out = g.valid().forward(three(batch.scales)?);
                    if let Some(h) = &self.hole_head {
                        let logits = head_values(h.valid().forward(out.latent).flatten::<1>(0, 1))?;
                        hole_scores.extend(
                            logits
                                .into_iter()
                                .zip(chunk)
                                .filter_map(|(z, item)| item.holed.map(|h| (z, h))),
                        );
                    }
                    out.fine
                }
                Net::Pcn(p) => {
                    p.valid()
                        .forward(batch.scales.into_iter().next().ok_or_else(|| {
                            TrainError::Config("PCN needs one input scale".into())
                        })?)
                        .fine
                }
            };
            for (pred, item) in tensor_to_clouds(fine)?.iter().zip(chunk) {
                let gt = match self.shapes.target {
                    Target::MissingRegion => &item.missing,
                    Target::Complete => &item.complete,
                };
                let m = reference_metrics(pred, gt, &MetricOptions::default())?;
                v.gt_to_pre += m.gt_to_pre;
                v.pre_to_gt += m.pre_to_gt;
                v.f_score += m.f_score;
                v.samples += 1;
            }
        }
        if v.samples > 0 {
            let n = v.samples as f64;
            v.gt_to_pre /= n;
            v.pre_to_gt /= n;
            v.f_score /= n;
        }
        v.hole_auc = Some(auc(&hole_scores)).filter(|a| a.is_finite());
        Ok(v)
    }

    /// The model directory's manifest for this run.
    pub fn manifest(&self) -> Result<Manifest, TrainError> {
        let name = self
            .out
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.config.arch.name().to_string());
        Ok(Manifest {
            name,
            arch: self.config.arch,
            version: format!("epoch-{}", self.progress.epoch),
            input_points: self.shapes.scales[0],
            input_mode: InputMode::Resample,
            pose_frame: self.config.pose_frame,
            output_mode: self.config.output,
            weights: files::WEIGHTS.into(),
            discriminator: self.disc.as_ref().map(|_| files::DISCRIMINATOR.into()),
            training_data_hash: Some(self.data_id.clone()),
            generator: self.config.generator.clone(),
            pcn: self.config.pcn.clone(),
            calibration: None,
            surface_k: None,
            stray_factor: None,
            hole_gate: self.hole_head.as_ref().map(|_| HoleGateEntry {
                file: PathBuf::from(GATE_FILE),
                threshold: 0.0,
                surface: None,
                coverage: None,
            }),
            familiarity: None,
            latent_heads: None,
            backend: Backend::default(),
            precision: Default::default(),
        })
    }

    /// Writes the checkpoint (into a fresh directory renamed over the old one, so an
    /// interruption never leaves half a checkpoint) and the loadable model directory.
    pub fn checkpoint(&self) -> Result<(), TrainError> {
        let dir = self.out.join(files::CHECKPOINT);
        let tmp = self.out.join("checkpoint.tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io_err(&tmp, e))?;
        let save_opt = |opt: &ModuleOptimizer, name: &str| {
            let path = tmp.join(name);
            opt.save(&path)
                .map_err(|e| TrainError::Checkpoint(format!("{}: {e}", path.display())))
        };
        match &self.net {
            Net::Generator(g) => save_weights(&**g, &tmp.join("net.bpk"))?,
            Net::Pcn(p) => save_weights(p, &tmp.join("net.bpk"))?,
            Net::Taken => return Err(TrainError::Config("the network is missing".into())),
        }
        save_opt(&self.opt_g, "optim_g.bpk")?;
        if let Some(d) = &self.disc {
            save_weights(d, &tmp.join("disc.bpk"))?;
            save_opt(&self.opt_d, "optim_d.bpk")?;
        }
        if let Some(h) = &self.hole_head {
            save_weights(h, &tmp.join(files::HOLE_HEAD))?;
            save_opt(&self.opt_h, "optim_h.bpk")?;
        }
        let state = CheckpointState {
            config: self.config.clone(),
            progress: self.progress,
            dataset_sha256: self.data_id.clone(),
            best: self.best,
        };
        let json =
            serde_json::to_vec_pretty(&state).map_err(|e| TrainError::Checkpoint(e.to_string()))?;
        std::fs::write(tmp.join("state.json"), json).map_err(|e| io_err(&tmp, e))?;
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        }
        std::fs::rename(&tmp, &dir).map_err(|e| io_err(&dir, e))?;
        self.write_model()?;
        write_loss_curve(&self.out.join(files::LOG), &self.out.join(files::LOSS_PNG))
    }

    /// Writes the current model as the chosen one into `OUT/best/` (before the checkpoint
    /// that records it, so a resumed run that redoes the epoch writes the same files).
    fn write_best(&self) -> Result<(), TrainError> {
        let dir = self.out.join(files::BEST);
        std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        match &self.net {
            Net::Generator(g) => save_weights(&**g, &dir.join(files::WEIGHTS))?,
            Net::Pcn(p) => save_weights(p, &dir.join(files::WEIGHTS))?,
            Net::Taken => return Err(TrainError::Config("the network is missing".into())),
        }
        if let Some(d) = &self.disc {
            save_weights(d, &dir.join(files::DISCRIMINATOR))?;
        }
        self.write_gate(&dir)?;
        Ok(self.manifest()?.write(&dir)?)
    }

    /// Writes the hole head as the gate file of the model directory `dir`.
    fn write_gate(&self, dir: &Path) -> Result<(), TrainError> {
        match &self.hole_head {
            Some(h) => Ok(head_gate(h, self.progress.step)?.write(&dir.join(GATE_FILE))?),
            None => Ok(()),
        }
    }

    /// Writes `model.toml`, `weights.bpk` (and `discriminator.bpk`) into the output directory.
    fn write_model(&self) -> Result<(), TrainError> {
        let copy = |from: &str, to: &str| {
            let (a, b) = (
                self.out.join(files::CHECKPOINT).join(from),
                self.out.join(to),
            );
            std::fs::copy(&a, &b).map(|_| ()).map_err(|e| io_err(&b, e))
        };
        copy("net.bpk", files::WEIGHTS)?;
        if self.disc.is_some() {
            copy("disc.bpk", files::DISCRIMINATOR)?;
        }
        self.write_gate(&self.out)?;
        Ok(self.manifest()?.write(&self.out)?)
    }

    /// Drops log lines past the checkpoint (written after it by a run that then died).
    fn trim_log(&self) -> Result<(), TrainError> {
        let path = self.out.join(files::LOG);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return Ok(());
        };
        let keep: Vec<&str> = text
            .lines()
            .filter(|line| {
                serde_json::from_str::<serde_json::Value>(line)
                    .ok()
                    .and_then(|v| v.get("step").and_then(serde_json::Value::as_u64))
                    .is_some_and(|s| s <= self.progress.step)
            })
            .collect();
        let mut body = keep.join("\n");
        if !body.is_empty() {
            body.push('\n');
        }
        std::fs::write(&path, body).map_err(|e| io_err(&path, e))
    }
}

/// Splits the three generator scales out of a list.
/// Every parameter's gradient of a generator step: Burn's for the graph from the pooled
/// features on, the host encoders' ([`TrainForward::encoder_gradients`]) for the encoders.
pub fn generator_gradients(
    generator: &Generator,
    tape: &TrainForward,
    grads: Gradients,
) -> Result<GradientsParams, TrainError> {
    let encoder = tape.encoder_gradients(generator, &grads)?;
    let mut params = GradientsParams::from_grads(grads, generator);
    for (id, g) in encoder.rank1 {
        params.register(id, g);
    }
    for (id, g) in encoder.rank2 {
        params.register(id, g);
    }
    for (id, g) in encoder.rank4 {
        params.register(id, g);
    }
    Ok(params)
}

fn three(scales: Vec<Tensor<3>>) -> Result<[Tensor<3>; 3], TrainError> {
    <[Tensor<3>; 3]>::try_from(scales)
        .map_err(|s| TrainError::Config(format!("the generator reads 3 scales, got {}", s.len())))
}
