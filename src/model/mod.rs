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
mod completer;
mod discriminator;
mod fused;
mod gemv;
mod generator;
mod import;
mod inventory;
mod layers;
pub mod package;
mod pcn;
mod pointwise;
mod weights;

use std::fmt;
use std::str::FromStr;
use std::sync::{Mutex, PoisonError};

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor};
use thiserror::Error;

pub use backend::Backend;
pub use bench::SeededModel;
pub use completer::{
    Completer, GeneratorCompleter, MultiScaleCloud, PcnCompleter, Predictions, tensor_to_clouds,
};
pub use discriminator::{DiscriminatorConfig, LocalDiscriminator};
pub use fused::{FusedDiscriminator, FusedGenerator, FusedPcn, LayerForm};
pub use generator::{
    Convlayer, Generator, GeneratorConfig, GeneratorOutput, Latentfeature, OutputMode, Refinement,
};
pub use import::{ImportError, ImportReport, WeightFormat, import_weights};
pub use inventory::{Inventory, TensorInfo, TensorKind};
pub use layers::ChannelAttention;
pub use pcn::{Pcn, PcnConfig, PcnOutput};
pub use weights::{load_weights, save_weights};

/// Model construction and inference errors.
#[derive(Debug, Error, PartialEq)]
pub enum ModelError {
    /// A configuration whose sizes do not fit together.
    #[error("invalid model configuration: {0}")]
    Config(String),
    /// An architecture name that is not known.
    #[error(
        "unknown architecture `{0}` (known: pfnet, pfnet-discriminator, pcn, aranet-full, aranet-compact)"
    )]
    UnknownArch(String),
    /// A backend name that is not known.
    #[error("unknown backend `{0}` (known: flex, ndarray)")]
    UnknownBackend(String),
    /// An inference call with no clouds.
    #[error("the batch is empty")]
    EmptyBatch,
    /// A cloud with fewer scales than the model reads.
    #[error("cloud {item} has {got} scales, the model reads {expected}")]
    ScaleCount {
        /// Index of the cloud in the batch.
        item: usize,
        /// Scales the model reads.
        expected: usize,
        /// Scales present.
        got: usize,
    },
    /// A scale with the wrong number of points.
    #[error("cloud {item}, scale {scale}: {got} points, the model reads {expected}")]
    ScaleSize {
        /// Index of the cloud in the batch.
        item: usize,
        /// Index of the scale, finest first.
        scale: usize,
        /// Points the model reads at this scale.
        expected: usize,
        /// Points present.
        got: usize,
    },
    /// A coordinate that is NaN or infinite.
    #[error("cloud {item} has a non-finite coordinate")]
    NonFinite {
        /// Index of the cloud in the batch.
        item: usize,
    },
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

/// The architectures `aranet inspect --arch NAME` knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arch {
    /// PF-Net's generator `_netG` (missing-region output).
    PfNet,
    /// PF-Net's local discriminator `_netlocalD`.
    PfNetDiscriminator,
    /// PCN at its published size.
    Pcn,
    /// ARaNet at the paper's size.
    AranetFull,
    /// ARaNet, same topology, CPU-trainable widths.
    AranetCompact,
}

impl Arch {
    /// Every architecture, in a stable order.
    pub const ALL: [Arch; 5] = [
        Arch::PfNet,
        Arch::PfNetDiscriminator,
        Arch::Pcn,
        Arch::AranetFull,
        Arch::AranetCompact,
    ];

    /// The CLI name (`pfnet`, `pfnet-discriminator`, `pcn`, `aranet-full`, `aranet-compact`).
    pub fn name(self) -> &'static str {
        match self {
            Arch::PfNet => "pfnet",
            Arch::PfNetDiscriminator => "pfnet-discriminator",
            Arch::Pcn => "pcn",
            Arch::AranetFull => "aranet-full",
            Arch::AranetCompact => "aranet-compact",
        }
    }

    /// Generator configuration of a generator architecture (`None` for PCN and the
    /// discriminator).
    pub fn generator_config(self, mode: OutputMode) -> Option<GeneratorConfig> {
        match self {
            Arch::PfNet => Some(GeneratorConfig::pfnet(mode)),
            Arch::AranetFull => Some(GeneratorConfig::aranet_full(mode)),
            Arch::AranetCompact => Some(GeneratorConfig::aranet_compact(mode)),
            Arch::Pcn | Arch::PfNetDiscriminator => None,
        }
    }

    /// Every tensor of the architecture (missing-region output mode) with path, shape and
    /// count. Cheap: parameters are listed from their lazy shapes, never initialised.
    pub fn inventory(self, device: &Device) -> Result<Inventory, ModelError> {
        Ok(match self {
            Arch::Pcn => Inventory::of(&PcnConfig::new().init(device)?),
            Arch::PfNetDiscriminator => Inventory::of(&DiscriminatorConfig::new().init(device)?),
            generator => {
                let config = generator
                    .generator_config(OutputMode::MissingRegion)
                    .ok_or_else(|| ModelError::UnknownArch(generator.name().into()))?;
                Inventory::of(&config.init(device)?)
            }
        })
    }
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Arch {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Arch::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| ModelError::UnknownArch(s.to_string()))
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
