//! Model directories: `model.toml` (name, architecture and its configuration, input size and
//! mode, output mode, version, training-data hash, calibration) beside the weights as a Burn
//! record. [`ModelPackage::load`] turns one into a ready [`Completer`]; [`write_seeded`] makes
//! one with reproducible random weights (tests, demos, a first deployment check);
//! [`write_imported`] makes one from PyTorch weights (`aranet import`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use aranet_core::calibration::Calibration;
use aranet_core::model::MANIFEST;
use aranet_core::pipeline::{GateTerm, GateTerms};
use aranet_core::{
    Arch, Backend, Completer, InputMode, LoadedModel, ModelCard, ModelLoader, OutputKind, PoseFrame,
};

use super::{
    ArchModules, BackendDevice, DiscriminatorConfig, Familiarity, GeneratorCompleter,
    GeneratorConfig, HoleGate, ImportError, ImportReport, LatentHeads, ModelError, OutputMode,
    PcnCompleter, PcnConfig, Precision, import_weights, init_seeded, load_weights, save_weights,
};

impl From<OutputKind> for OutputMode {
    fn from(o: OutputKind) -> Self {
        match o {
            OutputKind::MissingRegion => OutputMode::MissingRegion,
            OutputKind::Complete => OutputMode::Complete,
        }
    }
}

/// The contents of `model.toml`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Name the model is served under.
    pub name: String,
    /// Architecture (`aranet-compact`, `aranet-full`, `pfnet`, `pcn`).
    pub arch: Arch,
    /// Model version.
    pub version: String,
    /// Points the model reads at its finest scale.
    pub input_points: usize,
    /// How smaller scans are padded.
    #[serde(default)]
    pub input_mode: InputMode,
    /// The frame it reads scans in (absent: the scan's own axes).
    #[serde(default, skip_serializing_if = "is_scan_frame")]
    pub pose_frame: PoseFrame,
    /// What the model predicts.
    pub output_mode: OutputKind,
    /// Weights file (Burn burnpack), relative to the directory.
    #[serde(default = "default_weights")]
    pub weights: PathBuf,
    /// Discriminator weights (PF-Net's local discriminator), for the plausibility score.
    #[serde(default)]
    pub discriminator: Option<PathBuf>,
    /// Hash of the training data manifest.
    #[serde(default)]
    pub training_data_hash: Option<String>,
    /// Generator configuration replacing the architecture's preset (custom widths, scales).
    #[serde(default)]
    pub generator: Option<GeneratorConfig>,
    /// PCN configuration replacing PCN's published sizes.
    #[serde(default)]
    pub pcn: Option<PcnConfig>,
    /// Held-out calibration.
    #[serde(default)]
    pub calibration: Option<Calibration>,
    /// Default surface-filter factor (`RequestOptions::surface_k`), chosen on val for the
    /// model; absent: 0, every predicted point kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_k: Option<f32>,
    /// Default stray-filter factor (`RequestOptions::stray_factor`), chosen on val for the
    /// model; absent: 0, no point dropped as a stray.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stray_factor: Option<f32>,
    /// The hole gate (`aranet fit-gate`): its file and the default threshold below which an
    /// answer's predicted points are dropped; absent: every prediction kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hole_gate: Option<HoleGateEntry>,
    /// The familiarity reference (`aranet fit-familiarity`): every answer's
    /// `quality.familiarity`; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub familiarity: Option<LatentFileEntry>,
    /// The latent heads (`aranet calibrate --answers`): the latent's terms of the
    /// calibration's latent map, every answer's `failure_risk`; absent: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_heads: Option<LatentFileEntry>,
    /// CPU backend the model runs on (`flex`, the default, or `ndarray`); `--backend` and the
    /// service's `backend` key override it.
    #[serde(default, skip_serializing_if = "is_default_backend")]
    pub backend: Backend,
    /// Arithmetic of the generator's fused layers (`f32`, the default, or `bf16` where the CPU
    /// has AVX512-BF16, else f32); PCN runs in f32.
    #[serde(default, skip_serializing_if = "is_default_precision")]
    pub precision: Precision,
}

/// `[familiarity]` and `[latent_heads]` of `model.toml`: a file that reads the latent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentFileEntry {
    /// The file ([`Familiarity`] or [`LatentHeads`]), relative to the directory.
    pub file: PathBuf,
    /// What it was fitted on (free text, for the record).
    #[serde(default)]
    pub fitted_on: String,
}

impl LatentFileEntry {
    /// Reads the familiarity reference in `dir`, checking it reads the model's `latent`
    /// channels.
    pub fn familiarity(&self, dir: &Path, latent: usize) -> Result<Familiarity, PackageError> {
        let familiarity = Familiarity::read(&dir.join(&self.file))?;
        self.check(familiarity.dim(), latent)?;
        Ok(familiarity)
    }

