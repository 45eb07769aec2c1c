//! The [`Completer`] trait a model implements: a batch of normalised clouds in, the decoder
//! levels out. Implementations take `&self`, so one worker thread per core shares a single copy
//! of the weights. [`Predictions::into_items`] splits a batch's answer into one per request.

use aranet_geometry::cloud::Point;
use thiserror::Error;

/// One normalised input cloud as the scales a model reads, finest first.
///
/// PF-Net and ARaNet read three scales (the cloud and two farthest-point subsamples of it, e.g.
/// 2048/1024/512 points); PCN reads only the first. [`crate::pipeline::prepare`] builds it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MultiScaleCloud {
    /// Point sets, finest first.
    pub scales: Vec<Vec<Point>>,
}

/// What a model's latent heads read of one scan's latent: the latent's terms in the
/// calibration's two maps ([`crate::calibration::LatentMap`]), each a linear function of the
/// unit-length latent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LatentTerms {
    /// The latent's term in ln(Gt→Pre + ε).
    pub gt_to_pre: f32,
    /// The latent's term in the failure score (ln of the answer's missing-region Chamfer over
    /// the copied scan's).
    pub failure: f32,
}

/// One batch's predictions, one cloud per input, in the normalised frame of the input.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Predictions {
    /// The final output: the missing region (512) or the complete shape (2048; PCN 16,384).
    pub fine: Vec<Vec<Point>>,
    /// The coarsest decoder level (64; PCN 1024).
    pub coarse: Vec<Vec<Point>>,
    /// The medium level (128), where the architecture has one.
    pub medium: Option<Vec<Vec<Point>>>,
    /// Coarse + medium after residual refinement (192; ARaNet only).
    pub refined: Option<Vec<Vec<Point>>>,
    /// Discriminator probability that `fine` looks real, where a discriminator is attached.
    pub plausibility: Option<Vec<f32>>,
    /// Probability that each scan has a hole to complete, where the model carries a hole gate:
    /// the latent's part (the pipeline adds the gate's surface term, [`crate::pipeline::hole_probability`]).
    pub hole_probability: Option<Vec<f32>>,
    /// How familiar each scan's latent is to the model, in [0, 1], where the model carries a
    /// familiarity reference (the share of held-out in-distribution scans at least as far from
    /// the reference latents).
    pub familiarity: Option<Vec<f32>>,
    /// The latent heads' terms of each scan, where the model carries latent heads.
    pub latent_terms: Option<Vec<LatentTerms>>,
    /// Each scan's fused latent, where the model has one (what heads and references are
    /// fitted on).
    pub latents: Option<Vec<Vec<f32>>>,
}

/// One request's share of a batch's predictions, in the normalised frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ItemPrediction {
    /// The final decoder level (missing region or complete shape).
    pub fine: Vec<Point>,
    /// The coarsest decoder level.
    pub coarse: Vec<Point>,
    /// Discriminator score, where the model has a discriminator.
    pub plausibility: Option<f32>,
    /// Probability that the scan has a hole from the latent, where the model has a hole gate.
    pub hole_probability: Option<f32>,
    /// How familiar the scan's latent is, where the model carries a familiarity reference.
    pub familiarity: Option<f32>,
    /// The latent heads' terms, where the model carries latent heads.
    pub latent_terms: Option<LatentTerms>,
    /// The scan's fused latent, where the model has one.
    pub latent: Option<Vec<f32>>,
}

/// Why a batch could not be completed.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum InferenceError {
    /// An inference call with no clouds.
    #[error("the batch is empty")]
    EmptyBatch,
    /// A cloud with fewer scales than the model reads.
    #[error("cloud {item} has {got} scales, the model reads {expected}")]
    ScaleCount {
        /// Index of the cloud in the batch.
        item: usize,
        /// Scales the model reads.
        expected: usize,
        /// Scales present.
        got: usize,
    },
    /// A scale with the wrong number of points.
    #[error("cloud {item}, scale {scale}: {got} points, the model reads {expected}")]
    ScaleSize {
        /// Index of the cloud in the batch.
        item: usize,
        /// Index of the scale, finest first.
        scale: usize,
        /// Points the model reads at this scale.
        expected: usize,
        /// Points present.
        got: usize,
    },
    /// A coordinate that is NaN or infinite.
    #[error("cloud {item} has a non-finite coordinate")]
    NonFinite {
        /// Index of the cloud in the batch.
        item: usize,
    },
    /// The model answered for fewer clouds than it was given.
    #[error("the model answered {answered} of {asked} clouds")]
    Answered {
        /// Clouds in the batch.
        asked: usize,
        /// Clouds answered.
        answered: usize,
    },
    /// The model itself failed (a backend error).
    #[error("{0}")]
    Model(String),
}

