//! Reading a REST request body within `max_body_bytes`, `max_points` and the memory budget
//! (docs/operations.md "Memory"): a body that declares its length is refused or charged
//! **before a byte of it is read**, the body is kept once (not collected and then copied), and
//! its points are counted as it streams in — from a PLY/PCD header, from the point arrays of a
//! JSON body, from the length of raw `f32`s or the lines of a text format — so a scan with too
//! many points is refused when its count passes the limit, and its parsed cloud is charged
//! before it is parsed. The full parsers check everything again.

use std::sync::Arc;

use axum::body::Body;
use axum::http::{HeaderMap, header};
use http_body::Body as _;
use http_body_util::BodyExt;

use crate::error::{ErrorClass, ServeError};
use crate::listener::{BodyTimedOut, find_source};
use crate::memory::{CLOUD_BYTES_PER_POINT, OIP_JSON_BYTES_PER_NUMBER, Reservation};
use aranet_core::Limits;
use aranet_geometry::io::{DeclaredPoints, Format, declared_points};

/// What a body holds, which decides how its points are counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BodyKind {
    /// A completion request as JSON (`points`, optional `reference`).
    CompletionJson,
    /// A cloud file.
    Cloud(Format),
    /// An OIP inference request: JSON, or a JSON header of `header_length` bytes followed by
    /// binary tensors.
    Oip {
        /// `Inference-Header-Content-Length`, when given.
        header_length: Option<usize>,
    },
}

/// Reads `body` whole. Refuses with 413 what is over the limits (as soon as the length or the
/// count shows it), with 429 what does not fit the memory budget after its wait, and with 408
/// a body the accept loop's deadline cut. A refused body's charges are given back at once,
/// the answer goes out, and a task reads the body's rest and drops it (never keeps it; until
/// it ends, the accept loop's body deadline passes, or four times `max_body_bytes` were
/// read), so an HTTP/1 client still sending reads the answer rather than a broken pipe — a
/// lingering close. Not when the client sent `Expect: 100-continue` and so waits to be asked.
pub(crate) async fn read(
    mut body: Body,
    headers: &HeaderMap,
    kind: BodyKind,
    limits: Limits,
    reservation: Option<&Arc<Reservation>>,
) -> Result<Vec<u8>, ServeError> {
    let result = collect(&mut body, kind, limits, reservation).await;
    let waiting_for_continue = headers
        .get(header::EXPECT)
        .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"100-continue"));
    if let Err(e) = &result
        && matches!(e.class(), ErrorClass::TooLarge | ErrorClass::Overloaded)
    {
        if let Some(r) = reservation {
            r.release(r.held());
        }
        if !waiting_for_continue {
            tokio::spawn(discard(body, limits.max_body_bytes.saturating_mul(4)));
        }
    }
    result
}

/// Reads and drops up to `most` bytes of `body`.
async fn discard(mut body: Body, most: usize) {
    let mut seen = 0;
    while seen < most
        && let Some(Ok(frame)) = body.frame().await
    {
        seen += frame.data_ref().map_or(0, |d| d.len());
    }
}

async fn collect(
    body: &mut Body,
    kind: BodyKind,
    limits: Limits,
    reservation: Option<&Arc<Reservation>>,
) -> Result<Vec<u8>, ServeError> {
    let charge = async |n: usize| match reservation {
        Some(r) if n > 0 => r.grow(n).await.map_err(ServeError::from),
        _ => Ok(()),
    };
    let declared = body.size_hint().exact().map(|n| n as usize);
    if let Some(n) = declared.filter(|&n| n > limits.max_body_bytes) {
        return Err(too_large_body(n, limits));
    }
    charge(declared.unwrap_or(0)).await?;
    let mut bytes = Vec::with_capacity(declared.unwrap_or(0));
    let mut counter = PointCounter::new(kind, limits);
    while let Some(frame) = body.frame().await {
        let frame = frame.map_err(body_error)?;
        let Ok(data) = frame.into_data() else {
            continue;
        };
        let len = bytes.len() + data.len();
        if len > limits.max_body_bytes {
            return Err(too_large_body(len, limits));
        }
        if declared.is_none() && len > bytes.capacity() {
            let grown = len.max(2 * bytes.capacity()).min(limits.max_body_bytes);
            charge(grown - bytes.capacity()).await?;
            bytes.reserve_exact(grown - bytes.len());
        }
        bytes.extend_from_slice(&data);
        let more = counter.feed(&bytes, data.len())?;
        charge(more).await?;
    }
    charge(counter.finish(&bytes)).await?;
    Ok(bytes)
}

