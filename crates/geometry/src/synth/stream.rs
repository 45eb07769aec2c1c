//! Training samples generated on the fly: a fresh part and a fresh corruption for every
//! (seed, split, epoch, index), so a run never sees the same (part, corruption) twice and a
//! resumed run sees exactly the samples it would have seen (docs/training.md, "Data").
//!
//! The corruption of a sample is drawn from a [`CorruptionMix`]: a table of shares over the
//! kinds of [`Hole`] — weighted towards localised holes (PF-Net's viewpoint crops, crops from
//! random directions, fixture and self-occlusion), scattered removals rare — and, on a share
//! of the samples, an input-only [`InputNoise`] on top (jitter, spatter or a density change),
//! which alters the scan but never the target. The target is the hole's removed points. A
//! mix may also hold [`Hole::SingleView`]: the part scanned from one random camera, the hole
//! everything that camera cannot see.
//!
//! Validation and test parts do not depend on the epoch: they are fixed per index, with their
//! own seed streams. [`SampleStream::pfnet_crop`] cuts them by PF-Net's protocol (one of its
//! five viewpoints, a fixed share of the points).
//!
//! A [`RealPool`] mixes real third-party shapes into the train and val samples: a share of the
//! indices draws one of the pool's meshes instead of a generated part (its train shapes for
//! training, its val shapes for validation; its held-out test sources never).

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, UnitSphere};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::corrupt::{Corruption, CorruptionKind};
use super::dataset::mix;
use super::parts::{PartFamily, SampledPart, sample_part};
use super::protocol::{Pose, Rotation, ScanProtocol, protocol_scan, rotate_mesh};
use super::view::{ViewScanConfig, scan_view};
use super::{Span, SynthError};
use crate::cloud::PointCloud;
use crate::cloud::crop::PFNET_VIEWPOINTS;
use crate::cloud::mesh::TriangleMesh;
use crate::cloud::normalize::PoseHint;
use crate::io::ReadLimits;
use crate::io::datasets::Split;
use crate::io::datasets::real::RealShapes;
use crate::io::off::read_off_path;

/// The generator's version: it changes whenever the samples drawn for a seed change, so the
/// version and the seed name a stream's data as a dataset's SHA-256 names a directory's.
pub const STREAM_VERSION: &str = "aranet-synth-stream/2";

/// Fewest removed points a generated sample has; a draw that removes fewer is drawn again.
pub const MIN_HOLE_POINTS: usize = 8;

/// Draws per sample before [`SampleStream::sample`] gives up on reaching [`MIN_HOLE_POINTS`].
const MAX_DRAWS: usize = 16;

/// Dense surface samples of a [`Hole::SingleView`] scan per point of the complete part: the
/// camera sees about a third of them after the falloffs, more than the model's input takes.
pub const VIEW_SAMPLES_PER_POINT: usize = 8;

/// How a generated sample's hole is made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hole {
    /// PF-Net's crop: the points nearest to one of its five viewpoints.
    PfnetCrop,
    /// The same crop from a uniformly random direction.
    RandomCrop,
    /// Fixture or clamp boxes hiding parts of the surface.
    FixtureOcclusion,
    /// Surfaces the scanner stations cannot see.
    SelfOcclusion,
    /// Points missing all over: sparsity or non-uniform density, no hole.
    Scattered,
    /// Nothing missing: the whole part is scanned, and the target is the part itself, so a
    /// missing-region model learns to put its points on the surface of a complete scan, where
    /// the service's surface filter drops them (docs/decisions.md, D-train-11).
    Whole,
    /// A single view from a random camera outside the part ([`ViewScanConfig::scanner`]):
    /// everything the camera cannot see is the hole, the far side included — a scanner's
    /// one-station scan.
    SingleView,
}

impl Hole {
    /// Every kind, in a fixed order.
    pub const ALL: [Hole; 7] = [
        Hole::PfnetCrop,
        Hole::RandomCrop,
        Hole::FixtureOcclusion,
        Hole::SelfOcclusion,
        Hole::Scattered,
        Hole::Whole,
        Hole::SingleView,
    ];

    /// The kind's name (`pfnet_crop`, …).
    pub fn name(self) -> &'static str {
        match self {
            Hole::PfnetCrop => "pfnet_crop",
            Hole::RandomCrop => "random_crop",
            Hole::FixtureOcclusion => "fixture_occlusion",
            Hole::SelfOcclusion => "self_occlusion",
            Hole::Scattered => "scattered",
            Hole::Whole => "whole",
            Hole::SingleView => "single_view",
        }
    }
}

/// An input-only change on top of a hole.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InputNoise {
    /// Gaussian vibration jitter.
    Jitter,
    /// Welding-spatter outliers.
    Spatter,
    /// Density falling away from a scanner.
    Density,
}

impl InputNoise {
    /// Every kind, in a fixed order (drawn uniformly).
    pub const ALL: [InputNoise; 3] = [InputNoise::Jitter, InputNoise::Spatter, InputNoise::Density];

    fn corruption_kind(self) -> CorruptionKind {
        match self {
            InputNoise::Jitter => CorruptionKind::VibrationJitter,
            InputNoise::Spatter => CorruptionKind::WeldingSpatter,
            InputNoise::Density => CorruptionKind::NonUniformDensity,
        }
    }
}

/// One row of the mix: a kind of hole and its share of the samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HoleShare {
    /// The kind of hole.
    pub hole: Hole,
    /// Its share of the samples (the shares sum to 1).
    pub share: f64,
}

