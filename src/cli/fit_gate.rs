//! `aranet fit-gate --model DIR --out DIR [--samples N] [--seed S] [--write]
//! [--threshold-only] [--no-coverage] [--latent-only]`: fits the model's hole gate on generated
//! scans (on the latent, the prediction's share on the observed surface and the scan's share
//! the prediction covers; without the coverage with `--no-coverage`, the latent alone with
//! `--latent-only`; or keeps its own with `--threshold-only`), chooses its threshold on val,
//! writes hole-gate.json and hole-gate.md, and with `--write` stores the gate in the model
//! directory.

use std::path::PathBuf;

use aranet_train::hole_gate::{GateOptions, fit_hole_gate};

/// Arguments of `aranet fit-gate`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Model directory (model.toml + weights) of a PF-Net/ARaNet missing-region model.
    #[arg(long)]
    model: PathBuf,
    /// Where hole-gate.json and hole-gate.md go.
    #[arg(long)]
    out: PathBuf,
    /// Generated training scans (val draws a quarter as many).
    #[arg(long, default_value_t = 8000)]
    samples: usize,
    /// Seed of the generated parts.
    #[arg(long, default_value_t = 11)]
    seed: u64,
    /// Store the gate (hole-gate.toml) and its threshold (model.toml) in the model directory.
    #[arg(long)]
    write: bool,
    /// Keep the model's own gate (e.g. the head `aranet train --hole-weight` trained) and only
    /// choose its threshold on val.
    #[arg(long)]
    threshold_only: bool,
    /// Fit the gate on the latent alone, without the prediction's shares.
    #[arg(long)]
    latent_only: bool,
    /// Leave out the share of the scan the prediction covers (the latent and the surface
    /// share only).
    #[arg(long)]
    no_coverage: bool,
}

/// Fits, reports, and optionally writes the gate.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let options = GateOptions {
        samples: args.samples,
        seed: args.seed,
        write: args.write,
        refit: !args.threshold_only,
        surface_share: !args.latent_only,
        coverage: !(args.latent_only || args.no_coverage),
    };
    let report = fit_hole_gate(&args.model, &options)?;
    let (json, md) = super::write_report(&args.out, "hole-gate", &report, &report.markdown())?;
    print!("{}", report.markdown());
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}
