//! PCN (ShapeNet completion, as distributed with GRNet/PoinTr):
//!
//! ```text
//! root/PCN.json   [{"taxonomy_id": "02691156", "taxonomy_name": "airplane",
//!                   "train": [ids…], "val": [ids…], "test": [ids…]}, …]
//! root/<split>/partial/<synset>/<model_id>/NN.pcd   00.pcd … 07.pcd (8 views in train, 1 else)
//! root/<split>/complete/<synset>/<model_id>.pcd     16 384 points
//! ```
//!
//! Labels follow the category order of `PCN.json`.

use super::{Category, DatasetError, Sample, Split, has_ext, layout, list_dir, read_json};
use crate::cloud::PointCloud;
use crate::io::pcd::read_pcd;
use crate::io::{ReadLimits, read_file};
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Deserialize)]
struct Taxonomy {
    taxonomy_id: String,
    taxonomy_name: String,
    #[serde(default)]
    train: Vec<String>,
    #[serde(default)]
    val: Vec<String>,
    #[serde(default)]
    test: Vec<String>,
}

/// One PCN shape: the complete cloud ([`Sample::path`]) and its partial views.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PcnSample {
    /// The shape; `path` is the complete cloud.
    pub sample: Sample,
    /// The partial scans (`NN.pcd`), sorted by view number.
    pub partials: Vec<PathBuf>,
}

/// An opened PCN tree.
#[derive(Debug)]
pub struct Pcn {
    root: PathBuf,
    taxonomies: Vec<Taxonomy>,
}

impl Pcn {
    /// Opens the tree at `root`, reading `PCN.json`.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        Ok(Pcn {
            root: root.to_path_buf(),
            taxonomies: read_json(&root.join("PCN.json"))?,
        })
    }

    /// Categories in label order.
    pub fn categories(&self) -> Vec<Category> {
        self.taxonomies
            .iter()
            .map(|t| Category {
                name: t.taxonomy_name.clone(),
                id: t.taxonomy_id.clone(),
            })
            .collect()
    }

    /// The samples of `split`; every listed model must have a complete cloud and ≥ 1 view.
    pub fn samples(&self, split: Split) -> Result<Vec<PcnSample>, DatasetError> {
        let base = self.root.join(split.as_str());
        let mut out = Vec::new();
        for (label, t) in self.taxonomies.iter().enumerate() {
            let ids = match split {
                Split::Train => &t.train,
                Split::Val => &t.val,
                Split::Test => &t.test,
            };
            for id in ids {
                let complete = base
                    .join("complete")
                    .join(&t.taxonomy_id)
                    .join(format!("{id}.pcd"));
                if !complete.is_file() {
                    return Err(layout(&complete, "complete cloud missing"));
                }
                let views = base.join("partial").join(&t.taxonomy_id).join(id);
                let partials = list_dir(&views, |p| has_ext(p, "pcd"))?;
                if partials.is_empty() {
                    return Err(layout(&views, "no partial views"));
                }
                out.push(PcnSample {
                    sample: Sample {
                        path: complete,
                        category: t.taxonomy_name.clone(),
                        category_id: t.taxonomy_id.clone(),
                        model_id: id.clone(),
                        label,
                    },
                    partials,
                });
            }
        }
        Ok(out)
    }

    /// Loads view `view` of a sample and its complete cloud, as `(partial, complete)`.
    pub fn load(
        &self,
        sample: &PcnSample,
        view: usize,
        limits: &ReadLimits,
    ) -> Result<(PointCloud, PointCloud), DatasetError> {
        let partial_path = sample.partials.get(view).ok_or_else(|| {
            layout(
                &sample.sample.path,
                format!("view {view} of {} does not exist", sample.partials.len()),
            )
        })?;
        let partial = read_pcd(&read_file(partial_path, limits)?, limits)?;
        let complete = read_pcd(&read_file(&sample.sample.path, limits)?, limits)?;
        Ok((partial, complete))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::pcd::{PcdEncoding, write_pcd};
    use std::fs;

    fn put(path: &Path, n: usize) {
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        let cloud = PointCloud::from_points((0..n).map(|i| [i as f32, 0.0, 1.0]).collect());
        let mut f = fs::File::create(path).unwrap();
        write_pcd(&cloud, PcdEncoding::Binary, &mut f).unwrap();
    }

    #[test]
    fn enumerates_views_and_loads_pairs() {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        fs::write(
            r.join("PCN.json"),
            r#"[{"taxonomy_id": "02691156", "taxonomy_name": "airplane", "train": ["m1"], "test": ["m2"]},
                {"taxonomy_id": "02958343", "taxonomy_name": "car", "train": ["k1"], "val": []}]"#,
        )
        .unwrap();
        put(&r.join("train/complete/02691156/m1.pcd"), 16);
        put(&r.join("train/partial/02691156/m1/01.pcd"), 5);
        put(&r.join("train/partial/02691156/m1/00.pcd"), 4);
        put(&r.join("train/complete/02958343/k1.pcd"), 16);
        put(&r.join("train/partial/02958343/k1/00.pcd"), 3);
        put(&r.join("test/complete/02691156/m2.pcd"), 16);
        let ds = Pcn::open(r).unwrap();
        assert_eq!(ds.categories()[1].name, "car");
        let s = ds.samples(Split::Train).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].partials.len(), 2);
        assert!(s[0].partials[0].ends_with("00.pcd"));
        assert_eq!(
            (s[1].sample.label, s[1].sample.model_id.as_str()),
            (1, "k1")
        );
        let (partial, complete) = ds.load(&s[0], 1, &ReadLimits::default()).unwrap();
        assert_eq!((partial.len(), complete.len()), (5, 16));
        assert!(matches!(
            ds.load(&s[0], 2, &ReadLimits::default()),
            Err(DatasetError::Layout { .. })
        ));
        assert!(ds.samples(Split::Val).unwrap().is_empty());
        // The test model has no partial views.
        assert!(matches!(ds.samples(Split::Test), Err(DatasetError::Io(_))));
        assert!(matches!(
            Pcn::open(&r.join("train")),
            Err(DatasetError::Io(_))
        ));
    }
}
