//! Training and evaluation samples from an `aranet synth` dataset directory, and the tensors a
//! batch of them becomes.
//!
//! Layout (written by [`aranet_geometry::synth::dataset`]): `manifest.json` lists the `train`, `val` and
//! `test` splits as `<family>/<id>` names; each sample directory holds `partial.bin`,
//! `complete.bin`, `missing.bin` (raw f32le xyz, mm) and `meta.json`. Every cloud of a sample
//! is mapped into the frame of its **partial scan** (PF-Net normalisation fitted to the partial
//! cloud, as the service does at inference), so training sees what serving sees.

use std::path::{Path, PathBuf};

use burn::tensor::{Device, Tensor, TensorData};
use serde::Deserialize;

use aranet_core::pipeline::{InputSpec, Sampling, pyramid as core_pyramid};
use aranet_core::{InputMode, PoseFrame, PoseHint};

use super::TrainError;
use aranet_geometry::cloud::Point;
use aranet_geometry::cloud::fps::farthest_point_sample;
use aranet_geometry::cloud::normalize::Transform;
use aranet_geometry::synth::stream::StreamSample;

/// A dataset split of `manifest.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitName {
    /// `train`.
    Train,
    /// `val`.
    Val,
    /// `test`.
    Test,
}

#[derive(Debug, Deserialize)]
struct Splits {
    train: Vec<String>,
    val: Vec<String>,
    test: Vec<String>,
}

#[derive(Debug, Deserialize)]
struct DatasetManifest {
    format: String,
    sha256: String,
    splits: Splits,
}

/// An opened `aranet synth` dataset.
#[derive(Debug, Clone)]
pub struct SynthDataset {
    root: PathBuf,
    sha256: String,
    splits: [Vec<String>; 3],
}

/// One sample as stored, in millimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct RawSample {
    /// `<family>/<id>`.
    pub id: String,
    /// Part family name.
    pub family: String,
    /// Corruption kind name (`viewpoint_crop`, …, `combined`).
    pub corruption: String,
    /// Share of the complete cloud the corruption removed.
    pub missing_ratio: f64,
    /// The corrupted scan.
    pub partial: Vec<Point>,
    /// The complete cloud.
    pub complete: Vec<Point>,
    /// The removed points (empty for jitter and spatter).
    pub missing: Vec<Point>,
}

/// Reads a raw f32le xyz cloud.
pub fn read_cloud(path: &Path) -> Result<Vec<Point>, TrainError> {
    let bytes = std::fs::read(path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !bytes.len().is_multiple_of(12) {
        return Err(TrainError::Data(format!(
            "{}: {} bytes is not a whole number of f32 xyz points",
            path.display(),
            bytes.len()
        )));
    }
    let f = |c: &[u8]| f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
    Ok(bytes
        .chunks_exact(12)
        .map(|p| [f(&p[0..4]), f(&p[4..8]), f(&p[8..12])])
        .collect())
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, TrainError> {
    let text = std::fs::read(path).map_err(|source| TrainError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&text).map_err(|e| TrainError::Data(format!("{}: {e}", path.display())))
}

impl SynthDataset {
    /// Opens the dataset at `root` (reads `manifest.json`).
    pub fn open(root: &Path) -> Result<Self, TrainError> {
        if !root.is_dir() {
            return Err(TrainError::Data(format!(
                "{}: no such dataset directory",
                root.display()
            )));
        }
        let manifest: DatasetManifest = read_json(&root.join("manifest.json"))?;
        if !manifest.format.starts_with("aranet-synth/") {
            return Err(TrainError::Data(format!(
                "{}: format `{}` is not an aranet synth dataset",
                root.display(),
                manifest.format
            )));
        }
        let Splits { train, val, test } = manifest.splits;
        Ok(Self {
            root: root.to_path_buf(),
            sha256: manifest.sha256,
            splits: [train, val, test],
        })
    }

    /// SHA-256 of the dataset's sample files (from its manifest).
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// Sample names of a split, in manifest order.
    pub fn split(&self, split: SplitName) -> &[String] {
        match split {
            SplitName::Train => &self.splits[0],
            SplitName::Val => &self.splits[1],
            SplitName::Test => &self.splits[2],
        }
    }

    /// Loads one sample by name.
    pub fn load(&self, id: &str) -> Result<RawSample, TrainError> {
        let dir = self.root.join(id);
        let meta: serde_json::Value = read_json(&dir.join("meta.json"))?;
        let field = |v: Option<&serde_json::Value>, what: &str| {
            v.and_then(|v| v.as_str())
                .map(str::to_string)
                .ok_or_else(|| {
                    TrainError::Data(format!("{}: meta.json has no {what}", dir.display()))
                })
        };
        Ok(RawSample {
            id: id.to_string(),
            family: field(meta.get("family"), "family")?,
            corruption: field(
                meta.get("corruption").and_then(|c| c.get("kind")),
                "corruption kind",
            )?,
            missing_ratio: meta
                .get("missing_ratio")
                .and_then(serde_json::Value::as_f64)
                .unwrap_or(0.0),
            partial: read_cloud(&dir.join("partial.bin"))?,
            complete: read_cloud(&dir.join("complete.bin"))?,
            missing: read_cloud(&dir.join("missing.bin"))?,
        })
    }
}

/// What the network is trained to predict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// The removed region (PF-Net, ARaNet in missing-region mode).
    MissingRegion,
    /// The whole shape (PCN, complete-mode generators).
    Complete,
}

/// Point counts of the model's inputs and supervised outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Shapes {
    /// Input scales, finest first (one for PCN).
    pub scales: Vec<usize>,
    /// Points of the coarse level.
    pub coarse: usize,
    /// Points of the medium level (PF-Net / ARaNet only).
    pub medium: Option<usize>,
    /// Points of the final level.
    pub fine: usize,
    /// What the final level predicts.
    pub target: Target,
    /// The frame the scans are read in.
    pub pose_frame: PoseFrame,
}

