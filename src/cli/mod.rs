//! Subcommands of the `aranet` binary. Each module parses its own arguments and calls the
//! library; errors travel up as `anyhow` and are printed as one line by `main`.

mod bench;
mod calibrate;
mod complete;
mod convert;
mod eval;
mod fit_familiarity;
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
    /// Fit a model's familiarity reference (how like its training scans a scan is) on val scans.
    FitFamiliarity(fit_familiarity::Args),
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
        Command::FitFamiliarity(args) => fit_familiarity::run(args),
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

/// The generated sample stream of `aranet train --stream` and `aranet fit-familiarity`.
#[derive(Debug, clap::Args)]
pub(crate) struct StreamArgs {
    /// Seed of the generated parts and corruptions.
    #[arg(long, default_value_t = 1)]
    stream_seed: u64,
    /// How every generated sample is turned after its cut: canonical (as the generator builds
    /// it), yaw or so3 — a rotation of its own per sample.
    #[arg(long, default_value = "canonical")]
    stream_pose: PoseArg,
    /// Real shapes to mix into the stream's train and val samples: the output directory of
    /// `data/real/fetch.py`, whose train and val shapes are drawn (never its test sources).
    #[arg(long)]
    real_shapes: Option<std::path::PathBuf>,
    /// Share of the train and val samples that are real shapes (with --real-shapes).
    #[arg(long, default_value_t = 0.3, requires = "real_shapes")]
    real_share: f64,
    /// Share of the samples left in the generator's pose and read as a scan sent with
    /// `pose = canonical` (for a principal-frame model).
    #[arg(long, default_value_t = 0.0)]
    hint_canonical: f64,
    /// Share of the samples read in their upright frame, as a scan sent with its `up` (for a
    /// principal-frame model).
    #[arg(long, default_value_t = 0.0)]
    hint_up: f64,
    /// Points per generated part.
    #[arg(long, default_value_t = 2048)]
    stream_points: usize,
}

impl StreamArgs {
    /// The stream these arguments describe, the default families and mix.
    pub(crate) fn stream(&self) -> anyhow::Result<aranet_geometry::synth::stream::SampleStream> {
        use aranet_geometry::synth::stream::{HintShares, RealPool, SampleStream};
        let mut stream = SampleStream::new(self.stream_seed, self.stream_points);
        stream.pose = self.stream_pose.into();
        stream.hints = HintShares {
            canonical: self.hint_canonical,
            up: self.hint_up,
        };
        if let Some(root) = &self.real_shapes {
            stream.real = Some(RealPool::open(root, self.real_share)?);
        }
        stream.validate()?;
        Ok(stream)
    }

    /// Whether any argument differs from its default.
    pub(crate) fn is_set(&self) -> bool {
        self.stream_seed != 1
            || self.stream_pose != PoseArg::Canonical
            || self.real_shapes.is_some()
            || self.hint_canonical != 0.0
            || self.hint_up != 0.0
            || self.stream_points != 2048
    }
}

/// Writes a fitting command's report into `out` as `STEM.json` and `STEM.md`; gives both paths.
pub(crate) fn write_report<R: serde::Serialize>(
    out: &std::path::Path,
    stem: &str,
    report: &R,
    markdown: &str,
) -> anyhow::Result<(std::path::PathBuf, std::path::PathBuf)> {
    use anyhow::Context;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = out.join(format!("{stem}.json"));
    let md = out.join(format!("{stem}.md"));
    std::fs::write(&json, serde_json::to_vec_pretty(report)?)
        .with_context(|| format!("writing {}", json.display()))?;
    std::fs::write(&md, markdown).with_context(|| format!("writing {}", md.display()))?;
    Ok((json, md))
}
