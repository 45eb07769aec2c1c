//! aranet-core's [`Completer`] implemented for the PF-Net/ARaNet generator (optionally with the local
//! discriminator for a plausibility score) and for PCN. Weights sit behind an [`Arc`] and
//! inference takes `&self`, so one worker thread per core shares a single copy.

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor, TensorData};

use aranet_core::{Completer, InferenceError, MultiScaleCloud, Predictions};
use aranet_geometry::cloud::Point;

use super::ModelError;
use super::bf16::{Kernel, Precision};
use super::discriminator::LocalDiscriminator;
use super::familiarity::Familiarity;
use super::fused::{FusedDiscriminator, FusedGenerator, FusedPcn, LayerForm};
use super::generator::{Generator, GeneratorConfig, GeneratorOutput};
use super::hole_gate::HoleGate;
use super::latent_heads::LatentHeads;
use super::pcn::{Pcn, PcnOutput};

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
            return Err(InferenceError::ScaleSize {
                item,
                scale,
                expected: points,
                got,
            }
            .into());
        }
        let pts = &cloud.scales[scale];
        if pts.iter().flatten().any(|c| !c.is_finite()) {
            return Err(InferenceError::NonFinite { item }.into());
        }
        flat.extend(pts.iter().flatten());
    }
    Ok(Tensor::from_data(
        TensorData::new(flat, [batch.len(), points, 3]),
        device,
    ))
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

/// A generator in one of its [`LayerForm`]s.
#[derive(Debug, Clone)]
enum GeneratorNet {
    Module(Arc<Generator>),
    Fused(Arc<FusedGenerator>),
}

impl GeneratorNet {
    fn forward(&self, scales: [Tensor<3>; 3]) -> Result<GeneratorOutput, ModelError> {
        match self {
            GeneratorNet::Module(g) => Ok(g.forward(scales)),
            GeneratorNet::Fused(g) => g.forward(scales),
        }
    }
}

/// A discriminator in one of its [`LayerForm`]s.
#[derive(Debug, Clone)]
enum DiscriminatorNet {
    Module(Arc<LocalDiscriminator>),
    Fused(Arc<FusedDiscriminator>),
}

impl DiscriminatorNet {
    fn forward(&self, points: Tensor<3>) -> Result<Tensor<2>, ModelError> {
        match self {
            DiscriminatorNet::Module(d) => Ok(d.forward(points)),
            DiscriminatorNet::Fused(d) => d.forward(points),
        }
    }
}

/// One cloud's fused latent and fine prediction ([`GeneratorCompleter::encode_and_predict`]).
pub type Encoded = (Vec<f32>, Vec<Point>);

/// PF-Net or ARaNet behind the [`Completer`] trait.
#[derive(Debug, Clone)]
pub struct GeneratorCompleter {
    generator: GeneratorNet,
    discriminator: Option<DiscriminatorNet>,
    hole_gate: Option<Arc<HoleGate>>,
    familiarity: Option<Arc<Familiarity>>,
    latent_heads: Option<Arc<LatentHeads>>,
    point_scales: Vec<usize>,
    form: LayerForm,
    device: Device,
}

impl GeneratorCompleter {
    /// Wraps a generator built from `config` in inference form (BN uses running statistics,
    /// folded into the layers: [`LayerForm::Fused`]), with an optional discriminator for
    /// plausibility scores. Should folding fail (a parameter that is not f32), the module
    /// form is used.
    pub fn new(
        generator: Generator,
        config: &GeneratorConfig,
        discriminator: Option<LocalDiscriminator>,
        device: Device,
    ) -> Self {
        match Self::with_form(
            generator.clone(),
            config,
            discriminator.clone(),
            device.clone(),
            LayerForm::Fused,
        ) {
            Ok(c) => c,
            Err(_) => Self::module_form(generator, config, discriminator, device),
        }
    }