/// Fewest missing points a sample needs to train or score a missing-region model.
/// (A generated sample always has them: the stream redraws a hole with fewer.)
pub const MIN_MISSING: usize = aranet_geometry::synth::stream::MIN_HOLE_POINTS;

/// One sample ready for a model, every cloud in the partial scan's normalised frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    /// Input scales, finest first.
    pub scales: Vec<Vec<Point>>,
    /// Target of the final level, resampled to `Shapes::fine` points.
    pub fine: Vec<Point>,
    /// Target of the coarse level: FPS of the target.
    pub coarse: Vec<Point>,
    /// Target of the medium level: FPS of the target (empty without a medium level).
    pub medium: Vec<Point>,
    /// The normalisation fitted to the partial scan.
    pub transform: Transform,
    /// The partial scan, normalised.
    pub observed: Vec<Point>,
    /// The complete cloud, normalised.
    pub complete: Vec<Point>,
    /// The missing region, normalised.
    pub missing: Vec<Point>,
    /// Whether the scan has a hole, for the hole head ([`StreamSample::holed`]; `None`:
    /// unlabelled, as every stored dataset's sample).
    pub holed: Option<bool>,
}

/// `n` points of `points` by FPS from index 0 (repeating in order when `n` exceeds them).
pub fn fps(points: &[Point], n: usize) -> Result<Vec<Point>, TrainError> {
    if points.len() == n {
        return Ok(points.to_vec());
    }
    Ok(farthest_point_sample(points, n, 0)?
        .into_iter()
        .map(|i| points[i])
        .collect())
}

/// The model's input pyramid from a normalised scan, exactly as the service builds it
/// (aranet-core's [`pyramid`](aranet_core::pipeline::pyramid): FPS to the finest scale, FPS
/// repetition for a smaller scan — the `resample` mode every trained model is written with —
/// and each coarser scale by FPS of the finest).
pub fn pyramid(points: &[Point], scales: &[usize]) -> Result<Vec<Vec<Point>>, TrainError> {
    let spec = InputSpec {
        scales: scales.to_vec(),
        input_mode: InputMode::Resample,
        // The points arrive normalised (and turned) already.
        pose_frame: PoseFrame::Scan,
    };
    Ok(core_pyramid(points.to_vec(), &spec, Sampling::Fps, 0)?
        .input
        .scales)
}

/// Normalises a sample in its partial scan's frame (the model's pose frame, as `hint` picks
/// it) and builds inputs and targets; `None` when a missing-region model has fewer than
/// [`MIN_MISSING`] missing points to learn from.
pub fn prepare(
    partial: &[Point],
    complete: &[Point],
    missing: &[Point],
    hint: PoseHint,
    shapes: &Shapes,
) -> Result<Option<Item>, TrainError> {
    if shapes.target == Target::MissingRegion && missing.len() < MIN_MISSING {
        return Ok(None);
    }
    let transform = shapes.pose_frame.transform(partial, hint)?;
    let norm = |c: &[Point]| c.iter().map(|&p| transform.apply(p)).collect::<Vec<_>>();
    let (observed, complete, missing) = (norm(partial), norm(complete), norm(missing));
    let target = match shapes.target {
        Target::MissingRegion => &missing,
        Target::Complete => &complete,
    };
    Ok(Some(Item {
        scales: pyramid(&observed, &shapes.scales)?,
        fine: fps(target, shapes.fine)?,
        coarse: fps(target, shapes.coarse)?,
        medium: match shapes.medium {
            Some(n) => fps(target, n)?,
            None => Vec::new(),
        },
        transform,
        observed,
        complete,
        missing,
        holed: None,
    }))
}

