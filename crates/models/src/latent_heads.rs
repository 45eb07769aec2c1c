//! Latent heads: two linear functions of a scan's unit-length fused latent, the latent's terms
//! of the calibration's latent map (`aranet_core::calibration::LatentMap`): one in ln Gt→Pre,
//! one in the failure score. Fitted on evaluation answers (`aranet calibrate --answers`) and
//! stored beside the weights as one binary file (docs/decisions.md, D-train-27).

use std::path::Path;

use aranet_core::LatentTerms;

use super::ModelError;
use super::familiarity::{read_file, unit, write_file};

/// The file's first bytes.
const MAGIC: &[u8; 8] = b"ARLHEAD1";

/// The weights of the two heads over the unit-length latent.
#[derive(Debug, Clone, PartialEq)]
pub struct LatentHeads {
    /// Weights of the Gt→Pre head, one per latent channel.
    gt_to_pre: Vec<f32>,
    /// Weights of the failure head.
    failure: Vec<f32>,
}

impl LatentHeads {
    /// Heads with these weights, one per latent channel each (the same count, not zero, all
    /// finite).
    pub fn new(gt_to_pre: Vec<f32>, failure: Vec<f32>) -> Result<Self, ModelError> {
        Self::checked(gt_to_pre, failure).map_err(ModelError::Config)
    }

    fn checked(gt_to_pre: Vec<f32>, failure: Vec<f32>) -> Result<Self, String> {
        if gt_to_pre.is_empty() || gt_to_pre.len() != failure.len() {
            return Err(format!(
                "latent heads need the same non-zero channel count, got {} and {}",
                gt_to_pre.len(),
                failure.len()
            ));
        }
        if !gt_to_pre.iter().chain(&failure).all(|v| v.is_finite()) {
            return Err("a latent head weight that is not finite".into());
        }
        Ok(Self { gt_to_pre, failure })
    }

    /// Latent channels they read.
    pub fn dim(&self) -> usize {
        self.gt_to_pre.len()
    }

    /// Both heads' values for `latent` (scaled to unit length first).
    pub fn terms(&self, latent: &[f32]) -> Result<LatentTerms, ModelError> {
        let u = unit(latent, self.dim())?;
        let dot = |w: &[f32]| w.iter().zip(&u).map(|(a, b)| a * b).sum::<f32>();
        Ok(LatentTerms {
            gt_to_pre: dot(&self.gt_to_pre),
            failure: dot(&self.failure),
        })
    }

    /// Reads a latent-heads file.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        read_file(path, Self::from_bytes)
    }

    /// Writes the latent-heads file.
    pub fn write(&self, path: &Path) -> Result<(), ModelError> {
        write_file(path, &self.to_bytes())
    }

    /// The file's bytes: the magic, the channel count as u32 little-endian, then the Gt→Pre
    /// head's and the failure head's weights as f32 little-endian.
    fn to_bytes(&self) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        out.extend((self.dim() as u32).to_le_bytes());
        for v in self.gt_to_pre.iter().chain(&self.failure) {
            out.extend(v.to_le_bytes());
        }
        out
    }

    fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let header = MAGIC.len() + 4;
        if bytes.len() < header || &bytes[..MAGIC.len()] != MAGIC {
            return Err("not a latent-heads file".into());
        }
        let dim = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
        if dim.checked_mul(8) != Some(bytes.len() - header) {
            return Err(format!(
                "{} bytes do not hold two heads of {dim} floats",
                bytes.len()
            ));
        }
        let values: Vec<f32> = bytes[header..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let (gt_to_pre, failure) = values.split_at(dim);
        Self::checked(gt_to_pre.to_vec(), failure.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heads_read_the_unit_latent_and_the_file_round_trips() {
        let heads = LatentHeads::new(vec![1.0, 0.0, 2.0], vec![0.0, -1.0, 0.5]).unwrap();
        // Length does not matter: (3, 0, 4) reads as (0.6, 0, 0.8).
        let t = heads.terms(&[3.0, 0.0, 4.0]).unwrap();
        assert!((t.gt_to_pre - 2.2).abs() < 1e-6, "{t:?}");
        assert!((t.failure - 0.4).abs() < 1e-6, "{t:?}");
        assert!(heads.terms(&[1.0, 2.0]).is_err());
        assert!(heads.terms(&[0.0; 3]).is_err());
        assert!(LatentHeads::new(vec![1.0], vec![1.0, 2.0]).is_err());
        assert!(LatentHeads::new(vec![f32::NAN], vec![1.0]).is_err());

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latent-heads.bin");
        heads.write(&path).unwrap();
        assert_eq!(LatentHeads::read(&path).unwrap(), heads);
        let bytes = std::fs::read(&path).unwrap();
        for bad in [
            &bytes[..bytes.len() - 4],
            &bytes[..6],
            b"ARFAMIL1".as_slice(),
        ] {
            std::fs::write(&path, bad).unwrap();
            assert!(LatentHeads::read(&path).is_err());
        }
        let mut inf = bytes.clone();
        let at = inf.len() - 4;
        inf[at..].copy_from_slice(&f32::INFINITY.to_le_bytes());
        std::fs::write(&path, inf).unwrap();
        assert!(LatentHeads::read(&path).is_err());
    }
}
