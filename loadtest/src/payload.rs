//! Request bodies: a deterministic synthetic scan in either wire encoding of
//! `POST /v1/complete` (JSON `{"points": [[x,y,z],…]}` or raw f32le triplets), or a file sent
//! as is (a PLY/PCD/XYZ scan with its content type).

use crate::LoadError;
use bytes::Bytes;
use std::path::Path;

/// Wire encoding of a synthetic scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// `application/json` with a `points` array.
    Json,
    /// `application/octet-stream`, x y z as little-endian f32, point after point.
    F32le,
}

/// A request body and its content type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Payload {
    /// The bytes sent.
    pub body: Bytes,
    /// The `Content-Type` header.
    pub content_type: String,
}

impl Payload {
    /// `n` points on a half-cylinder shell (radius 1.5 m, length 2 m, in mm as a scanner
    /// reports them), spread by a golden-ratio sequence so the same `n` gives the same body.
    pub fn synthetic(n: usize, encoding: Encoding) -> Self {
        let golden = (5f64.sqrt() - 1.0) / 2.0;
        let points: Vec<[f32; 3]> = (0..n)
            .map(|k| {
                let angle = ((k as f64 * golden).fract()) * std::f64::consts::PI;
                let z = 2000.0 * (k as f64 + 0.5) / n as f64;
                [
                    (1500.0 * angle.cos()) as f32,
                    (1500.0 * angle.sin()) as f32,
                    z as f32,
                ]
            })
            .collect();
        match encoding {
            Encoding::Json => Self {
                body: serde_json::to_vec(&serde_json::json!({ "points": points }))
                    .expect("finite floats always serialise")
                    .into(),
                content_type: "application/json".into(),
            },
            Encoding::F32le => Self {
                body: points
                    .iter()
                    .flatten()
                    .flat_map(|c| c.to_le_bytes())
                    .collect::<Vec<u8>>()
                    .into(),
                content_type: "application/octet-stream".into(),
            },
        }
    }

    /// The contents of `path`, sent unchanged with `content_type`.
    pub fn from_file(path: &Path, content_type: &str) -> Result<Self, LoadError> {
        let body = std::fs::read(path).map_err(|source| LoadError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            body: body.into(),
            content_type: content_type.to_string(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_encodings_carry_the_same_points() {
        let json = Payload::synthetic(100, Encoding::Json);
        let raw = Payload::synthetic(100, Encoding::F32le);
        assert_eq!(json.content_type, "application/json");
        assert_eq!(raw.content_type, "application/octet-stream");
        assert_eq!(raw.body.len(), 100 * 12);
        let parsed: serde_json::Value = serde_json::from_slice(&json.body).unwrap();
        let points = parsed["points"].as_array().unwrap();
        assert_eq!(points.len(), 100);
        for (k, p) in points.iter().enumerate() {
            for (c, v) in p.as_array().unwrap().iter().enumerate() {
                let at = (k * 3 + c) * 4;
                let f = f32::from_le_bytes(raw.body[at..at + 4].try_into().unwrap());
                assert_eq!(v.as_f64().unwrap() as f32, f);
            }
        }
        assert_eq!(
            Payload::synthetic(100, Encoding::Json),
            json,
            "deterministic"
        );
    }

    #[test]
    fn points_lie_on_the_shell() {
        let raw = Payload::synthetic(500, Encoding::F32le);
        let f: Vec<f32> = raw
            .body
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        for p in f.chunks_exact(3) {
            let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
            assert!((r - 1500.0).abs() < 0.5, "radius {r}");
            assert!(p[1] >= -1e-3 && (0.0..=2000.0).contains(&p[2]), "{p:?}");
        }
    }
}
