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
    let cloud = read_table(&mut cursor, Delimiter::Whitespace, false, &extra_name, limits)?;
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
