//! Evaluation on real third-party shapes (`aranet eval --dataset real`): the meshes of
//! `data/real/fetch.py` (CAD part libraries, object models; mm at their real size), each
//! sampled to a cloud and put through the same crop and single-view tables as generated parts,
//! one row per source. The test split is whole sources held out from training.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::cases::{HintKind, Part, ViewKind, run_tables, table_kinds};
use super::{Report, latency, load_model};
use crate::TrainError;
use aranet_geometry::io::datasets::Split;
use aranet_geometry::io::datasets::real::RealShapes;
use aranet_geometry::synth::protocol::ScanProtocol;

/// Seed of the clouds sampled on the meshes (per shape: its index added).
const CLOUD_SEED: u64 = 0x4ea1;

/// Which real shapes and tables.
#[derive(Debug, Clone)]
pub struct RealEvalOptions {
    /// The `fetch.py` output directory (its `manifest.json`).
    pub root: PathBuf,
    /// `Test` to report (the held-out sources), `Val` to choose.
    pub split: Split,
    /// Points sampled on each mesh (the complete part of the tables).
    pub points: usize,
    /// Shapes at most (in manifest order).
    pub max_shapes: usize,
    /// The scan protocols of the crop tables.
    pub protocols: Vec<ScanProtocol>,
    /// What each crop and single-view table tells the model of the scan's pose, one set of
    /// tables per hint.
    pub hints: Vec<HintKind>,
    /// The single-view tables.
    pub views: Vec<ViewKind>,
    /// Dense surface samples of each single view.
    pub view_samples: usize,
}

/// Evaluates the model in `model_dir` on the real shapes of `options.split`, writing figures
/// of the first shape of each source into `figures` when given.
pub fn evaluate_real(
    model_dir: &Path,
    options: &RealEvalOptions,
    figures: Option<&Path>,
) -> Result<Report, TrainError> {
    let (model, name, arch) = load_model(model_dir)?;
    let dataset = RealShapes::open(&options.root)?;
    let shapes: Vec<_> = dataset
        .split(options.split)
        .into_iter()
        .take(options.max_shapes)
        .collect();
    if shapes.is_empty() {
        return Err(TrainError::Data(format!(
            "{}: no {} shapes",
            options.root.display(),
            options.split.as_str()
        )));
    }
    let part = |i: u64| -> Result<Part, TrainError> {
        let shape = shapes[i as usize];
        let mesh = dataset.load(shape)?;
        let mut rng = ChaCha8Rng::seed_from_u64(CLOUD_SEED.wrapping_add(i));
        let cloud = mesh.sample_surface(options.points, &mut rng);
        if cloud.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: the mesh has no area",
                shape.id
            )));
        }
        Ok(Part {
            label: shape.source.clone(),
            mesh,
            cloud,
        })
    };
    let kinds = table_kinds(
        &options.protocols,
        &options.hints,
        &options.views,
        options.view_samples,
        figures,
    );
    let mut times = Vec::new();
    let tables = run_tables(
        &model,
        &kinds,
        shapes.len() as u64,
        &part,
        &mut times,
        |_, _, _| {},
    )?;
    let sources: std::collections::BTreeSet<&str> =
        shapes.iter().map(|s| s.source.as_str()).collect();
    Ok(Report {
        model: name,
        arch,
        dataset: format!(
            "real shapes ({}, {} split: {} shapes of {})",
            options.root.display(),
            options.split.as_str(),
            shapes.len(),
            sources.into_iter().collect::<Vec<_>>().join(", ")
        ),
        tables,
        resilience: Vec::new(),
        latency: latency(times),
        criteria: Vec::new(),
        surface: Vec::new(),
    })
}
