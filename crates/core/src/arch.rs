//! The names a model is known by: its architecture ([`Arch`]) and the CPU backend it runs on
//! ([`Backend`]). Plain enums, so the service and the manifests can use them without Burn;
//! `aranet-models` maps each to its modules and devices.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A name that is not one of the known architectures or backends.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum UnknownName {
    /// An architecture name that is not known.
    #[error(
        "unknown architecture `{0}` (known: pfnet, pfnet-discriminator, pcn, aranet-full, aranet-compact)"
    )]
    Arch(String),
    /// A backend name that is not known.
    #[error("unknown backend `{0}` (known: flex, ndarray)")]
    Backend(String),
}

/// The architectures aranet knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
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
}

impl fmt::Display for Arch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Arch {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Arch::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| UnknownName::Arch(s.to_string()))
    }
}

impl TryFrom<String> for Arch {
    type Error = UnknownName;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<Arch> for String {
    fn from(a: Arch) -> Self {
        a.name().to_string()
    }
}

/// A CPU backend, by the name `--backend`, `model.toml` and the service's `backend` key use:
/// Burn's flex (the default; AVX-512 kernels where the CPU has them, dispatched at run time)
/// or burn-ndarray.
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
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = UnknownName;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Backend::ALL
            .into_iter()
            .find(|b| b.name() == s)
            .ok_or_else(|| UnknownName::Backend(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_unknown_names_are_errors() {
        for a in Arch::ALL {
            assert_eq!(a.name().parse::<Arch>(), Ok(a));
        }
        for b in Backend::ALL {
            assert_eq!(b.name().parse::<Backend>(), Ok(b));
        }
        assert!("pointnet".parse::<Arch>().is_err());
        assert!("cuda".parse::<Backend>().is_err());
    }
}
