//! Point Cloud Library PCD (v0.5–0.7): `ascii`, `binary` and `binary_compressed` (LZF,
//! column-major) read and written.
//!
//! Fields `x`, `y`, `z` are the positions; every other field becomes an
//! [`Attribute`](crate::cloud::Attribute) (a field with `COUNT` k > 1 becomes k attributes
//! `name_0` … `name_{k-1}`; `_` padding fields are skipped). A packed `rgb`/`rgba` float
//! stays one `F32` attribute whose bits are kept exactly in the binary encodings.

use super::builder::{
    AttrColumn, CloudBuilder, check_writable, write_binary_rows, write_text_rows,
};
use super::scalar::{self, ByteCursor, Endian, Value};
use super::text::{Delimiter, Line, TextCursor, clip, expect_blank_tail};
use super::{IoError, ReadLimits};
use crate::cloud::{PointCloud, ScalarKind};
use std::io::Write;

/// PCD body encoding (`DATA` line).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PcdEncoding {
    /// `DATA ascii`.
    Ascii,
    /// `DATA binary`: little-endian records, row-major.
    Binary,
    /// `DATA binary_compressed`: sizes, then LZF-compressed column-major data.
    BinaryCompressed,
}

impl PcdEncoding {
    fn keyword(self) -> &'static str {
        match self {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary => "binary",
            PcdEncoding::BinaryCompressed => "binary_compressed",
        }
    }

    fn from_keyword(word: &str) -> Option<Self> {
        [
            PcdEncoding::Ascii,
            PcdEncoding::Binary,
            PcdEncoding::BinaryCompressed,
        ]
        .into_iter()
        .find(|e| e.keyword() == word.to_ascii_lowercase())
    }
}

/// The PCD encoding of a buffer whose header starts like a PCD's (`# .PCD`, `VERSION`, `FIELDS`).
pub(crate) fn sniff(bytes: &[u8]) -> Option<PcdEncoding> {
    let mut c = TextCursor::new(bytes.get(..1024).unwrap_or(bytes));
    let first = c.next_line().ok()??;
    if !["# .PCD", "VERSION", "FIELDS"]
        .iter()
        .any(|m| first.text.starts_with(m))
    {
        return None;
    }
    let mut encoding = None;
    while let Ok(Some(line)) = c.next_line() {
        if let ["DATA", enc] = line.tokens(Delimiter::Whitespace).as_slice() {
            encoding = PcdEncoding::from_keyword(enc);
            break;
        }
    }
    Some(encoding.unwrap_or(PcdEncoding::Binary))
}

fn kind_of(line: &Line, ty: &str, size: &str) -> Result<ScalarKind, IoError> {
    Ok(match (ty, size) {
        ("I", "1") => ScalarKind::I8,
        ("U", "1") => ScalarKind::U8,
        ("I", "2") => ScalarKind::I16,
        ("U", "2") => ScalarKind::U16,
        ("I", "4") => ScalarKind::I32,
        ("U", "4") => ScalarKind::U32,
        ("F", "4") => ScalarKind::F32,
        ("F", "8") => ScalarKind::F64,
        _ => {
            return Err(IoError::UnknownType {
                line: line.number,
                name: clip(&format!("{ty}{size}")),
            });
        }
    })
}

/// `(TYPE, SIZE)` of a kind.
fn type_size(kind: ScalarKind) -> (char, usize) {
    let ty = match kind {
        ScalarKind::I8 | ScalarKind::I16 | ScalarKind::I32 => 'I',
        ScalarKind::U8 | ScalarKind::U16 | ScalarKind::U32 => 'U',
        ScalarKind::F32 | ScalarKind::F64 => 'F',
    };
    (ty, scalar::size(kind))
}

/// Most values one point may have (PCL's largest descriptors have a few hundred).
const MAX_COLUMNS: usize = 1 << 16;

#[derive(Debug)]
struct Field {
    name: String,
    kind: ScalarKind,
    count: usize,
}

#[derive(Debug)]
struct Header {
    fields: Vec<Field>,
    points: u64,
    encoding: PcdEncoding,
}

impl Header {
    fn record_bytes(&self) -> usize {
        self.fields
            .iter()
            .map(|f| scalar::size(f.kind) * f.count)
            .sum()
    }

    /// Kind of every value column, fields flattened by count.
    fn columns(&self) -> Vec<ScalarKind> {
        self.fields
            .iter()
            .flat_map(|f| std::iter::repeat_n(f.kind, f.count))
            .collect()
    }
}

