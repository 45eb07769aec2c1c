//! The model repository: the model directories of a folder, each loaded with its own batcher
//! and served by name with a default. A directory that fails to load is logged and listed, and
//! the others are served regardless. Under model control (`poll` or `explicit`, D-serve-15)
//! models are loaded, reloaded and unloaded while the server runs: a new version is loaded and
//! warmed before it replaces the old one, requests that already hold the old entry finish on it
//! (its batcher closes when the last of them lets go), and a version that fails to load leaves
//! the old one serving with the error in the index.

use std::collections::BTreeMap;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError, RwLock};

use aranet_core::pipeline::InputSpec;
use aranet_core::{
    Arch, Backend, InputMode, LoadedModel, ModelCard, ModelLoader, OutputKind, PoseFrame,
};

use super::batcher::{BatchPolicy, Batcher};
use super::config::ModelControl;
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
    /// Default surface-filter factor of its answers.
    pub surface_k: f32,
    /// Default stray-filter factor of its answers.
    pub stray_factor: f32,
    /// The frame it reads a scan in (whether pose hints matter to it).
    pub pose_frame: PoseFrame,
    /// Whether answers carry the hole gate's probability.
    pub hole_gate: bool,
    /// Default hole threshold of its answers.
    pub hole_threshold: f32,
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

/// The state of a model in the repository index (Triton's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelState {
    /// Served.
    Ready,
    /// Not served: never loaded, unloaded, or failed to load.
    Unavailable,
}

impl ModelState {
    /// The index's text for the state.
    pub fn as_str(self) -> &'static str {
        match self {
            ModelState::Ready => "READY",
            ModelState::Unavailable => "UNAVAILABLE",
        }
    }
}

/// One row of the repository index (`POST /v2/repository/index`, `RepositoryIndex`).
#[derive(Debug, Clone, PartialEq)]
pub struct IndexEntry {
    /// The model's name (its directory's name when it is not served).
    pub name: String,
    /// The served version, if any.
    pub version: Option<String>,
    /// Served or not.
    pub state: ModelState,
    /// Why it is not served, or why its last reload failed while the old version serves on.
    pub reason: Option<String>,
}

/// What the repository remembers of a directory between control calls and polls.
#[derive(Debug, Clone, Default)]
struct DirRecord {
    /// Fingerprint of its files at the last load attempt.
    fingerprint: Option<u64>,
    /// The name its model is served under, once loaded.
    served_as: Option<String>,
    /// The last load error, or "unloaded".
    reason: Option<String>,
}

/// Where models come from and how each is served.
struct Source {
    loader: Arc<dyn ModelLoader>,
    dir: PathBuf,
    backend: Option<Backend>,
    policy: BatchPolicy,
    metrics: Metrics,
}

/// The served versions of one model, in ascending order; a request that names no version gets
/// the last.
type Versions = Vec<Arc<ModelEntry>>;

/// Every served model, by name, and what the repository knows of its directories.
pub struct ModelRepository {
    source: Source,
    control: ModelControl,
    default: Option<String>,
    served: RwLock<BTreeMap<String, Versions>>,
    /// Directory records by directory name; the lock also serialises loads and unloads.
    records: Mutex<BTreeMap<String, DirRecord>>,
}

impl ModelRepository {
    /// Loads every sub-directory of `dir` that `loader` says holds a model, on `backend` (or,
    /// when `None`, the backend each directory names). Fails only when `dir` itself cannot be
    /// listed; broken models end up in [`ModelRepository::failures`]. Under `control` other
    /// than `none` a model is served under its directory's name.
    pub fn load(
        loader: Arc<dyn ModelLoader>,
        dir: &Path,
        default: Option<&str>,
        policy: BatchPolicy,
        metrics: &Metrics,
        backend: Option<Backend>,
        control: ModelControl,
    ) -> std::io::Result<Self> {
        let repo = Self {
            source: Source {
                loader,
                dir: dir.to_path_buf(),
                backend,
                policy,
                metrics: metrics.clone(),
            },
            control,
            default: default.map(str::to_string),
            served: RwLock::new(BTreeMap::new()),
            records: Mutex::new(BTreeMap::new()),
        };
        let dirs = repo.scan()?;
        let mut records = repo.lock_records();
        for name in dirs.keys() {
            let _ = repo.load_locked(&mut records, name);
        }
        drop(records);
        if let Some(name) = default.filter(|n| !repo.read().contains_key(*n)) {
            tracing::error!(model = name, "the configured default model is not loaded");
        }
        Ok(repo)
    }

