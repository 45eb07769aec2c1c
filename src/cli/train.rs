//! `aranet train`: trains a completion model on an `aranet synth` dataset, or on samples
//! generated on the fly (`--stream`), with PF-Net's protocol (PCN's for `pcn`), writing a
//! loadable model directory, checkpoints, a JSONL log and a loss curve into `--out` (see
//! docs/training.md).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use aranet_core::{Arch, OutputKind, PoseFrame};
use aranet_geometry::synth::parts::PartFamily;
use aranet_geometry::synth::stream::CorruptionMix;
use aranet_models::package::Manifest;
use aranet_models::{GeneratorConfig, PcnConfig};
use aranet_train::schedule::Schedule;
use aranet_train::{TrainConfig, Trainer};
use serde::Deserialize;

use super::StreamArgs;

/// Arguments of `aranet train`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Architecture: aranet-compact, aranet-full, pfnet or pcn (not needed with --resume).
    #[arg(long)]
    arch: Option<String>,
    /// Dataset directory written by `aranet synth` (not needed with --stream, nor to resume a
    /// stream's run).
    #[arg(long, required_unless_present_any = ["stream", "resume"])]
    data: Option<PathBuf>,
    /// Train on samples generated on the fly: a fresh part and corruption for every sample
    /// of every epoch (docs/training.md, "Data"), instead of a stored dataset.
    #[arg(long, conflicts_with = "data")]
    stream: bool,
    /// The frame the model reads scans in: scan (the scan's own axes) or principal (the scan's
    /// principal axes, the same input for every pose of a scan).
    #[arg(long, default_value = "scan")]
    pose_frame: PoseFrameArg,
    /// The generated samples (with --stream).
    #[command(flatten)]
    generated: StreamArgs,
    /// Generated training samples per epoch (with --stream).
    #[arg(long, default_value_t = 4000)]
    epoch_samples: usize,
    /// Output directory: model.toml + weights, checkpoint/, train_log.jsonl, loss.png.
    #[arg(long)]
    out: PathBuf,
    /// Total epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Batch size.
    #[arg(long, default_value_t = 8)]
    batch: usize,
    /// Seed of the initial weights and the epoch orders.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Continue the run checkpointed in --out exactly (its stored settings are used; --epochs
    /// and the schedule flags may re-plan it, the flags not given taking their defaults).
    #[arg(long)]
    resume: bool,
    /// Start from the weights of this model directory (e.g. the shipped `models/aranet-rail`)
    /// on a new plan: fresh Adam state, step 0; its architecture and sizes unless --arch or
    /// --config say otherwise.
    #[arg(long, conflicts_with = "resume")]
    init_from: Option<PathBuf>,
    /// Initial learning rate.
    #[arg(long, default_value_t = 1e-4)]
    lr: f64,
    /// Fractions of the total steps from which the learning rate is multiplied once more by
    /// --lr-gamma, comma-separated (default PF-Net's StepLR: 40, 80, 120, 160 of 201 epochs).
    #[arg(long, value_delimiter = ',')]
    lr_decay_at: Option<Vec<f64>>,
    /// Factor of each learning-rate decay (default 0.2).
    #[arg(long)]
    lr_gamma: Option<f64>,
    /// Two fractions of the total steps from which PF-Net's second and third α pairs apply
    /// (default PF-Net's epochs 30 and 80 of 201).
    #[arg(long, value_delimiter = ',')]
    alpha_at: Option<Vec<f64>>,
    /// Adam's L2 weight decay.
    #[arg(long, default_value_t = 1e-3)]
    weight_decay: f64,
    /// TOML file with a `[generator]` table (a full GeneratorConfig) or a `[pcn]` table
    /// (PcnConfig fields) replacing the architecture's sizes, and with --stream an optional
    /// `[stream]` table (`families`, a full `mix`) replacing the generated data's defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Predict the complete shape instead of the missing region (generators).
    #[arg(long)]
    complete: bool,
    /// Train without the discriminator and its adversarial term.
    #[arg(long)]
    no_adversarial: bool,
    /// Weight of the optional EMD term on the final level (0 = off).
    #[arg(long, default_value_t = 0.0)]
    emd_weight: f64,
    /// Weight of the hole head's BCE (generators on a stream; 0 = no head): a linear layer on
    /// the latent trained to tell scans with a hole from complete ones, written as the model's
    /// hole gate.
    #[arg(long, default_value_t = 0.0)]
    hole_weight: f64,
    /// The hole head's initial learning rate (decayed by the same schedule).
    #[arg(long, default_value_t = 1e-3)]
    hole_lr: f64,
    /// Validation samples scored after each epoch.
    #[arg(long, default_value_t = 64)]
    val_samples: usize,
    /// Points PCN reads per scan (generators take theirs from the configuration).
    #[arg(long, default_value_t = aranet_train::trainer::PCN_INPUT_POINTS)]
    input_points: usize,
    /// Stop (with a checkpoint) after this many steps of this invocation.
    #[arg(long)]
    max_steps: Option<u64>,
}

