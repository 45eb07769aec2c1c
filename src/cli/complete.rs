//! `aranet complete IN --out OUT`: the service's pipeline offline, on one file. OUT in PLY
//! carries the `source` vertex property; `--json` writes the body the REST API answers.

use std::path::PathBuf;

use anyhow::Context;
use aranet_core::Backend;
use aranet_core::pipeline::{Sampling, up_of_text};
use aranet_core::{CompletionRequest, Limits, PoseHint, RequestOptions, complete_offline};
use aranet_geometry::io::{Format, ReadLimits, read_path_located, write_path_located};
use aranet_models::package::ModelPackage;
use aranet_serve::config::ServeConfig;

/// Arguments of `aranet complete`.
#[derive(Debug, clap::Args)]
pub(super) struct Args {
    /// The partial scan (PLY, PCD, XYZ/CSV, PTS, raw f32).
    input: PathBuf,
    /// Where to write the completed cloud (format by extension; PLY keeps the source mask).
    #[arg(long)]
    out: PathBuf,
    /// Model directory.
    #[arg(long, default_value = "models/aranet-rail")]
    model: PathBuf,
    /// Reference cloud (CAD or ground truth) for the reference metrics.
    #[arg(long)]
    reference: Option<PathBuf>,
    /// Also write the JSON answer the REST API gives.
    #[arg(long)]
    json: Option<PathBuf>,
    /// `fps` or `random` reduction of large scans.
    #[arg(long, value_enum, default_value = "fps")]
    sampling: SamplingArg,
    /// Seed of random sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Surface filter: drop predicted points within K median scan spacings of an observed
    /// point (0 keeps all; default the model's `surface_k`).
    #[arg(long, value_name = "K")]
    surface_k: Option<f32>,
    /// Stray filter: drop predicted points whose 8th nearest other predicted point lies
    /// farther than F times the prediction's median of that distance (0 keeps all; default the
    /// model's `stray_factor`).
    #[arg(long, value_name = "F")]
    stray_factor: Option<f32>,
    /// Hole gate: drop the prediction when the model's probability that the scan has a hole
    /// is below T (0 keeps it; default the model's `[hole_gate]` threshold).
    #[arg(long, value_name = "T")]
    hole_threshold: Option<f32>,
    /// Remove the dominant support plane (the table or fixture the part rests on, by RANSAC)
    /// before completion; the answer's observed points are the scan without it.
    #[arg(long)]
    remove_plane: bool,
    /// The part is in its canonical pose (z up, x along the part), held by a fixture: a model
    /// that reads scans in their principal frame reads this one in its own axes.
    #[arg(long, conflicts_with = "up")]
    canonical_pose: bool,
    /// The upward direction (against gravity) in the scan's coordinates, `x,y,z`: a model that
    /// reads scans in their principal frame reads this one upright.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true)]
    up: Option<String>,
    /// CPU backend (flex or ndarray); default: the one model.toml names (flex if none).
    #[arg(long)]
    backend: Option<Backend>,
}

/// Sampling choices on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum SamplingArg {
    Fps,
    Random,
}

/// Completes one scan and writes the answer.
pub(super) fn run(args: Args) -> anyhow::Result<()> {
    let defaults = ServeConfig::default();
    let read_limits = ReadLimits {
        max_points: defaults.max_points,
        ..ReadLimits::default()
    };
    // Georeferenced LAS/LAZ and E57 scans are completed relative to their origin (f64), and the
    // answer is written back in their frame.
    let pose_hint = match (&args.up, args.canonical_pose) {
        (Some(up), _) => PoseHint::Up(up_of_text(up)?),
        (None, true) => PoseHint::Canonical,
        (None, false) => PoseHint::None,
    };
    let scan = read_path_located(&args.input, &read_limits)?;
    let reference = match &args.reference {
        Some(path) => Some(
            read_path_located(path, &read_limits)?
                .relative_to(scan.origin)
                .points,
        ),
        None => None,
    };
    let points = scan.cloud.points.clone();
    let model = ModelPackage::open(&args.model, args.backend)
        .and_then(|p| p.loaded())
        .with_context(|| format!("model {}", args.model.display()))?;
    let request = CompletionRequest {
        points,
        reference,
        options: RequestOptions {
            timeout_ms: None,
            sampling: Some(match args.sampling {
                SamplingArg::Fps => Sampling::Fps,
                SamplingArg::Random => Sampling::Random,
            }),
            seed: Some(args.seed),
            surface_k: args.surface_k,
            stray_factor: args.stray_factor,
            hole_threshold: args.hole_threshold,
            priority: None,
            remove_plane: Some(args.remove_plane),
            pose_hint,
        },
    };
    let limits = Limits {
        max_body_bytes: usize::MAX,
        max_points: defaults.max_points,
    };
    let completion = complete_offline(&model, request, limits)?;
    let origin = (scan.origin != [0.0; 3]).then_some(scan.origin);
    match Format::from_path(&args.out)? {
        Format::Ply(_) => std::fs::write(&args.out, completion.to_ply(origin)?)
            .with_context(|| format!("writing {}", args.out.display()))?,
        other => write_path_located(&scan.with_points(completion.cloud()), other, &args.out)?,
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec(&completion)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    eprintln!(
        "{} + {} predicted points → {} ({:.1} ms)",
        completion.points.len() - completion.predicted.len(),
        completion.predicted.len(),
        args.out.display(),
        completion.timing_ms.total
    );
    Ok(())
}
