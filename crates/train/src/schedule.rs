//! When the learning rate and PF-Net's α weights change during a run, as fractions of the
//! run's total steps (D-train-9), so that a run planned for a different budget keeps the
//! shape of its schedule.

use serde::{Deserialize, Serialize};

use super::TrainError;

/// PF-Net's α pairs (weights of the coarse and medium terms), one per stage.
pub const PFNET_ALPHAS: [(f64, f64); 3] = [(0.01, 0.02), (0.05, 0.1), (0.1, 0.2)];

/// A run's learning-rate decay and α stages, placed by fraction of its total steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// Fractions of the total steps from which the learning rate is multiplied once more by
    /// `lr_gamma`, ascending in (0, 1].
    pub lr_decay_at: Vec<f64>,
    /// Factor of each learning-rate decay.
    pub lr_gamma: f64,
    /// Fractions of the total steps from which PF-Net's second and third α pairs apply.
    pub alpha_at: [f64; 2],
}

impl Default for Schedule {
    /// PF-Net's schedule over its 201 epochs: StepLR(40, 0.2) decays at epochs 40, 80, 120
    /// and 160, the α pair changes at epochs 30 and 80.
    fn default() -> Self {
        Self {
            lr_decay_at: [40.0, 80.0, 120.0, 160.0]
                .map(|e| e / PFNET_EPOCHS)
                .to_vec(),
            lr_gamma: 0.2,
            alpha_at: [30.0 / PFNET_EPOCHS, 80.0 / PFNET_EPOCHS],
        }
    }
}

/// Epochs of PF-Net's published schedule.
const PFNET_EPOCHS: f64 = 201.0;

impl Schedule {
    /// The learning rate of `step` (0-based) of a run of `total` steps starting at `base`.
    pub fn lr(&self, base: f64, step: u64, total: u64) -> f64 {
        let passed = self
            .lr_decay_at
            .iter()
            .filter(|&&f| reached(f, step, total))
            .count();
        base * self.lr_gamma.powi(passed as i32)
    }

    /// PF-Net's α pair at `step` of a run of `total` steps.
    pub fn alphas(&self, step: u64, total: u64) -> (f64, f64) {
        let stage = self
            .alpha_at
            .iter()
            .filter(|&&f| reached(f, step, total))
            .count();
        PFNET_ALPHAS[stage]
    }

    /// Refuses fractions outside (0, 1] or out of order and a factor outside (0, 1].
    pub fn check(&self) -> Result<(), TrainError> {
        let fractions = self.lr_decay_at.iter().chain(&self.alpha_at);
        if let Some(f) = fractions.clone().find(|f| !(**f > 0.0 && **f <= 1.0)) {
            return Err(TrainError::Config(format!(
                "schedule fraction {f} is not in (0, 1]"
            )));
        }
        let ascending = |v: &[f64]| v.windows(2).all(|w| w[0] <= w[1]);
        if !ascending(&self.lr_decay_at) || !ascending(&self.alpha_at) {
            return Err(TrainError::Config(
                "schedule fractions must be in ascending order".into(),
            ));
        }
        if !(self.lr_gamma > 0.0 && self.lr_gamma <= 1.0) {
            return Err(TrainError::Config(format!(
                "learning-rate factor {} is not in (0, 1]",
                self.lr_gamma
            )));
        }
        Ok(())
    }
}

/// Whether 0-based `step` lies at or past `fraction` of `total` steps.
fn reached(fraction: f64, step: u64, total: u64) -> bool {
    step as f64 >= (fraction * total as f64).round()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pfnet_default_matches_its_epochs() {
        // PF-Net: 201 epochs of 100 steps; StepLR(40, 0.2), α stages from epochs 30 and 80.
        let s = Schedule::default();
        let total = 20_100;
        assert_eq!(s.lr(1e-4, 3_999, total), 1e-4);
        assert!((s.lr(1e-4, 4_000, total) - 2e-5).abs() < 1e-12);
        assert!((s.lr(1e-4, 20_099, total) - 1e-4 * 0.2f64.powi(4)).abs() < 1e-15);
        assert_eq!(s.alphas(2_999, total), PFNET_ALPHAS[0]);
        assert_eq!(s.alphas(3_000, total), PFNET_ALPHAS[1]);
        assert_eq!(s.alphas(8_000, total), PFNET_ALPHAS[2]);
    }

    #[test]
    fn fractions_scale_with_the_total() {
        let s = Schedule {
            lr_decay_at: vec![0.5, 0.75],
            lr_gamma: 0.1,
            alpha_at: [0.25, 0.5],
        };
        for total in [40, 4_000] {
            assert_eq!(s.lr(1.0, total / 2 - 1, total), 1.0);
            assert!((s.lr(1.0, total / 2, total) - 0.1).abs() < 1e-12);
            assert!((s.lr(1.0, total * 3 / 4, total) - 0.01).abs() < 1e-12);
            assert_eq!(s.alphas(total / 4 - 1, total), PFNET_ALPHAS[0]);
            assert_eq!(s.alphas(total / 4, total), PFNET_ALPHAS[1]);
        }
    }

    #[test]
    fn check_refuses_bad_schedules() {
        assert!(Schedule::default().check().is_ok());
        let bad = [
            Schedule {
                lr_decay_at: vec![0.8, 0.4],
                ..Schedule::default()
            },
            Schedule {
                lr_decay_at: vec![1.5],
                ..Schedule::default()
            },
            Schedule {
                alpha_at: [0.0, 0.5],
                ..Schedule::default()
            },
            Schedule {
                lr_gamma: 0.0,
                ..Schedule::default()
            },
        ];
        for s in bad {
            assert!(s.check().is_err(), "{s:?}");
        }
    }
}