/// [`prepare`] for a generated sample, whose hole always has points to learn from.
pub fn prepare_stream(sample: &StreamSample, shapes: &Shapes) -> Result<Item, TrainError> {
    let (partial, complete, missing) = (
        &sample.partial.points,
        &sample.complete.points,
        &sample.missing.points,
    );
    let item = prepare(partial, complete, missing, sample.hint, shapes)?.ok_or_else(|| {
        TrainError::Data(format!(
            "a generated {} sample has {} missing points, fewer than {MIN_MISSING}",
            sample.family,
            missing.len()
        ))
    })?;
    Ok(Item {
        holed: sample.holed(),
        ..item
    })
}

/// Stacks equally sized point lists into a `(B, N, 3)` tensor.
pub fn stack(clouds: &[&[Point]], device: &Device) -> Tensor<3> {
    let n = clouds.first().map_or(0, |c| c.len());
    let flat: Vec<f32> = clouds
        .iter()
        .flat_map(|c| c.iter().flatten().copied())
        .collect();
    Tensor::from_data(TensorData::new(flat, [clouds.len(), n, 3]), device)
}

/// A batch of items as tensors.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Input scales, finest first, each `(B, Nᵢ, 3)`.
    pub scales: Vec<Tensor<3>>,
    /// Final-level targets `(B, fine, 3)`.
    pub fine: Tensor<3>,
    /// Coarse targets.
    pub coarse: Tensor<3>,
    /// Medium targets, where the model has a medium level.
    pub medium: Option<Tensor<3>>,
    /// Per sample, whether it has a hole (`None`: unlabelled).
    pub holed: Vec<Option<bool>>,
}

impl Batch {
    /// Stacks `items` (all prepared with the same [`Shapes`]) on `device`.
    pub fn new(items: &[&Item], device: &Device) -> Self {
        let scales = (0..items.first().map_or(0, |i| i.scales.len()))
            .map(|s| {
                let clouds: Vec<&[Point]> = items.iter().map(|i| i.scales[s].as_slice()).collect();
                stack(&clouds, device)
            })
            .collect();
        let field = |f: fn(&Item) -> &[Point]| {
            let clouds: Vec<&[Point]> = items.iter().map(|i| f(i)).collect();
            stack(&clouds, device)
        };
        let has_medium = items.first().is_some_and(|i| !i.medium.is_empty());
        Self {
            scales,
            fine: field(|i| &i.fine),
            coarse: field(|i| &i.coarse),
            medium: has_medium.then(|| field(|i| &i.medium)),
            holed: items.iter().map(|i| i.holed).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, x0: f32) -> Vec<Point> {
        (0..n)
            .map(|i| [x0 + i as f32, (i % 3) as f32, 0.5])
            .collect()
    }

    #[test]
    fn prepare_normalises_in_the_partial_frame_and_sizes_every_level() {
        let partial = line(40, 0.0);
        let missing = line(10, 40.0);
        let complete: Vec<Point> = partial.iter().chain(&missing).copied().collect();
        let shapes = Shapes {
            scales: vec![64, 32, 16],
            coarse: 4,
            medium: Some(8),
            fine: 16,
            target: Target::MissingRegion,
            pose_frame: PoseFrame::Scan,
        };
        let item = prepare(&partial, &complete, &missing, PoseHint::None, &shapes)
            .unwrap()
            .unwrap();
        assert_eq!(
            item.scales.iter().map(Vec::len).collect::<Vec<_>>(),
            [64, 32, 16]
        );
        assert_eq!(
            (item.fine.len(), item.coarse.len(), item.medium.len()),
            (16, 4, 8)
        );
        let max_norm = item
            .observed
            .iter()
            .map(|p| p.iter().map(|c| c * c).sum::<f32>().sqrt())
            .fold(0.0, f32::max);
        assert!((max_norm - 1.0).abs() < 1e-5);
        // The missing region lies outside the partial scan's unit sphere.
        assert!(item.missing.iter().all(|p| p[0] > 0.9));
        let back = item.transform.invert(item.missing[0]);
        assert!((0..3).all(|k| (back[k] - missing[0][k]).abs() < 1e-3));
        assert!(
            prepare(&partial, &complete, &missing[..3], PoseHint::None, &shapes)
                .unwrap()
                .is_none()
        );
        let batch = Batch::new(&[&item, &item], &Device::flex());
        assert_eq!(batch.scales[1].dims(), [2, 32, 3]);
        assert_eq!(batch.medium.unwrap().dims(), [2, 8, 3]);
    }

    #[test]
    fn bad_clouds_and_directories_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("bad.bin"), [0u8; 13]).unwrap();
        assert!(matches!(
            read_cloud(&dir.path().join("bad.bin")),
            Err(TrainError::Data(_))
        ));
        assert!(SynthDataset::open(&dir.path().join("nope")).is_err());
        assert!(SynthDataset::open(dir.path()).is_err());
    }
}