/// What corruption a generated sample gets; [`Default`] is the table of docs/training.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CorruptionMix {
    /// The kinds of hole and their shares.
    pub holes: Vec<HoleShare>,
    /// Share of the points a crop removes (PF-Net's and random ones), drawn uniformly.
    pub crop_ratio: Span,
    /// Severity of fixture and self-occlusion and of scattered removals
    /// ([`Corruption::with_severity`]).
    pub severity: Span,
    /// Share of the samples that get an input-only noise on top of their hole.
    pub noise_share: f64,
    /// Severity of the input-only noise.
    pub noise_severity: Span,
}

impl Default for CorruptionMix {
    fn default() -> Self {
        let row = |hole, share| HoleShare { hole, share };
        Self {
            holes: vec![
                row(Hole::PfnetCrop, 0.38),
                row(Hole::RandomCrop, 0.24),
                row(Hole::FixtureOcclusion, 0.14),
                row(Hole::SelfOcclusion, 0.14),
                row(Hole::Scattered, 0.05),
                row(Hole::Whole, 0.05),
            ],
            crop_ratio: Span(0.1, 0.5),
            severity: Span(0.4, 1.0),
            noise_share: 0.3,
            noise_severity: Span(0.1, 0.5),
        }
    }
}

/// One drawn corruption: the hole and, maybe, the noise on top.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// The kind of hole.
    pub hole: Hole,
    /// The corruption that makes it (applied to the complete part); none for [`Hole::Whole`]
    /// and [`Hole::SingleView`] (the scanner, not a corruption, makes that one).
    pub corruption: Option<Corruption>,
    /// The input-only noise and its corruption (applied to the scan alone).
    pub noise: Option<(InputNoise, Corruption)>,
}

impl CorruptionMix {
    /// Checks that the shares are finite, ≥ 0 and sum to 1, and the ranges lie in [0, 1].
    pub fn validate(&self) -> Result<(), SynthError> {
        let bad = |m: &str| Err(SynthError::InvalidSpec(m.to_string()));
        let sum: f64 = self.holes.iter().map(|h| h.share).sum();
        if self.holes.iter().any(|h| h.share.is_nan() || h.share < 0.0) || (sum - 1.0).abs() > 1e-6
        {
            return bad("hole shares must be ≥ 0 and sum to 1");
        }
        let unit = |s: Span| (0.0..=1.0).contains(&s.0) && (0.0..=1.0).contains(&s.1) && s.0 <= s.1;
        if ![self.crop_ratio, self.severity, self.noise_severity]
            .into_iter()
            .all(unit)
            || !(0.0..=1.0).contains(&self.noise_share)
        {
            return bad("crop ratio, severities and the noise share must lie in [0, 1]");
        }
        Ok(())
    }

    /// Draws one corruption.
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> Result<Draw, SynthError> {
        let u: f64 = rng.random();
        let mut below = 0.0;
        let hole = self
            .holes
            .iter()
            .find(|h| {
                below += h.share;
                u < below
            })
            .or(self.holes.last())
            .ok_or_else(|| SynthError::InvalidSpec("the mix has no holes".into()))?
            .hole;
        let corruption = match hole {
            Hole::PfnetCrop => Some(Corruption::ViewpointCrop {
                viewpoint: rng.random_range(0..PFNET_VIEWPOINTS.len()),
                ratio: self.crop_ratio.sample(rng),
            }),
            Hole::RandomCrop => Some(Corruption::PointCrop {
                centre: UnitSphere.sample(rng),
                ratio: self.crop_ratio.sample(rng),
            }),
            Hole::FixtureOcclusion | Hole::SelfOcclusion | Hole::Scattered => {
                let kind = match hole {
                    Hole::FixtureOcclusion => CorruptionKind::FixtureOcclusion,
                    Hole::SelfOcclusion => CorruptionKind::SelfOcclusion,
                    _ if rng.random_bool(0.5) => CorruptionKind::Sparsity,
                    _ => CorruptionKind::NonUniformDensity,
                };
                let severity = self.severity.sample(rng);
                Some(Corruption::with_severity(kind, severity, rng)?)
            }
            Hole::Whole | Hole::SingleView => None,
        };
        let noise = if rng.random_bool(self.noise_share) {
            let kind = InputNoise::ALL[rng.random_range(0..InputNoise::ALL.len())];
            let severity = self.noise_severity.sample(rng);
            let c = Corruption::with_severity(kind.corruption_kind(), severity, rng)?;
            Some((kind, c))
        } else {
            None
        };
        Ok(Draw {
            hole,
            corruption,
            noise,
        })
    }
}

/// Which seed stream a sample comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StreamSplit {
    /// Training parts: fresh for every epoch.
    Train,
    /// Validation parts: fixed per index.
    Val,
    /// Test parts: fixed per index.
    Test,
}

impl StreamSplit {
    fn salt(self) -> u64 {
        match self {
            StreamSplit::Train => 1,
            StreamSplit::Val => 2,
            StreamSplit::Test => 3,
        }
    }
}

/// Real shapes mixed into a stream's train and val samples (`data/real/fetch.py`'s output;
/// only its train and val shapes are listed, never its held-out test sources).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RealPool {
    /// The fetch output directory the files are relative to.
    pub root: PathBuf,
    /// Share of the train and val samples that are real shapes, in [0, 1].
    pub share: f64,
    /// The first 16 hex digits of the SHA-256 of the manifest: the pool's identity.
    pub manifest: String,
    /// The train shapes' ids and mesh files, in manifest order.
    pub train: Vec<(String, PathBuf)>,
    /// The val shapes' ids and mesh files, in manifest order.
    pub val: Vec<(String, PathBuf)>,
}

