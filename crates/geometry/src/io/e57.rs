//! ASTM E57 (terrestrial and handheld scanners' exchange format), through the `e57` crate.
//!
//! Before the crate sees a byte, [`check`] reads the file itself: the 48-byte header (the
//! `ASTM-E57` signature, version 1.0, 1024-byte pages, the physical length equal to the
//! bytes there are), then the XML section — located through the header, its CRC pages
//! skipped, at most [`MAX_XML_BYTES`] — parsed with `roxmltree` to find every scan's
//! `points` vector: its offset inside the file and its record count, whose sum is checked
//! against [`ReadLimits::max_points`]. The crate then decodes at most that many records,
//! packet by packet; a panic inside it is an error.
//!
//! A file with several scans (scan positions) is read **merged in the file's common frame**:
//! each scan's pose is applied, as the E57 standard defines it, and the points of all scans
//! are concatenated in file order; spherical coordinates are converted to Cartesian; points
//! whose coordinates are marked invalid are skipped. The points come relative to an `f64`
//! origin ([`Located::origin`]), chosen as for LAS ([`super::origin_for`]) with the file's
//! finest plausible step, 0.1 mm. The coordinate metadata (the file's coordinate reference
//! system) is kept in [`E57Frame`] and written back by [`write_e57`], which writes one scan of
//! `f64` Cartesian coordinates in that frame and, for a completion, each point's source as
//! the extension field `aranet:source`.

use std::io::{Cursor, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};

use ::e57::{
    CartesianCoordinate, E57Reader, E57Writer, Extension, Record, RecordDataType, RecordName,
    RecordValue,
};

use super::scalar::{u32_at, u64_at};
use super::{DeclaredPoints, FileFrame, IoError, Located, ReadLimits, Recentred};
use crate::cloud::PointCloud;

/// The signature every E57 file starts with.
const SIGNATURE: &[u8; 8] = b"ASTM-E57";

/// The only page size E57 1.0 defines: 1020 bytes of data and a 4-byte CRC.
const PAGE: usize = 1024;

/// Data bytes of a page.
const PAGE_DATA: usize = PAGE - 4;

/// Longest XML section read (the `e57` crate's own limit).
pub const MAX_XML_BYTES: usize = 50 << 20;

/// The step the origin rule assumes for `f64` coordinates: 0.1 mm in metres.
const STEP: f64 = 1e-4;

/// The extension namespace of the `source` field written for a completion.
const NAMESPACE: &str = "aranet";

/// The extension namespace's URI.
const NAMESPACE_URI: &str = "urn:aranet:e57:source:1";

/// The E57 fields a written file keeps from the file read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct E57Frame {
    /// The file's coordinate metadata (a coordinate reference system, often OGC WKT).
    pub coordinate_metadata: Option<String>,
    /// Scans (scan positions) the points were merged from.
    pub scans: usize,
}

/// What [`check`] found in the header and the XML section.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct E57Layout {
    /// Records (points) declared per scan, in file order.
    pub scan_records: Vec<u64>,
}

impl E57Layout {
    /// Records declared by all scans together.
    pub fn records(&self) -> u64 {
        self.scan_records.iter().sum()
    }
}

/// Whether `bytes` start with the E57 signature.
pub fn sniff(bytes: &[u8]) -> bool {
    bytes.starts_with(SIGNATURE)
}

fn header_error(message: impl Into<String>) -> IoError {
    IoError::Header {
        line: 0,
        message: format!("E57: {}", message.into()),
    }
}

/// The XML section's physical offset and logical length from the header at the start of
/// `prefix`, checked against `len`, the whole file's length.
fn header(prefix: &[u8], len: usize) -> Result<(usize, usize), IoError> {
    if prefix.len() < 48 {
        return Err(IoError::Truncated {
            offset: 0,
            needed: 48,
            len: prefix.len(),
        });
    }
    if !sniff(prefix) {
        return Err(IoError::BadMagic { format: "E57" });
    }
    let (major, minor) = (u32_at(prefix, 8), u32_at(prefix, 12));
    if (major, minor) != (1, 0) {
        return Err(header_error(format!(
            "version {major}.{minor} (expected 1.0)"
        )));
    }
    let page_size = u64_at(prefix, 40);
    if page_size != PAGE as u64 {
        return Err(header_error(format!(
            "page size {page_size} (expected {PAGE})"
        )));
    }
    let physical = u64_at(prefix, 16);
    if physical != len as u64 || !len.is_multiple_of(PAGE) {
        return Err(header_error(format!(
            "the header declares {physical} bytes, the file has {len} (whole {PAGE}-byte pages)"
        )));
    }
    let (xml_offset, xml_length) = (u64_at(prefix, 24), u64_at(prefix, 32));
    if xml_length > MAX_XML_BYTES as u64 {
        return Err(header_error(format!(
            "an XML section of {xml_length} bytes (at most {MAX_XML_BYTES} are read)"
        )));
    }
    let end = physical_end(xml_offset, xml_length as usize)
        .filter(|&end| end <= len as u64 && xml_offset % (PAGE as u64) < PAGE_DATA as u64);
    if end.is_none() || xml_length == 0 {
        return Err(header_error(format!(
            "the XML section ({xml_length} bytes at {xml_offset}) lies outside the file's {len} bytes"
        )));
    }
    Ok((xml_offset as usize, xml_length as usize))
}

