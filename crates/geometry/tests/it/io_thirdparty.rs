//! Interoperability with third-party readers and writers: PLY with Python plyfile (files we
//! write open there with the same points, properties and comments; files it writes open here),
//! LAS 1.2/1.4 and LAZ with laspy (georeferenced coordinates to the file's precision, scale,
//! offset and the CRS VLR kept both ways), E57 with pye57 (two posed scan positions merged in
//! the file's frame, invalid points skipped, the coordinate metadata kept both ways).

use aranet_geometry::cloud::{Attribute, PointCloud, ScalarKind};
use aranet_geometry::io::ply::{PlyEncoding, read_ply_with_comments, write_ply};
use aranet_geometry::io::{Format, ReadLimits, read_path, read_path_located, write_path_located};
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

/// The points of a laspy report, in `f64`.
fn report_points(v: &Value) -> Vec<[f64; 3]> {
    v["points"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| [0, 1, 2].map(|k| p[k].as_f64().unwrap()))
        .collect()
}

#[test]
fn laspy_las_and_laz_files_open_here_at_full_georeferenced_precision() {
    let dir = tempfile::tempdir().unwrap();
    for (name, version) in [("a.las", "1.2"), ("b.las", "1.4"), ("c.laz", "1.4")] {
        let path = dir.path().join(name);
        let out = crate::python::run_python(
            "io_las.py",
            &[OsStr::new("write"), path.as_os_str(), OsStr::new(version)],
        );
        let written = report_points(&serde_json::from_str(&out).unwrap());
        let located = read_path_located(&path, &ReadLimits::default()).unwrap();
        assert!(located.origin[0] > 5e6, "{name}: {:?}", located.origin);
        let frame = located.las_frame().unwrap();
        assert_eq!(frame.scale, [1e-4; 3], "{name}");
        assert_eq!(frame.offset, [5_432_000.0, 612_000.0, 0.0], "{name}");
        assert!(
            frame.vlrs.iter().any(|v| v.user_id == "LASF_Projection"
                && v.record_id == 2112
                && v.data.starts_with(b"PROJCS")),
            "{name}: {:?}",
            frame.vlrs
        );
        let read: Vec<[f64; 3]> = located.absolute().collect();
        assert_eq!(read.len(), written.len(), "{name}");
        // The file holds 1e-4 steps; f32 relative to the origin keeps them.
        for (a, b) in read.iter().zip(&written) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 6e-5, "{name}: {a:?} vs {b:?}");
            }
        }
        // The f32 path loses the sub-metre part at these offsets: what recentring is for.
        let rounded = read_path(&path, &ReadLimits::default()).unwrap();
        let worst = rounded
            .points
            .iter()
            .zip(&written)
            .map(|(p, w)| (f64::from(p[0]) - w[0]).abs())
            .fold(0.0f64, f64::max);
        assert!(worst > 0.01, "{name}: f32 rounding error {worst}");
    }
}

#[test]
fn laspy_reads_the_las_and_laz_we_write_in_the_frame_we_read() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source.las");
    crate::python::run_python(
        "io_las.py",
        &[OsStr::new("write"), source.as_os_str(), OsStr::new("1.4")],
    );
    let located = read_path_located(&source, &ReadLimits::default()).unwrap();
    for (name, compressed) in [("out.las", false), ("out.laz", true)] {
        let path = dir.path().join(name);
        write_path_located(&located, Format::Las { compressed }, &path).unwrap();
        let v: Value = serde_json::from_str(&crate::python::run_python(
            "io_las.py",
            &[OsStr::new("read"), path.as_os_str()],
        ))
        .unwrap();
        assert_eq!(v["version"], "1.4", "{name}");
        assert_eq!(v["count"], 300, "{name}");
        assert_eq!(v["scales"], serde_json::json!([1e-4, 1e-4, 1e-4]), "{name}");
        assert_eq!(
            v["offsets"],
            serde_json::json!([5_432_000.0, 612_000.0, 0.0]),
            "{name}"
        );
        let vlrs = v["vlrs"].as_array().unwrap();
        assert!(
            vlrs.iter()
                .any(|r| r[0] == "LASF_Projection" && r[1] == 2112),
            "{name}: {vlrs:?}"
        );
        for (a, b) in located.absolute().zip(report_points(&v)) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 6e-5, "{name}: {a:?} vs {b:?}");
            }
        }
    }
}

#[test]
fn pye57_scans_open_here_merged_in_the_files_frame_at_georeferenced_precision() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two-positions.e57");
    let out = crate::python::run_python("io_e57.py", &[OsStr::new("write"), path.as_os_str()]);
    let written = report_points(&serde_json::from_str(&out).unwrap());
    let located = read_path_located(&path, &ReadLimits::default()).unwrap();
    assert!(located.origin[0] > 5e6, "{:?}", located.origin);
    let frame = located.e57_frame().unwrap();
    assert_eq!(frame.scans, 2);
    assert!(
        frame
            .coordinate_metadata
            .as_deref()
            .is_some_and(|m| m.starts_with("PROJCS[\"ETRS89")),
        "{frame:?}"
    );
    // 500 points less the 14 marked invalid, in pye57's order with both poses applied.
    let read: Vec<[f64; 3]> = located.absolute().collect();
    assert_eq!(read.len(), written.len());
    assert_eq!(read.len(), 486);
    for (a, b) in read.iter().zip(&written) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-5, "{a:?} vs {b:?}");
        }
    }
}

#[test]
fn pye57_reads_the_e57_we_write_in_the_frame_we_read() {
    let dir = tempfile::tempdir().unwrap();
    let source = dir.path().join("source.e57");
    crate::python::run_python("io_e57.py", &[OsStr::new("write"), source.as_os_str()]);
    let mut located = read_path_located(&source, &ReadLimits::default()).unwrap();
    let n = located.cloud.len();
    located.cloud.attributes.push(Attribute {
        name: "source".into(),
        kind: ScalarKind::U8,
        values: (0..n).map(|i| (i % 2) as f32).collect(),
    });
    let path = dir.path().join("out.e57");
    write_path_located(&located, Format::E57, &path).unwrap();
    let v: Value = serde_json::from_str(&crate::python::run_python(
        "io_e57.py",
        &[OsStr::new("read"), path.as_os_str()],
    ))
    .unwrap();
    assert_eq!(v["scans"], 1);
    assert_eq!(
        v["coordinate_metadata"].as_str(),
        located.e57_frame().unwrap().coordinate_metadata.as_deref()
    );
    assert_eq!(
        v["fields"][0],
        serde_json::json!(["cartesianX", "cartesianY", "cartesianZ", "aranet:source"])
    );
    let theirs = report_points(&v);
    assert_eq!(theirs.len(), n);
    for (a, b) in located.absolute().zip(&theirs) {
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() <= 1e-9, "{a:?} vs {b:?}");
        }
    }
}
