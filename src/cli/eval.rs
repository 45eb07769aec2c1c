//! `aranet eval`: scores a model directory on a synthetic test split (Table 1, resilience,
//! the paper's criteria, figures) or on ShapeNet-Part, writing report.json and report.md.

use std::path::PathBuf;

use anyhow::bail;
use aranet_train::eval::{EvalOptions, evaluate_shapenet, evaluate_synth};

/// Benchmark datasets `--dataset` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Benchmark {
    /// An `aranet synth` directory (`--data`).
    Synthetic,
    /// ShapeNet-Part (`--root`), PF-Net's benchmark protocol.
    ShapenetPart,
}

/// Arguments of `aranet eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Model directory (model.toml + weights).
    #[arg(long)]
    model: PathBuf,
    /// Which dataset.
    #[arg(long, value_enum, default_value = "synthetic")]
    dataset: Benchmark,
    /// Synthetic dataset directory (`aranet synth --out`).
    #[arg(long)]
    data: Option<PathBuf>,
    /// ShapeNet-Part root (`shapenetcore_partanno_segmentation_benchmark_v0`).
    #[arg(long)]
    root: Option<PathBuf>,
    /// Where report.json, report.md and figures/ go.
    #[arg(long)]
    out: PathBuf,
    /// Test parts per resilience cell (0: no resilience table).
    #[arg(long, default_value_t = 16)]
    resilience_samples: usize,
    /// Test samples of Table 1 at most.
    #[arg(long)]
    max_samples: Option<usize>,
    /// Seed of the resilience corruptions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
}

/// Runs the evaluation and prints where the reports went.
pub fn run(args: Args) -> anyhow::Result<()> {
    let options = EvalOptions {
        resilience_samples: args.resilience_samples,
        max_samples: args.max_samples.unwrap_or(usize::MAX),
        seed: args.seed,
    };
    let figures = args.out.join("figures");
    let report = match args.dataset {
        Benchmark::Synthetic => {
            let Some(data) = &args.data else {
                bail!("--data DIR is required for the synthetic dataset");
            };
            if !args.no_figures {
                std::fs::create_dir_all(&figures)?;
            }
            let figures = (!args.no_figures).then_some(figures.as_path());
            evaluate_synth(&args.model, data, &options, figures)?
        }
        Benchmark::ShapenetPart => {
            let Some(root) = &args.root else {
                bail!("--root DIR is required for --dataset shapenet-part");
            };
            evaluate_shapenet(&args.model, root, &options)?
        }
    };
    let (json, md) = report.write(&args.out)?;
    for c in &report.criteria {
        println!(
            "{}: {} ({})",
            c.name,
            if c.pass { "pass" } else { "fail" },
            c.value.map_or("n/a".into(), |v| format!("{v:.4}"))
        );
    }
    println!("wrote {} and {}", json.display(), md.display());
    Ok(())
}
