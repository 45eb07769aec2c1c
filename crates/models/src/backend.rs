//! The CPU backend a model runs on: Burn's flex (the default; AVX-512 kernels where the CPU
//! has them, dispatched at run time) or burn-ndarray (selectable by name, as some deployments
//! ask for it). `model.toml`'s `backend` key, `--backend` on `aranet bench` / `complete` /
//! `serve` and the service's `backend` configuration key all take these names.

use aranet_core::Backend;
use burn::tensor::Device;

/// The Burn device of a [`Backend`].
pub trait BackendDevice {
    /// A device of this backend.
    fn device(self) -> Device;
}

impl BackendDevice for Backend {
    #[allow(deprecated)] // `Device::ndarray()` is deprecated in Burn 0.22; we still ship it.
    fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            Backend::Ndarray => Device::ndarray(),
        }
    }
}