fn too_large_body(n: usize, limits: Limits) -> ServeError {
    ServeError::TooLarge(format!(
        "request body of {n} bytes is over the limit of {} bytes",
        limits.max_body_bytes
    ))
}

/// A body that could not be read: too slow (the accept loop's deadline) or broken off.
fn body_error(e: axum::Error) -> ServeError {
    match find_source::<BodyTimedOut>(&e) {
        Some(t) => ServeError::BodyTimeout(t.0),
        None => ServeError::InvalidArgument(format!("cannot read the request body: {e}")),
    }
}

/// Counts a body's points while it arrives, and says how many bytes to charge for them.
struct PointCounter {
    kind: BodyKind,
    limits: Limits,
    json: JsonScanner,
    /// The header's count, once read.
    declared: Option<u64>,
    /// Bytes charged for points so far.
    charged: usize,
}

impl PointCounter {
    fn new(kind: BodyKind, limits: Limits) -> Self {
        Self {
            kind,
            limits,
            json: JsonScanner::default(),
            declared: None,
            charged: 0,
        }
    }

    /// Takes the newest `new` bytes at the end of `bytes`; returns the bytes to charge more.
    fn feed(&mut self, bytes: &[u8], new: usize) -> Result<usize, ServeError> {
        let fresh = &bytes[bytes.len() - new..];
        let points = match self.kind {
            BodyKind::CompletionJson => {
                self.json.feed(fresh);
                let most = self.json.points.max(self.json.reference);
                if most > self.limits.max_points as u64 {
                    return Err(too_many(most, self.limits));
                }
                self.json.points + self.json.reference
            }
            BodyKind::Cloud(format) => match self.declared {
                Some(n) => n,
                None => match declared_points(bytes, format) {
                    DeclaredPoints::Declared(n) if n > self.limits.max_points as u64 => {
                        return Err(too_many(n, self.limits));
                    }
                    DeclaredPoints::Declared(n) => {
                        self.declared = Some(n);
                        n
                    }
                    DeclaredPoints::NeedMore | DeclaredPoints::Unknown => 0,
                },
            },
            BodyKind::Oip { header_length } => {
                let json_end = header_length.unwrap_or(usize::MAX).min(bytes.len());
                let start = bytes.len() - new;
                if start < json_end {
                    self.json.feed(&bytes[start..json_end]);
                }
                // Each number costs its place in the JSON tree and a third of a point; binary
                // tensors are `f32` triplets.
                let numbers = self.json.numbers as usize;
                return Ok(self.charge_to(
                    numbers * (OIP_JSON_BYTES_PER_NUMBER + CLOUD_BYTES_PER_POINT / 3)
                        + bytes.len().saturating_sub(json_end) / 12 * CLOUD_BYTES_PER_POINT,
                ));
            }
        };
        Ok(self.charge_to(points as usize * CLOUD_BYTES_PER_POINT))
    }

    /// What is left to charge once the whole body is here: the points of the formats that
    /// declare none (raw `f32`s by length, text formats one per line).
    fn finish(&mut self, bytes: &[u8]) -> usize {
        let points = match self.kind {
            BodyKind::Cloud(Format::RawF32) => bytes.len() / 12,
            BodyKind::Cloud(Format::Xyz | Format::Csv | Format::Pts) => {
                bytes.iter().filter(|&&b| b == b'\n').count() + 1
            }
            _ => 0,
        };
        self.charge_to(points.min(self.limits.max_points) * CLOUD_BYTES_PER_POINT)
    }

    fn charge_to(&mut self, total: usize) -> usize {
        let more = total.saturating_sub(self.charged);
        self.charged += more;
        more
    }
}

fn too_many(n: u64, limits: Limits) -> ServeError {
    ServeError::TooLarge(format!(
        "the scan has more than {} points (at least {n})",
        limits.max_points
    ))
}

/// A byte-at-a-time JSON scanner that counts, without parsing, the elements of the arrays
/// under the top-level keys `points` and `reference` (each `[` opening a point) and every
/// number outside strings. It never counts more than a JSON parser would find; an escaped key
/// (`"p\u006fints"`) is not recognised, which only means the parser's own limit applies.
#[derive(Debug, Default)]
struct JsonScanner {
    /// Open arrays and objects (`true`: array).
    stack: Vec<bool>,
    in_string: bool,
    escaped: bool,
    in_number: bool,
    /// The top-level key being read (its first bytes), and whether one is expected next.
    key: Vec<u8>,
    reading_key: bool,
    expect_key: bool,
    /// Which counted key the current top-level value belongs to.
    counting: Option<Counted>,
    points: u64,
    reference: u64,
    numbers: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Counted {
    Points,
    Reference,
}

impl JsonScanner {
    fn feed(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.byte(b);
        }
    }

