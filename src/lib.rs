//! aranet: completion of corrupted partial 3D scans of rail-vehicle parts with ARaNet.
//!
//! The crate is layered (see `DESIGN.md` §1): [`cloud`] holds geometry; `io`, `metrics` and
//! `synth` build on it; the models, training and the service build on those.

pub mod cloud;
pub mod io;
pub mod metrics;
pub mod model;
pub mod serve;
mod simd;
pub mod synth;
pub mod train;