impl RealPool {
    /// The train and val shapes of the fetch output at `root`, drawn on a `share` of the samples.
    pub fn open(root: &Path, share: f64) -> Result<Self, SynthError> {
        let bad =
            |m: String| SynthError::InvalidSpec(format!("real shapes {}: {m}", root.display()));
        if !(0.0..=1.0).contains(&share) {
            return Err(bad(format!("share {share} is not in [0, 1]")));
        }
        let shapes = RealShapes::open(root).map_err(|e| bad(e.to_string()))?;
        let manifest = std::fs::read(root.join("manifest.json")).map_err(|e| bad(e.to_string()))?;
        let digest = Sha256::digest(&manifest);
        let list = |split: Split| -> Vec<(String, PathBuf)> {
            shapes
                .split(split)
                .into_iter()
                .map(|s| (s.id.clone(), s.file.clone()))
                .collect()
        };
        let pool = Self {
            root: root.to_path_buf(),
            share,
            manifest: digest[..8].iter().map(|b| format!("{b:02x}")).collect(),
            train: list(Split::Train),
            val: list(Split::Val),
        };
        if share > 0.0 && (pool.train.is_empty() || pool.val.is_empty()) {
            return Err(bad("no train or no val shape".into()));
        }
        Ok(pool)
    }

    /// The shapes a split draws from (none for test).
    fn shapes(&self, split: StreamSplit) -> &[(String, PathBuf)] {
        match split {
            StreamSplit::Train => &self.train,
            StreamSplit::Val => &self.val,
            StreamSplit::Test => &[],
        }
    }
}

/// A generated sample, in millimetres.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSample {
    /// The family of the sample's index (for a real shape, the family whose slot it took).
    pub family: PartFamily,
    /// The real shape's id, when the sample is one of the pool's ([`RealPool`]).
    pub real: Option<String>,
    /// The complete part.
    pub complete: PointCloud,
    /// What the scanner delivers: the part less its hole, with the input noise on top.
    pub partial: PointCloud,
    /// The hole's points (the target of a missing-region model); the whole part for
    /// [`Hole::Whole`].
    pub missing: PointCloud,
    /// The kind of hole.
    pub hole: Hole,
    /// The input-only noise, if any.
    pub noise: Option<InputNoise>,
    /// The complete part's surface mesh (mm), in the pose of `complete`.
    pub mesh: TriangleMesh,
    /// What a caller would know of the sample's pose ([`SampleStream::hints`]).
    pub hint: PoseHint,
}

/// Smallest share of the part an occlusion must remove to count as a hole for
/// [`StreamSample::holed`].
pub const MIN_HOLE_SHARE: f64 = 0.05;

impl StreamSample {
    /// Whether the scan has a hole to complete, as the hole gate learns it: `Some(false)` for
    /// a whole scan, `Some(true)` for crops and for occlusions removing at least
    /// [`MIN_HOLE_SHARE`] of the part, `None` where either answer is right (scattered
    /// removals, smaller occlusions).
    pub fn holed(&self) -> Option<bool> {
        let share = self.missing.len() as f64 / self.complete.len().max(1) as f64;
        match self.hole {
            Hole::Whole => Some(false),
            Hole::Scattered => None,
            Hole::FixtureOcclusion | Hole::SelfOcclusion if share < MIN_HOLE_SHARE => None,
            Hole::PfnetCrop
            | Hole::RandomCrop
            | Hole::FixtureOcclusion
            | Hole::SelfOcclusion
            | Hole::SingleView => Some(true),
        }
    }
}

/// The parts and corruptions of a run, drawn from a seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleStream {
    /// The stream's seed.
    pub seed: u64,
    /// Families, cycled over the sample index (sample `i` is of `families[i % len]`).
    pub families: Vec<PartFamily>,
    /// Points per complete part (PF-Net: 2048).
    pub points: usize,
    /// The corruptions.
    pub mix: CorruptionMix,
    /// How every sample (and every val crop) is turned about its part's centroid after the
    /// cut, by a rotation of its own (canonical: as the generator builds it).
    #[serde(default)]
    pub pose: Pose,
    /// Real shapes mixed in (none: generated parts only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub real: Option<RealPool>,
    /// Shares of the samples that carry a pose hint (none: no sample does).
    #[serde(default, skip_serializing_if = "HintShares::is_none")]
    pub hints: HintShares,
}

/// Shares of a stream's samples that carry a pose hint, each in [0, 1], together at most 1:
/// `canonical` samples stay in the generator's pose (a fixture holds them) and say so, `up`
/// samples are turned by the stream's pose and carry their upward direction; the rest carry
/// none.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct HintShares {
    /// Share of samples in the canonical pose with [`PoseHint::Canonical`].
    pub canonical: f64,
    /// Share of samples with [`PoseHint::Up`].
    pub up: f64,
}

impl HintShares {
    /// Whether no sample carries a hint.
    pub fn is_none(&self) -> bool {
        self.canonical == 0.0 && self.up == 0.0
    }

    /// Checks each share is in [0, 1] and that they sum to at most 1.
    pub fn validate(&self) -> Result<(), SynthError> {
        let share = |s: f64| (0.0..=1.0).contains(&s);
        if share(self.canonical) && share(self.up) && self.canonical + self.up <= 1.0 {
            Ok(())
        } else {
            Err(SynthError::InvalidSpec(format!(
                "pose hint shares must lie in [0, 1] and sum to at most 1, got canonical {} and up {}",
                self.canonical, self.up
            )))
        }
    }
}