/// Values of a header line after its keyword, which must number `n` when given.
fn values<'a>(line: &Line<'a>, n: Option<usize>) -> Result<Vec<&'a str>, IoError> {
    let v: Vec<&str> = line
        .tokens(Delimiter::Whitespace)
        .into_iter()
        .skip(1)
        .collect();
    match n {
        Some(n) if v.len() != n => Err(line.error(format!(
            "expected {n} values after the keyword, found {}",
            v.len()
        ))),
        _ => Ok(v),
    }
}

fn parse_header(cursor: &mut TextCursor) -> Result<Header, IoError> {
    let mut names: Option<Vec<String>> = None;
    let (mut sizes, mut types, mut counts) = (None, None, None);
    let (mut width, mut height, mut points) = (None::<u64>, None::<u64>, None::<u64>);
    let mut any = false;
    let data_line = loop {
        let Some(line) = cursor.next_content_line(Some("#"))? else {
            return Err(if any {
                IoError::UnterminatedHeader { terminator: "DATA" }
            } else {
                IoError::BadMagic { format: "PCD" }
            });
        };
        let keyword = line
            .text
            .split_ascii_whitespace()
            .next()
            .unwrap_or_default();
        let n = names.as_ref().map(Vec::len);
        match keyword {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" => {
                let v = values(&line, None)?;
                if v.is_empty() {
                    return Err(line.error("FIELDS lists no fields"));
                }
                names = Some(v.iter().map(|s| s.to_string()).collect());
            }
            "SIZE" if n.is_some() => sizes = Some((line, values(&line, n)?)),
            "TYPE" if n.is_some() => types = Some(values(&line, n)?),
            "COUNT" if n.is_some() => counts = Some((line, values(&line, n)?)),
            "WIDTH" => width = Some(single(&line)?),
            "HEIGHT" => height = Some(single(&line)?),
            "POINTS" => points = Some(single(&line)?),
            "DATA" => break line,
            _ if !any => return Err(IoError::BadMagic { format: "PCD" }),
            _ => {
                return Err(line.error(format!(
                    "unexpected header line `{}` (FIELDS must come before SIZE/TYPE/COUNT)",
                    clip(line.text)
                )));
            }
        }
        any = true;
    };
    let encoding = match values(&data_line, Some(1))?.as_slice() {
        [enc] => PcdEncoding::from_keyword(enc),
        _ => None,
    }
    .ok_or_else(|| data_line.error("DATA must be ascii, binary or binary_compressed"))?;
    let missing = |name: &str| IoError::MissingProperty { name: name.into() };
    let names = names.ok_or_else(|| missing("FIELDS"))?;
    let (size_line, sizes) = sizes.ok_or_else(|| missing("SIZE"))?;
    let types = types.ok_or_else(|| missing("TYPE"))?;
    let counts: Vec<usize> = match counts {
        Some((line, c)) => c
            .iter()
            .enumerate()
            .map(|(i, t)| line.parse(t, i + 1))
            .collect::<Result<_, _>>()?,
        None => vec![1; names.len()],
    };
    let fields = names
        .into_iter()
        .zip(types.iter().zip(&sizes))
        .zip(counts)
        .map(|((name, (ty, size)), count)| {
            Ok(Field {
                kind: kind_of(&size_line, ty, size)?,
                name,
                count,
            })
        })
        .collect::<Result<Vec<_>, IoError>>()?;
    let columns = fields.iter().try_fold(0usize, |sum, f| match f.count {
        0 => None,
        c => sum.checked_add(c),
    });
    if columns.is_none_or(|c| c > MAX_COLUMNS) {
        return Err(size_line.error(format!(
            "every COUNT must be ≥ 1 and all together ≤ {MAX_COLUMNS}"
        )));
    }
    let from_dims = match (width, height) {
        (Some(w), h) => Some(
            w.checked_mul(h.unwrap_or(1))
                .ok_or_else(|| data_line.error("WIDTH × HEIGHT overflows"))?,
        ),
        (None, _) => None,
    };
    let points = match (points, from_dims) {
        (Some(p), Some(d)) if p != d => {
            return Err(data_line.error(format!("POINTS {p} differs from WIDTH × HEIGHT = {d}")));
        }
        (Some(p), _) | (None, Some(p)) => p,
        (None, None) => return Err(missing("POINTS")),
    };
    Ok(Header {
        fields,
        points,
        encoding,
    })
}

