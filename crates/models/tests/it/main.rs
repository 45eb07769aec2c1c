//! aranet-models' integration tests, linked as one test binary: forward shapes and levels,
//! parameter counts, the fused inference form against the module form, and weight files.
//! Seeded determinism is a binary of its own (`tests/determinism.rs`): Burn's CPU RNG is
//! process-wide. Parity with PyTorch runs `aranet import`, so it lives with the binary.

mod model_forward;
mod model_fused;
mod model_params;
mod model_weights;
