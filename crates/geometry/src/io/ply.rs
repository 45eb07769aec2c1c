//! Stanford PLY: `ascii`, `binary_little_endian` and `binary_big_endian` read;
//! `ascii` and both binary orders written.
//!
//! The `vertex` element's scalar properties `x`, `y`, `z` are the positions; its other scalar
//! properties become [`Attribute`](crate::cloud::Attribute)s with their [`ScalarKind`]; list
//! properties of `vertex` and every other element (`face`, `edge`, …, before or after
//! `vertex`) are parsed and skipped. Header `comment` lines are returned by
//! [`read_ply_with_comments`] and written by [`write_ply`].

use super::builder::{
    AttrColumn, CloudBuilder, check_writable, write_binary_rows, write_text_rows,
};
use super::scalar::{self, ByteCursor, Endian, Value};
use super::text::{Delimiter, Line, TextCursor, clip, expect_blank_tail};
use super::{IoError, ReadLimits};
use crate::cloud::{PointCloud, ScalarKind};
use std::io::Write;

/// PLY body encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlyEncoding {
    /// `format ascii 1.0`.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

impl PlyEncoding {
    fn keyword(self) -> &'static str {
        match self {
            PlyEncoding::Ascii => "ascii",
            PlyEncoding::BinaryLittleEndian => "binary_little_endian",
            PlyEncoding::BinaryBigEndian => "binary_big_endian",
        }
    }

    fn from_keyword(word: &str) -> Option<Self> {
        [
            PlyEncoding::Ascii,
            PlyEncoding::BinaryLittleEndian,
            PlyEncoding::BinaryBigEndian,
        ]
        .into_iter()
        .find(|e| e.keyword() == word)
    }
}

/// The PLY encoding named by a buffer's header, if it starts with the PLY signature.
pub(crate) fn sniff(bytes: &[u8]) -> Option<PlyEncoding> {
    let mut c = TextCursor::new(bytes.get(..256).unwrap_or(bytes));
    if c.next_line().ok()??.text != "ply" {
        return None;
    }
    let encoding = c.next_line().ok().flatten().and_then(|l| {
        l.text
            .split_ascii_whitespace()
            .nth(1)
            .and_then(PlyEncoding::from_keyword)
    });
    Some(encoding.unwrap_or(PlyEncoding::BinaryLittleEndian))
}

/// The PLY name of a scalar kind (the classic names every reader knows).
fn type_name(kind: ScalarKind) -> &'static str {
    match kind {
        ScalarKind::I8 => "char",
        ScalarKind::U8 => "uchar",
        ScalarKind::I16 => "short",
        ScalarKind::U16 => "ushort",
        ScalarKind::I32 => "int",
        ScalarKind::U32 => "uint",
        ScalarKind::F32 => "float",
        ScalarKind::F64 => "double",
    }
}

fn parse_type(line: &Line, name: &str) -> Result<ScalarKind, IoError> {
    Ok(match name {
        "char" | "int8" => ScalarKind::I8,
        "uchar" | "uint8" => ScalarKind::U8,
        "short" | "int16" => ScalarKind::I16,
        "ushort" | "uint16" => ScalarKind::U16,
        "int" | "int32" => ScalarKind::I32,
        "uint" | "uint32" => ScalarKind::U32,
        "float" | "float32" => ScalarKind::F32,
        "double" | "float64" => ScalarKind::F64,
        _ => {
            return Err(IoError::UnknownType {
                line: line.number,
                name: clip(name),
            });
        }
    })
}

#[derive(Debug)]
enum PropertyType {
    Scalar(ScalarKind),
    List { count: ScalarKind, item: ScalarKind },
}

#[derive(Debug)]
struct Property {
    name: String,
    ty: PropertyType,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    properties: Vec<Property>,
}

impl Element {
    /// Fewest body bytes one record can take in `encoding`.
    fn min_record_bytes(&self, encoding: PlyEncoding) -> u64 {
        self.properties
            .iter()
            .map(|p| match (encoding, &p.ty) {
                // A value and its separator.
                (PlyEncoding::Ascii, _) => 2,
                (_, PropertyType::Scalar(k)) => scalar::size(*k) as u64,
                (_, PropertyType::List { count, .. }) => scalar::size(*count) as u64,
            })
            .sum()
    }
}