/// A completion model ready for inference.
pub trait Completer: Send + Sync {
    /// Points expected in each input scale, finest first.
    fn input_scales(&self) -> &[usize];

    /// Completes a batch of normalised clouds.
    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, InferenceError>;
}

impl MultiScaleCloud {
    /// Checks that `batch` is non-empty and every cloud has as many scales as the model reads.
    pub fn check_batch(batch: &[MultiScaleCloud], scales: usize) -> Result<(), InferenceError> {
        if batch.is_empty() {
            return Err(InferenceError::EmptyBatch);
        }
        match batch.iter().position(|c| c.scales.len() < scales) {
            Some(item) => Err(InferenceError::ScaleCount {
                item,
                expected: scales,
                got: batch[item].scales.len(),
            }),
            None => Ok(()),
        }
    }
}

impl Predictions {
    /// Splits a batch's predictions into one per request; the error says the model answered
    /// for fewer clouds than it was given.
    pub fn into_items(self, n: usize) -> Result<Vec<ItemPrediction>, InferenceError> {
        if self.fine.len() != n || self.coarse.len() != n {
            return Err(InferenceError::Answered {
                asked: n,
                answered: self.fine.len().min(self.coarse.len()),
            });
        }
        let mut plausibility = self.plausibility.map(Vec::into_iter);
        let mut hole = self.hole_probability.map(Vec::into_iter);
        let mut familiarity = self.familiarity.map(Vec::into_iter);
        let mut terms = self.latent_terms.map(Vec::into_iter);
        let mut latents = self.latents.map(Vec::into_iter);
        Ok(self
            .fine
            .into_iter()
            .zip(self.coarse)
            .map(|(fine, coarse)| ItemPrediction {
                fine,
                coarse,
                plausibility: plausibility.as_mut().and_then(Iterator::next),
                hole_probability: hole.as_mut().and_then(Iterator::next),
                familiarity: familiarity.as_mut().and_then(Iterator::next),
                latent_terms: terms.as_mut().and_then(Iterator::next),
                latent: latents.as_mut().and_then(Iterator::next),
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_splits_into_items_and_a_short_answer_is_an_error() {
        let p = Predictions {
            fine: vec![vec![[1.0; 3]], vec![[2.0; 3]]],
            coarse: vec![vec![[0.1; 3]], vec![[0.2; 3]]],
            medium: None,
            refined: None,
            plausibility: Some(vec![0.25, 0.75]),
            hole_probability: Some(vec![0.9, 0.1]),
            familiarity: Some(vec![0.5, 0.0]),
            latent_terms: Some(vec![
                LatentTerms::default(),
                LatentTerms {
                    gt_to_pre: -1.0,
                    failure: 2.0,
                },
            ]),
            latents: None,
        };
        let items = p.clone().into_items(2).unwrap();
        assert_eq!(items[1].fine, vec![[2.0; 3]]);
        assert_eq!(items[1].plausibility, Some(0.75));
        assert_eq!(items[1].hole_probability, Some(0.1));
        assert_eq!(items[1].familiarity, Some(0.0));
        assert_eq!(items[1].latent_terms.map(|t| t.failure), Some(2.0));
        assert_eq!(items[1].latent, None);
        assert_eq!(
            p.into_items(3),
            Err(InferenceError::Answered {
                asked: 3,
                answered: 2
            })
        );
    }

    #[test]
    fn empty_batches_and_missing_scales_are_refused() {
        assert_eq!(
            MultiScaleCloud::check_batch(&[], 3),
            Err(InferenceError::EmptyBatch)
        );
        let one = MultiScaleCloud {
            scales: vec![vec![[0.0; 3]]],
        };
        assert!(matches!(
            MultiScaleCloud::check_batch(&[one], 3),
            Err(InferenceError::ScaleCount { got: 1, .. })
        ));
    }
}