impl SampleStream {
    /// A stream of `points`-point parts of every family, with the default mix.
    pub fn new(seed: u64, points: usize) -> Self {
        Self {
            seed,
            families: PartFamily::ALL.to_vec(),
            points,
            mix: CorruptionMix::default(),
            pose: Pose::Canonical,
            real: None,
            hints: HintShares::default(),
        }
    }

    /// Checks the families, point count and mix.
    pub fn validate(&self) -> Result<(), SynthError> {
        if self.points == 0 {
            return Err(SynthError::ZeroPoints);
        }
        if self.families.is_empty() {
            return Err(SynthError::InvalidSpec("a stream needs a family".into()));
        }
        self.hints.validate()?;
        self.mix.validate()
    }

    /// Names the stream's data, as a dataset's SHA-256 names a directory: the generator's
    /// version, the seed, and the first 16 hex digits of the SHA-256 of the families, point
    /// count and mix (as JSON), and the pose, real shapes and pose hints where there are any.
    pub fn fingerprint(&self) -> String {
        let mut setup = serde_json::json!({"families": self.families, "points": self.points,
            "mix": self.mix});
        if self.pose != Pose::Canonical {
            setup["pose"] = serde_json::json!(self.pose);
        }
        if let Some(pool) = &self.real {
            setup["real"] = serde_json::json!({"manifest": pool.manifest, "share": pool.share});
        }
        if !self.hints.is_none() {
            setup["hints"] = serde_json::json!(self.hints);
        }
        let digest = Sha256::digest(setup.to_string().as_bytes());
        let hex: String = digest[..8].iter().map(|b| format!("{b:02x}")).collect();
        format!("{STREAM_VERSION} seed {} setup {hex}", self.seed)
    }

    /// The random stream of sample `index` of `split` in `epoch` (ignored but for training).
    fn rng(&self, split: StreamSplit, epoch: u64, index: u64) -> ChaCha8Rng {
        let epoch = if split == StreamSplit::Train {
            epoch
        } else {
            0
        };
        let seed = mix(mix(mix(mix(self.seed) ^ split.salt()) ^ epoch) ^ index);
        ChaCha8Rng::seed_from_u64(seed)
    }

    /// `sample` turned by the stream's pose, with a rotation drawn from its own random stream
    /// (the draws of the part and its corruption are those of the canonical stream), and its
    /// pose hint drawn from another ([`Self::hints`]).
    fn turned(
        &self,
        sample: StreamSample,
        split: StreamSplit,
        epoch: u64,
        index: u64,
    ) -> Result<StreamSample, SynthError> {
        let hint_draw = (!self.hints.is_none()).then(|| {
            let mut own = self.rng(split, epoch, index);
            own.set_stream(3);
            own.random::<f64>()
        });
        let hinted = |up: [f64; 3]| match hint_draw {
            Some(u) if u < self.hints.canonical => PoseHint::Canonical,
            Some(u) if u < self.hints.canonical + self.hints.up => PoseHint::Up(up),
            _ => PoseHint::None,
        };
        let hint = hinted([0.0, 0.0, 1.0]);
        if self.pose == Pose::Canonical || hint == PoseHint::Canonical {
            return Ok(StreamSample { hint, ..sample });
        }
        let mut rng = self.rng(split, epoch, index);
        rng.set_stream(1);
        let rotation: Rotation = self.pose.draw(&mut rng);
        let centre = crate::cloud::normalize::Transform::fit(&sample.complete.points)?.centroid;
        let turn = |c: &PointCloud| {
            PointCloud::from_points(
                c.points
                    .iter()
                    .map(|&p| rotation.apply_about(p, centre))
                    .collect(),
            )
        };
        Ok(StreamSample {
            complete: turn(&sample.complete),
            partial: turn(&sample.partial),
            missing: turn(&sample.missing),
            mesh: rotate_mesh(&sample.mesh, &rotation, centre),
            hint: hinted(rotation.up()),
            ..sample
        })
    }

    /// The part of sample `index`: one of the real pool's shapes on its share of the indices
    /// (drawn from a random stream of its own), else a generated part of the index's family
    /// drawn from `rng`; its mesh, `points` samples on it, and the real shape's id.
    fn draw_part(
        &self,
        split: StreamSplit,
        epoch: u64,
        index: u64,
        rng: &mut ChaCha8Rng,
    ) -> Result<(TriangleMesh, PointCloud, Option<String>), SynthError> {
        if let Some(pool) = self.real.as_ref().filter(|p| !p.shapes(split).is_empty()) {
            let mut own = self.rng(split, epoch, index);
            own.set_stream(2);
            if own.random::<f64>() < pool.share {
                let shapes = pool.shapes(split);
                let (id, file) = &shapes[own.random_range(0..shapes.len())];
                let path = pool.root.join(file);
                let mesh = read_off_path(&path, &ReadLimits::default()).map_err(|e| {
                    SynthError::InvalidSpec(format!("real shape {}: {e}", path.display()))
                })?;
                let cloud = mesh.sample_surface(self.points, &mut own);
                cloud.validate()?;
                if cloud.is_empty() {
                    return Err(crate::cloud::CloudError::Empty.into());
                }
                return Ok((mesh, cloud, Some(id.clone())));
            }
        }
        let SampledPart { mesh, cloud, .. } = sample_part(self.family(index), self.points, rng)?;
        Ok((mesh, cloud, None))
    }

