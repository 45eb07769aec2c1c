//! ASPRS LAS 1.2–1.4 and its compressed form LAZ, through the `las` crate (with `laz`).
//!
//! Before the crate sees a byte, [`check_header`] reads the public header block itself: the
//! signature, a version from 1.2 to 1.4, the header and point-record sizes, the point count
//! (the 64-bit one of 1.4) against [`ReadLimits::max_points`] and, uncompressed, against the
//! bytes there are. The crate then reads at most that many records, in batches, so neither
//! a header nor a LAZ stream can make it allocate more; a panic inside it is an error.
//!
//! Scanner coordinates are often georeferenced (offsets of ≈ 5·10⁶ m), where `f32` keeps
//! nothing below 0.5 m. The reader therefore returns the points relative to an `f64` origin
//! ([`Located::origin`]: the first point in whole units when `f32` cannot hold the file's
//! scale steps there or a coordinate exceeds [`super::RECENTRE_ABOVE`], else 0) and keeps the header's scale, offset, point format and VLRs
//! (the coordinate reference system among them) so that [`write_las`] restores the
//! coordinates and writes them back in the same frame.

use std::io::{Cursor, Write};
use std::panic::{AssertUnwindSafe, catch_unwind};

use las::{Builder, PointDataBuilder, Transform, Vector, Version, Vlr};

use super::scalar::{f64_at, u16_at, u32_at, u64_at};
use super::{DeclaredPoints, FileFrame, IoError, Located, ReadLimits, Recentred};
use crate::cloud::PointCloud;

/// Whether a VLR read is kept for writing back: not the records that describe the layout of
/// the points we do not write (LASzip's, extra-bytes and waveform descriptors, COPC's).
fn keeps(v: &Vlr) -> bool {
    let layout = match v.user_id.as_str() {
        "laszip encoded" | "copc" => true,
        "LASF_Spec" => v.record_id == 4 || (100..=354).contains(&v.record_id),
        _ => false,
    };
    !layout
}

/// Most points read from the crate per batch.
const BATCH: u64 = 65_536;

/// Most bytes of records the crate decodes per batch (a LAZ record may be 64 KiB long).
const BATCH_BYTES: u64 = 8 << 20;

/// The LAS header fields a written file keeps from the file read.
#[derive(Debug, Clone, PartialEq)]
pub struct LasFrame {
    /// Version (major, minor).
    pub version: (u8, u8),
    /// Point data record format (0–10), without the compression bits.
    pub point_format: u8,
    /// Scale of the stored integer coordinates, per axis.
    pub scale: [f64; 3],
    /// Offset of the stored integer coordinates, per axis.
    pub offset: [f64; 3],
    /// Variable-length records (the coordinate reference system among them).
    pub vlrs: Vec<LasVlr>,
}

/// One variable-length record, as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct LasVlr {
    /// The registered user id (`LASF_Projection` for a CRS).
    pub user_id: String,
    /// The record type.
    pub record_id: u16,
    /// Free text.
    pub description: String,
    /// The record's bytes.
    pub data: Vec<u8>,
}

/// What the public header block says, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LasHeader {
    /// Version (major, minor).
    pub version: (u8, u8),
    /// Point records declared.
    pub points: u64,
    /// Whether the records are LAZ-compressed.
    pub compressed: bool,
    /// Point data record format (without the compression bits).
    pub point_format: u8,
    /// Bytes per point record.
    pub record_len: u16,
}

/// Smallest record of each point data format 0–10.
const RECORD_BYTES: [u16; 11] = [20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67];

fn header_error(message: impl Into<String>) -> IoError {
    IoError::Header {
        line: 0,
        message: format!("LAS header: {}", message.into()),
    }
}

/// Whether `bytes` start with the LAS signature.
pub fn sniff(bytes: &[u8]) -> bool {
    bytes.starts_with(b"LASF")
}

