//! Loaders for the public benchmark layouts users already have on disk: ShapeNet-Part
//! (PF-Net's benchmark), PCN and ModelNet40. Each enumerates the [`Sample`]s of a [`Split`]
//! and loads one sample to a [`PointCloud`](crate::cloud::PointCloud). [`real`] reads the
//! real third-party meshes `data/real/fetch.py` collects.

pub mod modelnet40;
pub mod pcn;
pub mod real;
pub mod shapenet_part;

use super::IoError;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// A dataset split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Training set.
    Train,
    /// Validation set.
    Val,
    /// Test set.
    Test,
}

impl Split {
    /// The split's name in file and directory names (`train`, `val`, `test`).
    pub fn as_str(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// A category of a dataset: its name and its id (ShapeNet synset, or the name again).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Category {
    /// Human-readable name (`Airplane`, `chair`, `night_stand`).
    pub name: String,
    /// Identifier used in paths (`02691156`; the name for ModelNet40).
    pub id: String,
}

/// One shape of a split.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Sample {
    /// The file holding the (complete) shape.
    pub path: PathBuf,
    /// Category name.
    pub category: String,
    /// Category id (synset for ShapeNet and PCN).
    pub category_id: String,
    /// Model id (file stem).
    pub model_id: String,
    /// Class label: the category's index in the dataset's category order.
    pub label: usize,
}

/// Why a dataset could not be enumerated or loaded.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// A file failed to read or parse.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The directory tree does not have the expected layout.
    #[error("{}: {message}", path.display())]
    Layout {
        /// The file or directory concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A JSON index file is malformed.
    #[error("{}: {source}", path.display())]
    Json {
        /// The file.
        path: PathBuf,
        /// The parse error.
        source: serde_json::Error,
    },
}

/// A layout error at `path`.
pub(crate) fn layout(path: &Path, message: impl Into<String>) -> DatasetError {
    DatasetError::Layout {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// Reads a small text index file (category lists, split lists).
pub(crate) fn read_index(path: &Path) -> Result<String, DatasetError> {
    std::fs::read_to_string(path).map_err(|source| {
        DatasetError::Io(IoError::File {
            path: path.to_path_buf(),
            source,
        })
    })
}

/// Parses a JSON index file.
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, DatasetError> {
    serde_json::from_str(&read_index(path)?).map_err(|source| DatasetError::Json {
        path: path.to_path_buf(),
        source,
    })
}

/// Entries of `dir` (sorted by name) that pass `keep`.
pub(crate) fn list_dir(
    dir: &Path,
    keep: impl Fn(&Path) -> bool,
) -> Result<Vec<PathBuf>, DatasetError> {
    let file_err = |source| {
        DatasetError::Io(IoError::File {
            path: dir.to_path_buf(),
            source,
        })
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(file_err)? {
        let path = entry.map_err(file_err)?.path();
        if keep(&path) {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

/// The file stem of `path` as a string.
pub(crate) fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// True when `path` has extension `ext` (case-insensitive).
pub(crate) fn has_ext(path: &Path, ext: &str) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case(ext))
}
