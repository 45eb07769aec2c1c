//! `aranet calibrate --model DIR --data DIR --out DIR [--write] [--no-recorrupt]`: fits the map
//! from the reference-free signals to `expected_gt_to_pre` on the val split (its scans and its
//! parts corrupted afresh), scores it on the test split, writes calibration.json and calibration.md, and with `--write` stores it in the
//! model's model.toml.

use std::path::PathBuf;

use aranet_train::calibrate::calibrate;

/// Arguments of `aranet calibrate`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Model directory (model.toml + weights).
    #[arg(long)]
    model: PathBuf,
    /// Synthetic dataset directory (`aranet synth --out`) with val and test splits.
    #[arg(long)]
    data: PathBuf,
    /// Where calibration.json and calibration.md go.
    #[arg(long)]
    out: PathBuf,
    /// Store the calibration in the model's model.toml.
    #[arg(long)]
    write: bool,
    /// Only the dataset's own scans (no fresh re-corruptions of each part).
    #[arg(long)]
    no_recorrupt: bool,
}

/// Fits, reports, and optionally writes the calibration.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let report = calibrate(&args.model, &args.data, !args.no_recorrupt, args.write)?;
    let (json, md) = super::write_report(&args.out, "calibration", &report, &report.markdown())?;
    println!(
        "test: median relative error {:.1} % (constant interval {:.1} %), coverage {:.0} %{}",
        100.0 * report.test.median_relative_error,
        100.0 * report.test_constant.median_relative_error,
        100.0 * report.test.coverage,
        if args.write {
            format!("; written to {}", args.model.join("model.toml").display())
        } else {
            String::new()
        }
    );
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}