/// Reads and checks the public header block at the start of `bytes`.
pub fn check_header(bytes: &[u8], limits: &ReadLimits) -> Result<LasHeader, IoError> {
    if !sniff(bytes) {
        return Err(IoError::BadMagic { format: "LAS" });
    }
    const V12: usize = 227;
    if bytes.len() < V12 {
        return Err(IoError::Truncated {
            offset: 0,
            needed: V12,
            len: bytes.len(),
        });
    }
    let version = (bytes[24], bytes[25]);
    let needed = match version {
        (1, 2) => V12,
        (1, 3) => 235,
        (1, 4) => 375,
        (major, minor) => {
            return Err(header_error(format!(
                "version {major}.{minor} (read: 1.2 to 1.4)"
            )));
        }
    };
    if bytes.len() < needed {
        return Err(IoError::Truncated {
            offset: 0,
            needed,
            len: bytes.len(),
        });
    }
    let header_size = usize::from(u16_at(bytes, 94));
    let data_offset = u32_at(bytes, 96) as usize;
    let vlr_count = u64::from(u32_at(bytes, 100));
    let format_byte = bytes[104];
    let record_len = u16_at(bytes, 105);
    let legacy = u64::from(u32_at(bytes, 107));
    if header_size < needed {
        return Err(header_error(format!(
            "header size {header_size} is below the {needed} bytes of version {}.{}",
            version.0, version.1
        )));
    }
    if data_offset < header_size || data_offset > bytes.len() {
        return Err(header_error(format!(
            "point data offset {data_offset} outside the header and file ({} bytes)",
            bytes.len()
        )));
    }
    // Each VLR has a 54-byte header of its own between the header block and the points.
    if vlr_count.saturating_mul(54) > (data_offset - header_size) as u64 {
        return Err(header_error(format!(
            "{vlr_count} VLRs do not fit in the {} bytes before the points",
            data_offset - header_size
        )));
    }
    let compressed = format_byte & 0x80 != 0;
    let point_format = format_byte & 0x3f;
    let Some(&min_record) = RECORD_BYTES.get(usize::from(point_format)) else {
        return Err(header_error(format!("point data format {point_format}")));
    };
    if record_len < min_record {
        return Err(header_error(format!(
            "point record length {record_len} below format {point_format}'s {min_record}"
        )));
    }
    if version == (1, 4) {
        check_evlrs(bytes)?;
    }
    let points = if version == (1, 4) {
        let wide = u64_at(bytes, 247);
        if legacy != 0 && wide != legacy {
            return Err(header_error(format!(
                "point counts disagree: {legacy} (legacy) and {wide}"
            )));
        }
        wide
    } else {
        legacy
    };
    for axis in 0..3 {
        let scale = f64_at(bytes, 131 + 8 * axis);
        let offset = f64_at(bytes, 155 + 8 * axis);
        if !(scale.is_finite() && scale != 0.0 && offset.is_finite()) {
            return Err(header_error(format!(
                "scale {scale} / offset {offset} of axis {axis}"
            )));
        }
    }
    let available = bytes.len() - data_offset;
    if compressed {
        limits.check_count(points, 0, available)?;
        check_laszip_vlr(bytes, header_size, vlr_count, data_offset, record_len)?;
        check_chunk_table(bytes, data_offset, points)?;
    } else {
        limits.check_count(points, u64::from(record_len), available)?;
    }
    Ok(LasHeader {
        version,
        points,
        compressed,
        point_format,
        record_len,
    })
}