fn single(line: &Line) -> Result<u64, IoError> {
    match values(line, Some(1))?.as_slice() {
        [v] => line.parse(v, 1),
        _ => Err(line.error("expected one value")),
    }
}

/// A builder over the header's flattened columns.
fn builder(header: &Header, count: usize, limits: &ReadLimits) -> Result<CloudBuilder, IoError> {
    let mut xyz = [None; 3];
    let mut attributes = Vec::new();
    let mut column = 0;
    for f in &header.fields {
        match (f.name.as_str(), f.count) {
            (axis @ ("x" | "y" | "z"), 1) => {
                let slot = usize::from(axis.as_bytes().first().copied().unwrap_or(b'x') - b'x');
                if let Some(s) = xyz.get_mut(slot) {
                    *s = Some(column);
                }
            }
            ("x" | "y" | "z", _) => {
                return Err(IoError::Header {
                    line: 0,
                    message: format!("field `{}` must have COUNT 1", f.name),
                });
            }
            ("_", _) => {}
            (name, 1) => attributes.push(AttrColumn {
                column,
                name: name.to_string(),
                kind: f.kind,
            }),
            (name, k) => attributes.extend((0..k).map(|i| AttrColumn {
                column: column + i,
                name: format!("{name}_{i}"),
                kind: f.kind,
            })),
        }
        column += f.count;
    }
    let get = |i: usize, n: &str| {
        xyz.get(i)
            .copied()
            .flatten()
            .ok_or(IoError::MissingProperty { name: n.into() })
    };
    let xyz = [get(0, "x")?, get(1, "y")?, get(2, "z")?];
    Ok(CloudBuilder::new(xyz, attributes, count, limits.max_points))
}

/// The point count a PCD header declares, from the first bytes of a file: `None` while the
/// header (up to its `DATA` line) is not complete in `prefix`, or is not valid.
pub(crate) fn declared_points(prefix: &[u8]) -> Option<u64> {
    let mut cursor = TextCursor::new(prefix);
    parse_header(&mut cursor).ok().map(|h| h.points)
}

/// Reads a PCD file into a cloud.
pub fn read_pcd(bytes: &[u8], limits: &ReadLimits) -> Result<PointCloud, IoError> {
    limits.check_bytes(bytes.len())?;
    let mut cursor = TextCursor::new(bytes);
    let header = parse_header(&mut cursor)?;
    let columns = header.columns();
    let record = header.record_bytes();
    let body = cursor.rest();
    match header.encoding {
        PcdEncoding::Ascii => {
            let count =
                limits.check_count(header.points, 2 * columns.len() as u64, body.len() + 1)?;
            let mut b = builder(&header, count, limits)?;
            let mut values = Vec::with_capacity(columns.len());
            for found in 0..header.points {
                let line = cursor.expect_record(None, "points", header.points, found)?;
                let tokens = line.tokens(Delimiter::Whitespace);
                if tokens.len() != columns.len() {
                    return Err(IoError::Columns {
                        line: line.number,
                        expected: columns.len(),
                        found: tokens.len(),
                    });
                }
                values.clear();
                for (i, (t, kind)) in tokens.iter().zip(&columns).enumerate() {
                    let v: f64 = line.parse(t, i)?;
                    if !scalar::fits(*kind, v) {
                        return Err(IoError::OutOfRange {
                            what: format!(
                                "line {}: `{}` does not fit its TYPE",
                                line.number,
                                clip(t)
                            ),
                        });
                    }
                    values.push(Value::F64(v));
                }
                b.push(&values)?;
            }
            cursor.expect_end(None)?;
            Ok(b.finish())
        }
        PcdEncoding::Binary => {
            let count = limits.check_count(header.points, record as u64, body.len())?;
            let b = builder(&header, count, limits)?;
            let mut c = ByteCursor::new(bytes, cursor.position());
            let cloud = read_rows(&mut c, count, &columns, b)?;
            expect_blank_tail(bytes, c.position())?;
            Ok(cloud)
        }
        PcdEncoding::BinaryCompressed => {
            let mut c = ByteCursor::new(bytes, cursor.position());
            let rows = decompress(&mut c, &header, limits)?;
            expect_blank_tail(bytes, c.position())?;
            let count = limits.check_count(header.points, record as u64, rows.len())?;
            let b = builder(&header, count, limits)?;
            read_rows(&mut ByteCursor::new(&rows, 0), count, &columns, b)
        }
    }
}