/// The physical offset one past the last byte of `length` logical bytes read from physical
/// `offset` on (CRCs skipped), if it fits in a `u64`.
fn physical_end(offset: u64, length: usize) -> Option<u64> {
    let page = offset / PAGE as u64;
    let logical = (offset % PAGE as u64).checked_add(length as u64)?;
    let pages = logical / PAGE_DATA as u64;
    let rest = logical % PAGE_DATA as u64;
    (page + pages).checked_mul(PAGE as u64)?.checked_add(rest)
}

/// The XML section's bytes, its pages' CRCs skipped (the crate checks the CRCs).
fn xml_bytes(bytes: &[u8], offset: usize, length: usize) -> Vec<u8> {
    let mut xml = Vec::with_capacity(length);
    let mut at = offset;
    while xml.len() < length {
        let page_end = (at / PAGE) * PAGE + PAGE_DATA;
        let take = (page_end - at).min(length - xml.len());
        xml.extend_from_slice(&bytes[at..at + take]);
        at += take;
        if at == page_end {
            at += 4;
        }
    }
    xml
}

/// Checks an E57 file's header and XML section (see the module documentation) and returns
/// the records each scan declares.
pub fn check(bytes: &[u8], limits: &ReadLimits) -> Result<E57Layout, IoError> {
    let len = bytes.len();
    let (offset, length) = header(bytes, len)?;
    let xml = xml_bytes(bytes, offset, length);
    let text = std::str::from_utf8(&xml).map_err(|_| header_error("the XML is not UTF-8"))?;
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| header_error(format!("the XML does not parse: {e}")))?;
    let root = doc.root_element();
    if !root.has_tag_name("e57Root") {
        return Err(header_error(format!(
            "the XML's root is `{}`, not `e57Root`",
            root.tag_name().name()
        )));
    }
    let mut scan_records = Vec::new();
    let data3d = root.children().find(|n| n.has_tag_name("data3D"));
    for scan in data3d
        .iter()
        .flat_map(|d| d.children().filter(|n| n.is_element()))
    {
        let points = scan
            .children()
            .find(|n| n.has_tag_name("points"))
            .ok_or_else(|| header_error("a scan without `points`"))?;
        let number = |name: &str| -> Result<u64, IoError> {
            points
                .attribute(name)
                .and_then(|v| v.trim().parse::<u64>().ok())
                .ok_or_else(|| header_error(format!("a scan's `points` without a valid `{name}`")))
        };
        let (file_offset, records) = (number("fileOffset")?, number("recordCount")?);
        if file_offset >= len as u64 {
            return Err(header_error(format!(
                "a scan's points at offset {file_offset}, past the file's {len} bytes"
            )));
        }
        scan_records.push(records);
    }
    let layout = E57Layout { scan_records };
    let declared = layout
        .scan_records
        .iter()
        .try_fold(0u64, |s, &n| s.checked_add(n))
        .unwrap_or(u64::MAX);
    if declared > limits.max_points as u64 {
        return Err(IoError::TooManyPoints {
            declared,
            limit: limits.max_points,
        });
    }
    Ok(layout)
}

/// The points an E57 body declares, once the whole file is there (its XML section is at its
/// end); the full reader checks everything again.
pub fn declared_points(prefix: &[u8]) -> DeclaredPoints {
    if prefix.len() < 48 {
        return if SIGNATURE.starts_with(&prefix[..prefix.len().min(8)]) {
            DeclaredPoints::NeedMore
        } else {
            DeclaredPoints::Unknown
        };
    }
    let physical = u64_at(prefix, 16);
    if sniff(prefix) && physical > prefix.len() as u64 {
        return DeclaredPoints::NeedMore;
    }
    let unlimited = ReadLimits {
        max_points: usize::MAX,
        max_bytes: usize::MAX,
    };
    match check(prefix, &unlimited) {
        Ok(layout) => DeclaredPoints::Declared(layout.records()),
        Err(_) => DeclaredPoints::Unknown,
    }
}

