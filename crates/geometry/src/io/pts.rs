//! `.pts` point files: ShapeNet-Part's `x y z` rows (`<synset>/points/<id>.pts`), also
//! accepting the Leica/laser-scanner variant whose first line is the point count and whose
//! rows may carry `intensity` and/or `red green blue`. The writer writes ShapeNet-Part style:
//! positions only, no count line.

use super::builder::{check_writable, write_text_rows};
use super::text::{Delimiter, TextCursor};
use super::xyz::read_table;
use super::{IoError, ReadLimits};
use crate::cloud::{PointCloud, ScalarKind};
use std::io::Write;

/// Names of extra columns by row width: Leica's `intensity` and `red green blue`.
fn extra_name(width: usize, column: usize) -> String {
    let names: &[&str] = match width {
        4 => &["intensity"],
        6 => &["red", "green", "blue"],
        7 => &["intensity", "red", "green", "blue"],
        _ => &[],
    };
    names
        .get(column.wrapping_sub(3))
        .map_or_else(|| format!("col{column}"), |n| n.to_string())
}

/// Reads a `.pts` file; a leading count line must match the rows that follow.
pub fn read_pts(bytes: &[u8], limits: &ReadLimits) -> Result<PointCloud, IoError> {
    limits.check_bytes(bytes.len())?;
    let mut cursor = TextCursor::new(bytes);
    let mut peek = cursor.clone();
    let declared = match peek.next_content_line(Some("#"))? {
        Some(line) => match line.tokens(Delimiter::Whitespace).as_slice() {
            [count] => Some(line.parse::<u64>(count, 0)?),
            _ => None,
        },
        None => None,
    };
    if let Some(d) = declared {
        limits.check_count(d, 0, 0)?;
        cursor = peek;
    }
    let cloud = read_table(
        &mut cursor,
        Delimiter::Whitespace,
        false,
        &extra_name,
        limits,
    )?;
    match declared {
        Some(d) if d != cloud.len() as u64 => Err(IoError::CountMismatch {
            what: "points".into(),
            declared: d,
            found: cloud.len() as u64,
        }),
        _ => Ok(cloud),
    }
}

/// Writes `cloud`'s positions as `x y z` rows (attributes are not written).
pub fn write_pts<W: Write>(cloud: &PointCloud, w: &mut W) -> Result<(), IoError> {
    check_writable(cloud)?;
    write_text_rows(cloud, &[ScalarKind::F32; 3], ' ', w)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lim() -> ReadLimits {
        ReadLimits::default()
    }

    #[test]
    fn reads_shapenet_and_leica_variants() {
        let c = read_pts(b"0.1 0.2 0.3\n-0.1 0.0 0.5\n", &lim()).unwrap();
        assert_eq!(c.points, vec![[0.1, 0.2, 0.3], [-0.1, 0.0, 0.5]]);
        let c = read_pts(b"2\n1 2 3 -100 10 20 30\n4 5 6 7 40 50 60\n", &lim()).unwrap();
        assert_eq!(c.points, vec![[1., 2., 3.], [4., 5., 6.]]);
        assert_eq!(c.attribute("intensity").unwrap().values, vec![-100., 7.]);
        assert_eq!(c.attribute("blue").unwrap().values, vec![30., 60.]);
        let c = read_pts(b"1 2 3 4 5\n", &lim()).unwrap();
        assert!(c.attribute("col4").is_some());
    }

    #[test]
    fn count_line_must_match_and_be_sane() {
        assert!(matches!(
            read_pts(b"3\n1 2 3\n", &lim()),
            Err(IoError::CountMismatch {
                declared: 3,
                found: 1,
                ..
            })
        ));
        assert!(matches!(
            read_pts(b"100000000000000000\n1 2 3\n", &lim()),
            Err(IoError::TooManyPoints { .. })
        ));
        assert!(matches!(
            read_pts(b"-3\n1 2 3\n", &lim()),
            Err(IoError::Number { .. })
        ));
        assert!(matches!(
            read_pts(b"1 2 inf\n", &lim()),
            Err(IoError::NonFinite { .. })
        ));
    }

    #[test]
    fn writes_positions_shapenet_style() {
        let c = PointCloud::from_points(vec![[1.0, 2.0, 3.5]]);
        let mut buf = Vec::new();
        write_pts(&c, &mut buf).unwrap();
        assert_eq!(buf, b"1.0 2.0 3.5\n");
        assert_eq!(read_pts(&buf, &lim()).unwrap(), c);
    }
}