    /// The model called `name` (the default one when `None`) at `version` (its latest served
    /// version when `None` or empty).
    pub fn get(
        &self,
        name: Option<&str>,
        version: Option<&str>,
    ) -> Result<Arc<ModelEntry>, ServeError> {
        let served = self.read();
        let name = match name {
            Some(n) => n,
            None => default_of(&served, self.default.as_deref())
                .ok_or_else(|| ServeError::Unavailable("no default model is loaded".into()))?,
        };
        let versions = served
            .get(name)
            .ok_or_else(|| ServeError::UnknownModel(name.to_string()))?;
        match version.filter(|v| !v.is_empty()) {
            None => versions.last(),
            Some(v) => versions.iter().find(|e| e.info.version == v),
        }
        .cloned()
        .ok_or_else(|| {
            ServeError::UnknownModel(format!("{name} version {}", version.unwrap_or("")))
        })
    }

    /// Every served model version, by name and then version; `default` marks the version
    /// `/v1/complete` uses.
    pub fn list(&self) -> Vec<ModelInfo> {
        let served = self.read();
        let default = default_of(&served, self.default.as_deref());
        served
            .values()
            .flat_map(|versions| {
                versions.iter().enumerate().map(|(i, e)| ModelInfo {
                    default: default == Some(e.info.name.as_str()) && i + 1 == versions.len(),
                    ..e.info.clone()
                })
            })
            .collect()
    }

    /// The served versions of `name`, ascending (empty when it is not served).
    pub fn versions(&self, name: &str) -> Vec<String> {
        self.read()
            .get(name)
            .map(|v| v.iter().map(|e| e.info.version.clone()).collect())
            .unwrap_or_default()
    }

    /// Directories whose last load failed (a failed reload too, while the old version serves).
    pub fn failures(&self) -> Vec<LoadFailure> {
        let records = self.lock_records();
        records
            .iter()
            .filter_map(|(dir, r)| {
                let error = r.reason.clone()?;
                (error != UNLOADED).then(|| LoadFailure {
                    dir: self.source.dir.join(dir).display().to_string(),
                    error,
                })
            })
            .collect()
    }

    /// True when no model is served.
    pub fn is_empty(&self) -> bool {
        self.read().is_empty()
    }

    /// How models may change while serving.
    pub fn control(&self) -> ModelControl {
        self.control
    }

    /// The index: every model directory in the folder and every served model, with its state.
    /// Only the served ones when `ready_only`.
    pub fn index(&self, ready_only: bool) -> Vec<IndexEntry> {
        let on_disk = self.scan().unwrap_or_default();
        let records = self.lock_records();
        let served = self.read();
        let mut index: BTreeMap<(String, Option<String>), IndexEntry> = BTreeMap::new();
        for name in on_disk.keys().chain(records.keys()) {
            let record = records.get(name).cloned().unwrap_or_default();
            let versions = record
                .served_as
                .as_deref()
                .and_then(|n| served.get(n))
                .or_else(|| served.get(name))
                .filter(|v| !v.is_empty());
            let rows: Vec<IndexEntry> = match versions {
                Some(versions) => versions
                    .iter()
                    .map(|e| IndexEntry {
                        name: e.info.name.clone(),
                        version: Some(e.info.version.clone()),
                        state: ModelState::Ready,
                        reason: record
                            .reason
                            .as_ref()
                            .map(|r| format!("the last load failed: {r}")),
                    })
                    .collect(),
                None => vec![IndexEntry {
                    name: name.clone(),
                    version: None,
                    state: ModelState::Unavailable,
                    reason: Some(record.reason.unwrap_or_else(|| "not loaded".into())),
                }],
            };
            for row in rows {
                index.insert((row.name.clone(), row.version.clone()), row);
            }
        }
        index
            .into_values()
            .filter(|r| !ready_only || r.state == ModelState::Ready)
            .collect()
    }

