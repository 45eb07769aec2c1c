//! Training and evaluation (`aranet train`, `aranet eval`): data loading from `aranet synth`
//! datasets, the differentiable losses and schedules of PF-Net and PCN, the training loop with
//! exact-resume checkpoints, PNG charts, and the evaluation reports (Table 1 per part family,
//! resilience per corruption type with the paper's criteria, ShapeNet-Part), and the
//! calibration of `expected_gt_to_pre` on held-out scans (`aranet calibrate`). See
//! docs/training.md.

pub mod adam;
pub mod calibrate;
pub mod data;
pub mod encoder;
pub mod eval;
pub mod familiarity;
pub mod hole_gate;
pub mod latent_map;
pub mod loss;
pub mod plot;
pub mod schedule;
pub mod trainer;

use std::path::{Path, PathBuf};

use thiserror::Error;

pub use trainer::{Outcome, Progress, StepLosses, StepReport, TrainConfig, Trainer, Validation};

/// Why training or evaluation failed.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A dataset that is missing, malformed or unusable.
    #[error("{0}")]
    Data(String),
    /// A training or evaluation setting that cannot work.
    #[error("{0}")]
    Config(String),
    /// A checkpoint that cannot be read or does not fit the run.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The loss became NaN or infinite.
    #[error("the loss diverged (non-finite) at step {0}")]
    Diverged(u64),
    /// A cloud that cannot be normalised or sampled.
    #[error(transparent)]
    Cloud(#[from] aranet_geometry::cloud::CloudError),
    /// The model could not be built, loaded or run.
    #[error(transparent)]
    Model(#[from] aranet_models::ModelError),
    /// A model refused or failed a batch.
    #[error(transparent)]
    Inference(#[from] aranet_core::InferenceError),
    /// A model directory could not be loaded.
    #[error(transparent)]
    Package(#[from] aranet_models::package::PackageError),
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] aranet_geometry::metrics::MetricsError),
    /// A corruption could not be applied or a PNG not written.
    #[error(transparent)]
    Synth(#[from] aranet_geometry::synth::SynthError),
    /// The completion pipeline refused or failed a held-out scan.
    #[error(transparent)]
    Completion(#[from] aranet_core::CompletionError),
    /// A benchmark dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] aranet_geometry::io::datasets::DatasetError),
}

/// An I/O error at `path`.
pub(crate) fn io_err(path: &Path, source: std::io::Error) -> TrainError {
    TrainError::Io {
        path: path.to_path_buf(),
        source,
    }
}