/// `--pose-frame`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum PoseFrameArg {
    Scan,
    Principal,
}

/// The `--config` file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Overrides {
    generator: Option<GeneratorConfig>,
    pcn: Option<PcnConfig>,
    stream: Option<StreamOverrides>,
}

/// The `[stream]` table of the `--config` file: what replaces [`SampleStream::new`]'s defaults.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct StreamOverrides {
    /// Families cycled over the sample index (a family listed twice gets twice the share).
    families: Option<Vec<PartFamily>>,
    /// The corruption mix.
    mix: Option<CorruptionMix>,
}

/// The schedule the flags ask for (`None` when no schedule flag is given).
fn schedule(args: &Args) -> anyhow::Result<Option<Schedule>> {
    if args.lr_decay_at.is_none() && args.lr_gamma.is_none() && args.alpha_at.is_none() {
        return Ok(None);
    }
    let default = Schedule::default();
    let alpha_at = match args.alpha_at.as_deref() {
        None => default.alpha_at,
        Some(&[a, b]) => [a, b],
        Some(_) => bail!("--alpha-at takes two fractions"),
    };
    Ok(Some(Schedule {
        lr_decay_at: args.lr_decay_at.clone().unwrap_or(default.lr_decay_at),
        lr_gamma: args.lr_gamma.unwrap_or(default.lr_gamma),
        alpha_at,
    }))
}