/// Reads `count` little-endian row-major records of `columns`.
fn read_rows(
    c: &mut ByteCursor,
    count: usize,
    columns: &[ScalarKind],
    mut b: CloudBuilder,
) -> Result<PointCloud, IoError> {
    let mut values = Vec::with_capacity(columns.len());
    for _ in 0..count {
        values.clear();
        for kind in columns {
            values.push(c.scalar(*kind, Endian::Little)?);
        }
        b.push(&values)?;
    }
    Ok(b.finish())
}

/// Most bytes LZF can expand one input byte into: a 3-byte back-reference yields 264.
const LZF_MAX_RATIO: u64 = 88;

/// Reads a `binary_compressed` body and returns it transposed to row-major records.
///
/// Both sizes are checked (declared size = points × record, within `max_bytes`, within
/// what the compressed size can expand to) before the output buffer is allocated.
fn decompress(
    c: &mut ByteCursor,
    header: &Header,
    limits: &ReadLimits,
) -> Result<Vec<u8>, IoError> {
    let corrupt = |message: String| IoError::Compression { message };
    let compressed = c.u32_le()? as usize;
    let size = c.u32_le()? as u64;
    let expected = header.points.saturating_mul(header.record_bytes() as u64);
    if size != expected {
        return Err(corrupt(format!(
            "declared size {size} differs from POINTS × record = {expected}"
        )));
    }
    limits.check_count(header.points, 0, 0)?;
    if size > limits.max_bytes as u64 {
        return Err(IoError::TooLarge {
            bytes: size,
            limit: limits.max_bytes,
        });
    }
    if size > (compressed as u64).saturating_mul(LZF_MAX_RATIO) {
        return Err(corrupt(format!(
            "{compressed} compressed bytes cannot expand to {size}"
        )));
    }
    let data = c.take(compressed)?;
    let size = size as usize;
    if size == 0 {
        return Ok(Vec::new());
    }
    let columns = lzf::decompress(data, size).map_err(|e| corrupt(e.to_string()))?;
    if columns.len() != size {
        return Err(corrupt(format!(
            "decompressed to {} bytes, expected {size}",
            columns.len()
        )));
    }
    let n = header.points as usize;
    let record = header.record_bytes();
    let mut rows = vec![0u8; size];
    let mut field_start = 0; // offset of this field's column block and of its bytes in a row
    for f in &header.fields {
        let width = scalar::size(f.kind) * f.count;
        let block = columns
            .get(field_start * n..(field_start + width) * n)
            .unwrap_or_default();
        for (i, value) in block.chunks_exact(width).enumerate() {
            let at = i * record + field_start;
            if let Some(dst) = rows.get_mut(at..at + width) {
                dst.copy_from_slice(value);
            }
        }
        field_start += width;
    }
    Ok(rows)
}

/// Writes `cloud` as PCD v0.7 (`HEIGHT 1`, identity `VIEWPOINT`), each attribute a field of its
/// own type.
pub fn write_pcd<W: Write>(
    cloud: &PointCloud,
    encoding: PcdEncoding,
    w: &mut W,
) -> Result<(), IoError> {
    check_writable(cloud)?;
    let kinds: Vec<ScalarKind> = [ScalarKind::F32; 3]
        .into_iter()
        .chain(cloud.attributes.iter().map(|a| a.kind))
        .collect();
    let names: Vec<&str> = ["x", "y", "z"]
        .into_iter()
        .chain(cloud.attributes.iter().map(|a| a.name.as_str()))
        .collect();
    let list = |f: &dyn Fn(ScalarKind) -> String| {
        kinds.iter().map(|k| f(*k)).collect::<Vec<_>>().join(" ")
    };
    let n = cloud.len();
    let header = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\nCOUNT {}\n\
         WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        names.join(" "),
        list(&|k| type_size(k).1.to_string()),
        list(&|k| type_size(k).0.to_string()),
        list(&|_| "1".to_string()),
        encoding.keyword()
    );
    w.write_all(header.as_bytes())?;
    match encoding {
        PcdEncoding::Ascii => write_text_rows(cloud, &kinds, ' ', w),
        PcdEncoding::Binary => write_binary_rows(cloud, &kinds, Endian::Little, w),
        PcdEncoding::BinaryCompressed => {
            let mut rows = Vec::new();
            write_binary_rows(cloud, &kinds, Endian::Little, &mut rows)?;
            let record: usize = kinds.iter().map(|k| scalar::size(*k)).sum();
            let mut columns = Vec::with_capacity(rows.len());
            let mut start = 0;
            for k in &kinds {
                let width = scalar::size(*k);
                for r in rows.chunks_exact(record) {
                    columns.extend_from_slice(r.get(start..start + width).unwrap_or_default());
                }
                start += width;
            }
            let packed = compress(&columns);
            let sizes = |v: usize| {
                u32::try_from(v).map_err(|_| IoError::InvalidHeaderText {
                    text: n.to_string(),
                    reason: "binary_compressed bodies are limited to 4 GiB",
                })
            };
            w.write_all(&sizes(packed.len())?.to_le_bytes())?;
            w.write_all(&sizes(columns.len())?.to_le_bytes())?;
            w.write_all(&packed)?;
            Ok(())
        }
    }
}