    /// Reads the latent heads in `dir`, checking they read the model's `latent` channels.
    pub fn heads(&self, dir: &Path, latent: usize) -> Result<LatentHeads, PackageError> {
        let heads = LatentHeads::read(&dir.join(&self.file))?;
        self.check(heads.dim(), latent)?;
        Ok(heads)
    }

    fn check(&self, reads: usize, latent: usize) -> Result<(), PackageError> {
        if reads == latent {
            return Ok(());
        }
        Err(PackageError::Manifest(format!(
            "{} reads {reads} latent channels, the model has {latent}",
            self.file.display()
        )))
    }
}

/// `[hole_gate]` of `model.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HoleGateEntry {
    /// The gate's weights ([`HoleGate`], TOML), relative to the directory.
    pub file: PathBuf,
    /// Default `hole_threshold` of the model's answers, chosen on val.
    pub threshold: f32,
    /// The gate's surface term (`surface = { k = 3.0, weight = -8.0 }`), fitted with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface: Option<GateTerm>,
    /// The gate's coverage term (`coverage = { k = 4.0, weight = -2.0 }`), fitted with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coverage: Option<GateTerm>,
}

impl HoleGateEntry {
    /// What the gate reads beside the latent.
    pub fn terms(&self) -> GateTerms {
        GateTerms {
            surface: self.surface,
            coverage: self.coverage,
        }
    }

    /// Reads the gate file in `dir`, checking its threshold (in [0, 1]) and that it has one
    /// weight per channel of the model's `latent` channels.
    pub fn load(&self, dir: &Path, latent: usize) -> Result<HoleGate, PackageError> {
        if !(0.0..=1.0).contains(&self.threshold) {
            return Err(PackageError::Manifest(format!(
                "hole_gate.threshold must be in [0, 1], not {}",
                self.threshold
            )));
        }
        for (name, term) in [("surface", self.surface), ("coverage", self.coverage)] {
            if let Some(t) = term
                && !(t.k.is_finite() && t.k >= 0.0 && t.weight.is_finite())
            {
                return Err(PackageError::Manifest(format!(
                    "hole_gate.{name} needs a finite k ≥ 0 and weight, not {t:?}"
                )));
            }
        }
        let gate = HoleGate::read(&dir.join(&self.file))?;
        if gate.weights.len() != latent {
            return Err(PackageError::Manifest(format!(
                "{} has {} weights, the model's latent {latent} channels",
                self.file.display(),
                gate.weights.len()
            )));
        }
        Ok(gate)
    }
}

fn is_scan_frame(f: &PoseFrame) -> bool {
    *f == PoseFrame::Scan
}

fn is_default_backend(b: &Backend) -> bool {
    *b == Backend::default()
}

fn is_default_precision(p: &Precision) -> bool {
    *p == Precision::default()
}

fn default_weights() -> PathBuf {
    PathBuf::from("weights.bpk")
}

/// Why a model directory could not be loaded or written.
#[derive(Debug, Error)]
pub enum PackageError {
    /// A file of the directory could not be read or written.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// `model.toml` is not a valid manifest.
    #[error("model.toml: {0}")]
    Manifest(String),
    /// The model could not be built or its weights loaded.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// PyTorch weights could not be imported.
    #[error(transparent)]
    Import(#[from] ImportError),
}

/// A loaded model directory.
pub struct ModelPackage {
    /// The directory it was loaded from.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// The model, ready for inference.
    pub completer: Arc<dyn Completer>,
}

impl Manifest {
    /// Reads and checks `dir/model.toml`.
    pub fn read(dir: &Path) -> Result<Self, PackageError> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|source| PackageError::File {
            path: path.clone(),
            source,
        })?;
        let manifest: Manifest =
            toml::from_str(&text).map_err(|e| PackageError::Manifest(e.to_string()))?;
        manifest.arch()?;
        Ok(manifest)
    }

    /// Writes `dir/model.toml`.
    pub fn write(&self, dir: &Path) -> Result<(), PackageError> {
        let text = toml::to_string(self).map_err(|e| PackageError::Manifest(e.to_string()))?;
        let path = dir.join(MANIFEST);
        std::fs::write(&path, text).map_err(|source| PackageError::File { path, source })
    }

    /// The architecture named by `arch`.
    pub fn arch(&self) -> Result<Arch, PackageError> {
        let arch = self.arch;
        if arch == Arch::PfNetDiscriminator {
            return Err(PackageError::Manifest(
                "the discriminator is not a completion model".into(),
            ));
        }
        Ok(arch)
    }

    /// The generator configuration (the manifest's own, else the architecture's preset),
    /// checked against `input_points`; `None` for PCN.
    pub fn generator_config(&self) -> Result<Option<GeneratorConfig>, PackageError> {
        let mode = OutputMode::from(self.output_mode);
        let config = match &self.generator {
            Some(c) => Some(c.clone()),
            None => self.arch()?.generator_config(mode),
        };
        if let Some(c) = &config {
            c.validate()?;
            if c.point_scales.first() != Some(&self.input_points) {
                return Err(PackageError::Manifest(format!(
                    "input_points = {} but the generator's finest scale is {:?}",
                    self.input_points,
                    c.point_scales.first()
                )));
            }
        }
        Ok(config)
    }
}

