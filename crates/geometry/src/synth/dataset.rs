//! The dataset writer behind `aranet synth`: seeded, reproducible byte for byte.
//!
//! Layout (documented in `docs/synth.md`):
//!
//! ```text
//! DIR/manifest.json                     splits, spec, sample count, SHA-256 of the data
//! DIR/<family>/<id>/complete.bin        the complete cloud (raw f32le x y z, mm)
//! DIR/<family>/<id>/partial.bin         the corrupted scan
//! DIR/<family>/<id>/missing.bin         the removed region (may be empty)
//! DIR/<family>/<id>/meta.json           family, params, seeds, corruption, missing ratio
//! DIR/previews/<family>_<k>.png         complete | partial (+outliers) | missing
//! ```
//!
//! Each sample draws from its own ChaCha8 stream seeded from (dataset seed, family, index),
//! so samples do not depend on which other families or how many samples are generated.

use super::corrupt::{Corrupted, Corruption, CorruptionKind};
use super::parts::{PartFamily, sample_part};
use super::preview::{Layer, View, colors, render};
use super::{Span, SynthError};
use crate::cloud::PointCloud;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::json;
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// File extension of the cloud files, matching [`write_cloud`].
pub const CLOUD_EXT: &str = "bin";

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSpec {
    /// Samples per family.
    pub per_family: usize,
    /// Dataset seed.
    pub seed: u64,
    /// Points per complete cloud (PF-Net: 2048).
    pub points: usize,
    /// Families to include.
    pub families: Vec<PartFamily>,
    /// Train, validation and test shares (summing to 1), applied per family.
    pub splits: [f64; 3],
    /// Corruption kinds, one drawn uniformly per sample.
    pub corruptions: Vec<CorruptionKind>,
    /// Severity range, drawn uniformly per sample.
    pub severity: Span,
    /// Preview images per family (the first samples of each).
    pub previews_per_family: usize,
}

impl Default for DatasetSpec {
    fn default() -> Self {
        Self {
            per_family: 100,
            seed: 0,
            points: 2048,
            families: PartFamily::ALL.to_vec(),
            splits: [0.8, 0.1, 0.1],
            corruptions: CorruptionKind::ALL.to_vec(),
            severity: Span(0.2, 0.8),
            previews_per_family: 3,
        }
    }
}

impl DatasetSpec {
    fn validate(&self) -> Result<(), SynthError> {
        let bad = |m: &str| Err(SynthError::InvalidSpec(m.to_string()));
        if self.points == 0 {
            return Err(SynthError::ZeroPoints);
        }
        if self.per_family == 0 || self.families.is_empty() || self.corruptions.is_empty() {
            return bad("need at least one family, one corruption and one sample per family");
        }
        let sum: f64 = self.splits.iter().sum();
        if self.splits.iter().any(|s| s.is_nan() || *s < 0.0) || (sum - 1.0).abs() > 1e-6 {
            return bad("split shares must be ≥ 0 and sum to 1");
        }
        let Span(lo, hi) = self.severity;
        if !(0.0..=1.0).contains(&lo) || !(0.0..=1.0).contains(&hi) || lo > hi {
            return bad("severity range must lie in [0, 1] with lo ≤ hi");
        }
        Ok(())
    }
}

/// Progress report after each sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Samples written so far.
    pub done: usize,
    /// Samples in total.
    pub total: usize,
    /// Family of the sample just written.
    pub family: PartFamily,
}

/// What [`generate`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSummary {
    /// Samples written.
    pub samples: usize,
    /// Path of `manifest.json`.
    pub manifest: PathBuf,
    /// SHA-256 (hex) over every sample file, in path order.
    pub sha256: String,
}

