//! The hole gate: a logistic head on the generator's fused latent that gives the probability
//! that a scan has a hole to complete. A missing-region model always predicts its 512 points;
//! on a complete scan they land inside the part, so the pipeline drops them when the gate's
//! probability is below the model's threshold (docs/decisions.md, D-train-15). Fitted after
//! training on generated scans (`aranet fit-gate`); stored beside the weights.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ModelError;

/// Logistic weights over the latent: `p = σ(bias + weights · latent)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleGate {
    /// What it was fitted on (free text, for the record).
    #[serde(default)]
    pub fitted_on: String,
    /// The intercept.
    pub bias: f32,
    /// One weight per latent channel.
    pub weights: Vec<f32>,
}

impl HoleGate {
    /// The probability that the scan with `latent` has a hole.
    pub fn probability(&self, latent: &[f32]) -> Result<f32, ModelError> {
        if latent.len() != self.weights.len() {
            return Err(ModelError::Config(format!(
                "the hole gate has {} weights, the latent {} channels",
                self.weights.len(),
                latent.len()
            )));
        }
        let z: f32 = self.bias
            + self
                .weights
                .iter()
                .zip(latent)
                .map(|(w, x)| w * x)
                .sum::<f32>();
        Ok(1.0 / (1.0 + (-z).exp()))
    }

    /// Reads a gate file (TOML).
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let fail = |message: String| ModelError::Weights {
            path: path.display().to_string(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
        let gate: Self = toml::from_str(&text).map_err(|e| fail(e.to_string()))?;
        if gate
            .weights
            .iter()
            .chain([&gate.bias])
            .any(|w| !w.is_finite())
        {
            return Err(fail("a weight that is not finite".into()));
        }
        Ok(gate)
    }

    /// Writes the gate file (TOML).
    pub fn write(&self, path: &Path) -> Result<(), ModelError> {
        let fail = |message: String| ModelError::Weights {
            path: path.display().to_string(),
            message,
        };
        let text = toml::to_string(self).map_err(|e| fail(e.to_string()))?;
        std::fs::write(path, text).map_err(|e| fail(e.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_probability_is_the_logistic_of_the_score_and_a_size_mismatch_is_an_error() {
        let gate = HoleGate {
            fitted_on: String::new(),
            bias: -1.0,
            weights: vec![2.0, -0.5],
        };
        let p = gate.probability(&[1.0, 2.0]).unwrap();
        assert!((p - 0.5).abs() < 1e-6, "{p}");
        let p = gate.probability(&[3.0, 0.0]).unwrap();
        assert!((p - 1.0 / (1.0 + (-5.0f32).exp())).abs() < 1e-6, "{p}");
        assert!(gate.probability(&[1.0]).is_err());

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("hole-gate.toml");
        gate.write(&path).unwrap();
        assert_eq!(HoleGate::read(&path).unwrap(), gate);
        std::fs::write(&path, "bias = nan\nweights = [1.0]\n").unwrap();
        assert!(HoleGate::read(&path).is_err());
    }
}
