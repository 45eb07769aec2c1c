//! What a model loader hands out: a [`LoadedModel`] — the [`ModelCard`] describing it and the
//! [`Completer`] that runs it. The service loads model directories through a [`ModelLoader`]
//! (aranet-models implements it for `model.toml` directories), so it never sees Burn.

use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::arch::{Arch, Backend};
use crate::calibration::Calibration;
use crate::completer::Completer;
use crate::pipeline::{GateTerms, InputMode, InputSpec, PoseFrame};

/// File name of the manifest inside a model directory.
pub const MANIFEST: &str = "model.toml";

/// What a model's final level predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OutputKind {
    /// The missing region only (PF-Net, ARaNet default).
    MissingRegion,
    /// The complete shape.
    Complete,
}

/// Everything the pipeline and the service need to know about a model, besides running it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCard {
    /// Name it is served under.
    pub name: String,
    /// Architecture.
    pub arch: Arch,
    /// Version.
    pub version: String,
    /// How smaller scans are padded.
    pub input_mode: InputMode,
    /// The frame it reads scans in.
    pub pose_frame: PoseFrame,
    /// What the model predicts.
    pub output_kind: OutputKind,
    /// Points the model predicts per scan.
    pub output_points: usize,
    /// Held-out calibration of `expected_gt_to_pre`.
    pub calibration: Option<Calibration>,
    /// Whether a discriminator scores plausibility.
    pub discriminator: bool,
    /// Hash of the training data, when recorded.
    pub training_data_hash: Option<String>,
    /// Default surface-filter factor of its answers (0: keep every predicted point).
    pub surface_k: f32,
    /// Default stray-filter factor of its answers (0: keep every predicted point).
    pub stray_factor: f32,
    /// Whether the model carries a hole gate (answers then give `quality.hole.probability`).
    pub hole_gate: bool,
    /// Default hole threshold of its answers: the predicted points are dropped when the hole
    /// gate's probability is below it (0: keep them; meaningless without a gate).
    pub hole_threshold: f32,
    /// What the hole gate reads of the prediction beside the latent.
    pub hole_terms: GateTerms,
}

/// A model ready to serve: its card and its completer.
#[derive(Clone)]
pub struct LoadedModel {
    /// What it is.
    pub card: ModelCard,
    /// What runs it.
    pub completer: Arc<dyn Completer>,
}

impl LoadedModel {
    /// What the model reads: its input scales, padding mode and frame.
    pub fn input_spec(&self) -> InputSpec {
        InputSpec {
            scales: self.completer.input_scales().to_vec(),
            input_mode: self.card.input_mode,
            pose_frame: self.card.pose_frame,
        }
    }
}

/// Loads model directories (the service's repository calls it for each one).
pub trait ModelLoader: Send + Sync {
    /// Whether `dir` holds a model (a [`MANIFEST`]).
    fn is_model_dir(&self, dir: &Path) -> bool {
        dir.join(MANIFEST).is_file()
    }

    /// Loads `dir` on `backend`, or the backend the directory names when `None`; the error is
    /// the message to report.
    fn load(&self, dir: &Path, backend: Option<Backend>) -> Result<LoadedModel, String>;
}
