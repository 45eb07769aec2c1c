//! What `aranet bench` and `benches/models.rs` time: an architecture with seeded weights in a
//! chosen backend and layer form, and a seeded batch already stacked as its input tensors, so
//! the timed call is the forward alone (plus reading the output back, as a caller must).

use burn::tensor::{Device, Tensor, TensorData};

use aranet_core::{Arch, Backend, Completer};

use super::{
    ArchModules, BackendDevice, GeneratorCompleter, LayerForm, ModelError, OutputMode,
    PcnCompleter, PcnConfig, Precision, init_seeded,
};

/// A completion network with seeded weights, ready to time.
#[derive(Debug, Clone)]
pub enum SeededModel {
    /// PF-Net or ARaNet.
    Generator(GeneratorCompleter),
    /// PCN.
    Pcn(PcnCompleter),
}

impl SeededModel {
    /// Builds `arch` (missing-region output; BN at its initial running statistics) on
    /// `backend` in `form`, weights drawn from `seed`.
    pub fn new(
        arch: Arch,
        backend: Backend,
        form: LayerForm,
        seed: u64,
    ) -> Result<Self, ModelError> {
        let device = backend.device();
        match arch {
            Arch::Pcn => {
                let pcn = init_seeded(&device, seed, |d| PcnConfig::new().init(d))?;
                Ok(Self::Pcn(PcnCompleter::with_form(pcn, 2048, device, form)?))
            }
            Arch::PfNetDiscriminator => Err(ModelError::Config(
                "the discriminator is not a completion model".into(),
            )),
            generator => {
                let config = generator
                    .generator_config(OutputMode::MissingRegion)
                    .ok_or_else(|| ModelError::Config(format!("{generator} has no generator")))?;
                let g = init_seeded(&device, seed, |d| config.init(d))?;
                Ok(Self::Generator(GeneratorCompleter::with_form(
                    g, &config, None, device, form,
                )?))
            }
        }
    }

    /// The model with a generator's fused layers in `precision` (PCN runs in f32).
    pub fn with_precision(self, precision: Precision) -> Self {
        match self {
            SeededModel::Generator(g) => SeededModel::Generator(g.with_precision(precision)),
            pcn => pcn,
        }
    }

    /// The precision the model's layers run in.
    pub fn precision(&self) -> Precision {
        match self {
            SeededModel::Generator(g) => g.precision(),
            SeededModel::Pcn(_) => Precision::F32,
        }
    }

    /// Points of each input scale, finest first.
    pub fn input_scales(&self) -> Vec<usize> {
        match self {
            SeededModel::Generator(g) => g.input_scales().to_vec(),
            SeededModel::Pcn(p) => p.input_scales().to_vec(),
        }
    }

    /// A seeded batch of `batch` clouds in the unit ball, as the model's input tensors on
    /// `device` (coarser scales are prefixes of a shuffled finest scale).
    pub fn inputs(&self, batch: usize, seed: u64, device: &Device) -> Vec<Tensor<3>> {
        let scales = self.input_scales();
        let finest = scales.first().copied().unwrap_or(0);
        let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
        let mut next = move || {
            // xorshift64*: cheap, deterministic, good enough for input clouds.
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut clouds = Vec::with_capacity(batch);
        for _ in 0..batch {
            let cloud: Vec<[f32; 3]> = (0..finest)
                .map(|_| {
                    let (u, v) = (next() * std::f32::consts::TAU, next() * 2.0 - 1.0);
                    let r = (1.0 - v * v).sqrt();
                    let s = 0.9 + 0.1 * next();
                    [s * r * u.cos(), s * r * u.sin() * 0.7, s * v * 0.45]
                })
                .collect();
            clouds.push(cloud);
        }
        scales
            .iter()
            .map(|&n| {
                let flat: Vec<f32> = clouds
                    .iter()
                    .flat_map(|c| c[..n].iter().flatten())
                    .copied()
                    .collect();
                Tensor::from_data(TensorData::new(flat, [batch, n, 3]), device)
            })
            .collect()
    }

    /// The forward on stacked inputs, its final level read back to the host; returns the
    /// number of values read.
    pub fn run(&self, inputs: &[Tensor<3>]) -> Result<usize, ModelError> {
        let fine = match self {
            SeededModel::Generator(g) => {
                let [a, b, c]: [Tensor<3>; 3] = inputs
                    .to_vec()
                    .try_into()
                    .map_err(|_| ModelError::Config("a generator reads three scales".into()))?;
                g.forward([a, b, c])?.fine
            }
            SeededModel::Pcn(p) => {
                let first = inputs
                    .first()
                    .cloned()
                    .ok_or(ModelError::Input(aranet_core::InferenceError::EmptyBatch))?;
                p.forward(first)?.fine
            }
        };
        let values = fine
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| ModelError::TensorData(format!("{e:?}")))?;
        Ok(values.len())
    }
}
