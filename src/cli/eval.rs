//! `aranet eval`: scores a model directory on generated test parts (PF-Net's protocol, the
//! scan protocols of `--pose`/`--cut`/`--noise`, single views, the training mix), real
//! third-party shapes, a synthetic test split, or ShapeNet-Part — tables, resilience, the
//! paper's criteria, figures — writing report.json and report.md.

use std::path::PathBuf;

use anyhow::bail;
use aranet_geometry::io::datasets::Split;
use aranet_geometry::synth::protocol::{Cut, ScanProtocol};

use super::PoseArg;
use aranet_geometry::synth::stream::{SampleStream, StreamSplit};
use aranet_train::eval::cases::{HintKind, ViewKind};
use aranet_train::eval::real::{RealEvalOptions, evaluate_real};
use aranet_train::eval::stream::{StreamEvalOptions, evaluate_stream};
use aranet_train::eval::{EvalOptions, evaluate_shapenet, evaluate_synth};

/// Benchmark datasets `--dataset` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Benchmark {
    /// Test parts generated on the fly (`--stream-seed`, `--parts-per-family`).
    Stream,
    /// An `aranet synth` directory (`--data`).
    Synthetic,
    /// ShapeNet-Part (`--root`), PF-Net's benchmark protocol.
    ShapenetPart,
    /// Real third-party shapes (`--root`: the output of `data/real/fetch.py`), one row per
    /// source; `--split test` is the held-out sources.
    Real,
}

/// The generated split `--split` picks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum SplitArg {
    /// Validation parts (for choices such as the surface factor).
    Val,
    /// Test parts (for the reported numbers).
    Test,
}

/// Where the cut is (`--cut`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum CutArg {
    /// Nearest to one of PF-Net's five viewpoints (cycled over the parts).
    Viewpoints,
    /// Nearest to a random direction.
    Random,
}

/// Arguments of `aranet eval`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// Model directory (model.toml + weights).
    #[arg(long)]
    model: PathBuf,
    /// Which dataset.
    #[arg(long, value_enum, default_value = "synthetic")]
    dataset: Benchmark,
    /// Synthetic dataset directory (`aranet synth --out`).
    #[arg(long)]
    data: Option<PathBuf>,
    /// ShapeNet-Part root (`shapenetcore_partanno_segmentation_benchmark_v0`), or the real
    /// shapes' directory (`manifest.json`).
    #[arg(long)]
    root: Option<PathBuf>,
    /// Where report.json, report.md and figures/ go.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the generated parts (with `--dataset stream`; their test split).
    #[arg(long, default_value_t = 1)]
    stream_seed: u64,
    /// Points per generated part or real shape (with `--dataset stream` or `real`).
    #[arg(long, default_value_t = 2048)]
    stream_points: usize,
    /// Which parts (with `--dataset stream` or `real`): `test` to report, `val` to choose.
    #[arg(long, value_enum, default_value = "test")]
    split: SplitArg,
    /// Generated test parts per family in each table (with `--dataset stream`).
    #[arg(long, default_value_t = 200)]
    parts_per_family: usize,
    /// Test parts per resilience cell, families cycled (0: no resilience table).
    #[arg(long, default_value_t = 16)]
    resilience_samples: usize,
    /// Test samples of Table 1 at most.
    #[arg(long)]
    max_samples: Option<usize>,
    /// Seed of the resilience corruptions.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Poses of the crop tables (with `--dataset stream`; comma-separated): every pose × cut
    /// × noise is a pair of tables at 25 % and 50 %.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "canonical")]
    pose: Vec<PoseArg>,
    /// Cuts of the crop tables (with `--dataset stream`; comma-separated).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "viewpoints")]
    cut: Vec<CutArg>,
    /// Gaussian noise on the scans of the crop tables, σ in scan radii (with `--dataset
    /// stream`; comma-separated; 0: none).
    #[arg(long, value_delimiter = ',', default_value = "0")]
    noise: Vec<f64>,
    /// What the crop and single-view tables tell the model of each scan's pose (with
    /// `--dataset stream` or `real`; comma-separated; a set of tables per hint): nothing, the
    /// part's upward direction (`up`), or that the pose is canonical (`canonical`).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "none")]
    hint: Vec<HintArg>,
    /// Single-view tables (with `--dataset stream` or `real`; comma-separated): the part alone
    /// (`bare`), on a support plane sent with the scan (`plane`), or with the plane removed
    /// before completion (`plane-removed`).
    #[arg(long, value_enum, value_delimiter = ',')]
    view: Vec<ViewArg>,
    /// Dense surface samples of each single view (the scan keeps what the camera sees).
    #[arg(long, default_value_t = 300_000)]
    view_points: usize,
    /// Skip the PNG figures.
    #[arg(long)]
    no_figures: bool,
    /// Also write every answer of every table (its quality block and its scores against the
    /// truth and the copy-observed baseline) to this file, one JSON object per line: the data
    /// `aranet calibrate --answers` fits on.
    #[arg(long)]
    answers: Option<PathBuf>,
}

