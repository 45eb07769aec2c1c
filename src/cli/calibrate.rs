//! `aranet calibrate --model DIR (--data DIR [--no-recorrupt] | --answers FILE…) --out DIR
//! [--write]`: fits the map from the reference-free signals to `expected_gt_to_pre`, either on
//! the val split of a synthetic dataset (its scans and its parts corrupted afresh, scored on
//! the test split) or on the answers `aranet eval --answers` wrote (any tables, coverage per
//! table; with the answers' latents also the latent map and the model's latent heads); writes
//! calibration.json and calibration.md, and with `--write` stores them in the model.

use std::path::PathBuf;

use anyhow::bail;
use aranet_train::calibrate::{calibrate, calibrate_answers};

/// Arguments of `aranet calibrate`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Model directory (model.toml + weights).
    #[arg(long)]
    model: PathBuf,
    /// Synthetic dataset directory (`aranet synth --out`) with val and test splits.
    #[arg(long, conflicts_with = "answers")]
    data: Option<PathBuf>,
    /// Answers files of `aranet eval --answers` on val parts (comma-separated or repeated):
    /// the calibration is fitted on all of them together.
    #[arg(long, value_delimiter = ',')]
    answers: Vec<PathBuf>,
    /// Where calibration.json and calibration.md go.
    #[arg(long)]
    out: PathBuf,
    /// Store the calibration in the model's model.toml.
    #[arg(long)]
    write: bool,
    /// Only the dataset's own scans (no fresh re-corruptions of each part; with `--data`).
    #[arg(long, conflicts_with = "answers")]
    no_recorrupt: bool,
}

/// Fits, reports, and optionally writes the calibration.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let written = if args.write {
        format!("; written to {}", args.model.join("model.toml").display())
    } else {
        String::new()
    };
    let (json, md) = if args.answers.is_empty() {
        let Some(data) = &args.data else {
            bail!("--data DIR or --answers FILE is required");
        };
        let report = calibrate(&args.model, data, !args.no_recorrupt, args.write)?;
        println!(
            "test: median relative error {:.1} % (constant interval {:.1} %), coverage {:.0} %{written}",
            100.0 * report.test.median_relative_error,
            100.0 * report.test_constant.median_relative_error,
            100.0 * report.test.coverage,
        );
        super::write_report(&args.out, "calibration", &report, &report.markdown())?
    } else {
        let report = calibrate_answers(&args.model, &args.answers, args.write)?;
        let worst = report
            .tables
            .iter()
            .map(|t| t.coverage)
            .fold(f64::INFINITY, f64::min);
        println!(
            "{} answers: coverage {:.0} % pooled, {:.0} % in the worst of {} tables{written}",
            report.calibration.samples,
            100.0 * report.fitted.coverage,
            100.0 * worst,
            report.tables.len(),
        );
        if let Some(oof) = &report.out_of_fold {
            println!(
                "latent map: the interval holds {:.0} % out of fold; failure risk AUROC {:.3} out of fold",
                100.0 * oof.coverage,
                report.out_of_fold_failure_auroc.unwrap_or(f64::NAN),
            );
        }
        super::write_report(&args.out, "calibration", &report, &report.markdown())?
    };
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}
