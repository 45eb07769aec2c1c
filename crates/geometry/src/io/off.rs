//! Object File Format (`.off`) meshes, as ModelNet40 ships them.
//!
//! `OFF`, then `vertices faces edges`, then one `x y z` line per vertex and one
//! `k i₁ … i_k [colour…]` line per face. Polygons are fan-triangulated. ModelNet40's known
//! defect — counts on the `OFF` line itself (`OFF490 518 0`) — is accepted. `#` comments and
//! blank lines are skipped. Turn a mesh into a cloud with
//! [`TriangleMesh::sample_surface`](crate::cloud::mesh::TriangleMesh::sample_surface).

use super::text::{Delimiter, Line, TextCursor};
use super::{IoError, ReadLimits, read_file};
use crate::cloud::mesh::TriangleMesh;
use std::path::Path;

/// Fewest bytes a vertex line (`0 0 0\n`) and a face line (`3 0 0 0\n`) can take.
const MIN_VERTEX_LINE: u64 = 6;
const MIN_FACE_LINE: u64 = 8;

/// Reads an OFF mesh.
pub fn read_off(bytes: &[u8], limits: &ReadLimits) -> Result<TriangleMesh, IoError> {
    limits.check_bytes(bytes.len())?;
    let mut cursor = TextCursor::new(bytes);
    let first = cursor
        .next_content_line(Some("#"))?
        .ok_or(IoError::BadMagic { format: "OFF" })?;
    let rest = first
        .text
        .trim()
        .strip_prefix("OFF")
        .ok_or(IoError::BadMagic { format: "OFF" })?;
    let counts_line = if rest.trim().is_empty() {
        cursor
            .next_content_line(Some("#"))?
            .ok_or(IoError::UnterminatedHeader {
                terminator: "vertex/face counts",
            })?
    } else {
        Line {
            number: first.number,
            text: rest,
        }
    };
    let counts = counts_line.tokens(Delimiter::Whitespace);
    let (nv, nf): (u64, u64) = match counts.as_slice() {
        [v, f] | [v, f, _] => (counts_line.parse(v, 0)?, counts_line.parse(f, 1)?),
        _ => return Err(counts_line.error("expected `vertices faces [edges]`")),
    };
    let body = cursor.rest().len() + 1;
    let nv = limits.check_count(nv, MIN_VERTEX_LINE, body)?;
    let unlimited = ReadLimits {
        max_points: usize::MAX,
        ..*limits
    };
    let min_all = (nv as u64) * MIN_VERTEX_LINE + nf.saturating_mul(MIN_FACE_LINE);
    unlimited.check_count(nf, MIN_FACE_LINE, body)?;
    if min_all > body as u64 {
        return Err(IoError::CountExceedsBody {
            declared: nv as u64 + nf,
            needed: min_all,
            available: body as u64,
        });
    }
    let mut mesh = TriangleMesh {
        vertices: Vec::with_capacity(nv),
        triangles: Vec::new(),
    };
    for i in 0..nv {
        let line = cursor.expect_record(Some("#"), "vertices", nv as u64, i as u64)?;
        let tokens = line.tokens(Delimiter::Whitespace);
        let [x, y, z] = match tokens.as_slice() {
            [x, y, z, ..] => [x, y, z],
            _ => {
                return Err(IoError::Columns {
                    line: line.number,
                    expected: 3,
                    found: tokens.len(),
                });
            }
        };
        let p = [line.parse(x, 0)?, line.parse(y, 1)?, line.parse(z, 2)?];
        if !p.iter().all(|c: &f32| c.is_finite()) {
            return Err(IoError::NonFinite { index: i });
        }
        mesh.vertices.push(p);
    }
    for f in 0..nf {
        let line = cursor.expect_record(Some("#"), "faces", nf, f)?;
        let tokens = line.tokens(Delimiter::Whitespace);
        let k: usize = match tokens.first() {
            Some(t) => line.parse(t, 0)?,
            None => 0,
        };
        let indices = tokens.get(1..).unwrap_or_default();
        if k < 3 || indices.len() < k {
            return Err(IoError::Columns {
                line: line.number,
                expected: k.max(3) + 1,
                found: tokens.len(),
            });
        }
        let corners = indices
            .iter()
            .take(k)
            .enumerate()
            .map(|(c, t)| {
                let i: u32 = line.parse(t, c + 1)?;
                if i as usize >= nv {
                    return Err(IoError::OutOfRange {
                        what: format!("line {}: vertex index {i} ≥ {nv} vertices", line.number),
                    });
                }
                Ok(i)
            })
            .collect::<Result<Vec<u32>, IoError>>()?;
        if let Some((&a, rest)) = corners.split_first() {
            mesh.triangles
                .extend(rest.windows(2).filter_map(|w| match w {
                    [b, c] => Some([a, *b, *c]),
                    _ => None,
                }));
        }
    }
    cursor.expect_end(Some("#"))?;
    Ok(mesh)
}

/// Reads an OFF mesh from a file (size checked against the limits first).
pub fn read_off_path(path: &Path, limits: &ReadLimits) -> Result<TriangleMesh, IoError> {
    read_off(&read_file(path, limits)?, limits)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim() -> ReadLimits {
        ReadLimits::default()
    }

    const SQUARE: &[u8] = b"OFF\n# unit square and a triangle\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n\
        0 0 1\n4 0 1 2 3\n3 0 1 4 255 0 0\n";

    #[test]
    fn fan_triangulates_polygons() {
        let m = read_off(SQUARE, &lim()).unwrap();
        assert_eq!(m.vertices.len(), 5);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [0, 1, 4]]);
        assert!((m.area() - 1.5).abs() < 1e-12);
    }

    #[test]
    fn accepts_modelnet_counts_on_the_off_line() {
        let m = read_off(b"OFF3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", &lim()).unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn malformed_meshes_are_typed_errors() {
        let err = |s: &[u8]| read_off(s, &lim()).unwrap_err();
        assert!(matches!(err(b""), IoError::BadMagic { .. }));
        assert!(matches!(err(b"PLY\n"), IoError::BadMagic { .. }));
        assert!(matches!(err(b"OFF\n"), IoError::UnterminatedHeader { .. }));
        assert!(matches!(err(b"OFF\n3\n"), IoError::Header { .. }));
        assert!(matches!(
            err(b"OFF\n1000000000000000 0 0\n"),
            IoError::TooManyPoints { .. }
        ));
        assert!(matches!(
            err(b"OFF\n3 1000000 0\n0 0 0\n1 0 0\n0 1 0\n"),
            IoError::CountExceedsBody { .. }
        ));
        assert!(matches!(
            err(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"),
            IoError::OutOfRange { .. }
        ));
        assert!(matches!(
            err(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n      \n"),
            IoError::Columns { .. }
        ));
        assert!(matches!(
            err(b"OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n"),
            IoError::NonFinite { index: 1 }
        ));
        assert!(matches!(
            err(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n"),
            IoError::TrailingData { .. }
        ));
        assert!(matches!(
            err(b"OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n                \n"),
            IoError::CountMismatch {
                declared: 2,
                found: 1,
                ..
            }
        ));
    }

    #[test]
    fn reads_from_a_path() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.off");
        std::fs::write(&p, SQUARE).unwrap();
        assert_eq!(read_off_path(&p, &lim()).unwrap().triangles.len(), 3);
    }
}