/// Writes a cloud as raw little-endian f32 triplets (12 bytes per point) to `stem.bin` and
/// returns the file name; the single place to change when clouds should be written as PLY.
pub fn write_cloud(stem: &Path, cloud: &PointCloud) -> Result<PathBuf, SynthError> {
    let path = stem.with_extension(CLOUD_EXT);
    let bytes: Vec<u8> = cloud
        .points
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    write_file(&path, &bytes)?;
    Ok(path)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    std::fs::write(path, bytes).map_err(|source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn create_dir(path: &Path) -> Result<(), SynthError> {
    std::fs::create_dir_all(path).map_err(|source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// SplitMix64's finaliser: decorrelates the seeds of sub-streams from their parent's.
pub(crate) fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of sample `index` of `family` in a dataset seeded with `seed`.
pub fn sample_seed(seed: u64, family: PartFamily, index: usize) -> u64 {
    let f = PartFamily::ALL
        .iter()
        .position(|&g| g == family)
        .unwrap_or(0) as u64;
    mix(mix(mix(seed) ^ f) ^ index as u64)
}

/// Generates the dataset of `spec` under `out`, calling `progress` after each sample.
pub fn generate(
    out: &Path,
    spec: &DatasetSpec,
    mut progress: impl FnMut(Progress),
) -> Result<DatasetSummary, SynthError> {
    spec.validate()?;
    let previews = out.join("previews");
    create_dir(&previews)?;
    let total = spec.per_family * spec.families.len();
    let mut hasher = Sha256::new();
    let mut splits: [Vec<String>; 3] = Default::default();
    let mut done = 0;
    for &family in &spec.families {
        let mut ids = Vec::with_capacity(spec.per_family);
        for index in 0..spec.per_family {
            let id = format!("{family}/{index:05}");
            let dir = out.join(&id);
            create_dir(&dir)?;
            let seed = sample_seed(spec.seed, family, index);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let part = sample_part(family, spec.points, &mut rng)?;
            let kind = spec.corruptions[rng.random_range(0..spec.corruptions.len())];
            let severity = spec.severity.sample(&mut rng);
            let corruption = Corruption::with_severity(kind, severity, &mut rng)?;
            let corrupted = corruption.apply(&part.cloud, &mut rng)?;
            let mut files = Vec::new();
            for (stem, cloud) in [
                ("complete", &part.cloud),
                ("partial", &corrupted.partial),
                ("missing", &corrupted.missing),
            ] {
                files.push(write_cloud(&dir.join(stem), cloud)?);
            }
            let meta = json!({
                "id": id,
                "family": family,
                "seed": seed,
                "units": "mm",
                "cloud_format": "f32le xyz, 12 bytes per point",
                "params": part.params,
                "corruption": corruption,
                "severity": severity,
                "description": corrupted.description,
                "points": {
                    "complete": part.cloud.len(),
                    "partial": corrupted.partial.len(),
                    "missing": corrupted.missing.len(),
                },
                "missing_ratio": corrupted.missing_ratio,
                "outliers_added": corrupted.outliers_added(),
                "outlier_indices": corrupted.outliers,
            });
            let meta_path = dir.join("meta.json");
            write_file(&meta_path, serde_json::to_string_pretty(&meta)?.as_bytes())?;
            files.push(meta_path);
            for f in &files {
                let rel = f
                    .strip_prefix(out)
                    .unwrap_or(f)
                    .to_string_lossy()
                    .replace('\\', "/");
                let bytes = std::fs::read(f).map_err(|source| SynthError::Io {
                    path: f.clone(),
                    source,
                })?;
                hasher.update((rel.len() as u64).to_le_bytes());
                hasher.update(rel.as_bytes());
                hasher.update((bytes.len() as u64).to_le_bytes());
                hasher.update(&bytes);
            }
            if index < spec.previews_per_family {
                preview(&part.cloud, &corrupted)
                    .write_png(&previews.join(format!("{family}_{index}.png")))?;
            }
            ids.push(id);
            done += 1;
            progress(Progress {
                done,
                total,
                family,
            });
        }
        // Per-family split, so every family appears in every split in the same proportions.
        let mut rng = ChaCha8Rng::seed_from_u64(sample_seed(!spec.seed, family, usize::MAX));
        ids.shuffle(&mut rng);
        let n = ids.len() as f64;
        let train = (spec.splits[0] * n).round() as usize;
        let val = ((spec.splits[1] * n).round() as usize).min(ids.len() - train);
        let mut rest = ids.into_iter();
        splits[0].extend(rest.by_ref().take(train));
        splits[1].extend(rest.by_ref().take(val));
        splits[2].extend(rest);
    }
    for s in &mut splits {
        s.sort();
    }
    let sha256: String = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    let [train, val, test] = splits;
    let manifest = json!({
        "format": "aranet-synth/1",
        "units": "mm",
        "cloud_format": "f32le xyz, 12 bytes per point",
        "seed": spec.seed,
        "points": spec.points,
        "per_family": spec.per_family,
        "families": spec.families,
        "corruptions": spec.corruptions,
        "severity": [spec.severity.0, spec.severity.1],
        "split_shares": spec.splits,
        "samples": total,
        "sha256": sha256,
        "splits": { "train": train, "val": val, "test": test },
    });
    let manifest_path = out.join("manifest.json");
    write_file(
        &manifest_path,
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    Ok(DatasetSummary {
        samples: total,
        manifest: manifest_path,
        sha256,
    })
}

/// Three panels: complete | partial with outliers | missing over a faint partial.
pub fn preview(complete: &PointCloud, corrupted: &Corrupted) -> super::preview::Image {
    let outliers = corrupted.partial.select(&corrupted.outliers);
    let panels = vec![
        vec![Layer {
            cloud: complete,
            color: colors::COMPLETE,
        }],
        vec![
            Layer {
                cloud: &corrupted.partial,
                color: colors::PARTIAL,
            },
            Layer {
                cloud: &outliers,
                color: colors::OUTLIER,
            },
        ],
        vec![
            Layer {
                cloud: &corrupted.partial,
                color: colors::CONTEXT,
            },
            Layer {
                cloud: &corrupted.missing,
                color: colors::MISSING,
            },
        ],
    ];
    render(&panels, 256, View::default(), "mm")
}