/// Checks a LAS 1.4 file's extended VLRs, whose 64-bit lengths the crate sizes buffers by:
/// each header (60 bytes) and its data must lie inside the file.
fn check_evlrs(bytes: &[u8]) -> Result<(), IoError> {
    let start = u64_at(bytes, 235);
    let count = u32_at(bytes, 243);
    if count == 0 || start == 0 {
        return Ok(());
    }
    let len = bytes.len() as u64;
    let mut at = start;
    for i in 0..count {
        let header_end = at.checked_add(60).filter(|&e| e <= len).ok_or_else(|| {
            header_error(format!(
                "extended VLR {i} at {at} is outside the file ({len} bytes)"
            ))
        })?;
        let data = u64_at(bytes, (at + 20) as usize);
        at = header_end
            .checked_add(data)
            .filter(|&e| e <= len)
            .ok_or_else(|| {
                header_error(format!(
                    "extended VLR {i} declares {data} bytes past the end of the file"
                ))
            })?;
    }
    Ok(())
}

/// Checks LASzip's VLR (user `laszip encoded`), which the crate builds its decompressor from:
/// present, listing at least one item, each of whose 6 bytes are there (the crate takes the
/// first item without looking; the fuzzer found it), and items whose sizes add up to the
/// header's point record length (the crate cuts each decompressed record by them and panics
/// past its end; the fuzzer found that too).
fn check_laszip_vlr(
    bytes: &[u8],
    header_size: usize,
    vlr_count: u64,
    data_offset: usize,
    record_len: u16,
) -> Result<(), IoError> {
    let mut at = header_size;
    for _ in 0..vlr_count {
        if at + 54 > data_offset {
            break;
        }
        let user = &bytes[at + 2..at + 18];
        let len = usize::from(u16_at(bytes, at + 20));
        let data = at + 54;
        if user.starts_with(b"laszip encoded") {
            let end = (data + len).min(data_offset);
            if end < data + 34 {
                return Err(header_error("LASzip VLR shorter than its 34 fixed bytes"));
            }
            let items = usize::from(u16_at(bytes, data + 32));
            if items == 0 || data + 34 + 6 * items > end {
                return Err(header_error(format!(
                    "LASzip VLR lists {items} items in {} bytes",
                    end - data
                )));
            }
            let sizes: usize = (0..items)
                .map(|i| usize::from(u16_at(bytes, data + 34 + 6 * i + 2)))
                .sum();
            if sizes != usize::from(record_len) {
                return Err(header_error(format!(
                    "LASzip items of {sizes} bytes for point records of {record_len}"
                )));
            }
            return Ok(());
        }
        at = data + len;
    }
    Err(header_error("a LAZ file without LASzip's VLR"))
}

/// Checks a LAZ stream's chunk table, which the crate sizes an allocation by and indexes: where
/// the stream's first 8 bytes (or, as LASzip falls back, the file's last 8) point, inside the
/// file, with no more chunks than there are compressed bytes before it, and at least one when
/// there are points (the crate indexes the first chunk without looking; the fuzzer found it).
fn check_chunk_table(bytes: &[u8], data_offset: usize, points: u64) -> Result<(), IoError> {
    let i64_at = |at: usize| -> Option<i64> {
        let b = bytes.get(at..at.checked_add(8)?)?;
        Some(i64::from_le_bytes(b.try_into().ok()?))
    };
    let start = data_offset as i64;
    let table = match i64_at(data_offset) {
        Some(t) if t > start => t,
        Some(_) => match bytes.len().checked_sub(8).and_then(i64_at) {
            Some(t) if t > start => t,
            // No table: the crate refuses the stream itself.
            _ => return Ok(()),
        },
        None => {
            return Err(IoError::Truncated {
                offset: data_offset,
                needed: 8,
                len: bytes.len(),
            });
        }
    };
    let table = usize::try_from(table).unwrap_or(usize::MAX);
    if table.saturating_add(8) > bytes.len() {
        return Err(header_error(format!(
            "LAZ chunk table at {table} is outside the file ({} bytes)",
            bytes.len()
        )));
    }
    let chunks = u64::from(u32_at(bytes, table + 4));
    let compressed = (table - data_offset).saturating_sub(8) as u64;
    if chunks > compressed.max(1) || (chunks == 0 && points > 0) {
        return Err(header_error(format!(
            "LAZ chunk table lists {chunks} chunks for {points} points in {compressed} compressed bytes"
        )));
    }
    Ok(())
}

