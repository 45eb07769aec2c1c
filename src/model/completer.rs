//! The [`Completer`] trait the service sees: a batch of normalised clouds in, the decoder
//! levels out. Implemented for the PF-Net/ARaNet generator (optionally with the local
//! discriminator for a plausibility score) and for PCN. Weights sit behind an [`Arc`] and
//! inference takes `&self`, so one worker thread per core shares a single copy.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};

use super::ModelError;
use super::discriminator::LocalDiscriminator;
use super::generator::{Generator, GeneratorConfig};
use super::pcn::Pcn;
use crate::cloud::Point;

/// One normalised input cloud as the scales a model reads, finest first.
///
/// PF-Net and ARaNet read three scales (the cloud and two farthest-point subsamples of it, e.g.
/// 2048/1024/512 points); PCN reads only the first. The caller builds the pyramid with the FPS
/// of [`crate::cloud`].
#[derive(Debug, Clone, PartialEq)]
pub struct MultiScaleCloud {
    /// Point sets, finest first.
    pub scales: Vec<Vec<Point>>,
}

/// One batch's predictions, one cloud per input, in the normalised frame of the input.
#[derive(Debug, Clone, PartialEq)]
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
}

/// A completion model ready for inference.
pub trait Completer: Send + Sync {
    /// Points expected in each input scale, finest first.
    fn input_scales(&self) -> &[usize];

    /// Completes a batch of normalised clouds.
    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, ModelError>;
}

/// Stacks scale `scale` of every cloud into a `(B, points, 3)` tensor, checking sizes.
fn scale_tensor(
    batch: &[MultiScaleCloud],
    scale: usize,
    points: usize,
    device: &Device,
) -> Result<Tensor<3>, ModelError> {
    let mut flat: Vec<f32> = Vec::with_capacity(batch.len() * points * 3);
    for (item, cloud) in batch.iter().enumerate() {
        let got = cloud.scales.get(scale).map_or(0, Vec::len);
        if got != points {
            return Err(ModelError::ScaleSize {
                item,
                scale,
                expected: points,
                got,
            });
        }
        let pts = &cloud.scales[scale];
        if pts.iter().flatten().any(|c| !c.is_finite()) {
            return Err(ModelError::NonFinite { item });
        }
        flat.extend(pts.iter().flatten());
    }
    Ok(Tensor::from_data(
        TensorData::new(flat, [batch.len(), points, 3]),
        device,
    ))
}

/// Checks the batch is non-empty and every cloud has as many scales as the model reads.
fn check_batch(batch: &[MultiScaleCloud], scales: usize) -> Result<(), ModelError> {
    if batch.is_empty() {
        return Err(ModelError::EmptyBatch);
    }
    match batch.iter().position(|c| c.scales.len() < scales) {
        Some(item) => Err(ModelError::ScaleCount {
            item,
            expected: scales,
            got: batch[item].scales.len(),
        }),
        None => Ok(()),
    }
}

/// `(B, P, 3)` tensor → one point list per batch item.
pub fn tensor_to_clouds(t: Tensor<3>) -> Result<Vec<Vec<Point>>, ModelError> {
    let [b, p, _] = t.dims();
    let values = t
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::TensorData(format!("{e:?}")))?;
    let points: Vec<Point> = values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(points
        .chunks(p.max(1))
        .take(b)
        .map(<[Point]>::to_vec)
        .collect())
}

/// PF-Net or ARaNet behind the [`Completer`] trait.
#[derive(Debug, Clone)]
pub struct GeneratorCompleter {
    generator: Arc<Generator>,
    discriminator: Option<Arc<LocalDiscriminator>>,
    point_scales: Vec<usize>,
    device: Device,
}

impl GeneratorCompleter {
    /// Wraps a generator built from `config` (switched to inference mode: BN uses running
    /// statistics), with an optional discriminator for plausibility scores.
    pub fn new(
        generator: Generator,
        config: &GeneratorConfig,
        discriminator: Option<LocalDiscriminator>,
        device: Device,
    ) -> Self {
        Self {
            generator: Arc::new(generator.valid()),
            discriminator: discriminator.map(|d| Arc::new(d.valid())),
            point_scales: config.point_scales.clone(),
            device,
        }
    }
}

impl Completer for GeneratorCompleter {
    fn input_scales(&self) -> &[usize] {
        &self.point_scales
    }

    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, ModelError> {
        check_batch(batch, 3)?;
        let s = &self.point_scales;
        let scales = [
            scale_tensor(batch, 0, s[0], &self.device)?,
            scale_tensor(batch, 1, s[1], &self.device)?,
            scale_tensor(batch, 2, s[2], &self.device)?,
        ];
        let out = self.generator.forward(scales);
        let plausibility = match &self.discriminator {
            Some(d) => Some(
                sigmoid(d.forward(out.fine.clone()))
                    .into_data()
                    .try_to_vec::<f32>()
                    .map_err(|e| ModelError::TensorData(format!("{e:?}")))?,
            ),
            None => None,
        };
        Ok(Predictions {
            fine: tensor_to_clouds(out.fine)?,
            coarse: tensor_to_clouds(out.coarse)?,
            medium: Some(tensor_to_clouds(out.medium)?),
            refined: out.refined.map(tensor_to_clouds).transpose()?,
            plausibility,
        })
    }
}

/// PCN behind the [`Completer`] trait.
#[derive(Debug, Clone)]
pub struct PcnCompleter {
    pcn: Arc<Pcn>,
    input_points: [usize; 1],
    device: Device,
}

impl PcnCompleter {
    /// Wraps a PCN that reads `input_points` points per cloud.
    pub fn new(pcn: Pcn, input_points: usize, device: Device) -> Self {
        Self {
            pcn: Arc::new(pcn.valid()),
            input_points: [input_points],
            device,
        }
    }
}

impl Completer for PcnCompleter {
    fn input_scales(&self) -> &[usize] {
        &self.input_points
    }

    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, ModelError> {
        check_batch(batch, 1)?;
        let input = scale_tensor(batch, 0, self.input_points[0], &self.device)?;
        let out = self.pcn.forward(input);
        Ok(Predictions {
            fine: tensor_to_clouds(out.fine)?,
            coarse: tensor_to_clouds(out.coarse)?,
            medium: None,
            refined: None,
            plausibility: None,
        })
    }
}
