//! PyTorch weights into the Burn modules: a `torch.save` state dict (`.pt`, `.pth`, in any of
//! the container formats `torch.save` has written) or a `.safetensors` file, read through
//! burn-store.
//!
//! Keys are PyTorch's state-dict names. The importer
//! - removes a checkpoint wrapper: the `state_dict.` / `model_state_dict.` entry of a
//!   `{"epoch": …, "state_dict": …}` checkpoint (PF-Net's Train_PFNet.py saves one; other
//!   entries, such as optimiser state, are ignored) and DataParallel's `module.` prefix;
//! - leaves out BatchNorm's `num_batches_tracked` counters (training bookkeeping);
//! - renumbers PCN's `nn.Sequential` indices (0, 2, 4 count the ReLUs) to Burn's list
//!   indices (0, 1, 2);
//! - hands BatchNorm `weight`/`bias` (Burn `gamma`/`beta`) and the transposition of Linear
//!   weights (PyTorch `[out, in]`, Burn `[in, out]`) to burn-store's `PyTorchToBurnAdapter`.
//!
//! Loading is strict, as PyTorch's `load_state_dict(strict=True)`: a missing tensor, a tensor
//! the model does not have, a wrong shape or a non-f32 tensor is an [`ImportError`] naming the
//! tensor by its key in the file.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::burn_pack::Tensor as PackTensor;
use burn::store::{
    ApplyError, ModuleSnapshot, ModuleStore, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore,
};
use burn::tensor::DType;
use thiserror::Error;

use aranet_core::Arch;

/// A weight file format [`import_weights`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WeightFormat {
    /// A `torch.save` file: `.pt` or `.pth`.
    Pytorch,
    /// A safetensors file: `.safetensors`.
    Safetensors,
}

impl WeightFormat {
    /// The format a file's extension names, if any.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "pt" | "pth" => Some(Self::Pytorch),
            "safetensors" => Some(Self::Safetensors),
            _ => None,
        }
    }
}

/// What an import did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportReport {
    /// The file's format.
    pub format: WeightFormat,
    /// Tensors loaded into the module (parameters and BN running statistics).
    pub applied: usize,
    /// BatchNorm `num_batches_tracked` counters left out.
    pub skipped_counters: usize,
    /// The wrapper removed from every key (`"state_dict.module."`, `"module."`), if any.
    pub stripped_prefix: Option<String>,
}

/// Why weights could not be imported. Tensors are named by their key in the file (without
/// a removed wrapper prefix).
#[derive(Debug, Error)]
pub enum ImportError {
    /// The file's extension is not one of a format the importer reads.
    #[error("{}: unknown weight format (expected .pt, .pth or .safetensors)", path.display())]
    Format {
        /// The file.
        path: PathBuf,
    },
    /// The file could not be opened or parsed.
    #[error("{}: {message}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The reader's error.
        message: String,
    },
    /// A tensor's shape differs from the model's.
    #[error(
        "{}: tensor `{tensor}` has shape {found:?}, the {arch} model expects {expected:?}",
        path.display()
    )]
    Shape {
        /// The file.
        path: PathBuf,
        /// The architecture imported into.
        arch: Arch,
        /// The tensor's key.
        tensor: String,
        /// Shape the model expects (PyTorch's layout).
        expected: Vec<usize>,
        /// Shape in the file.
        found: Vec<usize>,
    },
    /// A tensor that is not 32-bit float.
    #[error("{}: tensor `{tensor}` is {dtype}, the importer reads f32 weights", path.display())]
    DType {
        /// The file.
        path: PathBuf,
        /// The tensor's key.
        tensor: String,
        /// Its element type.
        dtype: String,
    },
    /// Tensors the model needs that the file lacks.
    #[error("{}: missing tensor(s) for the {arch} model: {}", path.display(), list(tensors))]
    Missing {
        /// The file.
        path: PathBuf,
        /// The architecture imported into.
        arch: Arch,
        /// Keys of the missing tensors.
        tensors: Vec<String>,
    },
    /// Tensors of the file that the model does not have.
    #[error("{}: tensor(s) the {arch} model does not have: {}", path.display(), list(tensors))]
    Unexpected {
        /// The file.
        path: PathBuf,
        /// The architecture imported into.
        arch: Arch,
        /// Keys of the unexpected tensors.
        tensors: Vec<String>,
    },
    /// A tensor that could not be read or converted.
    #[error("{}: tensor `{tensor}`: {message}", path.display())]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor's key.
        tensor: String,
        /// What went wrong.
        message: String,
    },
}

