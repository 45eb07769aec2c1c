//! The model repository: every model directory of a folder, loaded and given its own batcher,
//! served by name with a default. A directory that fails to load is logged and listed, and the
//! others are served regardless.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

use aranet_core::pipeline::InputSpec;
use aranet_core::{Arch, Backend, InputMode, ModelCard, ModelLoader, OutputKind};

use super::batcher::{BatchPolicy, Batcher};
use super::error::ServeError;
use super::telemetry::Metrics;

/// What `GET /v1/models` says about a model (its JSON form is [`crate::wire::ModelInfo`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelInfo {
    /// Name it is served under.
    pub name: String,
    /// Architecture.
    pub arch: Arch,
    /// Version.
    pub version: String,
    /// How smaller scans are padded.
    pub input_mode: InputMode,
    /// What the model predicts.
    pub output_mode: OutputKind,
    /// Points per input scale, finest first.
    pub input_points: Vec<usize>,
    /// Points the model predicts per scan.
    pub output_points: usize,
    /// Whether answers carry `expected_gt_to_pre`.
    pub calibrated: bool,
    /// Whether answers carry a plausibility score.
    pub discriminator: bool,
    /// Hash of the training data, when the manifest records it.
    pub training_data_hash: Option<String>,
    /// Whether this is the model `/v1/complete` uses.
    pub default: bool,
}

/// A served model.
pub struct ModelEntry {
    /// Its description.
    pub info: ModelInfo,
    /// What its input looks like.
    pub spec: InputSpec,
    /// Its card (calibration and surface filter for the post-processing).
    pub card: ModelCard,
    /// Its queue and inference threads.
    pub batcher: Batcher,
}

/// A model directory that could not be loaded (its JSON form is [`crate::wire::LoadFailure`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadFailure {
    /// The directory.
    pub dir: String,
    /// Why.
    pub error: String,
}

/// Every served model, by name.
pub struct ModelRepository {
    models: BTreeMap<String, Arc<ModelEntry>>,
    default: Option<String>,
    failures: Vec<LoadFailure>,
}

impl ModelRepository {
    /// Loads every sub-directory of `dir` that `loader` says holds a model, on `backend` (or,
    /// when `None`, the backend each directory names). Fails only when `dir` itself cannot be
    /// listed; broken models end up in [`ModelRepository::failures`].
    pub fn load(
        loader: &dyn ModelLoader,
        dir: &Path,
        default: Option<&str>,
        policy: BatchPolicy,
        metrics: &Metrics,
        backend: Option<Backend>,
    ) -> std::io::Result<Self> {
        let mut dirs: Vec<_> = std::fs::read_dir(dir)?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| loader.is_model_dir(p))
            .collect();
        dirs.sort();
        let mut models = BTreeMap::new();
        let mut failures = Vec::new();
        for path in dirs {
            match load_entry(loader, &path, backend, policy, metrics, &models) {
                Ok(entry) => {
                    tracing::info!(model = %entry.info.name, version = %entry.info.version,
                        dir = %path.display(), "model loaded");
                    metrics
                        .model_info
                        .with_label_values(&[&entry.info.name, &entry.info.version])
                        .set(1);
                    metrics
                        .queue_capacity
                        .with_label_values(&[&entry.info.name])
                        .set(policy.max_queue as i64);
                    models.insert(entry.info.name.clone(), Arc::new(entry));
                }
                Err(error) => {
                    tracing::error!(dir = %path.display(), %error, "model directory not loaded");
                    failures.push(LoadFailure {
                        dir: path.display().to_string(),
                        error,
                    });
                }
            }
        }
        let default = match default {
            Some(name) if models.contains_key(name) => Some(name.to_string()),
            Some(name) => {
                tracing::error!(model = name, "the configured default model is not loaded");
                None
            }
            None => models.keys().next().cloned(),
        };
        for (name, entry) in &mut models {
            if let Some(e) = Arc::get_mut(entry) {
                e.info.default = default.as_deref() == Some(name);
            }
        }
        Ok(Self {
            models,
            default,
            failures,
        })
    }

    /// The model called `name`, or the default one.
    pub fn get(&self, name: Option<&str>) -> Result<Arc<ModelEntry>, ServeError> {
        let name = match name {
            Some(n) => n,
            None => self
                .default
                .as_deref()
                .ok_or_else(|| ServeError::Unavailable("no default model is loaded".into()))?,
        };
        self.models
            .get(name)
            .cloned()
            .ok_or_else(|| ServeError::UnknownModel(name.to_string()))
    }

    /// Every served model, by name.
    pub fn list(&self) -> Vec<ModelInfo> {
        self.models.values().map(|e| e.info.clone()).collect()
    }

    /// Directories that could not be loaded.
    pub fn failures(&self) -> &[LoadFailure] {
        &self.failures
    }

    /// True when no model is served.
    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }

    /// Closes every queue and waits until the queued work is done.
    pub fn shutdown(&self) {
        for entry in self.models.values() {
            entry.batcher.join();
        }
    }
}

/// Loads one directory and starts its batcher; the error is the message to report.
fn load_entry(
    loader: &dyn ModelLoader,
    path: &Path,
    backend: Option<Backend>,
    policy: BatchPolicy,
    metrics: &Metrics,
    loaded: &BTreeMap<String, Arc<ModelEntry>>,
) -> Result<ModelEntry, String> {
    let model = loader.load(path, backend)?;
    let card = &model.card;
    if loaded.contains_key(&card.name) {
        return Err(format!("a model named `{}` is already loaded", card.name));
    }
    let spec = model.input_spec();
    let batcher = Batcher::start(
        &card.name,
        Arc::clone(&model.completer),
        policy,
        metrics.clone(),
    )
    .map_err(|e| format!("cannot start inference threads: {e}"))?;
    Ok(ModelEntry {
        info: ModelInfo {
            name: card.name.clone(),
            arch: card.arch,
            version: card.version.clone(),
            input_mode: card.input_mode,
            output_mode: card.output_kind,
            input_points: spec.scales.clone(),
            output_points: card.output_points,
            calibrated: card.calibration.is_some(),
            discriminator: card.discriminator,
            training_data_hash: card.training_data_hash.clone(),
            default: false,
        },
        spec,
        card: card.clone(),
        batcher,
    })
}
