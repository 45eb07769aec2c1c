//! Every format round-trips a realistic cloud through files on disk, through the public
//! `read`/`write`/`read_path`/`write_path` API, with attributes where the format keeps them.

use aranet_geometry::cloud::{Attribute, PointCloud, ScalarKind};
use aranet_geometry::io::{
    Format, IoError, PcdEncoding, PlyEncoding, ReadLimits, read, read_path, write, write_path,
};

fn scan(n: usize) -> PointCloud {
    let points: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let t = i as f32 * 0.013;
            [
                1500.0 + t.cos() * 250.0,
                -t.sin() * 80.125,
                (i % 97) as f32 * 0.001,
            ]
        })
        .collect();
    PointCloud {
        attributes: vec![
            Attribute {
                name: "intensity".into(),
                kind: ScalarKind::U16,
                values: (0..n).map(|i| (i * 37 % 4096) as f32).collect(),
            },
            Attribute {
                name: "nx".into(),
                kind: ScalarKind::F32,
                values: (0..n).map(|i| (i as f32 * 0.7).sin()).collect(),
            },
        ],
        points,
    }
}

#[test]
fn every_format_round_trips_through_files() {
    let dir = tempfile::tempdir().unwrap();
    let cloud = scan(5000);
    let positions = PointCloud::from_points(cloud.points.clone());
    let cases = [
        (Format::Ply(PlyEncoding::Ascii), "ply", true),
        (Format::Ply(PlyEncoding::BinaryLittleEndian), "ply", true),
        (Format::Ply(PlyEncoding::BinaryBigEndian), "ply", true),
        (Format::Pcd(PcdEncoding::Ascii), "pcd", true),
        (Format::Pcd(PcdEncoding::Binary), "pcd", true),
        (Format::Pcd(PcdEncoding::BinaryCompressed), "pcd", true),
        (Format::Xyz, "xyz", false),
        (Format::Csv, "csv", false),
        (Format::Pts, "pts", false),
        (Format::RawF32, "bin", false),
    ];
    for (i, (format, ext, keeps_kinds)) in cases.into_iter().enumerate() {
        let path = dir.path().join(format!("scan{i}.{ext}"));
        write_path(&cloud, format, &path).unwrap();
        let back = read_path(&path, &ReadLimits::default()).unwrap();
        assert_eq!(back.points, cloud.points, "{format:?}");
        match format {
            Format::Pts | Format::RawF32 => assert_eq!(back, positions, "{format:?}"),
            _ if keeps_kinds => assert_eq!(back, cloud, "{format:?}"),
            _ => {
                // Text tables keep names and values; kinds come back as F32.
                for (a, b) in cloud.attributes.iter().zip(&back.attributes) {
                    assert_eq!((&a.name, &a.values), (&b.name, &b.values), "{format:?}");
                    assert_eq!(b.kind, ScalarKind::F32);
                }
            }
        }
        // In-memory read of the same bytes agrees.
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(read(&bytes, format, &ReadLimits::default()).unwrap(), back);
    }
}

#[test]
fn limits_apply_to_real_files() {
    let mut buf = Vec::new();
    write(
        &scan(1000),
        Format::Ply(PlyEncoding::BinaryLittleEndian),
        &mut buf,
    )
    .unwrap();
    let tight = ReadLimits {
        max_points: 999,
        ..ReadLimits::default()
    };
    assert!(matches!(
        read(&buf, Format::Ply(PlyEncoding::Ascii), &tight),
        Err(IoError::TooManyPoints { declared: 1000, .. })
    ));
    // Cut the body: the header's count now lies.
    buf.truncate(buf.len() - 100);
    assert!(matches!(
        read(
            &buf,
            Format::Ply(PlyEncoding::Ascii),
            &ReadLimits::default()
        ),
        Err(IoError::CountExceedsBody { .. })
    ));
}