    fn byte(&mut self, b: u8) {
        if self.in_string {
            if self.escaped {
                self.escaped = false;
            } else if b == b'\\' {
                self.escaped = true;
                if self.reading_key {
                    // An escaped key never matches: it is marked, not decoded.
                    self.key.push(0xff);
                }
            } else if b == b'"' {
                self.in_string = false;
                if self.reading_key {
                    self.reading_key = false;
                    self.counting = match self.key.as_slice() {
                        b"points" => Some(Counted::Points),
                        b"reference" => Some(Counted::Reference),
                        _ => None,
                    };
                }
            } else if self.reading_key && self.key.len() < 16 {
                self.key.push(b);
            }
            return;
        }
        let numeric = b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.' | b'e' | b'E');
        if numeric && !self.in_number && !matches!(b, b'e' | b'E' | b'+') {
            self.in_number = true;
            self.numbers += 1;
        } else if !numeric {
            self.in_number = false;
        }
        match b {
            b'"' => {
                self.in_string = true;
                if self.stack.len() == 1 && self.expect_key {
                    self.reading_key = true;
                    self.expect_key = false;
                    self.key.clear();
                }
            }
            b'{' | b'[' => {
                let array = b == b'[';
                if array && self.stack.len() == 2 && self.stack[1] {
                    match self.counting {
                        Some(Counted::Points) => self.points += 1,
                        Some(Counted::Reference) => self.reference += 1,
                        None => {}
                    }
                }
                self.stack.push(array);
                if self.stack.len() == 1 && !array {
                    self.expect_key = true;
                }
            }
            b'}' | b']' => {
                self.stack.pop();
            }
            b',' if self.stack.len() == 1 => {
                self.expect_key = true;
                self.counting = None;
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan_in_pieces(text: &[u8], piece: usize) -> JsonScanner {
        let mut s = JsonScanner::default();
        for chunk in text.chunks(piece) {
            s.feed(chunk);
        }
        s
    }

    #[test]
    fn the_json_scanner_counts_points_and_reference_in_any_chunking() {
        let text = br#"{"options": {"seed": 3, "note": "[[1,2,3]] \" ]"},
            "points": [[0, 1e-3, -2.5], [1,2,3] , [4,5,6]],
            "x\"points": [[9,9,9]],
            "reference": [[1,1,1],[2,2,2]]}"#;
        for piece in [1, 2, 3, 7, text.len()] {
            let s = scan_in_pieces(text, piece);
            assert_eq!((s.points, s.reference), (3, 2), "pieces of {piece}");
            // 1 (seed) + 9 + 3 + 6 numbers outside strings.
            assert_eq!(s.numbers, 19, "pieces of {piece}");
        }
        // Nested deeper, or a points key inside another object: not counted.
        let s = scan_in_pieces(br#"{"a": {"points": [[1,2,3]]}, "points": []}"#, 1);
        assert_eq!(s.points, 0);
    }

    /// A random completion body in JSON: the keys in any order, some spelt with escapes, any
    /// whitespace, numbers in every form, `reference` absent, null or an array; now and then
    /// a defect (a duplicate key, a point of two numbers) that the parser refuses.
    fn random_body(rng: &mut impl rand::Rng) -> String {
        let space =
            |rng: &mut dyn rand::RngCore| [" ", "", "\n  ", "\t"][rng.next_u32() as usize % 4];
        let number = |rng: &mut dyn rand::RngCore| match rng.next_u32() % 4 {
            0 => format!("{}", rng.next_u32() % 1000),
            1 => format!("-{}.{}", rng.next_u32() % 100, rng.next_u32() % 100),
            2 => format!("{}e-{}", rng.next_u32() % 10, rng.next_u32() % 5),
            _ => format!("{}E+1", rng.next_u32() % 10),
        };
        let cloud = |rng: &mut dyn rand::RngCore| {
            let n = rng.next_u32() % 12;
            let points: Vec<String> = (0..n)
                .map(|_| {
                    let arity = if rng.next_u32().is_multiple_of(40) {
                        2
                    } else {
                        3
                    };
                    let xs: Vec<String> = (0..arity).map(|_| number(rng)).collect();
                    format!("[{}{}]", space(rng), xs.join(&format!(",{}", space(rng))))
                })
                .collect();
            format!("[{}]", points.join(&format!("{},", space(rng))))
        };
        let key = |rng: &mut dyn rand::RngCore, name: &str| match rng.next_u32() % 5 {
            0 => format!(
                "\"{}\\u{:04x}{}\"",
                &name[..1],
                name.as_bytes()[1],
                &name[2..]
            ),
            _ => format!("\"{name}\""),
        };
        let mut entries = vec![format!(
            "{}:{}{}",
            key(rng, "points"),
            space(rng),
            cloud(rng)
        )];
        match rng.random_range(0..3) {
            0 => {}
            1 => entries.push(format!("{}: null", key(rng, "reference"))),
            _ => entries.push(format!("{}:{}", key(rng, "reference"), cloud(rng))),
        }
        if rng.random_bool(0.5) {
            let options = format!("{{\"seed\": {}, \"surface_k\": 1.5}}", rng.next_u32());
            entries.push(format!("{}: {options}", key(rng, "options")));
        }
        if rng.random_bool(0.05) {
            entries.push(format!("\"points\": {}", cloud(rng)));
        }
        for i in (1..entries.len()).rev() {
            entries.swap(i, rng.random_range(0..=i));
        }
        format!(
            "{{{}{}}}",
            space(rng),
            entries.join(&format!(",{}", space(rng)))
        )
    }

    #[test]
    fn the_json_scanner_never_counts_more_points_than_the_parser_finds() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let mut parsed_bodies = 0;
        for _ in 0..4000 {
            let body = random_body(&mut rng);
            let s = scan_in_pieces(body.as_bytes(), rng.random_range(1..=body.len()));
            let Ok(parsed) = serde_json::from_str::<crate::wire::CompletionRequest>(&body) else {
                continue;
            };
            parsed_bodies += 1;
            let reference = parsed.reference.map_or(0, |r| r.len()) as u64;
            assert!(s.points <= parsed.points.len() as u64, "{body}");
            assert!(s.reference <= reference, "{body}");
        }
        // Most bodies are valid, so the comparison is made.
        assert!(parsed_bodies > 2000, "{parsed_bodies}");
    }

    fn limits(max_points: usize) -> Limits {
        Limits {
            max_body_bytes: 1 << 20,
            max_points,
        }
    }

    #[tokio::test]
    async fn a_json_body_over_the_point_limit_is_refused_while_it_streams() {
        let points: String = (0..50).map(|i| format!("[{i},0,0],")).collect();
        let text = format!("{{\"points\": [{}]}}", points.trim_end_matches(','));
        let ok = read(
            Body::from(text.clone()),
            &HeaderMap::new(),
            BodyKind::CompletionJson,
            limits(50),
            None,
        )
        .await;
        assert_eq!(ok.unwrap().len(), text.len());
        let e = read(
            Body::from(text),
            &HeaderMap::new(),
            BodyKind::CompletionJson,
            limits(49),
            None,
        )
        .await
        .unwrap_err();
        assert!(matches!(e, ServeError::TooLarge(_)), "{e}");
    }

    #[tokio::test]
    async fn a_declared_length_over_the_limit_is_refused_unread() {
        let e = read(
            Body::from(vec![0u8; 2 << 20]),
            &HeaderMap::new(),
            BodyKind::Cloud(Format::RawF32),
            limits(10),
            None,
        )
        .await
        .unwrap_err();
        assert!(matches!(e, ServeError::TooLarge(m) if m.contains("2097152 bytes")));
    }

    #[tokio::test]
    async fn an_e57_body_is_counted_by_the_records_its_xml_declares() {
        let cloud = aranet_geometry::cloud::PointCloud::from_points(vec![[1.0, 2.0, 3.0]; 60]);
        let mut e57 = Vec::new();
        aranet_geometry::io::write(&cloud, Format::E57, &mut e57).unwrap();
        let kind = BodyKind::Cloud(Format::E57);
        let ok = read(
            Body::from(e57.clone()),
            &HeaderMap::new(),
            kind,
            limits(60),
            None,
        )
        .await;
        assert_eq!(ok.unwrap(), e57);
        let e = read(Body::from(e57), &HeaderMap::new(), kind, limits(59), None)
            .await
            .unwrap_err();
        assert!(
            matches!(&e, ServeError::TooLarge(m) if m.contains("at least 60")),
            "{e}"
        );
    }
}