/// The point count the LAS header at the start of `prefix` declares (its public header
/// block must be complete; the full reader checks everything else).
pub fn declared_points(prefix: &[u8]) -> DeclaredPoints {
    if !sniff(prefix) || prefix.len() < 26 {
        return if prefix.len() < 4 && b"LASF".starts_with(prefix) {
            DeclaredPoints::NeedMore
        } else {
            DeclaredPoints::Unknown
        };
    }
    let needed = match (prefix[24], prefix[25]) {
        (1, 2) => 227,
        (1, 3) => 235,
        (1, 4) => 375,
        _ => return DeclaredPoints::Unknown,
    };
    if prefix.len() < needed {
        return DeclaredPoints::NeedMore;
    }
    let legacy = u64::from(u32_at(prefix, 107));
    if needed == 375 && legacy == 0 {
        DeclaredPoints::Declared(u64_at(prefix, 247))
    } else {
        DeclaredPoints::Declared(legacy)
    }
}

/// Reads a LAS or LAZ file: the points relative to the returned origin, the header's frame.
pub fn read_las(bytes: &[u8], limits: &ReadLimits) -> Result<Located, IoError> {
    limits.check_bytes(bytes.len())?;
    let header = check_header(bytes, limits)?;
    let owned = bytes.to_vec();
    let crate_error = |e: las::Error| IoError::Header {
        line: 0,
        message: format!("LAS: {e}"),
    };
    let read = catch_unwind(AssertUnwindSafe(|| -> Result<Located, IoError> {
        let mut reader = las::Reader::new(Cursor::new(owned)).map_err(crate_error)?;
        let h = reader.header();
        let t = h.transforms();
        let scale = [t.x.scale, t.y.scale, t.z.scale];
        let frame = LasFrame {
            version: (h.version().major, h.version().minor),
            point_format: header.point_format,
            scale,
            offset: [t.x.offset, t.y.offset, t.z.offset],
            vlrs: h
                .vlrs()
                .iter()
                .filter(|v| keeps(v))
                .map(|v| LasVlr {
                    user_id: v.user_id.clone(),
                    record_id: v.record_id,
                    description: v.description.clone(),
                    data: v.data.clone(),
                })
                .collect(),
        };
        let count = usize::try_from(header.points).unwrap_or(usize::MAX);
        // A LAZ stream's count is bounded by the limit, not by its bytes: grow as points come.
        let mut points = Recentred::new(scale, count.min(BATCH as usize));
        let mut batch = PointDataBuilder::new().for_header(h).build();
        let batch_points = (BATCH_BYTES / u64::from(header.record_len.max(1))).clamp(1, BATCH);
        while (points.len() as u64) < header.points {
            let want = (header.points - points.len() as u64).min(batch_points);
            let got = reader.fill_points(want, &mut batch).map_err(crate_error)?;
            if got == 0 {
                return Err(IoError::CountMismatch {
                    what: "points".into(),
                    declared: header.points,
                    found: points.len() as u64,
                });
            }
            for ((x, y), z) in batch.x().zip(batch.y()).zip(batch.z()) {
                points.push([x, y, z])?;
            }
        }
        Ok(points.located(FileFrame::Las(frame)))
    }));
    read.unwrap_or_else(|_| {
        Err(IoError::Header {
            line: 0,
            message: "LAS: the reader failed on this input".into(),
        })
    })
}

/// The attribute written as each point's `user_data` byte (a completion's 0 observed /
/// 1 predicted).
pub const SOURCE: &str = "source";