    /// Loads or reloads the model of directory `name` (explicit model control). The new version
    /// replaces the old only once it is loaded and warm; when it fails, the old one serves on.
    pub fn load_model(&self, name: &str) -> Result<(), ServeError> {
        self.require_explicit("load")?;
        let mut records = self.lock_records();
        if !self.is_model_dir(&self.source.dir.join(checked_name(name)?)) {
            return Err(no_directory(name));
        }
        self.load_locked(&mut records, name)
            .map_err(|e| ServeError::InvalidArgument(format!("failed to load `{name}`: {e}")))
    }

    /// Stops serving the model `name` (explicit model control); requests that hold it finish.
    pub fn unload_model(&self, name: &str) -> Result<(), ServeError> {
        self.require_explicit("unload")?;
        let mut records = self.lock_records();
        let served_as = records
            .get(name)
            .and_then(|r| r.served_as.clone())
            .unwrap_or_else(|| name.to_string());
        let known = records.contains_key(name)
            || self.read().contains_key(&served_as)
            || self.is_model_dir(&self.source.dir.join(checked_name(name)?));
        if !known {
            return Err(no_directory(name));
        }
        self.remove(&served_as);
        let record = records.entry(name.to_string()).or_default();
        record.served_as = None;
        record.reason = Some(UNLOADED.into());
        tracing::info!(model = name, "model unloaded");
        Ok(())
    }

    /// One poll (poll model control): loads new directories, reloads changed ones, unloads
    /// removed ones. A directory is reloaded when its files' names, sizes or modification
    /// times change, so a broken copy is retried only once it changes again.
    pub fn poll(&self) {
        let Ok(dirs) = self.scan() else {
            tracing::warn!(dir = %self.source.dir.display(), "model repository not readable");
            return;
        };
        let mut records = self.lock_records();
        for (name, path) in &dirs {
            let seen = records.get(name).map(|r| r.fingerprint);
            if seen.is_some_and(|f| f.is_some() && f == fingerprint(path)) {
                continue;
            }
            let _ = self.load_locked(&mut records, name);
        }
        let gone: Vec<String> = records
            .keys()
            .filter(|n| !dirs.contains_key(*n))
            .cloned()
            .collect();
        for name in gone {
            if let Some(served_as) = records.remove(&name).and_then(|r| r.served_as) {
                self.remove(&served_as);
                tracing::info!(model = %served_as, "model directory removed: unloaded");
            }
        }
    }

    /// Closes every queue and waits until the queued work is done.
    pub fn shutdown(&self) {
        for entry in self.read().values().flatten() {
            entry.batcher.join();
        }
    }