/// Reads an E57 file: every scan's valid points merged in the file's frame, relative to the
/// returned origin.
pub fn read_e57(bytes: &[u8], limits: &ReadLimits) -> Result<Located, IoError> {
    limits.check_bytes(bytes.len())?;
    let layout = check(bytes, limits)?;
    let crate_error = |e: ::e57::Error| header_error(e.to_string());
    let read = catch_unwind(AssertUnwindSafe(|| -> Result<Located, IoError> {
        let mut reader = E57Reader::new(Cursor::new(bytes)).map_err(crate_error)?;
        let scans = reader.pointclouds();
        if scans
            .iter()
            .map(|s| s.records)
            .ne(layout.scan_records.iter().copied())
        {
            return Err(header_error("the scans' records differ from the XML's"));
        }
        let declared = layout.records();
        let capacity = usize::try_from(declared).unwrap_or(0).min(1 << 16);
        let mut points = Recentred::new([STEP; 3], capacity);
        let mut records = 0u64;
        for scan in &scans {
            for point in reader.pointcloud_simple(scan).map_err(crate_error)? {
                records += 1;
                if records > declared {
                    return Err(IoError::CountMismatch {
                        what: "points".into(),
                        declared,
                        found: records,
                    });
                }
                if let CartesianCoordinate::Valid { x, y, z } =
                    point.map_err(crate_error)?.cartesian
                {
                    points.push([x, y, z])?;
                }
            }
        }
        let coordinate_metadata = reader
            .coordinate_metadata()
            .filter(|m| !m.is_empty())
            .map(str::to_owned);
        Ok(points.located(FileFrame::E57(E57Frame {
            coordinate_metadata,
            scans: scans.len(),
        })))
    }));
    read.unwrap_or_else(|_| Err(header_error("the reader failed on this input")))
}

/// A GUID for a written file or scan, derived from its points (so the same cloud writes the
/// same bytes) and `what` it names.
fn guid(cloud: &PointCloud, origin: [f64; 3], what: &str) -> String {
    // FNV-1a over the coordinates' bits: a name, not a checksum.
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    };
    eat(what.as_bytes());
    origin.iter().for_each(|c| eat(&c.to_le_bytes()));
    cloud
        .points
        .iter()
        .flatten()
        .for_each(|c| eat(&c.to_le_bytes()));
    let hi = h.rotate_left(29) ^ 0x9e37_79b9_7f4a_7c15;
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        h >> 32,
        (h >> 16) & 0xffff,
        h & 0xffff,
        hi >> 48,
        hi & 0xffff_ffff_ffff
    )
}