/// Writes `cloud`, relative to `origin`, as LAS (or LAZ when `compressed`): the coordinates
/// restored in `f64`, scale, offset, point format and VLRs taken from `frame` when there is
/// one ([`default_frame`] otherwise); a [`SOURCE`] attribute goes into `user_data`.
pub fn write_las<W: Write>(
    cloud: &PointCloud,
    origin: [f64; 3],
    frame: Option<&LasFrame>,
    compressed: bool,
    w: &mut W,
) -> Result<(), IoError> {
    cloud.validate()?;
    let fail = |e: las::Error| IoError::OutOfRange {
        what: format!("LAS: {e}"),
    };
    let mut builder = Builder::from((1, 2));
    let default;
    let frame = match frame {
        Some(f) => f,
        None => {
            default = default_frame(cloud, origin);
            &default
        }
    };
    builder.version = Version::new(frame.version.0, frame.version.1);
    // Waveform packets are not written: their formats become the same format without them.
    let point_format = match frame.point_format {
        4 => 1,
        5 => 3,
        9 => 6,
        10 => 7,
        f => f,
    };
    builder.point_format = las::point::Format::new(point_format).map_err(fail)?;
    builder.point_format.is_compressed = compressed;
    builder.has_wkt_crs = frame.version == (1, 4)
        && frame
            .vlrs
            .iter()
            .any(|v| v.user_id == "LASF_Projection" && v.record_id == 2112);
    let format = builder.point_format;
    let axis = |a: usize| Transform {
        scale: frame.scale[a],
        offset: frame.offset[a],
    };
    builder.transforms = Vector {
        x: axis(0),
        y: axis(1),
        z: axis(2),
    };
    builder.vlrs = frame
        .vlrs
        .iter()
        .map(|v| Vlr {
            user_id: v.user_id.clone(),
            record_id: v.record_id,
            description: v.description.clone(),
            data: v.data.clone(),
        })
        .collect();
    builder.generating_software = "aranet".into();
    let header = builder.into_header().map_err(fail)?;
    let mut writer = las::Writer::new(Cursor::new(Vec::new()), header).map_err(fail)?;
    let source = cloud.attribute(SOURCE).map(|a| &a.values);
    for (i, p) in cloud.points.iter().enumerate() {
        let point = las::Point {
            x: origin[0] + f64::from(p[0]),
            y: origin[1] + f64::from(p[1]),
            z: origin[2] + f64::from(p[2]),
            user_data: source.map_or(0, |s| s[i].clamp(0.0, 255.0) as u8),
            gps_time: format.has_gps_time.then_some(0.0),
            color: format.has_color.then(las::Color::default),
            nir: format.has_nir.then_some(0),
            ..Default::default()
        };
        writer.write_point(point).map_err(fail)?;
    }
    let bytes = writer.into_inner().map_err(fail)?.into_inner();
    w.write_all(&bytes)?;
    Ok(())
}

