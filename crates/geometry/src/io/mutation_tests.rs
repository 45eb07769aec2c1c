//! Bounded, deterministic mutation testing of every parser: valid files of each format get
//! thousands of seeded byte flips, truncations, insertions and digit inflations; each parser
//! must return `Ok` or `Err`, never panic, and never allocate from a lying header.

use super::*;
use crate::cloud::{Attribute, ScalarKind};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

type Parser = fn(&[u8], &ReadLimits) -> Result<(), IoError>;

fn cloud() -> PointCloud {
    let points: Vec<_> = (0..24)
        .map(|i| {
            let t = i as f32 * 0.37;
            [t.sin() * 100.0, t.cos(), t * 1e-3]
        })
        .collect();
    let n = points.len();
    PointCloud {
        points,
        attributes: vec![
            Attribute {
                name: "source".into(),
                kind: ScalarKind::U8,
                values: (0..n).map(|i| (i % 2) as f32).collect(),
            },
            Attribute {
                name: "intensity".into(),
                kind: ScalarKind::F64,
                values: (0..n).map(|i| i as f32 * 0.5).collect(),
            },
        ],
    }
}

/// Valid inputs of every format, with the parser each must go through.
fn corpus() -> Vec<(&'static str, Vec<u8>, Parser)> {
    let c = cloud();
    let mut out: Vec<(&'static str, Vec<u8>, Parser)> = Vec::new();
    let as_cloud: fn(Format) -> Parser = |f| match f {
        Format::Ply(_) => |b, l| read(b, Format::Ply(PlyEncoding::Ascii), l).map(drop),
        Format::Pcd(_) => |b, l| read(b, Format::Pcd(PcdEncoding::Ascii), l).map(drop),
        Format::Xyz => |b, l| read(b, Format::Xyz, l).map(drop),
        Format::Csv => |b, l| read(b, Format::Csv, l).map(drop),
        Format::Pts => |b, l| read(b, Format::Pts, l).map(drop),
        Format::RawF32 => |b, l| read(b, Format::RawF32, l).map(drop),
        Format::Las { .. } => |b, l| read(b, Format::Las { compressed: false }, l).map(drop),
        Format::E57 => |b, l| read(b, Format::E57, l).map(drop),
    };
    let formats = [
        ("ply-ascii", Format::Ply(PlyEncoding::Ascii)),
        ("ply-le", Format::Ply(PlyEncoding::BinaryLittleEndian)),
        ("ply-be", Format::Ply(PlyEncoding::BinaryBigEndian)),
        ("pcd-ascii", Format::Pcd(PcdEncoding::Ascii)),
        ("pcd-binary", Format::Pcd(PcdEncoding::Binary)),
        ("pcd-compressed", Format::Pcd(PcdEncoding::BinaryCompressed)),
        ("xyz", Format::Xyz),
        ("csv", Format::Csv),
        ("pts", Format::Pts),
        ("raw", Format::RawF32),
        ("las", Format::Las { compressed: false }),
        ("laz", Format::Las { compressed: true }),
        ("e57", Format::E57),
    ];
    for (name, f) in formats {
        let mut buf = Vec::new();
        write(&c, f, &mut buf).expect("write corpus file");
        out.push((name, buf, as_cloud(f)));
    }
    let with_faces = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n\
        property float x\nproperty float y\nproperty float z\n\
        element face 1\nproperty list uchar int vertex_indices\nend_header\n"
        .iter()
        .copied()
        .chain([0u8; 36])
        .chain([3u8])
        .chain([0u8, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0])
        .collect();
    out.push((
        "ply-faces",
        with_faces,
        as_cloud(Format::Ply(PlyEncoding::Ascii)),
    ));
    out.push((
        "pts-count",
        b"3\n1 2 3 4 5 6 7\n1 2 3 4 5 6 7\n0 0 0 0 0 0 0\n".to_vec(),
        as_cloud(Format::Pts),
    ));
    out.push((
        "off",
        b"OFF\n# cube corner\n4 2 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 1 2\n4 0 1 2 3 255 0 0\n"
            .to_vec(),
        |b, l| off::read_off(b, l).map(drop),
    ));
    out
}

fn mutate(rng: &mut ChaCha8Rng, input: &[u8]) -> Vec<u8> {
    let mut m = input.to_vec();
    for _ in 0..rng.random_range(1..=3) {
        let at = rng.random_range(0..=m.len());
        match rng.random_range(0..5) {
            0 if !m.is_empty() => {
                let i = at.min(m.len() - 1);
                m[i] = rng.random();
            }
            1 => m.truncate(at),
            2 => {
                const BYTES: &[u8] = b"0123456789 \n\r-+.eE#,nanif\xff\x00";
                let b = BYTES[rng.random_range(0..BYTES.len())];
                m.insert(at, b);
            }
            3 => m
                .splice(at..at, b"99999999999999999".iter().copied())
                .for_each(drop),
            _ => {
                let end = rng.random_range(at..=m.len());
                m.drain(at..end);
            }
        }
    }
    m
}

#[test]
fn parsers_never_panic_on_mutated_input() {
    let limits = ReadLimits {
        max_points: 1_000_000,
        max_bytes: 1 << 20,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    for (name, input, parse) in corpus() {
        assert!(
            parse(&input, &limits).is_ok(),
            "{name}: unmutated input must parse"
        );
        let mut errors = 0;
        for _ in 0..1500 {
            let m = mutate(&mut rng, &input);
            if parse(&m, &limits).is_err() {
                errors += 1;
            }
        }
        assert!(
            errors > 100,
            "{name}: only {errors} of 1500 mutations were rejected"
        );
    }
}