#[derive(Debug)]
struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    comments: Vec<String>,
}

fn parse_header(cursor: &mut TextCursor) -> Result<Header, IoError> {
    let magic = cursor.next_line().ok().flatten();
    if magic.map(|l| l.text) != Some("ply") {
        return Err(IoError::BadMagic { format: "PLY" });
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut comments = Vec::new();
    loop {
        let line = cursor.next_line()?.ok_or(IoError::UnterminatedHeader {
            terminator: "end_header",
        })?;
        let words: Vec<&str> = line.tokens(Delimiter::Whitespace);
        match words.as_slice() {
            ["end_header"] => break,
            ["comment", ..] => {
                let text = line.text.trim_start();
                comments.push(text.get(7..).unwrap_or_default().trim().to_string());
            }
            ["obj_info", ..] | [] => {}
            ["format", enc, _version] if encoding.is_none() => {
                encoding = Some(
                    PlyEncoding::from_keyword(enc)
                        .ok_or_else(|| line.error(format!("unknown format `{}`", clip(enc))))?,
                );
            }
            ["element", name, count] => {
                if elements.iter().any(|e| e.name == *name) {
                    return Err(line.error(format!("duplicate element `{}`", clip(name))));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count: line.parse(count, 2)?,
                    properties: Vec::new(),
                });
            }
            ["property", rest @ ..] => {
                let element = elements
                    .last_mut()
                    .ok_or_else(|| line.error("property before any element"))?;
                let (name, ty) = match rest {
                    ["list", count, item, name] => (
                        name,
                        PropertyType::List {
                            count: parse_type(&line, count)?,
                            item: parse_type(&line, item)?,
                        },
                    ),
                    [ty, name] => (name, PropertyType::Scalar(parse_type(&line, ty)?)),
                    _ => return Err(line.error("malformed property line")),
                };
                if element.properties.iter().any(|p| p.name == *name) {
                    return Err(line.error(format!("duplicate property `{}`", clip(name))));
                }
                element.properties.push(Property {
                    name: name.to_string(),
                    ty,
                });
            }
            _ => {
                return Err(line.error(format!("unexpected header line `{}`", clip(line.text))));
            }
        }
    }
    let encoding = encoding.ok_or(IoError::MissingProperty {
        name: "format".into(),
    })?;
    if let Some(e) = elements
        .iter()
        .find(|e| e.properties.is_empty() && e.count > 0)
    {
        return Err(IoError::Header {
            line: 0,
            message: format!("element `{}` has records but no properties", clip(&e.name)),
        });
    }
    Ok(Header {
        encoding,
        elements,
        comments,
    })
}

/// A source of element records, ascii or binary.
trait Records {
    /// Starts record `found` of `declared` records of element `what`.
    fn begin(&mut self, what: &str, declared: u64, found: u64) -> Result<(), IoError>;
    /// The next scalar.
    fn scalar(&mut self, kind: ScalarKind) -> Result<Value, IoError>;
    /// Skips `n` values of `kind`.
    fn skip(&mut self, kind: ScalarKind, n: u64) -> Result<(), IoError>;
    /// Ends a record.
    fn end(&mut self) -> Result<(), IoError>;
    /// Checks nothing but padding follows the last record.
    fn finish(&mut self) -> Result<(), IoError>;
}

struct AsciiRecords<'a> {
    cursor: TextCursor<'a>,
    line: Line<'a>,
    tokens: Vec<&'a str>,
    next: usize,
}

impl<'a> Records for AsciiRecords<'a> {
    fn begin(&mut self, what: &str, declared: u64, found: u64) -> Result<(), IoError> {
        self.line = self.cursor.expect_record(None, what, declared, found)?;
        self.tokens = self.line.tokens(Delimiter::Whitespace);
        self.next = 0;
        Ok(())
    }