    fn read(&self) -> std::sync::RwLockReadGuard<'_, BTreeMap<String, Versions>> {
        self.served.read().unwrap_or_else(PoisonError::into_inner)
    }

    fn lock_records(&self) -> MutexGuard<'_, BTreeMap<String, DirRecord>> {
        self.records.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn require_explicit(&self, what: &str) -> Result<(), ServeError> {
        match self.control {
            ModelControl::Explicit => Ok(()),
            other => Err(ServeError::InvalidArgument(format!(
                "explicit model {what} is not allowed under model control `{}`; start the \
                 server with --model-control explicit",
                other.as_str()
            ))),
        }
    }

    /// The model directories of the folder, by directory name; hidden ones (a leading `.`, where
    /// a new version is copied before it is renamed in) are not models.
    fn scan(&self) -> std::io::Result<BTreeMap<String, PathBuf>> {
        Ok(std::fs::read_dir(&self.source.dir)?
            .filter_map(Result::ok)
            .map(|e| e.path())
            .filter(|p| self.is_model_dir(p))
            .filter_map(|p| Some((p.file_name()?.to_str()?.to_string(), p)))
            .filter(|(name, _)| !name.starts_with('.'))
            .collect())
    }

    /// Whether `dir` holds a model: a model directory, or numbered version directories.
    fn is_model_dir(&self, dir: &Path) -> bool {
        self.source.loader.is_model_dir(dir)
            || version_dirs(dir)
                .iter()
                .any(|(_, p)| self.source.loader.is_model_dir(p))
    }

    /// Loads directory `name` — every version its policy serves — and serves it, replacing
    /// what its record served once all are loaded; records the outcome. A version that fails
    /// keeps its old entry, if it had one. The error is the message to report.
    fn load_locked(
        &self,
        records: &mut BTreeMap<String, DirRecord>,
        name: &str,
    ) -> Result<(), String> {
        let path = self.source.dir.join(name);
        let record = records.entry(name.to_string()).or_default();
        record.fingerprint = fingerprint(&path);
        let slots = match self.version_slots(&path) {
            Ok(slots) => slots,
            Err(error) => return self.failed(record, &path, error),
        };
        let current = record
            .served_as
            .as_deref()
            .and_then(|n| self.read().get(n).cloned())
            .unwrap_or_default();
        let (mut next, mut errors) = (Vec::new(), Vec::new());
        for (version, dir) in &slots {
            match self.load_version(name, version.as_deref(), dir, record) {
                Ok(entry) => next.push(Arc::new(entry)),
                Err(error) => {
                    let label = version
                        .as_deref()
                        .map_or(String::new(), |v| format!("version {v}: "));
                    errors.push(format!("{label}{error}"));
                    let old = current
                        .iter()
                        .find(|e| Some(&e.info.version) == version.as_ref());
                    next.extend(old.cloned());
                }
            }
        }
        if let Some(first) = next.first() {
            let served_as = first.info.name.clone();
            if record.served_as.as_deref().is_some_and(|n| n != served_as) {
                self.remove(record.served_as.as_deref().unwrap_or_default());
            }
            record.served_as = Some(served_as.clone());
            for e in next
                .iter()
                .filter(|e| !current.iter().any(|c| Arc::ptr_eq(c, e)))
            {
                tracing::info!(model = %e.info.name, version = %e.info.version,
                    dir = %path.display(), "model loaded");
            }
            self.install(&served_as, next);
        }
        if errors.is_empty() {
            record.reason = None;
            Ok(())
        } else {
            self.failed(record, &path, errors.join("; "))
        }
    }

    /// Records a failed load of `path`.
    fn failed(&self, record: &mut DirRecord, path: &Path, error: String) -> Result<(), String> {
        tracing::error!(dir = %path.display(), %error, "model directory not loaded");
        record.reason = Some(error.clone());
        Err(error)
    }

    /// The directories to load for the model at `path`, with their version names: the
    /// directory itself (version from its card), or the numbered versions its policy selects.
    fn version_slots(&self, path: &Path) -> Result<Vec<(Option<String>, PathBuf)>, String> {
        if self.source.loader.is_model_dir(path) {
            return Ok(vec![(None, path.to_path_buf())]);
        }
        let policy = VersionPolicy::read(path)?;
        let available: Vec<(u64, PathBuf)> = version_dirs(path)
            .into_iter()
            .filter(|(_, p)| self.source.loader.is_model_dir(p))
            .collect();
        let chosen = policy.select(&available)?;
        Ok(chosen
            .into_iter()
            .map(|(v, p)| (Some(v.to_string()), p))
            .collect())
    }

    /// Loads one version; a numbered version is served under the directory's name, and so is
    /// every model under model control.
    fn load_version(
        &self,
        name: &str,
        version: Option<&str>,
        dir: &Path,
        record: &DirRecord,
    ) -> Result<ModelEntry, String> {
        let served_name = |card_name: &str| {
            if version.is_some() || self.control != ModelControl::None {
                name.to_string()
            } else {
                card_name.to_string()
            }
        };
        let mut model = self.source.loader.load(dir, self.source.backend)?;
        let card = &mut model.card;
        if served_name(&card.name) != card.name {
            return Err(format!(
                "its model.toml names `{}`; a model under model control or with numbered \
                 versions is served under its directory's name",
                card.name
            ));
        }
        if self.read().contains_key(&card.name) && record.served_as.as_deref() != Some(&card.name) {
            return Err(format!("a model named `{}` is already loaded", card.name));
        }
        if let Some(v) = version {
            card.version = v.to_string();
        }
        start_entry(&self.source, model)
    }

    /// Serves `versions` as the model `name`, replacing what it served; the versions that go
    /// are retired and close once the requests holding them are done.
    fn install(&self, name: &str, versions: Versions) {
        let metrics = &self.source.metrics;
        for e in &versions {
            let labels = [name, e.info.version.as_str()];
            metrics
                .queue_capacity
                .with_label_values(&labels)
                .set(e.batcher.capacity() as i64);
            metrics.model_info.with_label_values(&labels).set(1);
        }
        let labels: Vec<String> = versions.iter().map(|e| e.info.version.clone()).collect();
        let old = self
            .served
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .insert(name.to_string(), versions);
        for o in old.into_iter().flatten() {
            if !labels.contains(&o.info.version) {
                self.retire(&o);
            }
        }
    }

    /// Stops serving `name`.
    fn remove(&self, name: &str) {
        let old = self
            .served
            .write()
            .unwrap_or_else(PoisonError::into_inner)
            .remove(name);
        for o in old.into_iter().flatten() {
            self.retire(&o);
        }
    }

    /// A version no longer served: its info and queue gauges go (the queue's once drained).
    fn retire(&self, entry: &ModelEntry) {
        let labels = [entry.info.name.as_str(), entry.info.version.as_str()];
        let _ = self.source.metrics.model_info.remove_label_values(&labels);
        entry.batcher.retire();
    }
}

