//! ShapeNet-Part (`shapenetcore_partanno_segmentation_benchmark_v0`), PF-Net's benchmark:
//!
//! ```text
//! root/synsetoffset2category.txt            "Airplane\t02691156" per line
//! root/<synset>/points/<model_id>.pts        x y z rows
//! root/<synset>/points_label/<model_id>.seg  one part label per point (optional)
//! root/train_test_split/shuffled_{train,val,test}_file_list.json
//!                                            ["shape_data/<synset>/<model_id>", …]
//! ```
//!
//! Labels follow the category names in sorted order, as PF-Net's and PointNet's loaders do.

use super::{Category, DatasetError, Sample, Split, layout, read_index, read_json};
use crate::cloud::{Attribute, PointCloud, ScalarKind};
use crate::io::pts::read_pts;
use crate::io::{ReadLimits, read_file};
use std::path::{Path, PathBuf};

/// An opened ShapeNet-Part tree.
#[derive(Debug, Clone)]
pub struct ShapeNetPart {
    root: PathBuf,
    categories: Vec<Category>,
}

impl ShapeNetPart {
    /// Opens the tree at `root`, reading `synsetoffset2category.txt`.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        let index = root.join("synsetoffset2category.txt");
        let mut categories = Vec::new();
        for line in read_index(&index)?.lines().filter(|l| !l.trim().is_empty()) {
            match line.split_whitespace().collect::<Vec<_>>().as_slice() {
                [name, id] => categories.push(Category {
                    name: name.to_string(),
                    id: id.to_string(),
                }),
                _ => return Err(layout(&index, format!("malformed line `{line}`"))),
            }
        }
        categories.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(ShapeNetPart {
            root: root.to_path_buf(),
            categories,
        })
    }

    /// Categories in label order.
    pub fn categories(&self) -> &[Category] {
        &self.categories
    }

    /// The samples of `split`, in the split file's order.
    pub fn samples(&self, split: Split) -> Result<Vec<Sample>, DatasetError> {
        let list = self
            .root
            .join("train_test_split")
            .join(format!("shuffled_{}_file_list.json", split.as_str()));
        let entries: Vec<String> = read_json(&list)?;
        entries
            .iter()
            .map(|entry| {
                let parts: Vec<&str> = entry.rsplit('/').take(2).collect();
                let [model_id, synset] = parts.as_slice() else {
                    return Err(layout(&list, format!("malformed entry `{entry}`")));
                };
                let (label, category) = self
                    .categories
                    .iter()
                    .enumerate()
                    .find(|(_, c)| c.id == *synset)
                    .ok_or_else(|| layout(&list, format!("unknown synset `{synset}`")))?;
                Ok(Sample {
                    path: self
                        .root
                        .join(synset)
                        .join("points")
                        .join(format!("{model_id}.pts")),
                    category: category.name.clone(),
                    category_id: category.id.clone(),
                    model_id: model_id.to_string(),
                    label,
                })
            })
            .collect()
    }

    /// Loads a sample's points; its `points_label/<id>.seg` part labels, when present,
    /// become a `U8` attribute `part` (their count must match the points).
    pub fn load(&self, sample: &Sample, limits: &ReadLimits) -> Result<PointCloud, DatasetError> {
        let mut cloud = read_pts(&read_file(&sample.path, limits)?, limits)?;
        let seg = self
            .root
            .join(&sample.category_id)
            .join("points_label")
            .join(format!("{}.seg", sample.model_id));
        if seg.exists() {
            let values = read_index(&seg)?
                .split_whitespace()
                .map(|t| t.parse::<u8>().map(f32::from))
                .collect::<Result<Vec<f32>, _>>()
                .map_err(|e| layout(&seg, format!("bad part label: {e}")))?;
            if values.len() != cloud.len() {
                return Err(layout(
                    &seg,
                    format!("{} labels for {} points", values.len(), cloud.len()),
                ));
            }
            cloud.attributes.push(Attribute {
                name: "part".into(),
                kind: ScalarKind::U8,
                values,
            });
        }
        Ok(cloud)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;

    fn fixture() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let r = dir.path();
        fs::write(
            r.join("synsetoffset2category.txt"),
            "Chair\t03001627\nAirplane\t02691156\n",
        )
        .unwrap();
        for (synset, id, pts) in [
            ("02691156", "a1", "0 0 0\n1 0 0\n"),
            ("03001627", "c1", "0 1 0\n0 0 1\n0 1 1\n"),
        ] {
            fs::create_dir_all(r.join(synset).join("points")).unwrap();
            fs::write(r.join(synset).join("points").join(format!("{id}.pts")), pts).unwrap();
        }
        fs::create_dir_all(r.join("03001627/points_label")).unwrap();
        fs::write(r.join("03001627/points_label/c1.seg"), "1\n2\n2\n").unwrap();
        fs::create_dir_all(r.join("train_test_split")).unwrap();
        fs::write(
            r.join("train_test_split/shuffled_train_file_list.json"),
            r#"["shape_data/03001627/c1", "shape_data/02691156/a1"]"#,
        )
        .unwrap();
        fs::write(
            r.join("train_test_split/shuffled_test_file_list.json"),
            r#"["shape_data/99999999/x"]"#,
        )
        .unwrap();
        fs::write(
            r.join("train_test_split/shuffled_val_file_list.json"),
            "{not json",
        )
        .unwrap();
        dir
    }

    #[test]
    fn enumerates_and_loads_with_sorted_labels_and_parts() {
        let dir = fixture();
        let ds = ShapeNetPart::open(dir.path()).unwrap();
        assert_eq!(ds.categories()[0].name, "Airplane");
        let s = ds.samples(Split::Train).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(
            (s[0].category.as_str(), s[0].label, s[0].model_id.as_str()),
            ("Chair", 1, "c1")
        );
        assert_eq!((s[1].category_id.as_str(), s[1].label), ("02691156", 0));
        let chair = ds.load(&s[0], &ReadLimits::default()).unwrap();
        assert_eq!(chair.len(), 3);
        assert_eq!(chair.attribute("part").unwrap().values, vec![1., 2., 2.]);
        assert!(
            ds.load(&s[1], &ReadLimits::default())
                .unwrap()
                .attribute("part")
                .is_none()
        );
    }

    #[test]
    fn bad_trees_are_typed_errors() {
        let dir = fixture();
        let ds = ShapeNetPart::open(dir.path()).unwrap();
        assert!(matches!(
            ds.samples(Split::Test),
            Err(DatasetError::Layout { .. })
        ));
        assert!(matches!(
            ds.samples(Split::Val),
            Err(DatasetError::Json { .. })
        ));
        fs::write(dir.path().join("03001627/points_label/c1.seg"), "1\n").unwrap();
        let s = ds.samples(Split::Train).unwrap();
        assert!(matches!(
            ds.load(&s[0], &ReadLimits::default()),
            Err(DatasetError::Layout { .. })
        ));
        assert!(matches!(
            ShapeNetPart::open(&dir.path().join("nope")),
            Err(DatasetError::Io(_))
        ));
    }
}