impl Manifest {
    /// The PCN configuration (the manifest's own, else PCN's published sizes).
    pub fn pcn_config(&self) -> PcnConfig {
        self.pcn.clone().unwrap_or_else(PcnConfig::new)
    }

    /// Points the model predicts per scan.
    pub fn output_points(&self) -> Result<usize, PackageError> {
        Ok(match self.generator_config()? {
            Some(c) => c.fine_points,
            None => {
                let c = self.pcn_config();
                c.num_coarse * c.grid_size * c.grid_size
            }
        })
    }
}

impl ModelPackage {
    /// What the service and the pipeline need to know about the model.
    pub fn card(&self) -> Result<ModelCard, PackageError> {
        let m = &self.manifest;
        Ok(ModelCard {
            name: m.name.clone(),
            arch: m.arch,
            version: m.version.clone(),
            input_mode: m.input_mode,
            pose_frame: m.pose_frame,
            output_kind: m.output_mode,
            output_points: m.output_points()?,
            calibration: m.calibration.clone(),
            discriminator: m.discriminator.is_some(),
            training_data_hash: m.training_data_hash.clone(),
            surface_k: m.surface_k.unwrap_or(0.0),
            stray_factor: m.stray_factor.unwrap_or(0.0),
            hole_gate: m.hole_gate.is_some(),
            hole_threshold: m.hole_gate.as_ref().map_or(0.0, |g| g.threshold),
            hole_terms: m
                .hole_gate
                .as_ref()
                .map_or_else(GateTerms::default, |g| g.terms()),
        })
    }

    /// The package as the core's [`LoadedModel`].
    pub fn loaded(&self) -> Result<LoadedModel, PackageError> {
        Ok(LoadedModel {
            card: self.card()?,
            completer: Arc::clone(&self.completer),
        })
    }

    /// Loads the model directory `dir` onto the backend `backend` names, or, when `None`,
    /// the one its `model.toml` names (flex by default). The returned manifest's `backend` is
    /// the one the model runs on.
    pub fn open(dir: &Path, backend: Option<Backend>) -> Result<Self, PackageError> {
        Self::open_as(dir, backend, None)
    }

    /// [`ModelPackage::open`], also overriding `model.toml`'s precision when given.
    pub fn open_as(
        dir: &Path,
        backend: Option<Backend>,
        precision: Option<Precision>,
    ) -> Result<Self, PackageError> {
        let mut manifest = Manifest::read(dir)?;
        if let Some(b) = backend {
            manifest.backend = b;
        }
        if let Some(p) = precision {
            manifest.precision = p;
        }
        let device = manifest.backend.device();
        Self::load_manifest(dir, manifest, &device)
    }

    /// Loads the model directory `dir` onto `device` (whatever backend `model.toml` names).
    pub fn load(dir: &Path, device: &Device) -> Result<Self, PackageError> {
        Self::load_manifest(dir, Manifest::read(dir)?, device)
    }

    fn load_manifest(
        dir: &Path,
        manifest: Manifest,
        device: &Device,
    ) -> Result<Self, PackageError> {
        let weights = dir.join(&manifest.weights);
        let generator = manifest.generator_config()?;
        if generator.is_none()
            && let Some(section) = [
                manifest.hole_gate.as_ref().map(|_| "hole_gate"),
                manifest.familiarity.as_ref().map(|_| "familiarity"),
                manifest.latent_heads.as_ref().map(|_| "latent_heads"),
            ]
            .into_iter()
            .flatten()
            .next()
        {
            return Err(PackageError::Manifest(format!(
                "[{section}] reads a PF-Net or ARaNet generator's latent; a PCN model has none"
            )));
        }
        let completer: Arc<dyn Completer> = match generator {
            Some(config) => {
                let generator = load_weights(config.init(device)?, &weights)?;
                let discriminator = match &manifest.discriminator {
                    Some(file) => Some(load_weights(
                        DiscriminatorConfig::new().init(device)?,
                        &dir.join(file),
                    )?),
                    None => None,
                };
                let completer =
                    GeneratorCompleter::new(generator, &config, discriminator, device.clone())
                        .with_precision(manifest.precision);
                let completer = match &manifest.hole_gate {
                    Some(entry) => completer.with_hole_gate(entry.load(dir, config.latent_dim())?),
                    None => completer,
                };
                let completer = match &manifest.familiarity {
                    Some(entry) => {
                        completer.with_familiarity(entry.familiarity(dir, config.latent_dim())?)
                    }
                    None => completer,
                };
                Arc::new(match &manifest.latent_heads {
                    Some(entry) => {
                        completer.with_latent_heads(entry.heads(dir, config.latent_dim())?)
                    }
                    None => completer,
                })
            }
            None => {
                let pcn = load_weights(manifest.pcn_config().init(device)?, &weights)?;
                Arc::new(PcnCompleter::new(
                    pcn,
                    manifest.input_points,
                    device.clone(),
                ))
            }
        };
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            completer,
        })
    }
}

