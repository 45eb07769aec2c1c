//! PLY interoperability with a third-party reader/writer (Python plyfile): files we write open
//! there with the same points, properties and comments; files it writes open here.

use aranet_geometry::cloud::{Attribute, PointCloud, ScalarKind};
use aranet_geometry::io::ply::{PlyEncoding, read_ply_with_comments, write_ply};
use aranet_geometry::io::{Format, ReadLimits, read_path};
use serde_json::Value;
use std::ffi::OsStr;

fn completed_cloud() -> PointCloud {
    let points: Vec<[f32; 3]> = (0..40)
        .map(|i| {
            let t = i as f32 * 0.1;
            [t.cos() * 120.5, t.sin() * -3.25, t * 1e-4]
        })
        .collect();
    let n = points.len();
    PointCloud {
        points,
        attributes: vec![Attribute {
            name: "source".into(),
            kind: ScalarKind::U8,
            values: (0..n).map(|i| if i < 30 { 0.0 } else { 1.0 }).collect(),
        }],
    }
}

#[test]
fn plyfile_reads_what_we_write() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = completed_cloud();
    let comments = vec!["aranet gt_to_pre 0.00123".to_string()];
    for (enc, text) in [
        (PlyEncoding::Ascii, true),
        (PlyEncoding::BinaryLittleEndian, false),
    ] {
        let path = dir.path().join(format!("out-{text}.ply"));
        let mut f = std::fs::File::create(&path).unwrap();
        write_ply(&cloud, enc, &comments, &mut f).unwrap();
        drop(f);
        let out =
            crate::python::run_python("io_plyfile.py", &[OsStr::new("read"), path.as_os_str()]);
        let v: Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["count"], 40);
        assert_eq!(v["text"], text);
        assert_eq!(
            v["properties"],
            serde_json::json!([
                ["x", "float32"],
                ["y", "float32"],
                ["z", "float32"],
                ["source", "uint8"]
            ])
        );
        assert_eq!(v["comments"], serde_json::json!(comments));
        let rows = v["rows"].as_array().unwrap();
        for (i, row) in rows.iter().enumerate() {
            // plyfile may hold ascii values as f64: compare at f32 precision, exactly.
            let row: Vec<f32> = row
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
                .collect();
            assert_eq!(row[..3], cloud.points[i], "{enc:?} row {i}");
            assert_eq!(row[3], cloud.attributes[0].values[i]);
        }
    }
}

#[test]
fn we_read_what_plyfile_writes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("plyfile.ply");
    crate::python::run_python("io_plyfile.py", &[OsStr::new("write"), path.as_os_str()]);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(
        Format::sniff(&bytes),
        Some(Format::Ply(PlyEncoding::BinaryLittleEndian))
    );
    let (cloud, comments) = read_ply_with_comments(&bytes, &ReadLimits::default()).unwrap();
    assert_eq!(comments, ["written by plyfile"]);
    assert_eq!(cloud.len(), 5);
    for (i, p) in cloud.points.iter().enumerate() {
        assert_eq!(*p, [i as f32 * 0.5, -(i as f32), 1.25]);
    }
    let intensity = cloud.attribute("intensity").unwrap();
    assert_eq!(intensity.kind, ScalarKind::F64);
    assert_eq!(intensity.values, [0.0, 0.25, 0.5, 0.75, 1.0]);
    let red = cloud.attribute("red").unwrap();
    assert_eq!(red.kind, ScalarKind::U8);
    assert_eq!(red.values, [0.0, 50.0, 100.0, 150.0, 200.0]);
    assert_eq!(read_path(&path, &ReadLimits::default()).unwrap(), cloud);
}