    /// As [`GeneratorCompleter::new`], in the given layer form.
    pub fn with_form(
        generator: Generator,
        config: &GeneratorConfig,
        discriminator: Option<LocalDiscriminator>,
        device: Device,
        form: LayerForm,
    ) -> Result<Self, ModelError> {
        if form == LayerForm::Module {
            return Ok(Self::module_form(generator, config, discriminator, device));
        }
        let generator = generator.valid();
        Ok(Self {
            generator: GeneratorNet::Fused(Arc::new(FusedGenerator::new(&generator)?)),
            discriminator: match discriminator {
                Some(d) => Some(DiscriminatorNet::Fused(Arc::new(FusedDiscriminator::new(
                    &d.valid(),
                )?))),
                None => None,
            },
            hole_gate: None,
            familiarity: None,
            latent_heads: None,
            point_scales: config.point_scales.clone(),
            form,
            device,
        })
    }

    fn module_form(
        generator: Generator,
        config: &GeneratorConfig,
        discriminator: Option<LocalDiscriminator>,
        device: Device,
    ) -> Self {
        Self {
            generator: GeneratorNet::Module(Arc::new(generator.valid())),
            discriminator: discriminator.map(|d| DiscriminatorNet::Module(Arc::new(d.valid()))),
            hole_gate: None,
            familiarity: None,
            latent_heads: None,
            point_scales: config.point_scales.clone(),
            form: LayerForm::Module,
            device,
        }
    }

    /// The layer form inference runs in.
    pub fn form(&self) -> LayerForm {
        self.form
    }

    /// The completer with its fused layers in `precision` on this CPU's kernel (f32 where it
    /// has no bf16, and in the module form).
    pub fn with_precision(mut self, precision: Precision) -> Self {
        if let GeneratorNet::Fused(g) = &self.generator {
            let g = (**g).clone().with_precision(precision, Kernel::detect());
            self.generator = GeneratorNet::Fused(Arc::new(g));
        }
        self
    }

    /// The precision the generator's layers run in.
    pub fn precision(&self) -> Precision {
        match &self.generator {
            GeneratorNet::Fused(g) => g.precision(),
            GeneratorNet::Module(_) => Precision::F32,
        }
    }

    /// The completer with `gate` scoring every scan's hole probability.
    pub fn with_hole_gate(mut self, gate: HoleGate) -> Self {
        self.hole_gate = Some(Arc::new(gate));
        self
    }

    /// The completer with `familiarity` scoring every scan's latent.
    pub fn with_familiarity(mut self, familiarity: Familiarity) -> Self {
        self.familiarity = Some(Arc::new(familiarity));
        self
    }

    /// The completer with `heads` reading every scan's latent (the latent terms of the
    /// calibration's latent map).
    pub fn with_latent_heads(mut self, heads: LatentHeads) -> Self {
        self.latent_heads = Some(Arc::new(heads));
        self
    }

    /// The fused latent (what the hole gate reads) and the fine prediction of every cloud of
    /// `batch`.
    pub fn encode_and_predict(
        &self,
        batch: &[MultiScaleCloud],
    ) -> Result<Vec<Encoded>, ModelError> {
        let out = self.generator.forward(self.stack(batch)?)?;
        Ok(latent_rows(out.latent)?
            .into_iter()
            .zip(tensor_to_clouds(out.fine)?)
            .collect())
    }

    fn stack(&self, batch: &[MultiScaleCloud]) -> Result<[Tensor<3>; 3], ModelError> {
        MultiScaleCloud::check_batch(batch, 3)?;
        let s = &self.point_scales;
        Ok([
            scale_tensor(batch, 0, s[0], &self.device)?,
            scale_tensor(batch, 1, s[1], &self.device)?,
            scale_tensor(batch, 2, s[2], &self.device)?,
        ])
    }

    /// The generator's forward on a batch already stacked as the three `(B, Nᵢ, 3)` scale
    /// tensors (benchmarks time this: no conversion to and from point lists).
    pub fn forward(&self, scales: [Tensor<3>; 3]) -> Result<GeneratorOutput, ModelError> {
        self.generator.forward(scales)
    }
}

impl Completer for GeneratorCompleter {
    fn input_scales(&self) -> &[usize] {
        &self.point_scales
    }

    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, InferenceError> {
        self.predict(batch).map_err(ModelError::into_inference)
    }
}

