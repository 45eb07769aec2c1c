//! Subcommands of the `aranet` binary. Each module parses its own arguments and calls the
//! library; errors travel up as `anyhow` and are printed as one line by `main`.

mod bench;
mod calibrate;
mod complete;
mod convert;
mod eval;
mod fit_gate;
mod import;
mod inspect;
mod metrics;
mod serve;
mod synth;
mod train;

use clap::{Parser, Subcommand};

/// aranet: completion of partial 3D scans of rail-vehicle parts.
#[derive(Debug, Parser)]
#[command(name = "aranet", version, about)]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Generate a synthetic rail-part dataset with corruptions, a manifest and previews.
    Synth(synth::Args),
    /// Score a predicted cloud against a ground truth (Gt→Pre, Pre→Gt, Chamfer, F-score, …).
    Metrics(metrics::Args),
    /// Print a cloud file's point count, bounds, attributes and spacing statistics.
    Inspect(inspect::Args),
    /// Convert a cloud file from one format to another.
    Convert(convert::Args),
    /// Import PyTorch weights (.pt/.pth state dict or .safetensors) into a model directory.
    Import(import::Args),
    /// Complete one partial scan offline with the service's pipeline.
    Complete(complete::Args),
    /// Serve the models of a repository over REST (and gRPC).
    Serve(Box<serve::Args>),
    /// Train a completion model on a synthetic dataset (PF-Net's protocol).
    Train(train::Args),
    /// Evaluate a model: Table 1 per family, resilience, the paper's criteria.
    Eval(eval::Args),
    /// Fit a model's expected_gt_to_pre on a dataset's val split; report its test error.
    Calibrate(calibrate::Args),
    /// Fit a model's hole gate (drops the prediction of complete scans) on generated scans.
    FitGate(fit_gate::Args),
    /// Time an architecture's forward (ms per sample, peak memory, throughput of K workers).
    Bench(bench::Args),
}

/// Runs the parsed command.
pub(crate) fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Synth(args) => synth::run(args),
        Command::Metrics(args) => metrics::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Serve(args) => serve::run(*args),
        Command::Complete(args) => complete::run(args),
        Command::Import(args) => import::run(args),
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::FitGate(args) => fit_gate::run(args),
    }
}

/// A progress bar in the project's style, hidden when stderr is not a terminal.
pub(crate) fn progress_bar(total: u64, what: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(total);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:40}] {pos}/{len} {msg} ({elapsed} elapsed, ETA {eta})",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

/// How a part is turned (`aranet eval --pose`, `aranet train --stream-pose`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum PoseArg {
    /// As the generator builds it (z up).
    Canonical,
    /// Turned about the vertical axis by a random angle.
    Yaw,
    /// A random rotation in SO(3).
    So3,
}

impl From<PoseArg> for aranet_geometry::synth::protocol::Pose {
    fn from(arg: PoseArg) -> Self {
        match arg {
            PoseArg::Canonical => Self::Canonical,
            PoseArg::Yaw => Self::Yaw,
            PoseArg::So3 => Self::So3,
        }
    }
}
