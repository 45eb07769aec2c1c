//! Delimited text: `.xyz` (whitespace) and `.csv` (commas).
//!
//! One point per row, at least three columns, every row the same width; blank lines and `#`
//! comments are skipped. The first row may be a header of names (any row with a non-number):
//! then the `x`, `y`, `z` columns (any case) are the positions, wherever they are. Other
//! columns become `F32` attributes named by the header, or `col3`, `col4`, … without one.
//! The writer puts a header row only when the cloud has attributes.

use super::builder::{AttrColumn, CloudBuilder, check_writable, write_text_rows};
use super::scalar::Value;
pub use super::text::Delimiter;
use super::text::TextCursor;
use super::{IoError, ReadLimits};
use crate::cloud::{PointCloud, ScalarKind};
use std::io::Write;

/// Reads delimited text rows into a cloud (whitespace rows that contain commas are read as CSV).
pub fn read_xyz(
    bytes: &[u8],
    delimiter: Delimiter,
    limits: &ReadLimits,
) -> Result<PointCloud, IoError> {
    limits.check_bytes(bytes.len())?;
    let mut cursor = TextCursor::new(bytes);
    // `.txt` point files are often comma-separated (ModelNet40's resampled clouds).
    let first = cursor.clone().next_content_line(Some("#"))?;
    let delimiter = match first {
        Some(line) if delimiter == Delimiter::Whitespace && line.text.contains(',') => {
            Delimiter::Comma
        }
        _ => delimiter,
    };
    read_table(
        &mut cursor,
        delimiter,
        true,
        &|_, column| format!("col{column}"),
        limits,
    )
}

/// Reads rows from `cursor` to the end. Without a header, the first three columns are the
/// positions and `extra_name(width, column)` names the others.
pub(crate) fn read_table(
    cursor: &mut TextCursor,
    delimiter: Delimiter,
    header_allowed: bool,
    extra_name: &dyn Fn(usize, usize) -> String,
    limits: &ReadLimits,
) -> Result<PointCloud, IoError> {
    let Some(first) = cursor.next_content_line(Some("#"))? else {
        return Ok(PointCloud::default());
    };
    let tokens = first.tokens(delimiter);
    let width = tokens.len();
    if width < 3 {
        return Err(IoError::Columns {
            line: first.number,
            expected: 3,
            found: width,
        });
    }
    let is_header = tokens.iter().any(|t| t.parse::<f64>().is_err());
    let (xyz, names): ([usize; 3], Vec<String>) = if is_header && header_allowed {
        let names: Vec<String> = tokens
            .iter()
            .map(|t| t.trim_matches(|c| c == '"' || c == '\'').to_string())
            .collect();
        let find = |axis: &str| {
            names
                .iter()
                .position(|n| n.eq_ignore_ascii_case(axis))
                .ok_or(IoError::MissingProperty { name: axis.into() })
        };
        ([find("x")?, find("y")?, find("z")?], names)
    } else {
        (
            [0, 1, 2],
            (0..width).map(|c| extra_name(width, c)).collect(),
        )
    };
    let attributes = names
        .into_iter()
        .enumerate()
        .filter(|(c, _)| !xyz.contains(c))
        .map(|(column, name)| AttrColumn {
            column,
            name: if name.is_empty() {
                format!("col{column}")
            } else {
                name
            },
            kind: ScalarKind::F32,
        })
        .collect();
    let capacity = cursor.rest().len() / (2 * width);
    let mut b = CloudBuilder::new(xyz, attributes, capacity, limits.max_points);
    let mut row = Vec::with_capacity(width);
    let mut line = if is_header && header_allowed {
        cursor.next_content_line(Some("#"))?
    } else {
        Some(first)
    };
    while let Some(l) = line {
        let tokens = l.tokens(delimiter);
        if tokens.len() != width {
            return Err(IoError::Columns {
                line: l.number,
                expected: width,
                found: tokens.len(),
            });
        }
        row.clear();
        for (i, t) in tokens.iter().enumerate() {
            row.push(Value::F64(l.parse(t, i)?));
        }
        b.push(&row)?;
        line = cursor.next_content_line(Some("#"))?;
    }
    Ok(b.finish())
}

/// The separator a writer puts between values.
fn separator(delimiter: Delimiter) -> char {
    match delimiter {
        Delimiter::Whitespace => ' ',
        Delimiter::Comma => ',',
    }
}

