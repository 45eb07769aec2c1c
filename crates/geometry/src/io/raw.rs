//! Raw little-endian `f32` triplets: `x y z` per point, 12 bytes each, no header — the body
//! of `application/octet-stream` requests and of the gRPC `points` field.

use super::builder::{CloudBuilder, check_writable, write_binary_rows};
use super::scalar::{ByteCursor, Endian};
use super::{IoError, ReadLimits};
use crate::cloud::{PointCloud, ScalarKind};
use std::io::Write;

const POINT_BYTES: usize = 12;

/// Reads raw `f32le` triplets; the length must be a multiple of 12.
pub fn read_raw(bytes: &[u8], limits: &ReadLimits) -> Result<PointCloud, IoError> {
    limits.check_bytes(bytes.len())?;
    let whole = bytes.len() - bytes.len() % POINT_BYTES;
    if whole != bytes.len() {
        return Err(IoError::Truncated {
            offset: whole,
            needed: POINT_BYTES,
            len: bytes.len(),
        });
    }
    let count = limits.check_count((whole / POINT_BYTES) as u64, POINT_BYTES as u64, whole)?;
    let mut b = CloudBuilder::new([0, 1, 2], Vec::new(), count, limits.max_points);
    let mut c = ByteCursor::new(bytes, 0);
    for _ in 0..count {
        let v = [0; 3].map(|_| c.scalar(ScalarKind::F32, Endian::Little));
        let [x, y, z] = v;
        b.push(&[x?, y?, z?])?;
    }
    Ok(b.finish())
}

/// Writes `cloud`'s positions as `f32le` triplets (attributes are not written).
pub fn write_raw<W: Write>(cloud: &PointCloud, w: &mut W) -> Result<(), IoError> {
    check_writable(cloud)?;
    write_binary_rows(cloud, &[ScalarKind::F32; 3], Endian::Little, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_rejects_partial_points_and_non_finite() {
        let lim = ReadLimits::default();
        let c = PointCloud::from_points(vec![[1.0, -2.0, 3.0], [f32::MAX, f32::MIN_POSITIVE, 0.0]]);
        let mut buf = Vec::new();
        write_raw(&c, &mut buf).unwrap();
        assert_eq!(buf.len(), 24);
        assert_eq!(&buf[..4], &1.0f32.to_le_bytes());
        assert_eq!(read_raw(&buf, &lim).unwrap(), c);
        assert!(read_raw(&[], &lim).unwrap().is_empty());
        assert!(matches!(
            read_raw(&buf[..23], &lim),
            Err(IoError::Truncated { offset: 12, .. })
        ));
        buf[16..20].copy_from_slice(&f32::NAN.to_le_bytes());
        assert!(matches!(
            read_raw(&buf, &lim),
            Err(IoError::NonFinite { index: 1 })
        ));
        let one = ReadLimits {
            max_points: 1,
            ..lim
        };
        assert!(matches!(
            read_raw(&[0; 24], &one),
            Err(IoError::TooManyPoints { declared: 2, .. })
        ));
    }
}