impl GeneratorCompleter {
    /// [`Completer::complete`] with the model's own error.
    pub fn predict(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, ModelError> {
        let out = self.generator.forward(self.stack(batch)?)?;
        let latents = latent_rows(out.latent.clone())?;
        let hole_probability = match &self.hole_gate {
            Some(gate) => Some(
                latents
                    .iter()
                    .map(|l| gate.probability(l))
                    .collect::<Result<Vec<f32>, _>>()?,
            ),
            None => None,
        };
        let familiarity = match &self.familiarity {
            Some(f) => Some(
                latents
                    .iter()
                    .map(|l| f.familiarity(l))
                    .collect::<Result<Vec<f32>, _>>()?,
            ),
            None => None,
        };
        let latent_terms = match &self.latent_heads {
            Some(h) => Some(
                latents
                    .iter()
                    .map(|l| h.terms(l))
                    .collect::<Result<Vec<_>, _>>()?,
            ),
            None => None,
        };
        let plausibility = match &self.discriminator {
            Some(d) => Some(
                sigmoid(d.forward(out.fine.clone())?)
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
            hole_probability,
            familiarity,
            latent_terms,
            latents: Some(latents),
        })
    }
}

/// `(B, L)` latent → one row per batch item.
fn latent_rows(latent: Tensor<2>) -> Result<Vec<Vec<f32>>, ModelError> {
    let [_, l] = latent.dims();
    let values = latent
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::TensorData(format!("{e:?}")))?;
    Ok(values.chunks(l.max(1)).map(<[f32]>::to_vec).collect())
}

/// PCN in one of its [`LayerForm`]s.
#[derive(Debug, Clone)]
enum PcnNet {
    Module(Arc<Pcn>),
    Fused(Arc<FusedPcn>),
}

/// PCN behind the [`Completer`] trait.
#[derive(Debug, Clone)]
pub struct PcnCompleter {
    pcn: PcnNet,
    input_points: [usize; 1],
    device: Device,
}

impl PcnCompleter {
    /// Wraps a PCN that reads `input_points` points per cloud, in the fused form (the
    /// module form should conversion fail).
    pub fn new(pcn: Pcn, input_points: usize, device: Device) -> Self {
        Self::with_form(pcn.clone(), input_points, device.clone(), LayerForm::Fused).unwrap_or(
            Self {
                pcn: PcnNet::Module(Arc::new(pcn.valid())),
                input_points: [input_points],
                device,
            },
        )
    }

    /// As [`PcnCompleter::new`], in the given layer form.
    pub fn with_form(
        pcn: Pcn,
        input_points: usize,
        device: Device,
        form: LayerForm,
    ) -> Result<Self, ModelError> {
        let pcn = pcn.valid();
        Ok(Self {
            pcn: match form {
                LayerForm::Module => PcnNet::Module(Arc::new(pcn)),
                LayerForm::Fused => PcnNet::Fused(Arc::new(FusedPcn::new(&pcn)?)),
            },
            input_points: [input_points],
            device,
        })
    }

    /// The layer form inference runs in.
    pub fn form(&self) -> LayerForm {
        match self.pcn {
            PcnNet::Module(_) => LayerForm::Module,
            PcnNet::Fused(_) => LayerForm::Fused,
        }
    }

    /// PCN's forward on a stacked `(B, N, 3)` batch (benchmarks time this).
    pub fn forward(&self, points: Tensor<3>) -> Result<PcnOutput, ModelError> {
        match &self.pcn {
            PcnNet::Module(p) => Ok(p.forward(points)),
            PcnNet::Fused(p) => p.forward(points),
        }
    }
}

impl Completer for PcnCompleter {
    fn input_scales(&self) -> &[usize] {
        &self.input_points
    }

    fn complete(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, InferenceError> {
        self.predict(batch).map_err(ModelError::into_inference)
    }
}

impl PcnCompleter {
    /// [`Completer::complete`] with the model's own error.
    pub fn predict(&self, batch: &[MultiScaleCloud]) -> Result<Predictions, ModelError> {
        MultiScaleCloud::check_batch(batch, 1)?;
        let input = scale_tensor(batch, 0, self.input_points[0], &self.device)?;
        let out = self.forward(input)?;
        Ok(Predictions {
            fine: tensor_to_clouds(out.fine)?,
            coarse: tensor_to_clouds(out.coarse)?,
            medium: None,
            refined: None,
            plausibility: None,
            ..Default::default()
        })
    }
}