    fn family(&self, index: u64) -> PartFamily {
        self.families[(index % self.families.len() as u64) as usize]
    }

    /// Sample `index` of `split` in `epoch`: a fresh part, a corruption from the mix (drawn
    /// again while it removes fewer than [`MIN_HOLE_POINTS`] points), the noise on the scan.
    pub fn sample(
        &self,
        split: StreamSplit,
        epoch: u64,
        index: u64,
    ) -> Result<StreamSample, SynthError> {
        self.validate()?;
        let mut rng = self.rng(split, epoch, index);
        let family = self.family(index);
        let (mesh, complete, real) = self.draw_part(split, epoch, index, &mut rng)?;
        for _ in 0..MAX_DRAWS {
            let draw = self.mix.draw(&mut rng)?;
            let (scan, missing) = match (&draw.corruption, draw.hole) {
                (Some(hole), _) => {
                    let holed = hole.apply(&complete, &mut rng)?;
                    (holed.partial, holed.missing)
                }
                (None, Hole::SingleView) => {
                    let samples = VIEW_SAMPLES_PER_POINT * self.points;
                    let view = scan_view(&mesh, &ViewScanConfig::scanner(samples), &mut rng)?;
                    if view.scan.len() < MIN_HOLE_POINTS {
                        continue;
                    }
                    (
                        PointCloud::from_points(view.scan),
                        PointCloud::from_points(view.hidden),
                    )
                }
                (None, _) => (complete.clone(), complete.clone()),
            };
            if missing.len() < MIN_HOLE_POINTS {
                continue;
            }
            let partial = match &draw.noise {
                Some((_, noise)) => noise.apply(&scan, &mut rng)?.partial,
                None => scan,
            };
            let sample = StreamSample {
                family,
                real,
                complete,
                partial,
                missing,
                hole: draw.hole,
                noise: draw.noise.map(|(kind, _)| kind),
                mesh,
                hint: PoseHint::None,
            };
            return self.turned(sample, split, epoch, index);
        }
        Err(SynthError::InvalidSpec(format!(
            "no draw of {MAX_DRAWS} removed {MIN_HOLE_POINTS} points of {family} part {index}"
        )))
    }

    /// Generated part `index` of `split`: the part [`Self::sample`] draws there, before any
    /// corruption, where the index is not a real shape's.
    pub fn part(&self, split: StreamSplit, index: u64) -> Result<SampledPart, SynthError> {
        self.validate()?;
        sample_part(
            self.family(index),
            self.points,
            &mut self.rng(split, 0, index),
        )
    }