fn config(args: &Args) -> anyhow::Result<TrainConfig> {
    let init = match &args.init_from {
        Some(dir) => Some(Manifest::read(dir)?),
        None => None,
    };
    let arch: Arch = match (&args.arch, &init) {
        (Some(name), _) => name.parse()?,
        (None, Some(m)) => m.arch,
        (None, None) => bail!("--arch is required unless --resume or --init-from is given"),
    };
    let output = match (&init, args.complete) {
        (_, true) => OutputKind::Complete,
        (Some(m), false) => m.output_mode,
        (None, false) => OutputKind::MissingRegion,
    };
    let mut c = TrainConfig::new(arch, output)?;
    // The directory's sizes for its own architecture; another one fails in `Trainer::new`.
    if let Some(m) = init.filter(|m| m.arch == arch) {
        c.generator = m.generator.or(c.generator);
        c.pcn = m.pcn.or(c.pcn);
    }
    c.init_from = args.init_from.clone();
    let overrides = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let o: Overrides = toml::from_str(&text).map_err(|e| {
                anyhow::anyhow!("{}: {}", path.display(), e.message().replace('\n', " "))
            })?;
            Some((path, o))
        }
        None => None,
    };
    let mut stream_overrides = None;
    if let Some((path, o)) = overrides {
        stream_overrides = o.stream;
        match (arch, o.generator, o.pcn) {
            (Arch::Pcn, None, Some(p)) => c.pcn = Some(p),
            (Arch::Pcn, Some(_), _) => bail!("{}: pcn takes a [pcn] table", path.display()),
            (_, Some(g), None) => c.generator = Some(g),
            (_, _, Some(_)) => bail!("{}: generators take a [generator] table", path.display()),
            (_, None, None) => {}
        }
    }
    c.epochs = args.epochs.unwrap_or(c.epochs);
    c.batch = args.batch;
    c.seed = args.seed;
    c.lr = args.lr;
    c.weight_decay = args.weight_decay;
    c.schedule = schedule(args)?.unwrap_or_default();
    c.adversarial &= !args.no_adversarial;
    c.emd_weight = args.emd_weight;
    c.hole_weight = args.hole_weight;
    c.hole_lr = args.hole_lr;
    c.val_samples = args.val_samples;
    c.pcn_input_points = args.input_points;
    c.pose_frame = match args.pose_frame {
        PoseFrameArg::Scan => PoseFrame::Scan,
        PoseFrameArg::Principal => PoseFrame::Principal,
    };
    match (args.stream, stream_overrides) {
        (true, overrides) => {
            let mut stream = args.generated.stream()?;
            if let Some(o) = overrides {
                stream.families = o.families.unwrap_or(stream.families);
                stream.mix = o.mix.unwrap_or(stream.mix);
            }
            stream.validate()?;
            c.stream = Some(stream);
            c.stream_epoch_samples = args.epoch_samples;
        }
        (false, Some(_)) => bail!("a [stream] table needs --stream"),
        (false, None) if args.generated.is_set() => {
            bail!("--stream-seed, --stream-pose, --real-shapes and the hint shares need --stream")
        }
        (false, None) => {}
    }
    Ok(c)
}

/// Trains with a progress bar; Ctrl-C finishes the current step and checkpoints.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let mut trainer = if args.resume {
        Trainer::resume(
            args.data.as_deref(),
            &args.out,
            args.epochs,
            schedule(&args)?,
        )?
    } else {
        Trainer::new(config(&args)?, args.data.as_deref(), &args.out)?
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("aranet: stopping after this step (Ctrl-C again to abort)");
    })?;
    let per_epoch = trainer.batches_per_epoch() as u64;
    let epochs = trainer.config().epochs as u64;
    let bar = super::progress_bar(per_epoch * epochs, "train");
    bar.set_position(trainer.progress().step.min(per_epoch * epochs));
    let outcome = trainer.run(&stop, args.max_steps, |r| {
        bar.set_position(r.progress.step);
        bar.set_message(format!(
            "epoch {}/{} loss {:.4} cd {:.5}",
            r.progress.epoch + 1,
            r.epochs,
            r.losses.loss_g,
            r.losses.cd_fine
        ));
    })?;
    bar.finish_and_clear();
    let p = outcome.progress;
    if let Some(v) = outcome.validation {
        println!(
            "val after epoch {}: Gt→Pre {:.6}, Pre→Gt {:.6}, F@0.01 {:.3} ({} samples)",
            p.epoch, v.gt_to_pre, v.pre_to_gt, v.f_score, v.samples
        );
    }
    if outcome.interrupted {
        bail!(
            "stopped at epoch {} batch {} (step {}); checkpoint in {}; continue with --resume",
            p.epoch,
            p.batch,
            p.step,
            args.out.join("checkpoint").display()
        );
    }
    println!(
        "trained {} steps ({} epochs); model in {}",
        p.step,
        p.epoch,
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every training config the repository ships parses, and its stream's mix is valid.
    #[test]
    fn every_shipped_training_config_parses() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/train");
        let mut mixes = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            let o: Overrides = toml::from_str(&text)
                .unwrap_or_else(|e| panic!("{}: {}", path.display(), e.message()));
            if let Some(mix) = o.stream.and_then(|s| s.mix) {
                mix.validate()
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                mixes += 1;
            }
        }
        assert!(mixes >= 5, "{mixes} stream mixes in {}", dir.display());
    }
}