/// Up to eight names, then how many more.
fn list(names: &[String]) -> String {
    const SHOWN: usize = 8;
    let mut s = names
        .iter()
        .take(SHOWN)
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > SHOWN {
        s.push_str(&format!(" and {} more", names.len() - SHOWN));
    }
    s
}

/// PCN's `nn.Sequential` stacks, whose indices count the ReLUs.
const PCN_SEQUENTIALS: [&str; 4] = ["first_conv", "second_conv", "mlp", "final_conv"];

/// The module path (Burn, but with PyTorch's BN names) of a state-dict key, or `None` when
/// the key cannot belong to the model (an odd PCN `Sequential` index is a ReLU's slot or
/// another port's BN).
fn module_path(arch: Arch, key: &str) -> Option<String> {
    if arch != Arch::Pcn {
        return Some(key.to_string());
    }
    let mut parts: Vec<&str> = key.split('.').collect();
    if parts.len() > 2 && PCN_SEQUENTIALS.contains(&parts[0]) {
        let index: usize = parts[1].parse().ok()?;
        if index % 2 == 1 {
            return None;
        }
        let renumbered = (index / 2).to_string();
        parts[1] = &renumbered;
        return Some(parts.join("."));
    }
    Some(key.to_string())
}

/// The state-dict key of a Burn module path: BN `gamma`/`beta` are `weight`/`bias`, PCN list
/// index k is `Sequential` index 2k.
fn state_dict_key(arch: Arch, path: &str) -> String {
    let mut parts: Vec<String> = path.split('.').map(str::to_string).collect();
    if let Some(last) = parts.last_mut() {
        match last.as_str() {
            "gamma" => *last = "weight".into(),
            "beta" => *last = "bias".into(),
            _ => {}
        }
    }
    if arch == Arch::Pcn
        && parts.len() > 2
        && PCN_SEQUENTIALS.contains(&parts[0].as_str())
        && let Ok(index) = parts[1].parse::<usize>()
    {
        parts[1] = (2 * index).to_string();
    }
    parts.join(".")
}

/// Removes a checkpoint wrapper (`state_dict.`, `model_state_dict.`, keeping only that entry)
/// and DataParallel's `module.` prefix; returns the removed prefix.
fn strip_wrappers(tensors: Vec<PackTensor>) -> (Option<String>, Vec<PackTensor>) {
    let mut prefix = String::new();
    let mut tensors = tensors;
    for wrapper in ["state_dict.", "model_state_dict."] {
        if tensors.iter().any(|t| t.name.starts_with(wrapper)) {
            tensors.retain(|t| t.name.starts_with(wrapper));
            prefix.push_str(wrapper);
            break;
        }
    }
    let strip_module = !tensors.is_empty()
        && tensors
            .iter()
            .all(|t| t.name[prefix.len()..].starts_with("module."));
    if strip_module {
        prefix.push_str("module.");
    }
    for t in &mut tensors {
        t.name = t.name[prefix.len()..].to_string();
    }
    ((!prefix.is_empty()).then_some(prefix), tensors)
}

/// Reads every tensor of `path` (lazily: data is read when applied).
fn read_tensors(path: &Path, format: WeightFormat) -> Result<Vec<PackTensor>, ImportError> {
    let read_error = |message: String| ImportError::Read {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(read_error("no such file".into()));
    }
    Ok(match format {
        WeightFormat::Pytorch => {
            let mut store = PytorchStore::from_file(path).map_indices_contiguous(false);
            store
                .get_all_tensors()
                .map_err(|e| read_error(e.to_string()))?
                .values()
                .cloned()
                .collect()
        }
        WeightFormat::Safetensors => {
            let mut store = SafetensorsStore::from_file(path);
            store
                .get_all_tensors()
                .map_err(|e| read_error(e.to_string()))?
                .values()
                .cloned()
                .collect()
        }
    })
}