/// Writes `cloud` as delimited rows, with a header row of names when it has attributes.
pub fn write_xyz<W: Write>(
    cloud: &PointCloud,
    delimiter: Delimiter,
    w: &mut W,
) -> Result<(), IoError> {
    check_writable(cloud)?;
    let sep = separator(delimiter);
    if !cloud.attributes.is_empty() {
        let names: Vec<&str> = ["x", "y", "z"]
            .into_iter()
            .chain(cloud.attributes.iter().map(|a| a.name.as_str()))
            .collect();
        writeln!(w, "{}", names.join(&sep.to_string()))?;
    }
    let kinds: Vec<ScalarKind> = [ScalarKind::F32; 3]
        .into_iter()
        .chain(cloud.attributes.iter().map(|a| a.kind))
        .collect();
    write_text_rows(cloud, &kinds, sep, w)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Attribute;

    fn lim() -> ReadLimits {
        ReadLimits::default()
    }

    #[test]
    fn reads_plain_rows_headers_and_extra_columns() {
        let c = read_xyz(b"# scan\n1 2 3\n\n4\t5  6\n", Delimiter::Whitespace, &lim()).unwrap();
        assert_eq!(c.points, vec![[1., 2., 3.], [4., 5., 6.]]);
        assert!(c.attributes.is_empty());
        let c = read_xyz(
            b"intensity,\"X\",Y,Z\r\n0.5,1,2,3\r\n0.25, 4 ,5,6\r\n",
            Delimiter::Comma,
            &lim(),
        )
        .unwrap();
        assert_eq!(c.points, vec![[1., 2., 3.], [4., 5., 6.]]);
        assert_eq!(c.attribute("intensity").unwrap().values, vec![0.5, 0.25]);
        let c = read_xyz(b"1,2,3,9,8\n", Delimiter::Whitespace, &lim()).unwrap();
        assert_eq!(c.attribute("col4").unwrap().values, vec![8.0]);
        assert!(read_xyz(b"", Delimiter::Comma, &lim()).unwrap().is_empty());
    }

    #[test]
    fn round_trips_with_and_without_attributes() {
        let mut c = PointCloud::from_points(vec![[1.5, -2.0, 1e-9], [0.0, 3.0, 4.0]]);
        for d in [Delimiter::Whitespace, Delimiter::Comma] {
            let mut buf = Vec::new();
            write_xyz(&c, d, &mut buf).unwrap();
            assert_eq!(read_xyz(&buf, d, &lim()).unwrap(), c);
        }
        c.attributes.push(Attribute {
            name: "nx".into(),
            kind: ScalarKind::F32,
            values: vec![0.5, -1.0],
        });
        let mut buf = Vec::new();
        write_xyz(&c, Delimiter::Comma, &mut buf).unwrap();
        assert!(buf.starts_with(b"x,y,z,nx\n"));
        assert_eq!(read_xyz(&buf, Delimiter::Comma, &lim()).unwrap(), c);
    }

    #[test]
    fn malformed_rows_are_typed_errors() {
        let err = |s: &[u8]| read_xyz(s, Delimiter::Whitespace, &lim()).unwrap_err();
        assert!(matches!(err(b"1 2\n"), IoError::Columns { line: 1, .. }));
        assert!(matches!(
            err(b"1 2 3\n4 5\n"),
            IoError::Columns {
                line: 2,
                expected: 3,
                found: 2
            }
        ));
        assert!(matches!(
            err(b"1 2 3\n4 5 x\n"),
            IoError::Number {
                line: 2,
                column: 3,
                ..
            }
        ));
        assert!(matches!(
            err(b"1 2 3\nnan 0 0\n"),
            IoError::NonFinite { index: 1 }
        ));
        assert!(matches!(
            err(b"1 2 3\n1e39 0 0\n"),
            IoError::NonFinite { index: 1 }
        ));
        assert!(matches!(
            err(b"a b c\n1 2 3\n"),
            IoError::MissingProperty { .. }
        ));
        assert!(matches!(
            err(b"1 2 3\n\xff\n"),
            IoError::NotUtf8 { line: 2 }
        ));
        let tiny = ReadLimits {
            max_points: 1,
            max_bytes: 100,
        };
        assert!(matches!(
            read_xyz(b"1 2 3\n4 5 6\n", Delimiter::Whitespace, &tiny),
            Err(IoError::TooManyPoints { .. })
        ));
    }
}
