//! aranet-core: what every way of running a model shares — the [`Completer`] trait a model
//! implements, the model description a loader hands out ([`model`]), and the one completion
//! pipeline: validate, normalise, FPS pyramid ([`pipeline::prepare`]), inference, the way back
//! to the caller's units with the quality block and the calibrated expectation
//! ([`pipeline::finish`]). The service, `aranet complete`, evaluation and calibration all run
//! it, so none can drift from the others.
//!
//! No Burn and no transport: models plug in through [`ModelLoader`], transports translate
//! [`CompletionError`] into their own status codes (docs/architecture.md).

#![forbid(unsafe_code)]

pub mod arch;
pub mod calibration;
pub mod completer;
pub mod completion;
mod error;
pub mod model;
pub mod pipeline;

pub use arch::{Arch, Backend, UnknownName};
pub use completer::{
    Completer, InferenceError, ItemPrediction, LatentTerms, MultiScaleCloud, Predictions,
};
pub use completion::{
    Completion, CompletionRequest, Limits, RequestOptions, Timing, complete_offline,
};
pub use error::CompletionError;
pub use model::{LoadedModel, ModelCard, ModelLoader, OutputKind};
pub use pipeline::{InputMode, PoseFrame, PoseHint};
