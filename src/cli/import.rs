//! `aranet import IN --arch NAME --out DIR`: PyTorch weights (a `.pt`/`.pth` state dict, with
//! or without DataParallel's `module.` prefix or a checkpoint's `state_dict` wrapper, or a
//! `.safetensors` file) into a model directory that `aranet complete --model DIR` and
//! `aranet serve --models` load.

use std::path::PathBuf;

use anyhow::Context;
use aranet_core::model::MANIFEST;
use aranet_core::{Arch, InputMode, OutputKind};
use aranet_models::package::{Manifest, write_imported};
use aranet_models::{ArchModules, WeightFormat};
use burn::tensor::Device;

/// Arguments of `aranet import`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// PyTorch weights: a state dict (`.pt`, `.pth`) or a `.safetensors` file.
    input: PathBuf,
    /// Architecture of the weights: pfnet, pcn, aranet-full, aranet-compact.
    #[arg(long)]
    arch: Arch,
    /// Model directory to write (model.toml and weights.bpk).
    #[arg(long)]
    out: PathBuf,
    /// Name the model is served under (default: the directory's name).
    #[arg(long)]
    name: Option<String>,
    /// Model version written to model.toml.
    #[arg(long, default_value = "1")]
    version: String,
    /// What the fine level predicts (generators; PCN always completes the shape).
    #[arg(long, value_enum, default_value = "missing-region")]
    output: OutputArg,
    /// How scans with fewer points than the model reads are padded.
    #[arg(long, value_enum, default_value = "resample")]
    input_mode: InputModeArg,
    /// PF-Net local discriminator weights to import beside a generator.
    #[arg(long)]
    discriminator: Option<PathBuf>,
    /// Replace an existing model directory's manifest and weights.
    #[arg(long)]
    force: bool,
}

/// Output modes on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum OutputArg {
    MissingRegion,
    Complete,
}

/// Input modes on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum InputModeArg {
    Resample,
    ZeroFill,
}

/// Points PCN reads (its encoder takes any count; the service samples scans to this).
const PCN_INPUT_POINTS: usize = 2048;

/// Imports the weights and writes the model directory.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    if args.arch == Arch::PfNetDiscriminator {
        anyhow::bail!(
            "the discriminator is not a completion model: import a generator and pass --discriminator"
        );
    }
    if args.out.join(MANIFEST).exists() && !args.force {
        anyhow::bail!(
            "{} already holds a model (--force replaces it)",
            args.out.display()
        );
    }
    let output_mode = match (args.arch, args.output) {
        (Arch::Pcn, _) => OutputKind::Complete,
        (_, OutputArg::MissingRegion) => OutputKind::MissingRegion,
        (_, OutputArg::Complete) => OutputKind::Complete,
    };
    let input_points = args
        .arch
        .generator_config(output_mode.into())
        .map_or(PCN_INPUT_POINTS, |c| c.point_scales[0]);
    let name = match args.name {
        Some(name) => name,
        None => args
            .out
            .file_name()
            .and_then(|n| n.to_str())
            .context("--out has no directory name; give --name")?
            .to_string(),
    };
    let manifest = Manifest {
        name,
        arch: args.arch,
        version: args.version,
        input_points,
        input_mode: match args.input_mode {
            InputModeArg::Resample => InputMode::Resample,
            InputModeArg::ZeroFill => InputMode::ZeroFill,
        },
        pose_frame: Default::default(),
        output_mode,
        weights: PathBuf::from("weights.bpk"),
        discriminator: args
            .discriminator
            .as_ref()
            .map(|_| PathBuf::from("discriminator.bpk")),
        training_data_hash: None,
        generator: None,
        pcn: None,
        calibration: None,
        surface_k: None,
        stray_factor: None,
        hole_gate: None,
        familiarity: None,
        latent_heads: None,
        backend: Default::default(),
        precision: Default::default(),
    };
    let reports = write_imported(
        &args.out,
        &manifest,
        &args.input,
        args.discriminator.as_deref(),
        &Device::flex(),
    )?;
    for (source, report) in std::iter::once(&args.input)
        .chain(args.discriminator.as_ref())
        .zip(&reports)
    {
        let format = match report.format {
            WeightFormat::Pytorch => "PyTorch state dict",
            WeightFormat::Safetensors => "safetensors",
        };
        let prefix = report
            .stripped_prefix
            .as_ref()
            .map(|p| format!(", removed key prefix `{p}`"))
            .unwrap_or_default();
        eprintln!(
            "{}: {format}, {} tensors imported, {} num_batches_tracked counters skipped{prefix}",
            source.display(),
            report.applied,
            report.skipped_counters
        );
    }
    println!("{}", args.out.display());
    Ok(())
}