/// LZF-compresses `data`; input LZF cannot shrink is stored as literal runs (still valid LZF).
fn compress(data: &[u8]) -> Vec<u8> {
    if data.is_empty() {
        return Vec::new();
    }
    lzf::compress(data).unwrap_or_else(|_| {
        let mut out = Vec::with_capacity(data.len() + data.len() / 32 + 1);
        for run in data.chunks(32) {
            out.push((run.len() - 1) as u8);
            out.extend_from_slice(run);
        }
        out
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Attribute;

    fn lim() -> ReadLimits {
        ReadLimits::default()
    }

    fn sample() -> PointCloud {
        let n = 50;
        let mut c =
            PointCloud::from_points((0..n).map(|i| [i as f32, 0.5, -1.25 * i as f32]).collect());
        c.attributes.push(Attribute {
            name: "rgb".into(),
            kind: ScalarKind::F32,
            values: (0..n)
                .map(|i| f32::from_bits(0xff00_0000 | i as u32))
                .collect(),
        });
        c.attributes.push(Attribute {
            name: "label".into(),
            kind: ScalarKind::U16,
            values: (0..n).map(|i| (i % 7) as f32).collect(),
        });
        c
    }

    fn bits(c: &PointCloud) -> Vec<u32> {
        c.attributes[0].values.iter().map(|v| v.to_bits()).collect()
    }

    #[test]
    fn binary_encodings_round_trip_bit_exactly() {
        let c = sample();
        for enc in [PcdEncoding::Binary, PcdEncoding::BinaryCompressed] {
            let mut buf = Vec::new();
            write_pcd(&c, enc, &mut buf).unwrap();
            assert_eq!(sniff(&buf), Some(enc));
            let back = read_pcd(&buf, &lim()).unwrap();
            assert_eq!(back.points, c.points);
            assert_eq!(bits(&back), bits(&c), "packed rgb keeps its bits");
            assert_eq!(back.attributes[1], c.attributes[1]);
        }
    }

    #[test]
    fn ascii_round_trips_and_reads_pcl_style_headers() {
        let mut c = sample();
        c.attributes.remove(0);
        let mut buf = Vec::new();
        write_pcd(&c, PcdEncoding::Ascii, &mut buf).unwrap();
        assert_eq!(read_pcd(&buf, &lim()).unwrap(), c);

        let pcl = "# .PCD v.7 - Point Cloud Data file format\nVERSION .7\nFIELDS x y z rgb normal _\n\
            SIZE 4 4 4 4 4 1\nTYPE F F F F F U\nCOUNT 1 1 1 1 3 2\nWIDTH 2\nHEIGHT 1\n\
            VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n\
            0.1 0.2 0.3 4.2108e+06 0 0 1 0 0\n1 2 3 0 1 0 0 5 5\n";
        let c = read_pcd(pcl.as_bytes(), &lim()).unwrap();
        assert_eq!(c.points, vec![[0.1, 0.2, 0.3], [1., 2., 3.]]);
        let names: Vec<&str> = c.attributes.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["rgb", "normal_0", "normal_1", "normal_2"]);
        assert_eq!(c.attribute("normal_2").unwrap().values, vec![1.0, 0.0]);
    }

    #[test]
    fn compressed_body_is_column_major() {
        // Two points, fields x y z (F4) and i (U1), built by hand in PCL's layout.
        let mut cols = Vec::new();
        for axis in [[1.0f32, 4.0], [2.0, 5.0], [3.0, 6.0]] {
            for v in axis {
                cols.extend_from_slice(&v.to_le_bytes());
            }
        }
        cols.extend_from_slice(&[7, 8]);
        let packed = compress(&cols);
        let mut f = b"VERSION 0.7\nFIELDS x y z i\nSIZE 4 4 4 1\nTYPE F F F U\nCOUNT 1 1 1 1\n\
            WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary_compressed\n"
            .to_vec();
        f.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        f.extend_from_slice(&(cols.len() as u32).to_le_bytes());
        f.extend_from_slice(&packed);
        let c = read_pcd(&f, &lim()).unwrap();
        assert_eq!(c.points, vec![[1., 2., 3.], [4., 5., 6.]]);
        assert_eq!(c.attributes[0].values, vec![7., 8.]);
        assert_eq!(c.attributes[0].kind, ScalarKind::U8);
    }

    const HEAD: &str = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n";

    #[test]
    fn malformed_inputs_are_typed_errors() {
        let err = |s: &[u8]| read_pcd(s, &lim()).unwrap_err();
        let file = |points: &str, data: &str, body: &[u8]| {
            let mut f = format!("{HEAD}WIDTH {points}\nHEIGHT 1\nPOINTS {points}\nDATA {data}\n")
                .into_bytes();
            f.extend_from_slice(body);
            f
        };
        assert!(matches!(err(b""), IoError::BadMagic { .. }));
        assert!(matches!(err(b"hello world\n"), IoError::BadMagic { .. }));
        assert!(matches!(
            err(HEAD.as_bytes()),
            IoError::UnterminatedHeader { .. }
        ));
        assert!(matches!(
            err(&file("1000000000000000", "binary", b"")),
            IoError::TooManyPoints { .. }
        ));
        assert!(matches!(
            err(&file("2", "binary", &[0u8; 23])),
            IoError::CountExceedsBody { needed: 24, .. }
        ));
        assert!(matches!(
            err(&file("1", "binary", b"\0\0\0\0\0\0\0\0\0\0\0\0x")),
            IoError::TrailingData { .. }
        ));
        let mut nan = [0u8; 12];
        nan[4..8].copy_from_slice(&f32::INFINITY.to_le_bytes());
        assert!(matches!(
            err(&file("1", "binary", &nan)),
            IoError::NonFinite { index: 0 }
        ));
        assert!(matches!(
            err(&file("2", "ascii", b"1 2 3\n           \n")),
            IoError::CountMismatch {
                declared: 2,
                found: 1,
                ..
            }
        ));
        assert!(matches!(
            err(&file("1", "ascii", b"1 2 3 4\n")),
            IoError::Columns { .. }
        ));
        assert!(matches!(
            err(&file("1", "ascii", b"1 2 NaN\n")),
            IoError::NonFinite { .. }
        ));
        assert!(matches!(
            err(&file("1", "gzip", b"")),
            IoError::Header { .. }
        ));
        assert!(matches!(
            err(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F Q\nPOINTS 0\nDATA ascii\n"),
            IoError::UnknownType { .. }
        ));
        assert!(matches!(
            err(format!("{HEAD}WIDTH 3\nPOINTS 2\nDATA ascii\n").as_bytes()),
            IoError::Header { .. }
        ));
        assert!(matches!(
            err(b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 0\nDATA ascii\n"),
            IoError::MissingProperty { .. }
        ));
        assert!(matches!(
            err(b"VERSION 0.7\nFIELDS x y z h\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 70000\nPOINTS 0\nDATA ascii\n"),
            IoError::Header { line: 3, .. }
        ));
        assert!(matches!(
            err(b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n"),
            IoError::Header { line: 3, .. }
        ));
        // Compressed: declared size lies, absurd expansion, corrupt stream.
        let sizes = |c: u32, u: u32, data: &[u8]| {
            let mut b = c.to_le_bytes().to_vec();
            b.extend_from_slice(&u.to_le_bytes());
            b.extend_from_slice(data);
            file("2", "binary_compressed", &b)
        };
        assert!(matches!(
            err(&sizes(4, 25, &[0; 4])),
            IoError::Compression { .. }
        ));
        assert!(matches!(
            err(&sizes(0, 24, &[])),
            IoError::Compression { .. }
        ));
        assert!(matches!(
            err(&sizes(9, 24, &[0; 4])),
            IoError::Truncated { .. }
        ));
        assert!(matches!(
            err(&sizes(2, 24, &[0xe0, 0xff])),
            IoError::Compression { .. }
        ));
    }

    #[test]
    fn incompressible_data_still_writes_valid_lzf() {
        let data: Vec<u8> = (0..200u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        let packed = compress(&data);
        assert_eq!(lzf::decompress(&packed, data.len()).unwrap(), data);
    }
}