/// Loads `model.toml` directories: the [`ModelLoader`] the service's repository is given.
#[derive(Debug, Clone, Copy, Default)]
pub struct PackageLoader;

impl ModelLoader for PackageLoader {
    fn load(&self, dir: &Path, backend: Option<Backend>) -> Result<LoadedModel, String> {
        ModelPackage::open(dir, backend)
            .and_then(|p| p.loaded())
            .map_err(|e| e.to_string())
    }
}

/// Creates `dir` (and its parents).
fn create_dir(dir: &Path) -> Result<(), PackageError> {
    std::fs::create_dir_all(dir).map_err(|source| PackageError::File {
        path: dir.to_path_buf(),
        source,
    })
}

/// Writes a model directory for `manifest` into `dir` with weights drawn from `seed`
/// (and a seeded discriminator when the manifest names one).
pub fn write_seeded(
    dir: &Path,
    manifest: &Manifest,
    seed: u64,
    device: &Device,
) -> Result<(), PackageError> {
    create_dir(dir)?;
    let weights = dir.join(&manifest.weights);
    match manifest.generator_config()? {
        Some(config) => save_weights(&init_seeded(device, seed, |d| config.init(d))?, &weights)?,
        None => save_weights(
            &init_seeded(device, seed, |d| manifest.pcn_config().init(d))?,
            &weights,
        )?,
    }
    if let Some(file) = &manifest.discriminator {
        let d = init_seeded(device, seed ^ 0x5eed, |d| {
            DiscriminatorConfig::new().init(d)
        })?;
        save_weights(&d, &dir.join(file))?;
    }
    manifest.write(dir)
}

/// Writes a model directory for `manifest` into `dir` with PyTorch weights: `weights` (a
/// state dict or safetensors file of the manifest's architecture) and, when the manifest names
/// a discriminator file, `discriminator` (PF-Net's local discriminator). The weights are
/// checked tensor by tensor on import and stored as burnpack; returns what each import did.
pub fn write_imported(
    dir: &Path,
    manifest: &Manifest,
    weights: &Path,
    discriminator: Option<&Path>,
    device: &Device,
) -> Result<Vec<ImportReport>, PackageError> {
    if discriminator.is_some() != manifest.discriminator.is_some() {
        return Err(PackageError::Manifest(
            "a discriminator source needs a discriminator file in the manifest, and back".into(),
        ));
    }
    let arch = manifest.arch()?;
    let target = dir.join(&manifest.weights);
    // Every import is checked before anything is written.
    let mut reports = Vec::new();
    let mut saves: Vec<Box<dyn FnOnce() -> Result<(), ModelError>>> = Vec::new();
    match manifest.generator_config()? {
        Some(config) => {
            let (g, report) = import_weights(config.init(device)?, weights, arch)?;
            reports.push(report);
            saves.push(Box::new(move || save_weights(&g, &target)));
        }
        None => {
            let (p, report) = import_weights(PcnConfig::new().init(device)?, weights, arch)?;
            reports.push(report);
            saves.push(Box::new(move || save_weights(&p, &target)));
        }
    }
    if let (Some(source), Some(file)) = (discriminator, &manifest.discriminator) {
        let d = DiscriminatorConfig::new().init(device)?;
        let (d, report) = import_weights(d, source, Arch::PfNetDiscriminator)?;
        reports.push(report);
        let target = dir.join(file);
        saves.push(Box::new(move || save_weights(&d, &target)));
    }
    create_dir(dir)?;
    for save in saves {
        save()?;
    }
    manifest.write(dir)?;
    Ok(reports)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pcn_model_with_a_hole_gate_is_refused_before_its_weights_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let manifest = "name = \"pcn\"\narch = \"pcn\"\nversion = \"1\"\ninput_points = 2048\n\
                        output_mode = \"complete\"\n\n[hole_gate]\nfile = \"gate.toml\"\n\
                        threshold = 0.5\n";
        std::fs::write(dir.path().join(MANIFEST), manifest).unwrap();
        let err = ModelPackage::open(dir.path(), None)
            .err()
            .expect("a PCN gate loads");
        assert!(err.to_string().contains("PCN model has none"), "{err}");
    }
}
