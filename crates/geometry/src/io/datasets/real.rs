//! Real third-party shapes (`data/real/fetch.py`): triangle meshes in millimetres at their real
//! size, taken from software packages (CAD part libraries, robot and object models), each with
//! its source, category, licence and split in `manifest.json`. The split is by source: whole
//! sources are held out as the test set, the others split by shape into train and val.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{DatasetError, Split, layout, read_json};
use crate::cloud::mesh::TriangleMesh;
use crate::io::ReadLimits;
use crate::io::off::read_off_path;

/// One shape of the manifest.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct RealShape {
    /// `source/name`.
    pub id: String,
    /// The package it came from (rows of the tables are per source).
    pub source: String,
    /// What it is (`bearing`, `gear`, `robot_link`, …).
    pub category: String,
    /// The OFF mesh, relative to the root.
    pub file: PathBuf,
    /// Its licence (SPDX name).
    pub licence: String,
    /// `train`, `val` or `test`.
    pub split: String,
}

#[derive(Debug, Deserialize)]
struct Manifest {
    version: u32,
    shapes: Vec<RealShape>,
}

/// The shapes of a `fetch.py` output directory.
#[derive(Debug, Clone)]
pub struct RealShapes {
    root: PathBuf,
    shapes: Vec<RealShape>,
}

impl RealShapes {
    /// Reads `root/manifest.json` (version 1).
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let path = root.join("manifest.json");
        let manifest: Manifest = read_json(&path)?;
        if manifest.version != 1 {
            return Err(layout(
                &path,
                format!(
                    "manifest version {} (this reader knows 1)",
                    manifest.version
                ),
            ));
        }
        Ok(Self {
            root: root.to_path_buf(),
            shapes: manifest.shapes,
        })
    }

    /// The shapes of `split`, in manifest order.
    pub fn split(&self, split: Split) -> Vec<&RealShape> {
        self.shapes
            .iter()
            .filter(|s| s.split == split.as_str())
            .collect()
    }

    /// Loads a shape's mesh (mm).
    pub fn load(&self, shape: &RealShape) -> Result<TriangleMesh, DatasetError> {
        Ok(read_off_path(
            &self.root.join(&shape.file),
            &ReadLimits::default(),
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_lists_its_splits_and_loads_meshes() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("src")).unwrap();
        std::fs::write(
            dir.path().join("src/tet.off"),
            "OFF\n4 4 0\n0 0 0\n10 0 0\n0 10 0\n0 0 10\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n",
        )
        .unwrap();
        let shape = |id: &str, split: &str| {
            format!(
                r#"{{"id": "{id}", "source": "src", "category": "c", "file": "src/tet.off", "licence": "CC0-1.0", "split": "{split}", "size_mm": 10.0}}"#
            )
        };
        std::fs::write(
            dir.path().join("manifest.json"),
            format!(
                r#"{{"version": 1, "units": "mm", "shapes": [{}, {}]}}"#,
                shape("src/a", "test"),
                shape("src/b", "train")
            ),
        )
        .unwrap();
        let shapes = RealShapes::open(dir.path()).unwrap();
        let test = shapes.split(Split::Test);
        assert_eq!(test.len(), 1);
        assert_eq!(test[0].id, "src/a");
        assert_eq!(shapes.split(Split::Val).len(), 0);
        let mesh = shapes.load(test[0]).unwrap();
        assert_eq!((mesh.vertices.len(), mesh.triangles.len()), (4, 4));
        std::fs::write(
            dir.path().join("manifest.json"),
            r#"{"version": 2, "shapes": []}"#,
        )
        .unwrap();
        assert!(RealShapes::open(dir.path()).is_err());
        assert!(RealShapes::open(&dir.path().join("nope")).is_err());
    }
}
