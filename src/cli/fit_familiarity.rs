//! `aranet fit-familiarity --model DIR --out DIR [stream arguments | --stream-of RUN] [--reference N]
//! [--held-out M] [--k K] [--write]`: fits the model's familiarity reference on the val scans
//! of the stream it was trained on, writes familiarity.json and familiarity.md, and with
//! `--write` stores it in the model directory.

use std::path::PathBuf;

use anyhow::Context;
use aranet_train::Trainer;
use aranet_train::familiarity::{FamiliarityOptions, fit_familiarity};

use super::StreamArgs;

/// Arguments of `aranet fit-familiarity`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Model directory (model.toml + weights) of a PF-Net/ARaNet model.
    #[arg(long)]
    model: PathBuf,
    /// Where familiarity.json and familiarity.md go.
    #[arg(long)]
    out: PathBuf,
    /// The stream the model was trained on (its val scans are the reference), as arguments.
    #[command(flatten)]
    stream: StreamArgs,
    /// The stream the model was trained on, read from its training run's checkpoint (the
    /// `--out` of `aranet train`) instead of the stream arguments.
    #[arg(long, value_name = "RUN")]
    stream_of: Option<PathBuf>,
    /// Val scans whose latents are the reference.
    #[arg(long, default_value_t = 512)]
    reference: usize,
    /// Further val scans whose scores calibrate the familiarity.
    #[arg(long, default_value_t = 256)]
    held_out: usize,
    /// Which neighbour's distance is the score.
    #[arg(long, default_value_t = 5)]
    k: usize,
    /// Store the reference (familiarity.bin) and `[familiarity]` (model.toml) in the model
    /// directory.
    #[arg(long)]
    write: bool,
}

/// Fits, reports, and optionally writes the familiarity.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let options = FamiliarityOptions {
        stream: match &args.stream_of {
            Some(run) => {
                anyhow::ensure!(
                    !args.stream.is_set(),
                    "--stream-of takes the run's stream; leave out the stream arguments"
                );
                Trainer::checkpointed_config(run)?
                    .stream
                    .with_context(|| format!("the run in {} trained on no stream", run.display()))?
            }
            None => args.stream.stream()?,
        },
        reference: args.reference,
        held_out: args.held_out,
        k: args.k,
        write: args.write,
    };
    let report = fit_familiarity(&args.model, &options)?;
    let (json, md) = super::write_report(&args.out, "familiarity", &report, &report.markdown())?;
    print!("{}", report.markdown());
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}
