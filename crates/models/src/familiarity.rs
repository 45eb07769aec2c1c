//! Familiarity: how much a scan's latent looks like the latents of the scans a model was fitted
//! on. The score is the distance from the scan's unit-length latent to its k-th nearest
//! neighbour among reference latents (deep nearest neighbours, as out-of-distribution
//! detection does it); the familiarity is the share of held-out in-distribution scans that lie
//! at least as far, so it is uniform in [0, 1] on scans like the fitted ones and near 0 on scans
//! unlike any of them (docs/decisions.md, D-train-24). Fitted on val scans (`aranet
//! fit-familiarity`); stored beside the weights as one binary file.

use std::path::Path;

use super::ModelError;

/// The file's first bytes.
const MAGIC: &[u8; 8] = b"ARFAMIL1";

/// Reference latents and the held-out scores that turn a distance into a familiarity.
#[derive(Debug, Clone, PartialEq)]
pub struct Familiarity {
    /// Latent channels.
    dim: usize,
    /// Unit-length reference latents, row after row.
    reference: Vec<f32>,
    /// Which neighbour's distance is the score (1: the nearest).
    k: usize,
    /// Scores of held-out scans, ascending.
    held_out: Vec<f32>,
}

impl Familiarity {
    /// Fits on `reference` latents (the neighbours) and `held_out` latents of other scans from
    /// the same distribution (their scores calibrate the familiarity); `k` ≥ 1, at most the
    /// reference's size.
    pub fn fit(
        reference: &[Vec<f32>],
        held_out: &[Vec<f32>],
        k: usize,
    ) -> Result<Self, ModelError> {
        let dim = reference.first().map_or(0, Vec::len);
        if dim == 0 || k == 0 || k > reference.len() || held_out.is_empty() {
            return Err(ModelError::Config(format!(
                "familiarity needs k in 1..={} reference latents and held-out latents, got k {k}, {} held out, {dim} channels",
                reference.len(),
                held_out.len()
            )));
        }
        let mut rows = Vec::with_capacity(reference.len() * dim);
        for latent in reference {
            rows.extend(unit(latent, dim)?);
        }
        let mut fitted = Self {
            dim,
            reference: rows,
            k,
            held_out: Vec::new(),
        };
        let mut scores = held_out
            .iter()
            .map(|l| fitted.score(l))
            .collect::<Result<Vec<f32>, _>>()?;
        scores.sort_by(f32::total_cmp);
        fitted.held_out = scores;
        Ok(fitted)
    }

    /// Latent channels it reads.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Distance of the unit-length `latent` to its k-th nearest reference latent (0 to 2).
    pub fn score(&self, latent: &[f32]) -> Result<f32, ModelError> {
        let query = unit(latent, self.dim)?;
        let mut distances: Vec<f32> = self
            .reference
            .chunks_exact(self.dim)
            .map(|row| {
                let cos: f32 = row.iter().zip(&query).map(|(a, b)| a * b).sum();
                (2.0 - 2.0 * cos).max(0.0).sqrt()
            })
            .collect();
        let (_, kth, _) = distances.select_nth_unstable_by(self.k - 1, f32::total_cmp);
        Ok(*kth)
    }

    /// The share of held-out scans whose score is at least this latent's: near 1 for a scan
    /// like the fitted ones, near 0 for one unlike them.
    pub fn familiarity(&self, latent: &[f32]) -> Result<f32, ModelError> {
        let score = self.score(latent)?;
        let closer = self.held_out.partition_point(|&s| s < score);
        Ok((self.held_out.len() - closer) as f32 / self.held_out.len() as f32)
    }

    /// Reads a familiarity file.
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        read_file(path, Self::from_bytes)
    }

    /// Writes the familiarity file.
    pub fn write(&self, path: &Path) -> Result<(), ModelError> {
        write_file(path, &self.to_bytes())
    }

    /// The file's bytes: the magic, then `dim`, reference rows, `k` and held-out count as u32
    /// little-endian, then the reference and the held-out scores as f32 little-endian.
    fn to_bytes(&self) -> Vec<u8> {
        let rows = self.reference.len() / self.dim;
        let mut out = MAGIC.to_vec();
        for n in [self.dim, rows, self.k, self.held_out.len()] {
            out.extend((n as u32).to_le_bytes());
        }
        for v in self.reference.iter().chain(&self.held_out) {
            out.extend(v.to_le_bytes());
        }
        out
    }

    fn from_bytes(bytes: &[u8]) -> Result<Self, String> {
        let header = MAGIC.len() + 16;
        if bytes.len() < header || &bytes[..MAGIC.len()] != MAGIC {
            return Err("not a familiarity file".into());
        }
        let word = |i: usize| {
            let at = MAGIC.len() + 4 * i;
            u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]) as usize
        };
        let (dim, rows, k, held) = (word(0), word(1), word(2), word(3));
        let floats = dim
            .checked_mul(rows)
            .and_then(|n| n.checked_add(held))
            .filter(|&n| n.checked_mul(4) == Some(bytes.len() - header))
            .ok_or_else(|| {
                format!(
                    "{} bytes do not hold {rows} × {dim} + {held} floats",
                    bytes.len()
                )
            })?;
        if dim == 0 || k == 0 || k > rows || held == 0 {
            return Err(format!(
                "k {k} of {rows} rows of {dim} channels, {held} held out"
            ));
        }
        let values: Vec<f32> = bytes[header..]
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        debug_assert_eq!(values.len(), floats);
        if !values.iter().all(|v| v.is_finite()) {
            return Err("a value that is not finite".into());
        }
        let (reference, held_out) = values.split_at(dim * rows);
        if held_out.windows(2).any(|w| w[0] > w[1]) {
            return Err("held-out scores out of order".into());
        }
        Ok(Self {
            dim,
            reference: reference.to_vec(),
            k,
            held_out: held_out.to_vec(),
        })
    }
}