/// Imports the PyTorch weights at `path` (format by extension) into `module`, an `arch`
/// module built with the matching configuration. Strict: every tensor of the module must be
/// in the file with its shape, and every tensor of the file in the module.
pub fn import_weights<M: Module>(
    module: M,
    path: &Path,
    arch: Arch,
) -> Result<(M, ImportReport), ImportError> {
    let format = WeightFormat::from_path(path).ok_or_else(|| ImportError::Format {
        path: path.to_path_buf(),
    })?;
    let (stripped_prefix, tensors) = strip_wrappers(read_tensors(path, format)?);
    let file = || path.to_path_buf();

    let mut skipped_counters = 0;
    let mut unexpected = Vec::new();
    let mut file_shapes: HashMap<String, Vec<usize>> = HashMap::new();
    let mut kept = Vec::with_capacity(tensors.len());
    for mut tensor in tensors {
        if tensor.name.ends_with(".num_batches_tracked") {
            skipped_counters += 1;
            continue;
        }
        let Some(module_path) = module_path(arch, &tensor.name) else {
            unexpected.push(tensor.name);
            continue;
        };
        if tensor.dtype != DType::F32 {
            return Err(ImportError::DType {
                path: file(),
                tensor: tensor.name,
                dtype: format!("{:?}", tensor.dtype),
            });
        }
        file_shapes.insert(state_dict_key(arch, &module_path), tensor.shape.to_vec());
        tensor.name = module_path;
        kept.push(tensor);
    }

    let mut module = module;
    let result = module.apply(kept, None, Some(Box::new(PyTorchToBurnAdapter)), true);

    if let Some(error) = result.errors.first() {
        return Err(match error {
            ApplyError::ShapeMismatch { path, expected, .. } => {
                let tensor = state_dict_key(arch, path);
                // Linear weights (the only 2-D `weight`s of these models) are compared after
                // the adapter's transposition: report PyTorch's `[out, in]`.
                let mut expected = expected.to_vec();
                if expected.len() == 2 && path.ends_with(".weight") {
                    expected.reverse();
                }
                ImportError::Shape {
                    path: file(),
                    arch,
                    found: file_shapes.get(&tensor).cloned().unwrap_or_default(),
                    tensor,
                    expected,
                }
            }
            ApplyError::DTypeMismatch { path, found, .. } => ImportError::DType {
                path: file(),
                tensor: state_dict_key(arch, path),
                dtype: format!("{found:?}"),
            },
            ApplyError::AdapterError { path, message }
            | ApplyError::LoadError { path, message } => ImportError::Tensor {
                path: file(),
                tensor: state_dict_key(arch, path),
                message: message.clone(),
            },
        });
    }
    if !result.missing.is_empty() {
        return Err(ImportError::Missing {
            path: file(),
            arch,
            tensors: result
                .missing
                .iter()
                .map(|(p, _)| state_dict_key(arch, p))
                .collect(),
        });
    }
    unexpected.extend(result.unused.iter().map(|p| state_dict_key(arch, p)));
    if !unexpected.is_empty() {
        unexpected.sort();
        return Err(ImportError::Unexpected {
            path: file(),
            arch,
            tensors: unexpected,
        });
    }
    Ok((
        module,
        ImportReport {
            format,
            applied: result.applied.len(),
            skipped_counters,
            stripped_prefix,
        },
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcn_sequential_indices_map_both_ways() {
        assert_eq!(
            module_path(Arch::Pcn, "mlp.4.weight").as_deref(),
            Some("mlp.2.weight")
        );
        assert_eq!(
            module_path(Arch::Pcn, "final_conv.0.bias").as_deref(),
            Some("final_conv.0.bias")
        );
        assert_eq!(module_path(Arch::Pcn, "first_conv.1.weight"), None);
        assert_eq!(state_dict_key(Arch::Pcn, "mlp.2.weight"), "mlp.4.weight");
        assert_eq!(
            module_path(Arch::PfNet, "latentfeature.Convlayers1.0.bn1.weight").as_deref(),
            Some("latentfeature.Convlayers1.0.bn1.weight")
        );
        assert_eq!(
            state_dict_key(Arch::PfNet, "latentfeature.Convlayers1.0.bn1.gamma"),
            "latentfeature.Convlayers1.0.bn1.weight"
        );
        assert_eq!(state_dict_key(Arch::AranetFull, "bn2_.beta"), "bn2_.bias");
    }

    #[test]
    fn unknown_extensions_and_missing_files_are_errors() {
        assert_eq!(
            WeightFormat::from_path(Path::new("a/b.PTH")),
            Some(WeightFormat::Pytorch)
        );
        assert_eq!(WeightFormat::from_path(Path::new("w.bpk")), None);
        let pcn = || super::super::PcnConfig::new().init(&burn::tensor::Device::flex());
        let err = import_weights(pcn().unwrap(), Path::new("w.npz"), Arch::Pcn).unwrap_err();
        assert!(matches!(err, ImportError::Format { .. }), "{err}");
        let err = import_weights(pcn().unwrap(), Path::new("/no/such.pt"), Arch::Pcn).unwrap_err();
        assert!(matches!(err, ImportError::Read { .. }), "{err}");
    }
}