    fn scalar(&mut self, kind: ScalarKind) -> Result<Value, IoError> {
        let column = self.next;
        let token = self.tokens.get(column).ok_or(IoError::Columns {
            line: self.line.number,
            expected: column + 1,
            found: self.tokens.len(),
        })?;
        let v: f64 = self.line.parse(token, column)?;
        if !scalar::fits(kind, v) {
            return Err(IoError::OutOfRange {
                what: format!(
                    "line {}: `{}` does not fit {}",
                    self.line.number,
                    clip(token),
                    type_name(kind)
                ),
            });
        }
        self.next += 1;
        Ok(Value::F64(v))
    }

    fn skip(&mut self, kind: ScalarKind, n: u64) -> Result<(), IoError> {
        (0..n).try_for_each(|_| self.scalar(kind).map(drop))
    }

    fn end(&mut self) -> Result<(), IoError> {
        if self.next != self.tokens.len() {
            return Err(IoError::Columns {
                line: self.line.number,
                expected: self.next,
                found: self.tokens.len(),
            });
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), IoError> {
        self.cursor.expect_end(None)
    }
}

struct BinaryRecords<'a> {
    cursor: ByteCursor<'a>,
    bytes: &'a [u8],
    endian: Endian,
}

impl<'a> Records for BinaryRecords<'a> {
    fn begin(&mut self, _: &str, _: u64, _: u64) -> Result<(), IoError> {
        Ok(())
    }

    fn scalar(&mut self, kind: ScalarKind) -> Result<Value, IoError> {
        self.cursor.scalar(kind, self.endian)
    }

    fn skip(&mut self, kind: ScalarKind, n: u64) -> Result<(), IoError> {
        let bytes = usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_mul(scalar::size(kind)))
            .unwrap_or(usize::MAX);
        self.cursor.take(bytes).map(drop)
    }

    fn end(&mut self) -> Result<(), IoError> {
        Ok(())
    }

    fn finish(&mut self) -> Result<(), IoError> {
        expect_blank_tail(self.bytes, self.cursor.position())
    }
}

/// The vertex count a PLY header declares, from the first bytes of a file: `None` while the
/// header is not complete in `prefix` (or is not a valid header; the full reader reports why).
pub(crate) fn declared_vertices(prefix: &[u8]) -> Option<u64> {
    let mut cursor = TextCursor::new(prefix);
    let header = parse_header(&mut cursor).ok()?;
    header
        .elements
        .iter()
        .find(|e| e.name == "vertex")
        .map(|e| e.count)
}

/// Reads a PLY file's vertices into a cloud.
pub fn read_ply(bytes: &[u8], limits: &ReadLimits) -> Result<PointCloud, IoError> {
    read_ply_with_comments(bytes, limits).map(|(cloud, _)| cloud)
}

/// Reads a PLY file's vertices and its header `comment` lines (text after `comment `).
pub fn read_ply_with_comments(
    bytes: &[u8],
    limits: &ReadLimits,
) -> Result<(PointCloud, Vec<String>), IoError> {
    limits.check_bytes(bytes.len())?;
    let mut cursor = TextCursor::new(bytes);
    let header = parse_header(&mut cursor)?;
    let body = cursor.rest().len();
    let vertex = header
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or(IoError::MissingProperty {
            name: "element vertex".into(),
        })?;
    // Check every declared count against the body before reading any of it.
    let mut total_min = 0u64;
    for (i, e) in header.elements.iter().enumerate() {
        let min = e.min_record_bytes(header.encoding);
        let cap = if i == vertex {
            *limits
        } else {
            ReadLimits {
                max_points: usize::MAX,
                ..*limits
            }
        };
        cap.check_count(e.count, min, body + 1)?;
        total_min = total_min.saturating_add(e.count.saturating_mul(min));
    }
    if total_min > body as u64 + 1 {
        return Err(IoError::CountExceedsBody {
            declared: header.elements.iter().map(|e| e.count).sum(),
            needed: total_min,
            available: body as u64,
        });
    }
    let builder = vertex_builder(&header.elements[vertex], limits)?;
    let cloud = match header.encoding {
        PlyEncoding::Ascii => {
            let mut r = AsciiRecords {
                cursor,
                line: Line {
                    number: 0,
                    text: "",
                },
                tokens: Vec::new(),
                next: 0,
            };
            read_body(&header.elements, vertex, builder, &mut r)?
        }
        PlyEncoding::BinaryLittleEndian | PlyEncoding::BinaryBigEndian => {
            let endian = if header.encoding == PlyEncoding::BinaryBigEndian {
                Endian::Big
            } else {
                Endian::Little
            };
            let mut r = BinaryRecords {
                cursor: ByteCursor::new(bytes, cursor.position()),
                bytes,
                endian,
            };
            read_body(&header.elements, vertex, builder, &mut r)?
        }
    };
    Ok((cloud, header.comments))
}

