//! The CPU backend a model runs on: Burn's flex (the default; AVX-512 kernels where the CPU
//! has them, dispatched at run time) or burn-ndarray (selectable by name, as some deployments
//! ask for it). `model.toml`'s `backend` key, `--backend` on `aranet bench` / `complete` /
//! `serve` and the service's `backend` configuration key all take these names.

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::ModelError;

/// A CPU backend, by the name `--backend` and `model.toml` use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// burn-flex (default).
    #[default]
    Flex,
    /// burn-ndarray.
    Ndarray,
}

impl Backend {
    /// Every backend, default first.
    pub const ALL: [Backend; 2] = [Backend::Flex, Backend::Ndarray];

    /// The name (`flex`, `ndarray`).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Ndarray => "ndarray",
        }
    }

    /// A device of this backend.
    #[allow(deprecated)] // `Device::ndarray()` is deprecated in Burn 0.22; we still ship it.
    pub fn device(self) -> Device {
        match self {
            Backend::Flex => Device::flex(),
            Backend::Ndarray => Device::ndarray(),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Backend::ALL
            .into_iter()
            .find(|b| b.name() == s)
            .ok_or_else(|| ModelError::UnknownBackend(s.to_string()))
    }
}