/// The frame of a LAS written from a cloud that was not read from one: version 1.2, format 0,
/// the offset at the cloud's centre in whole units, the scale the smallest power of ten (from
/// 1e-9 to 1e-3 of the unit) that keeps every coordinate in the 32-bit range and is no finer
/// than the `f32` points' own precision (so that reading it back does not recentre).
fn default_frame(cloud: &PointCloud, origin: [f64; 3]) -> LasFrame {
    let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for p in &cloud.points {
        for a in 0..3 {
            let c = origin[a] + f64::from(p[a]);
            min[a] = min[a].min(c);
            max[a] = max[a].max(c);
        }
    }
    let offset = [0, 1, 2].map(|a| {
        let c = (min[a] + max[a]) / 2.0;
        if c.is_finite() { c.round() } else { 0.0 }
    });
    let half = (0..3)
        .map(|a| (max[a] - offset[a]).abs().max((min[a] - offset[a]).abs()))
        .filter(|h| h.is_finite())
        .fold(0.0f64, f64::max);
    let held = cloud
        .points
        .iter()
        .flatten()
        .fold(0.0f64, |m, &c| m.max(f64::from(c.abs())));
    let finest = (half / 2e9).max(held * f64::from(f32::EPSILON));
    let exponent = finest.log10().ceil().clamp(-9.0, -3.0);
    let scale = if exponent.is_finite() {
        10f64.powf(exponent)
    } else {
        1e-3
    };
    LasFrame {
        version: (1, 2),
        point_format: 0,
        scale: [scale; 3],
        offset,
        vlrs: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `located` written as LAS or LAZ.
    fn bytes_of(located: &Located, compressed: bool) -> Result<Vec<u8>, IoError> {
        let mut bytes = Vec::new();
        let frame = located.las_frame();
        write_las(
            &located.cloud,
            located.origin,
            frame,
            compressed,
            &mut bytes,
        )?;
        Ok(bytes)
    }

    fn survey(n: usize) -> Located {
        let points = (0..n)
            .map(|i| {
                let t = i as f32 * 0.01;
                [t.sin() * 3.0 + 0.001 * i as f32, t.cos() * 2.0, 0.5 * t]
            })
            .collect();
        Located {
            cloud: PointCloud::from_points(points),
            origin: [5_123_456.0, 612_345.0, 250.0],
            frame: Some(FileFrame::Las(LasFrame {
                version: (1, 4),
                point_format: 0,
                scale: [1e-4; 3],
                offset: [5_123_000.0, 612_000.0, 0.0],
                vlrs: vec![LasVlr {
                    user_id: "LASF_Projection".into(),
                    record_id: 2112,
                    description: "OGC WKT".into(),
                    data: b"PROJCS[\"ETRS89 / UTM zone 32N\"]\0".to_vec(),
                }],
            })),
        }
    }

    #[test]
    fn georeferenced_points_survive_a_round_trip_to_a_tenth_of_a_millimetre() {
        for compressed in [false, true] {
            let original = survey(500);
            let bytes = bytes_of(&original, compressed).unwrap();
            let h = check_header(&bytes, &ReadLimits::default()).unwrap();
            assert_eq!(
                (h.version, h.points, h.compressed),
                ((1, 4), 500, compressed)
            );
            let back = read_las(&bytes, &ReadLimits::default()).unwrap();
            let frame = back.las_frame().unwrap();
            assert_eq!(frame.scale, [1e-4; 3]);
            assert_eq!(frame.offset, [5_123_000.0, 612_000.0, 0.0]);
            assert!(
                frame.vlrs.iter().any(|v| v.user_id == "LASF_Projection"
                    && v.record_id == 2112
                    && v.data.starts_with(b"PROJCS")),
                "{:?}",
                frame.vlrs
            );
            assert!(back.origin[0] > 5e6, "recentred: {:?}", back.origin);
            for (a, b) in original.absolute().zip(back.absolute()) {
                for k in 0..3 {
                    assert!((a[k] - b[k]).abs() <= 1e-4, "{a:?} vs {b:?}");
                }
            }
        }
    }

    #[test]
    fn bad_headers_are_refused_before_the_crate_reads() {
        let bytes = bytes_of(&survey(10), false).unwrap();
        let lim = ReadLimits::default();
        let with = |at: usize, patch: &[u8]| {
            let mut b = bytes.clone();
            b[at..at + patch.len()].copy_from_slice(patch);
            b
        };
        // A count the body cannot hold, a count above the limit, a bad version and scale.
        let mut huge = with(247, &u64::MAX.to_le_bytes());
        huge[107..111].copy_from_slice(&0u32.to_le_bytes());
        assert!(matches!(
            check_header(&huge, &lim),
            Err(IoError::TooManyPoints { .. })
        ));
        let more = with(247, &11u64.to_le_bytes());
        assert!(read_las(&more, &lim).is_err());
        assert!(check_header(&with(25, &[9]), &lim).is_err());
        assert!(check_header(&with(131, &0f64.to_le_bytes()), &lim).is_err());
        assert!(check_header(&with(104, &[42]), &lim).is_err());
        assert!(check_header(&bytes[..100], &lim).is_err());
        let small = ReadLimits {
            max_points: 5,
            ..lim
        };
        assert!(matches!(
            read_las(&bytes, &small),
            Err(IoError::TooManyPoints { .. })
        ));
        // Every prefix and a run of corrupted bytes: an error, never a panic.
        for cut in 0..bytes.len() {
            let _ = read_las(&bytes[..cut], &lim);
        }
        for at in (0..bytes.len()).step_by(7) {
            let _ = read_las(&with(at, &[0xff, 0x00, 0x7f]), &lim);
        }
    }

    #[test]
    fn laszip_items_that_do_not_fill_the_point_record_are_refused() {
        let good = bytes_of(&survey(10), true).unwrap();
        let lim = ReadLimits::default();
        assert!(read_las(&good, &lim).is_ok());
        let at = good
            .windows(14)
            .position(|w| w == b"laszip encoded")
            .expect("a LASzip VLR")
            - 2;
        let first_size = at + 54 + 34 + 2;
        let mut bad = good.clone();
        let size = u16_at(&bad, first_size);
        bad[first_size..first_size + 2].copy_from_slice(&(size + 8).to_le_bytes());
        let e = read_las(&bad, &lim).unwrap_err();
        assert!(e.to_string().contains("LASzip items"), "{e}");
    }

    #[test]
    fn an_extended_vlr_longer_than_the_file_is_refused_before_the_crate_allocates() {
        let mut bytes = bytes_of(&survey(10), false).unwrap();
        let end = bytes.len() as u64;
        bytes[235..243].copy_from_slice(&end.to_le_bytes());
        bytes[243..247].copy_from_slice(&1u32.to_le_bytes());
        let mut evlr = vec![0u8; 60];
        evlr[20..28].copy_from_slice(&(1u64 << 46).to_le_bytes());
        bytes.extend(evlr);
        let e = read_las(&bytes, &ReadLimits::default()).unwrap_err();
        assert!(e.to_string().contains("extended VLR"), "{e}");
    }

    #[test]
    fn every_point_format_is_written_and_read_back() {
        for (format, version) in [
            (1, (1, 2)),
            (3, (1, 2)),
            (5, (1, 3)),
            (6, (1, 4)),
            (10, (1, 4)),
        ] {
            let mut located = survey(50);
            let Some(FileFrame::Las(frame)) = located.frame.as_mut() else {
                unreachable!("a survey is read from LAS")
            };
            frame.point_format = format;
            frame.version = version;
            for compressed in [false, true] {
                let bytes = bytes_of(&located, compressed)
                    .unwrap_or_else(|e| panic!("format {format}: {e}"));
                let back = read_las(&bytes, &ReadLimits::default()).unwrap();
                assert_eq!(back.cloud.len(), 50, "format {format}");
                for (a, b) in located.absolute().zip(back.absolute()) {
                    assert!((a[0] - b[0]).abs() <= 1e-4, "format {format}");
                }
            }
        }
    }

    #[test]
    fn a_cloud_without_a_frame_is_written_at_a_scale_its_coordinates_fit() {
        // Survey-sized coordinates held in f32 (no origin): the offset moves to the data.
        let far = Located::plain(PointCloud::from_points(vec![
            [5_432_100.0, 612_345.0, 250.0],
            [5_432_110.0, 612_355.0, 251.0],
        ]));
        let bytes = bytes_of(&far, false).unwrap();
        let back = read_las(&bytes, &ReadLimits::default()).unwrap();
        for (a, b) in far.absolute().zip(back.absolute()) {
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 1e-3, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn small_coordinates_are_not_recentred() {
        let located = Located {
            cloud: PointCloud::from_points(vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 0.25]]),
            origin: [0.0; 3],
            frame: None,
        };
        let bytes = bytes_of(&located, false).unwrap();
        let back = read_las(&bytes, &ReadLimits::default()).unwrap();
        assert_eq!(back.origin, [0.0; 3]);
        assert_eq!(back.cloud.points, located.cloud.points);
    }
}
