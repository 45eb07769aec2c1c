//! `synth::generate` end to end: layout, determinism, splits, metadata and previews.

use aranet_geometry::synth::{DatasetSpec, PartFamily, SynthError, generate};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

fn files(root: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

fn spec(seed: u64) -> DatasetSpec {
    DatasetSpec {
        per_family: 5,
        seed,
        points: 256,
        previews_per_family: 2,
        ..DatasetSpec::default()
    }
}

#[test]
fn dataset_is_deterministic_complete_and_split_cleanly() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let mut seen = Vec::new();
    let sa = generate(a.path(), &spec(7), |p| seen.push((p.done, p.total))).unwrap();
    let sb = generate(b.path(), &spec(7), |_| {}).unwrap();
    let sc = generate(c.path(), &spec(8), |_| {}).unwrap();
    assert_eq!(seen.len(), 40);
    assert_eq!(seen.last(), Some(&(40, 40)));
    let (fa, fb) = (files(a.path()), files(b.path()));
    assert_eq!(fa.keys().collect::<Vec<_>>(), fb.keys().collect::<Vec<_>>());
    for (k, v) in &fa {
        assert!(
            fb[k] == *v,
            "{k} differs between two runs with the same seed"
        );
    }
    assert_eq!(sa.sha256, sb.sha256);
    assert_ne!(sa.sha256, sc.sha256, "another seed gives other data");

    let manifest: Value = serde_json::from_slice(&fa["manifest.json"]).unwrap();
    assert_eq!(manifest["sha256"], sa.sha256.as_str());
    assert_eq!(manifest["samples"], 40);
    let split = |name: &str| -> BTreeSet<String> {
        manifest["splits"][name]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    let (train, val, test) = (split("train"), split("val"), split("test"));
    assert!(train.is_disjoint(&val) && train.is_disjoint(&test) && val.is_disjoint(&test));
    let all: BTreeSet<String> = train.iter().chain(&val).chain(&test).cloned().collect();
    let expected: BTreeSet<String> = PartFamily::ALL
        .iter()
        .flat_map(|f| (0..5).map(move |i| format!("{f}/{i:05}")))
        .collect();
    assert_eq!(all, expected, "splits cover every sample exactly once");
    assert_eq!(train.len(), 32, "80 % of 5 per family = 4 per family");

    for id in &expected {
        let meta: Value = serde_json::from_slice(&fa[&format!("{id}/meta.json")]).unwrap();
        let n = |f: &str| fa[&format!("{id}/{f}.bin")].len();
        assert_eq!(n("complete"), 256 * 12);
        assert_eq!(n("partial") % 12, 0);
        let missing = n("missing") / 12;
        assert_eq!(meta["points"]["missing"], missing);
        assert_eq!(
            meta["missing_ratio"].as_f64().unwrap(),
            missing as f64 / 256.0
        );
        assert_eq!(meta["units"], "mm");
        assert_eq!(meta["params"]["family"], meta["family"]);
        let outliers = meta["outliers_added"].as_u64().unwrap() as usize;
        assert_eq!(n("partial") / 12, 256 - missing + outliers, "{id}");
    }
    for f in PartFamily::ALL {
        for k in 0..2 {
            let png = &fa[&format!("previews/{f}_{k}.png")];
            assert_eq!(&png[1..4], b"PNG");
        }
        assert!(!fa.contains_key(&format!("previews/{f}_2.png")));
    }
}

#[test]
fn invalid_specs_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let zero = DatasetSpec {
        points: 0,
        ..spec(0)
    };
    assert!(matches!(
        generate(dir.path(), &zero, |_| {}),
        Err(SynthError::ZeroPoints)
    ));
    let splits = DatasetSpec {
        splits: [0.5, 0.1, 0.1],
        ..spec(0)
    };
    assert!(matches!(
        generate(dir.path(), &splits, |_| {}),
        Err(SynthError::InvalidSpec(_))
    ));
    let none = DatasetSpec {
        families: vec![],
        ..spec(0)
    };
    assert!(matches!(
        generate(dir.path(), &none, |_| {}),
        Err(SynthError::InvalidSpec(_))
    ));
}
