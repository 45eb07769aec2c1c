//! Weight files in Burn 0.22's own record format, burnpack (`.bpk`): every parameter and BN
//! running statistic keyed by its module path. (Burn 0.22 replaced the older `.mpk`
//! recorders with burnpack.)

use std::path::Path;

use burn::module::Module;

use super::ModelError;

/// Writes `module`'s parameters and running statistics to `path` (burnpack).
pub fn save_weights<M: Module>(module: &M, path: &Path) -> Result<(), ModelError> {
    module
        .clone()
        .save_file(path)
        .map_err(|e| ModelError::Weights {
            path: path.display().to_string(),
            message: e.to_string(),
        })
}

/// Loads the weights at `path` into `module` (built with the same config), checking that every
/// tensor is present with its shape.
pub fn load_weights<M: Module>(module: M, path: &Path) -> Result<M, ModelError> {
    module.try_load_file(path).map_err(|e| ModelError::Weights {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}