/// The reason the index gives for a model unloaded on request.
const UNLOADED: &str = "unloaded";

/// The default model: the configured one, or the first by name when none is configured.
fn default_of<'a>(
    served: &'a BTreeMap<String, Versions>,
    configured: Option<&'a str>,
) -> Option<&'a str> {
    match configured {
        Some(name) => served.contains_key(name).then_some(name),
        None => served.keys().next().map(String::as_str),
    }
}

/// `name` when it can only name a directory inside the repository folder.
fn checked_name(name: &str) -> Result<&str, ServeError> {
    let plain = !name.is_empty()
        && !name.starts_with('.')
        && name.len() <= 255
        && !name.contains(['/', '\\', '\0']);
    if plain {
        Ok(name)
    } else {
        Err(ServeError::InvalidArgument(format!(
            "`{name}` is not a model name (a directory name in the repository)"
        )))
    }
}

fn no_directory(name: &str) -> ServeError {
    ServeError::UnknownModel(name.to_string())
}

/// A hash of the names, sizes and modification times of the files under `dir` (`None` when
/// it cannot be read). Symlinks are followed, so a swapped link counts as a change.
fn fingerprint(dir: &Path) -> Option<u64> {
    fn walk(
        dir: &Path,
        base: &Path,
        files: &mut Vec<(PathBuf, u64, std::time::SystemTime)>,
    ) -> std::io::Result<()> {
        for entry in std::fs::read_dir(dir)? {
            let path = entry?.path();
            let meta = std::fs::metadata(&path)?;
            if meta.is_dir() {
                walk(&path, base, files)?;
            } else {
                let relative = path.strip_prefix(base).unwrap_or(&path).to_path_buf();
                files.push((relative, meta.len(), meta.modified()?));
            }
        }
        Ok(())
    }
    let mut files = Vec::new();
    walk(dir, dir, &mut files).ok()?;
    files.sort();
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    files.hash(&mut hasher);
    Some(hasher.finish())
}

/// Starts the batcher of a loaded model; the error is the message to report.
fn start_entry(source: &Source, model: LoadedModel) -> Result<ModelEntry, String> {
    let card = &model.card;
    let spec = model.input_spec();
    let batcher = Batcher::start(
        &card.name,
        &card.version,
        Arc::clone(&model.completer),
        source.policy.clone(),
        source.metrics.clone(),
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
            surface_k: card.surface_k,
            stray_factor: card.stray_factor,
            pose_frame: card.pose_frame,
            hole_gate: card.hole_gate,
            hole_threshold: card.hole_threshold,
            default: false,
        },
        spec,
        card: card.clone(),
        batcher,
    })
}

