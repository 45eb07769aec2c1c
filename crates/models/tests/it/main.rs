//! aranet-models' integration tests, linked as one test binary: forward shapes and levels,
//! parameter counts, seeded determinism, the fused inference form against the module form,
//! and weight files. (Parity with PyTorch runs `aranet import`, so it lives with the binary.)

mod model_determinism;
mod model_forward;
mod model_fused;
mod model_params;
mod model_weights;
