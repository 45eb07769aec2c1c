//! ModelNet40, in either public layout:
//!
//! ```text
//! Meshes (ModelNet40.zip):           root/<class>/{train,test}/<class>_NNNN.off
//! Resampled (modelnet40_normal_resampled):
//!   root/modelnet40_shape_names.txt  one class per line, label order
//!   root/modelnet40_{train,test}.txt "<class>_NNNN" per line
//!   root/<class>/<class>_NNNN.txt    "x,y,z,nx,ny,nz" rows (10 000 points)
//! ```
//!
//! Mesh labels follow sorted class directory names (which equal the shape-names order).
//! ModelNet40 has no validation split.

use super::{DatasetError, Sample, Split, has_ext, layout, list_dir, read_index, stem};
use crate::cloud::PointCloud;
use crate::io::off::read_off;
use crate::io::xyz::{Delimiter, read_xyz};
use crate::io::{ReadLimits, read_file};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Which of the two public layouts a tree has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// `.off` meshes per class and split.
    Meshes,
    /// Resampled `.txt` point clouds with normals.
    Resampled,
}

/// An opened ModelNet40 tree.
#[derive(Debug, Clone)]
pub struct ModelNet40 {
    root: PathBuf,
    layout: Layout,
    classes: Vec<String>,
}

const SHAPE_NAMES: &str = "modelnet40_shape_names.txt";