/// Which numbered versions of a model are served (`versions.toml` in the model's directory;
/// Triton's version policies). Absent: the latest one.
#[derive(Debug, Clone, PartialEq, Eq, serde::Deserialize)]
#[serde(tag = "policy", rename_all = "lowercase", deny_unknown_fields)]
pub(crate) enum VersionPolicy {
    /// The `latest` highest-numbered versions.
    Latest {
        /// How many.
        #[serde(default = "one")]
        latest: usize,
    },
    /// Every version.
    All,
    /// The versions listed.
    Specific {
        /// Their numbers.
        versions: Vec<u64>,
    },
}

fn one() -> usize {
    1
}

/// The file of a model's version policy.
pub(crate) const VERSION_POLICY_FILE: &str = "versions.toml";

impl VersionPolicy {
    /// The policy of the model at `dir` (the latest version when it has no policy file).
    pub(crate) fn read(dir: &Path) -> Result<Self, String> {
        let path = dir.join(VERSION_POLICY_FILE);
        match std::fs::read_to_string(&path) {
            Ok(text) => toml::from_str(&text).map_err(|e| format!("{}: {e}", path.display())),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Self::Latest { latest: 1 }),
            Err(e) => Err(format!("{}: {e}", path.display())),
        }
    }

    /// The versions of `available` (ascending) this policy serves, ascending; an error when it
    /// selects none or names one that is not there.
    pub(crate) fn select<T: Clone>(&self, available: &[(u64, T)]) -> Result<Vec<(u64, T)>, String> {
        let chosen: Vec<(u64, T)> = match self {
            Self::Latest { latest: 0 } => return Err("`latest` must be at least 1".into()),
            Self::Latest { latest } => {
                available[available.len().saturating_sub(*latest)..].to_vec()
            }
            Self::All => available.to_vec(),
            Self::Specific { versions } => {
                if let Some(v) = versions
                    .iter()
                    .find(|v| !available.iter().any(|(a, _)| a == *v))
                {
                    return Err(format!("version {v} of the policy has no model directory"));
                }
                available
                    .iter()
                    .filter(|(a, _)| versions.contains(a))
                    .cloned()
                    .collect()
            }
        };
        if chosen.is_empty() {
            return Err("no version to serve".into());
        }
        Ok(chosen)
    }
}