/// What a table tells the model of each scan's pose (`--hint`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum HintArg {
    /// Nothing.
    None,
    /// The part's upward direction.
    Up,
    /// That the pose is canonical.
    Canonical,
}

impl From<HintArg> for HintKind {
    fn from(h: HintArg) -> Self {
        match h {
            HintArg::None => HintKind::None,
            HintArg::Up => HintKind::Up,
            HintArg::Canonical => HintKind::Canonical,
        }
    }
}

/// A single-view table (`--view`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ViewArg {
    /// The part alone.
    Bare,
    /// The part on a support plane, the plane in the scan.
    Plane,
    /// The part on a support plane, the plane removed before completion.
    PlaneRemoved,
}

impl From<ViewArg> for ViewKind {
    fn from(v: ViewArg) -> Self {
        match v {
            ViewArg::Bare => ViewKind::Bare,
            ViewArg::Plane => ViewKind::Plane,
            ViewArg::PlaneRemoved => ViewKind::PlaneRemoved,
        }
    }
}

/// Every pose × cut × noise of the arguments, in their order.
fn protocols(args: &Args) -> anyhow::Result<Vec<ScanProtocol>> {
    let mut out = Vec::new();
    for &pose in &args.pose {
        for &cut in &args.cut {
            for &noise in &args.noise {
                let protocol = ScanProtocol {
                    pose: pose.into(),
                    cut: match cut {
                        CutArg::Viewpoints => Cut::Viewpoints,
                        CutArg::Random => Cut::Random,
                    },
                    noise,
                };
                protocol.validate()?;
                if !out.contains(&protocol) {
                    out.push(protocol);
                }
            }
        }
    }
    Ok(out)
}

/// Runs the evaluation and prints where the reports went.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let options = EvalOptions {
        resilience_samples: args.resilience_samples,
        max_samples: args.max_samples.unwrap_or(usize::MAX),
        seed: args.seed,
    };
    let figures = args.out.join("figures");
    if !args.no_figures {
        std::fs::create_dir_all(&figures)?;
    }
    let figures = (!args.no_figures).then_some(figures.as_path());
    let report = match args.dataset {
        Benchmark::Stream => {
            let options = StreamEvalOptions {
                stream: SampleStream::new(args.stream_seed, args.stream_points),
                split: match args.split {
                    SplitArg::Val => StreamSplit::Val,
                    SplitArg::Test => StreamSplit::Test,
                },
                parts_per_family: args.parts_per_family,
                resilience_parts: args.resilience_samples,
                seed: args.seed,
                protocols: protocols(&args)?,
                hints: args.hint.iter().map(|&h| h.into()).collect(),
                views: args.view.iter().map(|&v| v.into()).collect(),
                view_samples: args.view_points,
            };
            evaluate_stream(&args.model, &options, figures)?
        }
        Benchmark::Real => {
            let Some(root) = &args.root else {
                bail!(
                    "--root DIR (the output of data/real/fetch.py) is required for --dataset real"
                );
            };
            let options = RealEvalOptions {
                root: root.clone(),
                split: match args.split {
                    SplitArg::Val => Split::Val,
                    SplitArg::Test => Split::Test,
                },
                points: args.stream_points,
                max_shapes: args.max_samples.unwrap_or(usize::MAX),
                protocols: protocols(&args)?,
                hints: args.hint.iter().map(|&h| h.into()).collect(),
                views: args.view.iter().map(|&v| v.into()).collect(),
                view_samples: args.view_points,
            };
            evaluate_real(&args.model, &options, figures)?
        }
        Benchmark::Synthetic => {
            let Some(data) = &args.data else {
                bail!("--data DIR is required for the synthetic dataset");
            };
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
    if let Some(path) = &args.answers {
        let n = report.write_answers(path)?;
        println!("wrote {n} answers to {}", path.display());
    }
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
