//! Completion networks as Burn modules: PF-Net's generator and local discriminator (official
//! layout and parameter names), PCN, and ARaNet (PF-Net plus channel attention, decoder BN and
//! residual refinement) in a paper-size and a CPU-trainable configuration.
//!
//! Burn 0.22 has no backend type parameter: tensors are `Tensor<D>` and the backend is the
//! run-time [`Device`] (`Device::flex()` by default, `Device::ndarray()`). Inference runs on a
//! device without autodiff, where batch norm uses its running statistics. See `docs/models.md`
//! for the architectures, the parameter counts and the readings of the ARaNet paper.

mod backend;
mod bench;
mod bf16;
mod completer;
mod discriminator;
mod familiarity;
mod fused;
mod gemv;
mod generator;
mod hole_gate;
mod import;
mod inventory;
mod latent_heads;
mod layers;
pub mod package;
mod pcn;
mod pointwise;
mod weights;

use std::sync::{Mutex, PoisonError};

use aranet_core::{Arch, InferenceError, UnknownName};

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use thiserror::Error;

pub use backend::BackendDevice;
pub use bench::SeededModel;
pub use bf16::{CpuFeatures, Kernel, Precision};
pub use completer::{Encoded, GeneratorCompleter, PcnCompleter, tensor_to_clouds};
pub use discriminator::{DiscriminatorConfig, LocalDiscriminator};
pub use familiarity::Familiarity;
pub use fused::{FusedDiscriminator, FusedGenerator, FusedPcn, LayerForm};
pub use generator::{
    Convlayer, Generator, GeneratorConfig, GeneratorOutput, Latentfeature, OutputMode, Refinement,
};
pub use hole_gate::HoleGate;
pub use import::{ImportError, ImportReport, WeightFormat, import_weights};
pub use inventory::{Inventory, TensorInfo, TensorKind};
pub use latent_heads::LatentHeads;
pub use layers::ChannelAttention;
pub use package::PackageLoader;
pub use pcn::{Pcn, PcnConfig, PcnOutput};
pub use weights::{load_weights, save_weights};

/// Model construction and inference errors.
#[derive(Debug, Error, PartialEq)]
pub enum ModelError {
    /// A configuration whose sizes do not fit together.
    #[error("invalid model configuration: {0}")]
    Config(String),
    /// An architecture or backend name that is not known.
    #[error(transparent)]
    Name(#[from] UnknownName),
    /// A batch the model cannot read.
    #[error(transparent)]
    Input(#[from] InferenceError),
    /// A weight file that could not be written or read, or does not fit the module.
    #[error("weights {path}: {message}")]
    Weights {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Tensor data that could not be read back.
    #[error("tensor data: {0}")]
    TensorData(String),
}

impl ModelError {
    /// The error as the core's [`InferenceError`]: input errors as they are, the rest as a
    /// model failure.
    pub fn into_inference(self) -> InferenceError {
        match self {
            ModelError::Input(e) => e,
            other => InferenceError::Model(other.to_string()),
        }
    }
}

/// What an [`Arch`] is made of in Burn.
pub trait ArchModules {
    /// Generator configuration of a generator architecture (`None` for PCN and the
    /// discriminator).
    fn generator_config(self, mode: OutputMode) -> Option<GeneratorConfig>;

    /// Every tensor of the architecture (missing-region output mode) with path, shape and
    /// count. Cheap: parameters are listed from their lazy shapes, never initialised.
    fn inventory(self, device: &Device) -> Result<Inventory, ModelError>;
}

impl ArchModules for Arch {
    fn generator_config(self, mode: OutputMode) -> Option<GeneratorConfig> {
        match self {
            Arch::PfNet => Some(GeneratorConfig::pfnet(mode)),
            Arch::AranetFull => Some(GeneratorConfig::aranet_full(mode)),
            Arch::AranetCompact => Some(GeneratorConfig::aranet_compact(mode)),
            Arch::Pcn | Arch::PfNetDiscriminator => None,
        }
    }

    fn inventory(self, device: &Device) -> Result<Inventory, ModelError> {
        Ok(match self {
            Arch::Pcn => Inventory::of(&PcnConfig::new().init(device)?),
            Arch::PfNetDiscriminator => Inventory::of(&DiscriminatorConfig::new().init(device)?),
            generator => {
                let config = generator
                    .generator_config(OutputMode::MissingRegion)
                    .ok_or_else(|| ModelError::Config(format!("{generator} has no generator")))?;
                Inventory::of(&config.init(device)?)
            }
        })
    }
}

/// Serialises seeded initialisation: Burn's CPU backends keep one process-wide RNG.
static SEED_LOCK: Mutex<()> = Mutex::new(());

/// Forces every lazily initialised parameter, in visiting order.
struct Materialise;

impl ModuleVisitor for Materialise {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Builds a module with reproducible weights: seeds the device's RNG and initialises every
/// parameter at once, under a process-wide lock so concurrent seeded builds do not interleave
/// their draws. The same seed, config and backend give the same weights.
pub fn init_seeded<M: Module>(
    device: &Device,
    seed: u64,
    build: impl FnOnce(&Device) -> Result<M, ModelError>,
) -> Result<M, ModelError> {
    let _guard = SEED_LOCK.lock().unwrap_or_else(PoisonError::into_inner);
    device.seed(seed);
    let module = build(device)?;
    module.visit(&mut Materialise);
    Ok(module)
}