/// The numbered sub-directories of `dir` (`<model>/<version>/`), ascending by number.
fn version_dirs(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut found: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name();
            let name = name.to_str()?;
            let number = name
                .bytes()
                .all(|b| b.is_ascii_digit())
                .then(|| name.parse::<u64>().ok())??;
            Some((number, e.path()))
        })
        .filter(|(_, p)| p.is_dir())
        .collect();
    found.sort();
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{TextLoader, write_model};
    use aranet_core::MultiScaleCloud;
    use std::time::Duration;

    fn repo(root: &Path, control: ModelControl) -> ModelRepository {
        let policy = BatchPolicy {
            priorities: Arc::new(crate::priority::Priorities::single(4, None)),
            max_batch: 1,
            max_queue_delay: Duration::ZERO,
            workers: 1,
            latency_budget: Duration::from_millis(250),
        };
        ModelRepository::load(
            Arc::new(TextLoader),
            root,
            None,
            policy,
            &Metrics::new().unwrap(),
            None,
            control,
        )
        .unwrap()
    }

    fn input() -> MultiScaleCloud {
        MultiScaleCloud {
            scales: vec![vec![[1.0, 2.0, 3.0]]],
        }
    }

    fn state_of(repo: &ModelRepository, name: &str) -> IndexEntry {
        repo.index(false)
            .into_iter()
            .find(|e| e.name == name)
            .unwrap()
    }

    #[test]
    fn a_reload_serves_the_new_version_while_holders_of_the_old_finish_on_it() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "a", "a 1");
        let repo = repo(root.path(), ModelControl::Explicit);
        let old = repo.get(Some("a"), None).unwrap();
        write_model(root.path(), "a", "a 2");
        repo.load_model("a").unwrap();
        assert_eq!(repo.get(None, None).unwrap().info.version, "2");
        // The old entry still takes work and answers it.
        let rx = old.batcher.submit(input(), None, 0).unwrap();
        let answer = rx.blocking_recv().unwrap().unwrap();
        assert_eq!(answer.prediction.fine, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(old.info.version, "1");
        let row = state_of(&repo, "a");
        assert_eq!(
            (row.state, row.version.as_deref()),
            (ModelState::Ready, Some("2"))
        );
        assert_eq!(row.reason, None);
    }

    #[test]
    fn a_broken_version_leaves_the_old_one_serving_and_says_why() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "a", "a 1");
        let repo = repo(root.path(), ModelControl::Explicit);
        write_model(root.path(), "a", "broken");
        let err = repo.load_model("a").unwrap_err();
        assert!(matches!(err, ServeError::InvalidArgument(_)), "{err}");
        assert!(err.to_string().contains("weights are truncated"), "{err}");
        assert_eq!(repo.get(Some("a"), None).unwrap().info.version, "1");
        let row = state_of(&repo, "a");
        assert_eq!(row.state, ModelState::Ready);
        assert!(row.reason.unwrap().contains("weights are truncated"));
        assert_eq!(repo.failures().len(), 1);
        // Fixed: the next load clears the reason.
        write_model(root.path(), "a", "a 3");
        repo.load_model("a").unwrap();
        assert_eq!(state_of(&repo, "a").reason, None);
        assert!(repo.failures().is_empty());
    }

    #[test]
    fn unload_stops_serving_and_names_outside_the_folder_are_refused() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "a", "a 1");
        write_model(root.path(), "b", "b 1");
        write_model(root.path(), "c", "other 1");
        let repo = repo(root.path(), ModelControl::Explicit);
        // Under model control a model is served under its directory's name.
        assert!(repo.get(Some("other"), None).is_err());
        let c = state_of(&repo, "c");
        assert_eq!(c.state, ModelState::Unavailable);
        assert!(c.reason.unwrap().contains("directory's name"));

        repo.unload_model("a").unwrap();
        assert!(matches!(
            repo.get(Some("a"), None),
            Err(ServeError::UnknownModel(_))
        ));
        assert_eq!(
            repo.get(None, None).unwrap().info.name,
            "b",
            "the default moves on"
        );
        let a = state_of(&repo, "a");
        assert_eq!(
            (a.state, a.reason.as_deref()),
            (ModelState::Unavailable, Some(UNLOADED))
        );
        assert_eq!(repo.index(true).len(), 1);
        assert!(repo.failures().iter().all(|f| !f.dir.ends_with("/a")));
        repo.unload_model("a").unwrap();
        repo.load_model("a").unwrap();
        assert_eq!(repo.get(Some("a"), None).unwrap().info.version, "1");

        for bad in ["", "../a", ".hidden", "a/b"] {
            let err = repo.load_model(bad).unwrap_err();
            assert!(
                matches!(err, ServeError::InvalidArgument(_)),
                "{bad}: {err}"
            );
        }
        assert!(matches!(
            repo.load_model("absent"),
            Err(ServeError::UnknownModel(_))
        ));
        assert!(matches!(
            repo.unload_model("absent"),
            Err(ServeError::UnknownModel(_))
        ));
    }

    #[test]
    fn only_explicit_control_takes_load_and_unload_calls() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "a", "other 1");
        for control in [ModelControl::None, ModelControl::Poll] {
            let repo = repo(root.path(), control);
            for err in [repo.load_model("a"), repo.unload_model("a")] {
                let err = err.unwrap_err();
                assert!(
                    err.to_string().contains("--model-control explicit"),
                    "{err}"
                );
            }
        }
        // Without model control the card's name is the served name, as before.
        let repo = repo(root.path(), ModelControl::None);
        assert_eq!(repo.get(None, None).unwrap().info.name, "other");
    }

    fn write_version(root: &Path, model: &str, version: u64, text: &str) {
        write_model(&root.join(model), &version.to_string(), text);
    }

    #[test]
    fn numbered_versions_are_served_by_their_policy_and_the_latest_by_default() {
        let root = tempfile::tempdir().unwrap();
        for v in [1, 2, 10] {
            write_version(root.path(), "a", v, &format!("a card-{v}"));
        }
        std::fs::create_dir_all(root.path().join("a/notes")).unwrap();
        let repo = repo(root.path(), ModelControl::Explicit);
        assert_eq!(repo.versions("a"), ["10"], "latest 1 without a policy file");
        let policy =
            |text: &str| std::fs::write(root.path().join("a/versions.toml"), text).unwrap();
        policy("policy = \"latest\"\nlatest = 2\n");
        repo.load_model("a").unwrap();
        assert_eq!(repo.versions("a"), ["2", "10"], "numeric order");
        assert_eq!(repo.get(Some("a"), None).unwrap().info.version, "10");
        assert_eq!(repo.get(Some("a"), Some("2")).unwrap().info.version, "2");
        let err = repo.get(Some("a"), Some("1")).err().unwrap();
        assert_eq!(err.to_string(), "unknown model `a version 1`");
        assert_eq!(repo.index(true).len(), 2);
        assert_eq!(repo.list().iter().filter(|m| m.default).count(), 1);
        policy("policy = \"specific\"\nversions = [1]\n");
        repo.load_model("a").unwrap();
        assert_eq!(repo.versions("a"), ["1"]);
        policy("policy = \"all\"\n");
        repo.load_model("a").unwrap();
        assert_eq!(repo.versions("a"), ["1", "2", "10"]);
        // A broken version keeps what it served; the others load.
        write_version(root.path(), "a", 2, "broken");
        write_version(root.path(), "a", 3, "a card-3");
        let err = repo.load_model("a").unwrap_err();
        assert!(
            err.to_string().contains("version 2: weights are truncated"),
            "{err}"
        );
        assert_eq!(repo.versions("a"), ["1", "2", "3", "10"]);
        // Bad policies fail the load and change nothing.
        for bad in [
            "policy = \"specific\"\nversions = [7]\n",
            "policy = \"latest\"\nlatest = 0\n",
            "policy = \"newest\"\n",
            "policy = \"all\"\nlatest = 2\n",
        ] {
            policy(bad);
            assert!(repo.load_model("a").is_err(), "{bad}");
            assert_eq!(repo.versions("a"), ["1", "2", "3", "10"], "{bad}");
        }
    }

    #[test]
    fn a_numbered_version_naming_another_model_is_refused() {
        let root = tempfile::tempdir().unwrap();
        write_version(root.path(), "a", 1, "b 1");
        let repo = repo(root.path(), ModelControl::None);
        assert!(repo.is_empty());
        assert!(repo.failures()[0].error.contains("directory's name"));
    }

    #[test]
    fn a_poll_loads_new_reloads_changed_and_unloads_removed_directories() {
        let root = tempfile::tempdir().unwrap();
        write_model(root.path(), "a", "a 1");
        let repo = repo(root.path(), ModelControl::Poll);
        repo.poll();
        assert_eq!(repo.list().len(), 1);
        write_model(root.path(), "b", "b 1");
        write_model(root.path(), "a", "a 22");
        repo.poll();
        assert_eq!(repo.get(Some("a"), None).unwrap().info.version, "22");
        assert_eq!(repo.get(Some("b"), None).unwrap().info.version, "1");
        // A hidden directory is not a model.
        write_model(root.path(), ".incoming", "incoming 1");
        repo.poll();
        assert!(repo.get(Some("incoming"), None).is_err());
        // A broken copy fails, and the old version serves on.
        write_model(root.path(), "b", "broken copy");
        repo.poll();
        repo.poll();
        assert_eq!(repo.get(Some("b"), None).unwrap().info.version, "1");
        std::fs::remove_dir_all(root.path().join("a")).unwrap();
        repo.poll();
        assert!(repo.get(Some("a"), None).is_err());
        assert_eq!(
            repo.list()
                .iter()
                .map(|m| m.name.as_str())
                .collect::<Vec<_>>(),
            ["b"]
        );
        assert!(repo.index(false).iter().all(|e| e.name != "a"));
    }
}