impl ModelNet40 {
    /// Opens the tree at `root`; the resampled layout is recognised by its shape-names file.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let names = root.join(SHAPE_NAMES);
        let (layout, classes) = if names.is_file() {
            let classes = read_index(&names)?
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(String::from)
                .collect();
            (Layout::Resampled, classes)
        } else {
            let dirs = list_dir(root, |p| {
                p.join("train").is_dir() || p.join("test").is_dir()
            })?;
            (Layout::Meshes, dirs.iter().map(|d| stem(d)).collect())
        };
        if Vec::is_empty(&classes) {
            return Err(super::layout(root, "no ModelNet40 classes found"));
        }
        Ok(ModelNet40 {
            root: root.to_path_buf(),
            layout,
            classes,
        })
    }

    /// The layout found.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Class names in label order.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }

    fn sample(&self, class: &str, model_id: String, path: PathBuf) -> Result<Sample, DatasetError> {
        let label = self
            .classes
            .iter()
            .position(|c| c == class)
            .ok_or_else(|| layout(&path, format!("unknown class `{class}`")))?;
        Ok(Sample {
            path,
            category: class.to_string(),
            category_id: class.to_string(),
            model_id,
            label,
        })
    }

    /// The samples of `split` (`Val` is a layout error: ModelNet40 has none).
    pub fn samples(&self, split: Split) -> Result<Vec<Sample>, DatasetError> {
        if split == Split::Val {
            return Err(layout(&self.root, "ModelNet40 has no validation split"));
        }
        match self.layout {
            Layout::Meshes => {
                let mut out = Vec::new();
                for class in &self.classes {
                    let dir = self.root.join(class).join(split.as_str());
                    for path in list_dir(&dir, |p| has_ext(p, "off"))? {
                        out.push(self.sample(class, stem(&path), path)?);
                    }
                }
                Ok(out)
            }
            Layout::Resampled => {
                let list = self.root.join(format!("modelnet40_{}.txt", split.as_str()));
                read_index(&list)?
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .map(|id| {
                        let (class, _) = id
                            .rsplit_once('_')
                            .ok_or_else(|| layout(&list, format!("malformed entry `{id}`")))?;
                        let path = self.root.join(class).join(format!("{id}.txt"));
                        self.sample(class, id.to_string(), path)
                    })
                    .collect()
            }
        }
    }

    /// Loads `points` points of a sample: surface samples of the mesh (seeded by `seed`), or
    /// the first `points` rows of a resampled file, with normals as `nx`, `ny`, `nz`.
    pub fn load(
        &self,
        sample: &Sample,
        points: usize,
        seed: u64,
        limits: &ReadLimits,
    ) -> Result<PointCloud, DatasetError> {
        let bytes = read_file(&sample.path, limits)?;
        match self.layout {
            Layout::Meshes => {
                let mesh = read_off(&bytes, limits)?;
                let n = points.min(limits.max_points);
                let cloud = mesh.sample_surface(n, &mut ChaCha8Rng::seed_from_u64(seed));
                if cloud.is_empty() && n > 0 {
                    return Err(layout(&sample.path, "mesh has no surface area"));
                }
                Ok(cloud)
            }
            Layout::Resampled => {
                let mut cloud = read_xyz(&bytes, Delimiter::Comma, limits)?;
                if !cloud.attributes.is_empty() {
                    if cloud.attributes.len() != 3 {
                        return Err(layout(&sample.path, "expected x,y,z,nx,ny,nz rows"));
                    }
                    for (a, name) in cloud.attributes.iter_mut().zip(["nx", "ny", "nz"]) {
                        a.name = name.to_string();
                    }
                }
                let keep: Vec<usize> = (0..cloud.len().min(points)).collect();
                Ok(cloud.select(&keep))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    const TETRA: &str =
        "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n";

    #[test]
    fn mesh_layout_enumerates_and_samples_surfaces() {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        for (class, split, id) in [
            ("night_stand", "train", "night_stand_0001"),
            ("airplane", "train", "airplane_0002"),
            ("airplane", "train", "airplane_0001"),
            ("airplane", "test", "airplane_0627"),
            ("night_stand", "test", "night_stand_0201"),
        ] {
            fs::create_dir_all(r.join(class).join(split)).unwrap();
            fs::write(r.join(class).join(split).join(format!("{id}.off")), TETRA).unwrap();
        }
        fs::write(r.join("README.txt"), "not a class").unwrap();
        let ds = ModelNet40::open(r).unwrap();
        assert_eq!(ds.layout(), Layout::Meshes);
        assert_eq!(ds.classes(), ["airplane", "night_stand"]);
        let s = ds.samples(Split::Train).unwrap();
        let ids: Vec<(&str, usize)> = s.iter().map(|s| (s.model_id.as_str(), s.label)).collect();
        assert_eq!(
            ids,
            [
                ("airplane_0001", 0),
                ("airplane_0002", 0),
                ("night_stand_0001", 1)
            ]
        );
        assert_eq!(ds.samples(Split::Test).unwrap().len(), 2);
        fs::remove_dir_all(r.join("night_stand/test")).unwrap();
        assert!(matches!(ds.samples(Split::Test), Err(DatasetError::Io(_))));
        assert!(matches!(
            ds.samples(Split::Val),
            Err(DatasetError::Layout { .. })
        ));
        let lim = ReadLimits::default();
        let a = ds.load(&s[0], 256, 3, &lim).unwrap();
        assert_eq!(a.len(), 256);
        assert_eq!(
            a,
            ds.load(&s[0], 256, 3, &lim).unwrap(),
            "seeded sampling is deterministic"
        );
        assert!(
            a.points
                .iter()
                .all(|p| p.iter().all(|&c| c >= -1e-6) && p.iter().sum::<f32>() <= 1.0 + 1e-5)
        );
    }

    #[test]
    fn resampled_layout_reads_normals() {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        fs::write(r.join(SHAPE_NAMES), "airplane\nbathtub\nnight_stand\n").unwrap();
        fs::write(
            r.join("modelnet40_train.txt"),
            "night_stand_0001\nairplane_0001\n",
        )
        .unwrap();
        fs::write(r.join("modelnet40_test.txt"), "sofa_0001\n").unwrap();
        for (class, id) in [
            ("night_stand", "night_stand_0001"),
            ("airplane", "airplane_0001"),
        ] {
            fs::create_dir_all(r.join(class)).unwrap();
            fs::write(
                r.join(class).join(format!("{id}.txt")),
                "0.1,0.2,0.3,0,0,1\n0.4,0.5,0.6,1,0,0\n0.7,0.8,0.9,0,1,0\n",
            )
            .unwrap();
        }
        let ds = ModelNet40::open(r).unwrap();
        assert_eq!(ds.layout(), Layout::Resampled);
        let s = ds.samples(Split::Train).unwrap();
        assert_eq!((s[0].category.as_str(), s[0].label), ("night_stand", 2));
        let c = ds.load(&s[0], 2, 0, &ReadLimits::default()).unwrap();
        assert_eq!(c.points, vec![[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]]);
        assert_eq!(c.attribute("nz").unwrap().values, vec![1.0, 0.0]);
        assert!(matches!(
            ds.samples(Split::Test),
            Err(DatasetError::Layout { .. })
        ));
    }
}