/// Reads the file at `path` and parses its bytes; either failure names the file.
pub(crate) fn read_file<T>(
    path: &Path,
    parse: impl FnOnce(&[u8]) -> Result<T, String>,
) -> Result<T, ModelError> {
    let fail = |message: String| ModelError::Weights {
        path: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| fail(e.to_string()))?;
    parse(&bytes).map_err(fail)
}

/// Writes `bytes` to `path`; the error names the file.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), ModelError> {
    std::fs::write(path, bytes).map_err(|e| ModelError::Weights {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// `latent` scaled to unit length, checked to have `dim` finite channels, not all zero.
pub(crate) fn unit(latent: &[f32], dim: usize) -> Result<Vec<f32>, ModelError> {
    if latent.len() != dim {
        return Err(ModelError::Config(format!(
            "the model's latent references read {dim} channels, got {}",
            latent.len()
        )));
    }
    let norm = latent.iter().map(|v| v * v).sum::<f32>().sqrt();
    if !(norm > 0.0 && norm.is_finite()) {
        return Err(ModelError::Config(
            "a latent of zero or non-finite length".into(),
        ));
    }
    Ok(latent.iter().map(|v| v / norm).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Latents around `centre` with a spread of `spread` (a splitmix64 sequence from `salt`).
    fn cloud(centre: &[f32], spread: f32, n: usize, salt: u64) -> Vec<Vec<f32>> {
        let mut state = salt;
        let mut next = move || {
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        (0..n)
            .map(|_| centre.iter().map(|&x| x + spread * next()).collect())
            .collect()
    }

    #[test]
    fn familiar_latents_score_high_strange_ones_low_and_the_file_round_trips() {
        let centre = [1.0, 2.0, 0.5, -1.0, 0.2, 0.3];
        let f = Familiarity::fit(
            &cloud(&centre, 0.4, 200, 1),
            &cloud(&centre, 0.4, 100, 2),
            5,
        )
        .unwrap();
        let like: Vec<f32> = cloud(&centre, 0.4, 50, 3)
            .iter()
            .map(|l| f.familiarity(l).unwrap())
            .collect();
        let mean = like.iter().sum::<f32>() / like.len() as f32;
        assert!((0.3..0.7).contains(&mean), "{mean}");
        let strange = [-1.0, 0.5, 2.0, 1.0, -0.3, 0.0];
        assert_eq!(f.familiarity(&strange).unwrap(), 0.0);
        // Length does not matter: the latent is compared by direction.
        let scaled: Vec<f32> = centre.iter().map(|x| 3.0 * x).collect();
        assert!(f.familiarity(&scaled).unwrap() > 0.9);
        assert!(f.familiarity(&[1.0; 5]).is_err());
        assert!(f.familiarity(&[0.0; 6]).is_err());

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("familiarity.bin");
        f.write(&path).unwrap();
        assert_eq!(Familiarity::read(&path).unwrap(), f);
        let bytes = std::fs::read(&path).unwrap();
        for bad in [
            &bytes[..bytes.len() - 4],
            &bytes[..10],
            b"ARFAMIL2".as_slice(),
        ] {
            std::fs::write(&path, bad).unwrap();
            assert!(Familiarity::read(&path).is_err());
        }
        let mut nan = bytes.clone();
        let at = nan.len() - 4;
        nan[at..].copy_from_slice(&f32::NAN.to_le_bytes());
        std::fs::write(&path, nan).unwrap();
        assert!(Familiarity::read(&path).is_err());
        assert!(
            Familiarity::fit(&cloud(&centre, 0.1, 3, 1), &cloud(&centre, 0.1, 3, 2), 4).is_err()
        );
    }
}