/// A builder over the vertex element's scalar properties (list properties take no column).
fn vertex_builder(vertex: &Element, limits: &ReadLimits) -> Result<CloudBuilder, IoError> {
    let scalars: Vec<(&str, ScalarKind)> = vertex
        .properties
        .iter()
        .filter_map(|p| match p.ty {
            PropertyType::Scalar(k) => Some((p.name.as_str(), k)),
            PropertyType::List { .. } => None,
        })
        .collect();
    let column = |axis: &str| {
        scalars
            .iter()
            .position(|(n, _)| *n == axis)
            .ok_or(IoError::MissingProperty { name: axis.into() })
    };
    let xyz = [column("x")?, column("y")?, column("z")?];
    let attributes = scalars
        .iter()
        .enumerate()
        .filter(|(i, _)| !xyz.contains(i))
        .map(|(column, (name, kind))| AttrColumn {
            column,
            name: name.to_string(),
            kind: *kind,
        })
        .collect();
    // The count was checked against the limits and the body by the caller.
    let count = usize::try_from(vertex.count).unwrap_or(0);
    Ok(CloudBuilder::new(xyz, attributes, count, limits.max_points))
}

fn read_body<R: Records>(
    elements: &[Element],
    vertex: usize,
    mut builder: CloudBuilder,
    records: &mut R,
) -> Result<PointCloud, IoError> {
    let mut record = Vec::new();
    for (i, e) in elements.iter().enumerate() {
        for n in 0..e.count {
            records.begin(&e.name, e.count, n)?;
            record.clear();
            for p in &e.properties {
                match p.ty {
                    PropertyType::Scalar(kind) => {
                        let v = records.scalar(kind)?;
                        if i == vertex {
                            record.push(v);
                        }
                    }
                    PropertyType::List { count, item } => {
                        let len = records.scalar(count)?.as_f64();
                        if !(len >= 0.0 && len.fract() == 0.0) {
                            return Err(IoError::OutOfRange {
                                what: format!("list `{}` has length {len}", clip(&p.name)),
                            });
                        }
                        records.skip(item, len as u64)?;
                    }
                }
            }
            records.end()?;
            if i == vertex {
                builder.push(&record)?;
            }
        }
    }
    records.finish()?;
    Ok(builder.finish())
}

