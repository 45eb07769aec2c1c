//! aranet-geometry: the point-cloud layer of aranet — clouds and their normalisation, FPS and
//! kNN ([`cloud`]), file formats and public dataset layouts ([`io`]), reference metrics and
//! reference-free quality signals ([`metrics`]), procedural rail parts and their corruptions
//! ([`synth`]), and the run-time SIMD dispatch of the host kernels ([`simd`]).
//!
//! No neural network, no transport: the fuzz targets and the geometry benchmarks build this
//! crate alone (docs/architecture.md).

pub mod cloud;
pub mod io;
pub mod metrics;
pub mod simd;
pub mod synth;

/// The code examples of docs/formats.md, compiled by `cargo test --doc`.
#[cfg(doctest)]
#[doc = include_str!("../../../docs/formats.md")]
pub struct FormatsDoc;