    /// Part `index` of `split` (the part [`Self::sample`] gives there) cut by PF-Net's
    /// protocol: the `ratio` share of its points nearest to viewpoint `index % 5` removed,
    /// nothing else changed (then turned by the stream's pose).
    pub fn pfnet_crop(
        &self,
        split: StreamSplit,
        index: u64,
        ratio: f64,
    ) -> Result<StreamSample, SynthError> {
        self.validate()?;
        let (mesh, cloud, real) =
            self.draw_part(split, 0, index, &mut self.rng(split, 0, index))?;
        // PF-Net's protocol draws nothing at random.
        let mut unused = ChaCha8Rng::seed_from_u64(0);
        let scan = protocol_scan(
            &mesh,
            &cloud,
            index,
            ratio,
            &ScanProtocol::PFNET,
            &mut unused,
        )?;
        let sample = StreamSample {
            family: self.family(index),
            real,
            complete: scan.complete,
            partial: scan.partial,
            missing: scan.missing,
            mesh: scan.mesh,
            hole: Hole::PfnetCrop,
            noise: None,
            hint: PoseHint::None,
        };
        self.turned(sample, split, 0, index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn protocols_turn_cut_and_noise_the_same_part() {
        use super::super::protocol::{Cut, Pose};
        let stream = SampleStream::new(7, 512);
        let dist =
            |c: &PointCloud, a: usize, b: usize| crate::cloud::dist_sq(&c.points[a], &c.points[b]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for index in 0..8 {
            let canonical = stream.pfnet_crop(StreamSplit::Test, index, 0.25).unwrap();
            let part = stream.part(StreamSplit::Test, index).unwrap();
            assert_eq!(part.cloud, canonical.complete);
            for pose in Pose::ALL {
                let protocol = ScanProtocol {
                    pose,
                    cut: Cut::Random,
                    noise: 0.01,
                };
                let s = protocol_scan(&part.mesh, &part.cloud, index, 0.25, &protocol, &mut rng)
                    .unwrap();
                assert_eq!(s.missing.len(), 128, "{pose:?}");
                assert_eq!(s.partial.len(), 512 - 128);
                // The same part, turned: distances between its points are kept.
                for (a, b) in [(0, 1), (5, 400), (17, 311)] {
                    let (x, y) = (dist(&s.complete, a, b), dist(&canonical.complete, a, b));
                    assert!((x - y).abs() <= 1e-3 * y.max(1.0), "{pose:?}: {x} vs {y}");
                }
                assert_eq!(s.mesh.triangles, canonical.mesh.triangles);
                assert_eq!(pose == Pose::Canonical, s.complete == canonical.complete);
                // Missing points are the part's own; the noise is on the scan only.
                let kept = s
                    .partial
                    .points
                    .iter()
                    .filter(|p| s.complete.points.contains(p));
                assert_eq!(kept.count(), 0, "every scan point is moved by the noise");
                assert!(
                    s.missing
                        .points
                        .iter()
                        .all(|p| s.complete.points.contains(p))
                );
            }
        }
        let bad = ScanProtocol {
            noise: -1.0,
            ..ScanProtocol::PFNET
        };
        let part = stream.part(StreamSplit::Test, 0).unwrap();
        assert!(protocol_scan(&part.mesh, &part.cloud, 0, 0.25, &bad, &mut rng).is_err());
    }

    #[test]
    fn ten_thousand_draws_follow_the_table() {
        let mix = CorruptionMix::default();
        mix.validate().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 10_000;
        let mut holes: HashMap<Hole, usize> = HashMap::new();
        let mut noise: HashMap<InputNoise, usize> = HashMap::new();
        for _ in 0..n {
            let d = mix.draw(&mut rng).unwrap();
            *holes.entry(d.hole).or_default() += 1;
            match &d.corruption {
                Some(
                    Corruption::ViewpointCrop { ratio, .. } | Corruption::PointCrop { ratio, .. },
                ) => {
                    assert!(mix.crop_ratio.contains(*ratio), "{ratio}");
                    assert!(matches!(d.hole, Hole::PfnetCrop | Hole::RandomCrop));
                }
                Some(Corruption::FixtureOcclusion { .. }) => {
                    assert_eq!(d.hole, Hole::FixtureOcclusion)
                }
                Some(Corruption::SelfOcclusion { .. }) => assert_eq!(d.hole, Hole::SelfOcclusion),
                Some(Corruption::Sparsity { .. } | Corruption::NonUniformDensity { .. }) => {
                    assert_eq!(d.hole, Hole::Scattered)
                }
                Some(other) => panic!("a hole made by {other}"),
                None => assert_eq!(d.hole, Hole::Whole),
            }
            if let Some((kind, _)) = d.noise {
                *noise.entry(kind).or_default() += 1;
            }
        }
        // Each count within 4 standard errors of its share.
        let near = |count: usize, share: f64| {
            let sd = (n as f64 * share * (1.0 - share)).sqrt();
            (count as f64 - n as f64 * share).abs() <= 4.0 * sd
        };
        for row in &mix.holes {
            let c = holes.get(&row.hole).copied().unwrap_or(0);
            assert!(near(c, row.share), "{}: {c} of {n}", row.hole.name());
        }
        let noisy: usize = noise.values().sum();
        assert!(near(noisy, mix.noise_share), "noise on {noisy} of {n}");
        for kind in InputNoise::ALL {
            let c = noise.get(&kind).copied().unwrap_or(0);
            assert!(near(c, mix.noise_share / 3.0), "{kind:?}: {c}");
        }
        // Localised holes dominate; scattered removals and whole scans are rare.
        for rare in [Hole::Scattered, Hole::Whole] {
            let c = holes.get(&rare).copied().unwrap_or(0);
            assert!(c > 0 && c * 10 < n, "{}: {c}", rare.name());
        }
    }

    /// A fetch output directory with one tetrahedron per split.
    fn real_root() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("src")).unwrap();
        for (name, size) in [("a", 10), ("b", 20), ("c", 30)] {
            std::fs::write(
                dir.path().join(format!("src/{name}.off")),
                format!("OFF\n4 4 0\n0 0 0\n{size} 0 0\n0 {size} 0\n0 0 {size}\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n"),
            )
            .unwrap();
        }
        let shape = |name: &str, split: &str| {
            format!(
                r#"{{"id": "src/{name}", "source": "src", "category": "c", "file": "src/{name}.off", "licence": "CC0-1.0", "split": "{split}"}}"#
            )
        };
        std::fs::write(
            dir.path().join("manifest.json"),
            format!(
                r#"{{"version": 1, "shapes": [{}, {}, {}]}}"#,
                shape("a", "train"),
                shape("b", "val"),
                shape("c", "test")
            ),
        )
        .unwrap();
        dir
    }

    #[test]
    fn a_real_pool_puts_its_train_and_val_shapes_in_those_splits_only() {
        let root = real_root();
        let plain = SampleStream::new(4, 256);
        let with = |share: f64| SampleStream {
            real: Some(RealPool::open(root.path(), share).unwrap()),
            ..plain.clone()
        };
        let (all, none) = (with(1.0), with(0.0));
        assert_ne!(all.fingerprint(), plain.fingerprint());
        for index in 0..4 {
            let train = all.sample(StreamSplit::Train, 1, index).unwrap();
            assert_eq!(train.real.as_deref(), Some("src/a"));
            assert!(
                train
                    .complete
                    .points
                    .iter()
                    .all(|p| p.iter().all(|&c| (0.0..=10.0).contains(&c)))
            );
            let val = all.pfnet_crop(StreamSplit::Val, index, 0.25).unwrap();
            assert_eq!(val.real.as_deref(), Some("src/b"));
            assert_eq!(
                all.sample(StreamSplit::Val, 0, index)
                    .unwrap()
                    .real
                    .as_deref(),
                Some("src/b")
            );
            let test = all.sample(StreamSplit::Test, 0, index).unwrap();
            assert_eq!(
                test,
                plain.sample(StreamSplit::Test, 0, index).unwrap(),
                "no test shape"
            );
            // A share of 0 draws the generated stream's samples.
            assert_eq!(
                none.sample(StreamSplit::Train, 1, index).unwrap(),
                plain.sample(StreamSplit::Train, 1, index).unwrap()
            );
        }
        assert!(RealPool::open(root.path(), 1.5).is_err());
        assert!(RealPool::open(&root.path().join("missing"), 0.5).is_err());
    }

    /// With hint shares, the canonical share stays in the generator's pose and says so, the up
    /// share carries where the turn took the part's z (its upright frame is the canonical
    /// sample's), and the rest carry no hint; without shares nothing changes.
    #[test]
    fn hinted_samples_say_what_a_caller_would_know_of_their_pose() {
        use crate::cloud::normalize::Transform;
        let canonical = SampleStream::new(4, 256);
        let turned = SampleStream {
            pose: Pose::So3,
            ..canonical.clone()
        };
        let hinted = SampleStream {
            hints: HintShares {
                canonical: 0.3,
                up: 0.3,
            },
            ..turned.clone()
        };
        assert_ne!(turned.fingerprint(), hinted.fingerprint());
        let mut seen = [0usize; 3];
        for index in 0..30 {
            let base = canonical.sample(StreamSplit::Train, 1, index).unwrap();
            let plain = turned.sample(StreamSplit::Train, 1, index).unwrap();
            let sample = hinted.sample(StreamSplit::Train, 1, index).unwrap();
            assert_eq!(plain.hint, PoseHint::None);
            match sample.hint {
                PoseHint::Canonical => {
                    seen[0] += 1;
                    assert_eq!(sample.partial, base.partial);
                }
                PoseHint::Up(up) => {
                    seen[1] += 1;
                    assert_eq!(sample.partial, plain.partial);
                    let frame = |c: &PointCloud, up| {
                        let t = Transform::upright(&c.points, up).unwrap();
                        c.points.iter().map(|&p| t.apply(p)).collect::<Vec<_>>()
                    };
                    let (a, b) = (
                        frame(&base.partial, [0.0, 0.0, 1.0]),
                        frame(&sample.partial, up),
                    );
                    let worst = a
                        .iter()
                        .zip(&b)
                        .map(|(p, q)| crate::cloud::dist_sq(p, q))
                        .fold(0.0f32, f32::max);
                    assert!(worst < 1e-6, "upright frames differ by {worst}");
                }
                PoseHint::None => {
                    seen[2] += 1;
                    assert_eq!(sample.partial, plain.partial);
                }
            }
        }
        assert!(seen.iter().all(|&n| n >= 4), "{seen:?}");
        let bad = SampleStream {
            hints: HintShares {
                canonical: 0.7,
                up: 0.5,
            },
            ..turned
        };
        assert!(bad.sample(StreamSplit::Train, 0, 0).is_err());
    }

    #[test]
    fn a_turned_stream_turns_the_canonical_samples_rigidly() {
        let canonical = SampleStream::new(9, 256);
        let turned = SampleStream {
            pose: Pose::So3,
            ..canonical.clone()
        };
        assert_ne!(canonical.fingerprint(), turned.fingerprint());
        let dist =
            |c: &PointCloud, a: usize, b: usize| crate::cloud::dist_sq(&c.points[a], &c.points[b]);
        for (a, b) in [
            (
                canonical.sample(StreamSplit::Train, 2, 5).unwrap(),
                turned.sample(StreamSplit::Train, 2, 5).unwrap(),
            ),
            (
                canonical.pfnet_crop(StreamSplit::Val, 3, 0.25).unwrap(),
                turned.pfnet_crop(StreamSplit::Val, 3, 0.25).unwrap(),
            ),
        ] {
            assert_eq!((a.family, a.hole), (b.family, b.hole));
            assert_eq!(a.partial.len(), b.partial.len());
            assert_eq!(a.missing.len(), b.missing.len());
            assert_ne!(a.partial, b.partial, "turned");
            for (x, y) in [(0, 1), (3, 40), (7, a.partial.len() - 1)] {
                let (da, db) = (dist(&a.partial, x, y), dist(&b.partial, x, y));
                assert!((da - db).abs() <= 1e-3 * da.max(1.0), "{da} vs {db}");
            }
            // The hole's points are still points of the complete part, bit for bit.
            assert!(
                b.missing
                    .points
                    .iter()
                    .all(|p| b.complete.points.contains(p))
            );
        }
    }

    #[test]
    fn samples_are_fresh_per_epoch_fixed_per_seed_and_hold_their_hole() {
        let stream = SampleStream::new(9, 512);
        let a = stream.sample(StreamSplit::Train, 0, 3).unwrap();
        assert_eq!(a, stream.sample(StreamSplit::Train, 0, 3).unwrap());
        let b = stream.sample(StreamSplit::Train, 1, 3).unwrap();
        assert_eq!(a.family, b.family, "the family follows the index");
        assert_ne!(a.complete, b.complete, "a new epoch draws a new part");
        let other_points = SampleStream::new(9, 256);
        assert_ne!(stream.fingerprint(), other_points.fingerprint());
        assert!(
            stream
                .fingerprint()
                .starts_with("aranet-synth-stream/2 seed 9 setup ")
        );
        let v0 = stream.sample(StreamSplit::Val, 0, 3).unwrap();
        assert_eq!(v0, stream.sample(StreamSplit::Val, 7, 3).unwrap());
        assert_ne!(v0.complete, a.complete);
        assert_ne!(
            SampleStream::new(10, 512)
                .sample(StreamSplit::Train, 0, 3)
                .unwrap()
                .complete,
            a.complete
        );
        for i in 0..16 {
            let s = stream.sample(StreamSplit::Train, 2, i).unwrap();
            assert_eq!(s.family, PartFamily::ALL[i as usize % 8]);
            assert!(s.missing.len() >= MIN_HOLE_POINTS);
            assert_eq!(s.complete.len(), 512);
            if s.noise.is_none() && s.hole != Hole::Whole {
                // Without noise the scan and the hole are the part, split.
                assert_eq!(s.partial.len() + s.missing.len(), 512);
            }
        }
        // A whole scan: nothing removed, the target is the part itself.
        let whole = (0..400)
            .map(|i| stream.sample(StreamSplit::Train, 0, i).unwrap())
            .find(|s| s.hole == Hole::Whole)
            .expect("a whole scan among 400 draws");
        assert_eq!(whole.missing, whole.complete);
        if whole.noise.is_none() {
            assert_eq!(whole.partial, whole.complete);
        }
        assert_eq!(whole.holed(), Some(false));
    }

    #[test]
    fn single_views_see_one_side_and_hide_the_rest() {
        let mut stream = SampleStream::new(4, 512);
        stream.mix.holes = vec![HoleShare {
            hole: Hole::SingleView,
            share: 1.0,
        }];
        stream.mix.noise_share = 0.0;
        let samples = VIEW_SAMPLES_PER_POINT * 512;
        for i in 0..8 {
            let s = stream.sample(StreamSplit::Train, 0, i).unwrap();
            assert_eq!(s, stream.sample(StreamSplit::Train, 0, i).unwrap());
            assert_eq!(s.hole, Hole::SingleView);
            assert_eq!(s.holed(), Some(true));
            assert_eq!(s.complete.len(), 512);
            // The view's own dense samples, split into what the camera kept and what it could
            // not see (falloff drops some visible ones).
            let (seen, hidden) = (s.partial.len(), s.missing.len());
            assert!(
                seen >= MIN_HOLE_POINTS && hidden >= MIN_HOLE_POINTS,
                "{seen} / {hidden}"
            );
            assert!(seen + hidden <= samples, "{seen} + {hidden} of {samples}");
            // One side seen: the scan's centroid is off the part's, towards the camera.
            let centre = |c: &PointCloud| {
                let n = c.len() as f64;
                [0, 1, 2].map(|k| c.points.iter().map(|p| f64::from(p[k])).sum::<f64>() / n)
            };
            let (a, b, part) = (centre(&s.partial), centre(&s.missing), centre(&s.complete));
            let gap = crate::cloud::dist_sq(&a.map(|v| v as f32), &b.map(|v| v as f32)).sqrt();
            let radius = s
                .complete
                .points
                .iter()
                .map(|p| crate::cloud::dist_sq(p, &part.map(|v| v as f32)).sqrt())
                .fold(0.0f32, f32::max);
            assert!(
                gap > 0.05 * radius,
                "sample {i}: seen and hidden centres {gap} apart"
            );
        }
    }

    #[test]
    fn crops_are_holed_scattered_removals_and_slight_occlusions_unlabelled() {
        let stream = SampleStream::new(3, 512);
        let mut seen = HashMap::new();
        for i in 0..300 {
            let s = stream.sample(StreamSplit::Train, 0, i).unwrap();
            let share = s.missing.len() as f64 / s.complete.len() as f64;
            let expected = match s.hole {
                Hole::Whole => Some(false),
                Hole::Scattered => None,
                Hole::FixtureOcclusion | Hole::SelfOcclusion => {
                    (share >= MIN_HOLE_SHARE).then_some(true)
                }
                Hole::PfnetCrop | Hole::RandomCrop | Hole::SingleView => Some(true),
            };
            assert_eq!(s.holed(), expected, "{:?} removing {share}", s.hole);
            *seen.entry(s.holed()).or_insert(0) += 1;
        }
        assert!(seen.get(&Some(true)).is_some_and(|&n| n > 200), "{seen:?}");
        let crop = stream.pfnet_crop(StreamSplit::Val, 0, 0.1).unwrap();
        assert_eq!(crop.holed(), Some(true));
    }

    #[test]
    fn pfnet_crops_cut_the_share_nearest_to_the_cycled_viewpoint() {
        let stream = SampleStream::new(1, 2048);
        for index in 0..5 {
            let cut = stream.pfnet_crop(StreamSplit::Val, index, 0.25).unwrap();
            assert_eq!(cut.family, PartFamily::ALL[index as usize]);
            assert_eq!(cut.missing.len(), 512);
            assert_eq!(cut.partial.len() + 512, cut.complete.len());
            assert_eq!((cut.hole, cut.noise), (Hole::PfnetCrop, None));
        }
        let again = stream
            .pfnet_crop(StreamSplit::Val, 2, 0.5)
            .unwrap()
            .complete;
        assert_eq!(
            again,
            stream
                .pfnet_crop(StreamSplit::Val, 2, 0.25)
                .unwrap()
                .complete
        );
        let mixed = stream.sample(StreamSplit::Val, 0, 2).unwrap().complete;
        assert_eq!(again, mixed, "the crop cuts the val part the stream gives");
    }

    #[test]
    fn bad_mixes_are_refused() {
        let mut m = CorruptionMix::default();
        m.holes[0].share = 0.9;
        assert!(m.validate().is_err());
        let m = CorruptionMix {
            crop_ratio: Span(0.6, 0.2),
            ..CorruptionMix::default()
        };
        assert!(m.validate().is_err());
        let mut s = SampleStream::new(0, 64);
        s.families.clear();
        assert!(s.sample(StreamSplit::Train, 0, 0).is_err());
    }
}