/// Writes `cloud` as PLY: `x y z` as `float`, then each attribute with its own type; each of
/// `comments` becomes a `comment` header line (the service puts metrics there).
pub fn write_ply<W: Write>(
    cloud: &PointCloud,
    encoding: PlyEncoding,
    comments: &[String],
    w: &mut W,
) -> Result<(), IoError> {
    check_writable(cloud)?;
    let mut header = format!("ply\nformat {} 1.0\n", encoding.keyword());
    for c in comments {
        if c.contains(['\n', '\r']) {
            return Err(IoError::InvalidHeaderText {
                text: clip(c),
                reason: "a comment must be one line",
            });
        }
        header.push_str("comment ");
        header.push_str(c);
        header.push('\n');
    }
    header.push_str(&format!(
        "element vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        cloud.len()
    ));
    for a in &cloud.attributes {
        header.push_str(&format!("property {} {}\n", type_name(a.kind), a.name));
    }
    header.push_str("end_header\n");
    w.write_all(header.as_bytes())?;
    let kinds: Vec<ScalarKind> = [ScalarKind::F32; 3]
        .into_iter()
        .chain(cloud.attributes.iter().map(|a| a.kind))
        .collect();
    match encoding {
        PlyEncoding::Ascii => write_text_rows(cloud, &kinds, ' ', w),
        PlyEncoding::BinaryLittleEndian => write_binary_rows(cloud, &kinds, Endian::Little, w),
        PlyEncoding::BinaryBigEndian => write_binary_rows(cloud, &kinds, Endian::Big, w),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Attribute;

    fn lim() -> ReadLimits {
        ReadLimits::default()
    }

    fn sample() -> PointCloud {
        let kinds = ScalarKind::ALL;
        let mut c = PointCloud::from_points(vec![[0.1, -2.5, 3e-7], [1e6, 0.0, -0.0], [7.0; 3]]);
        for (i, kind) in kinds.into_iter().enumerate() {
            c.attributes.push(Attribute {
                name: format!("a{i}"),
                kind,
                values: vec![1.0, 100.0, i as f32],
            });
        }
        c
    }

    #[test]
    fn round_trips_every_encoding_with_attributes_and_comments() {
        let cloud = sample();
        let comments = vec!["chamfer 0.0012".to_string(), String::new()];
        for enc in [
            PlyEncoding::Ascii,
            PlyEncoding::BinaryLittleEndian,
            PlyEncoding::BinaryBigEndian,
        ] {
            let mut buf = Vec::new();
            write_ply(&cloud, enc, &comments, &mut buf).unwrap();
            assert_eq!(sniff(&buf), Some(enc));
            let (back, got_comments) = read_ply_with_comments(&buf, &lim()).unwrap();
            assert_eq!(back, cloud, "{enc:?}");
            assert_eq!(got_comments, comments);
        }
    }

    #[test]
    fn skips_other_elements_and_vertex_lists() {
        let text = "ply\nformat ascii 1.0\ncomment made by hand\nobj_info x\n\
            element material 1\nproperty uint8 id\nproperty list uchar int ids\n\
            element vertex 3\nproperty double x\nproperty float32 y\nproperty float z\n\
            property list uint8 float junk\nproperty uint8 red\n\
            element face 1\nproperty list uchar int vertex_indices\nend_header\n\
            5 2 10 11\n0 1 2 0 200\n3 4 5 2 1.5 2.5 0\n\n6 7 8 1 9 255\n3 0 1 2\n";
        let c = read_ply(text.as_bytes(), &lim()).unwrap();
        assert_eq!(c.points, vec![[0., 1., 2.], [3., 4., 5.], [6., 7., 8.]]);
        assert_eq!(c.attributes.len(), 1);
        assert_eq!(c.attributes[0].name, "red");
        assert_eq!(c.attributes[0].kind, ScalarKind::U8);
        assert_eq!(c.attributes[0].values, vec![200., 0., 255.]);

        // The same layout in binary: a face list after the vertices is skipped.
        let mut bin = b"ply\r\nformat binary_little_endian 1.0\r\nelement vertex 1\r\n\
            property float x\r\nproperty float y\r\nproperty float z\r\n\
            element face 2\r\nproperty list uchar uint vertex_indices\r\nend_header\r\n"
            .to_vec();
        for v in [1.0f32, 2.0, 3.0] {
            bin.extend_from_slice(&v.to_le_bytes());
        }
        for _ in 0..2 {
            bin.push(3);
            bin.extend_from_slice(&[0u8; 12]);
        }
        assert_eq!(read_ply(&bin, &lim()).unwrap().points, vec![[1., 2., 3.]]);
        bin.truncate(bin.len() - 1);
        assert!(matches!(
            read_ply(&bin, &lim()),
            Err(IoError::Truncated { .. })
        ));
    }

    fn header(enc: &str, n: &str, props: &str) -> String {
        format!("ply\nformat {enc} 1.0\nelement vertex {n}\n{props}end_header\n")
    }

    const XYZ: &str = "property float x\nproperty float y\nproperty float z\n";

    #[test]
    fn malformed_inputs_are_typed_errors() {
        let err = |s: &str| read_ply(s.as_bytes(), &lim()).unwrap_err();
        let ascii = |n: &str, body: &str| header("ascii", n, XYZ) + body;
        assert!(matches!(err(""), IoError::BadMagic { .. }));
        assert!(matches!(err("plx\n"), IoError::BadMagic { .. }));
        assert!(matches!(
            err("ply\nformat ascii 1.0\nelement vertex 1\n"),
            IoError::UnterminatedHeader { .. }
        ));
        assert!(matches!(
            err(&ascii("1000000000000000", "")),
            IoError::TooManyPoints { .. }
        ));
        assert!(matches!(
            err(&ascii("1000", "1 2 3\n")),
            IoError::CountExceedsBody { declared: 1000, .. }
        ));
        assert!(matches!(
            err(&ascii("2", "1.000 2.000 3.000\n")),
            IoError::CountMismatch {
                declared: 2,
                found: 1,
                ..
            }
        ));
        assert!(matches!(
            err(&ascii("1", "1 2 3\n4 5 6\n")),
            IoError::TrailingData { .. }
        ));
        assert!(matches!(
            err(&ascii("1", "1 2 3 4\n")),
            IoError::Columns { line: 8, .. }
        ));
        assert!(matches!(
            err(&ascii("1", "1      2\n")),
            IoError::Columns { .. }
        ));
        assert!(matches!(
            err(&ascii("1", "1 nan 3\n")),
            IoError::NonFinite { index: 0 }
        ));
        assert!(matches!(
            err(&ascii("1", "1 inf 3\n")),
            IoError::NonFinite { .. }
        ));
        assert!(matches!(
            err(&ascii("1", "1 2 zz\n")),
            IoError::Number {
                line: 8,
                column: 3,
                ..
            }
        ));
        assert!(matches!(
            err(&header(
                "ascii",
                "0",
                "property float x\nproperty float y\n"
            )),
            IoError::MissingProperty { .. }
        ));
        assert!(matches!(
            err(&header("ascii", "1", "property float128 x\n")),
            IoError::UnknownType { line: 4, .. }
        ));
        assert!(matches!(
            err(&header("ebcdic", "1", XYZ)),
            IoError::Header { line: 2, .. }
        ));
        assert!(matches!(
            err(
                &(header("ascii", "1", XYZ).replace("end_header", "property uchar r\nend_header")
                    + "1 2 3 300\n")
            ),
            IoError::OutOfRange { .. }
        ));
        assert!(matches!(
            err(&header("ascii", "-1", XYZ)),
            IoError::Number { .. }
        ));
        assert!(matches!(
            err("ply\nformat ascii 1.0\nproperty float x\nend_header\n"),
            IoError::Header { line: 3, .. }
        ));
        assert!(matches!(
            err("ply\nformat ascii 1.0\nelement face 0\nend_header\n"),
            IoError::MissingProperty { .. }
        ));
        // A face element that claims 10^15 records in a binary file.
        let lie = header("binary_little_endian", "0", XYZ).replace(
            "end_header",
            "element face 1000000000000000\nproperty list uchar int v\nend_header",
        );
        assert!(matches!(err(&lie), IoError::CountExceedsBody { .. }));
        // A binary list that claims 4 billion items.
        let mut bin = header("binary_little_endian", "1", XYZ)
            .replace("end_header", "property list uint uchar v\nend_header")
            .into_bytes();
        bin.extend_from_slice(&[0u8; 12]);
        bin.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            read_ply(&bin, &lim()),
            Err(IoError::Truncated { .. })
        ));
        let mut short = header("binary_big_endian", "2", XYZ).into_bytes();
        short.extend_from_slice(&[0u8; 20]);
        assert!(matches!(
            read_ply(&short, &lim()),
            Err(IoError::CountExceedsBody { .. })
        ));
    }

    #[test]
    fn writer_refuses_multiline_comments_and_bad_clouds() {
        let mut buf = Vec::new();
        let c = PointCloud::from_points(vec![[0.0; 3]]);
        assert!(matches!(
            write_ply(&c, PlyEncoding::Ascii, &["a\nend_header".into()], &mut buf),
            Err(IoError::InvalidHeaderText { .. })
        ));
        let nan = PointCloud::from_points(vec![[f32::NAN, 0.0, 0.0]]);
        assert!(matches!(
            write_ply(&nan, PlyEncoding::Ascii, &[], &mut buf),
            Err(IoError::InvalidCloud(_))
        ));
    }
}
