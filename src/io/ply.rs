//! Stanford PLY: `ascii`, `binary_little_endian` and `binary_big_endian` read;
//! `ascii` and both binary orders written.
//!
//! The `vertex` element's scalar properties `x`, `y`, `z` are the positions; its other scalar
//! properties become [`Attribute`](crate::cloud::Attribute)s with their [`ScalarKind`]; list
//! properties of `vertex` and every other element (`face`, `edge`, …, before or after
//! `vertex`) are parsed and skipped. Header `comment` lines are returned by
//! [`read_ply_with_comments`] and written by [`write_ply`].

use super::builder::{AttrColumn, CloudBuilder, check_writable, write_binary_rows, write_text_rows};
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
    let encoding = c
        .next_line()
        .ok()
        .flatten()
        .and_then(|l| l.text.split_ascii_whitespace().nth(1).and_then(PlyEncoding::from_keyword));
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
                return Err(line.error(format!(
                    "unexpected header line `{}`",
                    clip(line.text)
                )));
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
