//! Procedural rail-vehicle parts and scanner corruption models: the training and evaluation
//! data of `aranet` (docs/synth.md), since no real dataset can be downloaded here.
//!
//! * [`parts`]: eight parametric part families ([`PartFamily`]), each a params struct sampled
//!   from seeded ranges in millimetres and built into a [`TriangleMesh`](crate::cloud::mesh::TriangleMesh)
//!   from the primitives of [`shapes`]; clouds are sampled uniformly by area on the surface.
//! * [`corrupt`]: viewpoint crop, fixture occlusion, self-occlusion, welding spatter, jitter,
//!   non-uniform density, sparsity and combinations, each from a severity in [0, 1].
//! * [`dataset`]: writes a seeded, byte-for-byte reproducible dataset with a manifest.
//! * [`stream`]: training samples generated on the fly, a fresh part and corruption for every
//!   (seed, split, epoch, index), from a weighted mix of holes.
//! * [`protocol`]: test scans turned before the cut, cut toward a random direction, noisy,
//!   and the dense truth of their missing surface.
//! * [`preview`]: renders clouds to PNG.
//! * [`view`]: single-view scans of a mesh (PCN's partial views) through a depth buffer, with the
//!   hidden surface as truth, optional noise, density falloff and a support plane.
//!
//! Axes: x along the track (or the part's length), y across, z up; units are millimetres.

pub mod corrupt;
pub mod dataset;
pub mod parts;
pub mod preview;
pub mod protocol;
pub mod shapes;
pub mod stream;
pub mod view;

pub use corrupt::{Corrupted, Corruption, CorruptionKind};
pub use dataset::{DatasetSpec, Progress, generate};
pub use parts::{PartFamily, PartParams, SampledPart, sample_part};

use thiserror::Error;

/// Errors of the generator, the corruptions and the dataset writer.
#[derive(Debug, Error)]
pub enum SynthError {
    /// A severity outside [0, 1] (or NaN).
    #[error("severity must be in [0, 1], got {0}")]
    InvalidSeverity(f64),
    /// A corruption parameter outside its domain.
    #[error("invalid corruption parameter: {0}")]
    InvalidParameter(String),
    /// Zero points were requested.
    #[error("at least one point must be requested")]
    ZeroPoints,
    /// The input cloud is empty, non-finite or has no extent.
    #[error("invalid input cloud: {0}")]
    Cloud(#[from] crate::cloud::CloudError),
    /// A family name that is not one of [`PartFamily::ALL`].
    #[error("unknown part family `{0}`")]
    UnknownFamily(String),
    /// A corruption name that is not one of [`CorruptionKind::ALL`].
    #[error("unknown corruption `{0}`")]
    UnknownCorruption(String),
    /// A dataset specification that cannot be generated.
    #[error("invalid dataset spec: {0}")]
    InvalidSpec(String),
    /// A file could not be written.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file or directory.
        path: std::path::PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A PNG preview could not be encoded.
    #[error("cannot encode PNG: {0}")]
    Png(#[from] png::EncodingError),
    /// JSON metadata could not be serialised.
    #[error("cannot serialise metadata: {0}")]
    Json(#[from] serde_json::Error),
}

/// A closed range `[lo, hi]` a parameter is drawn from, uniformly.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Span(pub f64, pub f64);

impl Span {
    /// A uniform draw from the range.
    pub fn sample<R: rand::Rng + ?Sized>(self, rng: &mut R) -> f64 {
        self.0 + (self.1 - self.0) * rng.random::<f64>()
    }

    /// True when `v` lies in the range (with a relative tolerance of 1e-6 for f32 round-off).
    pub fn contains(self, v: f64) -> bool {
        let tol = 1e-6 * self.0.abs().max(self.1.abs()).max(1.0);
        v >= self.0 - tol && v <= self.1 + tol
    }
}