/// Writes `cloud`, relative to `origin`, as an E57 file of one scan: the coordinates restored
/// in `f64`, the coordinate metadata from `frame`; a [`super::las::SOURCE`] attribute goes into
/// the extension field `aranet:source`.
pub fn write_e57<W: Write>(
    cloud: &PointCloud,
    origin: [f64; 3],
    frame: Option<&E57Frame>,
    w: &mut W,
) -> Result<(), IoError> {
    cloud.validate()?;
    let fail = |e: ::e57::Error| IoError::OutOfRange {
        what: format!("E57: {e}"),
    };
    let source = cloud.attribute(super::las::SOURCE).map(|a| &a.values);
    let double = RecordDataType::Double {
        min: None,
        max: None,
    };
    let mut prototype = [
        RecordName::CartesianX,
        RecordName::CartesianY,
        RecordName::CartesianZ,
    ]
    .map(|name| Record {
        name,
        data_type: double.clone(),
    })
    .to_vec();
    let source_name = RecordName::Unknown {
        namespace: NAMESPACE.into(),
        name: "source".into(),
    };
    if source.is_some() {
        prototype.push(Record {
            name: source_name,
            data_type: RecordDataType::Integer { min: 0, max: 255 },
        });
    }
    let mut buffer = Cursor::new(Vec::new());
    {
        let mut file = E57Writer::new(&mut buffer, &guid(cloud, origin, "file")).map_err(fail)?;
        file.set_coordinate_metadata(frame.and_then(|f| f.coordinate_metadata.clone()));
        if source.is_some() {
            file.register_extension(Extension::new(NAMESPACE, NAMESPACE_URI))
                .map_err(fail)?;
        }
        let mut scan = file
            .add_pointcloud(&guid(cloud, origin, "scan"), prototype)
            .map_err(fail)?;
        scan.set_name(Some("aranet".into()));
        for (i, p) in cloud.points.iter().enumerate() {
            let mut values: Vec<RecordValue> = (0..3)
                .map(|a| RecordValue::Double(origin[a] + f64::from(p[a])))
                .collect();
            if let Some(s) = source {
                values.push(RecordValue::Integer(s[i].clamp(0.0, 255.0) as i64));
            }
            scan.add_point(values).map_err(fail)?;
        }
        scan.finalize().map_err(fail)?;
        file.finalize().map_err(fail)?;
    }
    w.write_all(buffer.get_ref())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cloud::Point;

    fn written(cloud: &PointCloud, origin: [f64; 3], frame: Option<&E57Frame>) -> Vec<u8> {
        let mut bytes = Vec::new();
        write_e57(cloud, origin, frame, &mut bytes).unwrap();
        bytes
    }

    #[test]
    fn a_georeferenced_cloud_round_trips_at_full_precision_with_its_crs() {
        let base = [5_432_100.0, 612_345.0, 250.0];
        let points: Vec<Point> = (0..500)
            .map(|i| {
                let t = i as f32 * 0.01;
                [t.cos() * 3.0 + 1e-4 * i as f32, t.sin() * 2.0, 0.5 * t]
            })
            .collect();
        let cloud = PointCloud::from_points(points);
        let frame = E57Frame {
            coordinate_metadata: Some("PROJCS[\"ETRS89 / UTM zone 32N\"]".into()),
            scans: 1,
        };
        let bytes = written(&cloud, base, Some(&frame));
        assert!(sniff(&bytes));
        assert_eq!(
            check(&bytes, &ReadLimits::default()).unwrap().records(),
            500
        );
        assert_eq!(declared_points(&bytes), DeclaredPoints::Declared(500));
        assert_eq!(
            declared_points(&bytes[..bytes.len() - 1]),
            DeclaredPoints::NeedMore
        );
        let read = read_e57(&bytes, &ReadLimits::default()).unwrap();
        assert!(read.origin[0] > 5e6, "{:?}", read.origin);
        assert_eq!(read.frame, Some(FileFrame::E57(frame)));
        let wanted = Located {
            cloud: cloud.clone(),
            origin: base,
            frame: None,
        };
        for (a, b) in read.absolute().zip(wanted.absolute()) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn a_completion_keeps_its_source_field() {
        let mut cloud = PointCloud::from_points(vec![[0.0, 0.0, 0.0], [1.0, 0.5, 0.25]]);
        cloud.attributes.push(crate::cloud::Attribute {
            name: super::super::las::SOURCE.into(),
            kind: crate::cloud::ScalarKind::U8,
            values: vec![0.0, 1.0],
        });
        let bytes = written(&cloud, [0.0; 3], None);
        let reader = E57Reader::new(Cursor::new(&bytes[..])).unwrap();
        let scan = reader.pointclouds().remove(0);
        assert!(scan.prototype.iter().any(|r| matches!(
            &r.name,
            RecordName::Unknown { namespace, name } if namespace == NAMESPACE && name == "source"
        )));
        let read = read_e57(&bytes, &ReadLimits::default()).unwrap();
        assert_eq!(read.cloud.points, cloud.points);
    }

    #[test]
    fn lying_headers_and_xml_are_refused_before_the_crate_reads() {
        let cloud = PointCloud::from_points(vec![[1.0, 2.0, 3.0]; 40]);
        let good = written(&cloud, [0.0; 3], None);
        let limits = ReadLimits::default();
        let mut short = good.clone();
        short.truncate(good.len() - PAGE);
        assert!(read_e57(&short, &limits).is_err());
        let mut xml_far = good.clone();
        xml_far[32..40].copy_from_slice(&(40u64 << 20).to_le_bytes());
        let err = read_e57(&xml_far, &limits).unwrap_err().to_string();
        assert!(err.contains("outside the file"), "{err}");
        let mut xml_huge = good.clone();
        xml_huge[32..40].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(read_e57(&xml_huge, &limits).is_err());
        let few = ReadLimits {
            max_points: 39,
            ..limits
        };
        assert!(matches!(
            read_e57(&good, &few),
            Err(IoError::TooManyPoints { declared: 40, .. })
        ));
        assert!(matches!(
            read_e57(b"ASTM-E5", &limits),
            Err(IoError::Truncated { .. })
        ));
        assert_eq!(declared_points(b"ASTM"), DeclaredPoints::NeedMore);
        assert_eq!(declared_points(b"PLY\n"), DeclaredPoints::Unknown);
    }
}
