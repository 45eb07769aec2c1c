//! Adam as one pass over each parameter on the host, for `aranet train`.
//!
//! Burn's `Adam` updates a parameter in about a dozen tensor ops (the moments, the bias
//! correction, the square root, the division, the step), each a pass over the whole tensor,
//! most on one thread: on the 5.4 M parameters of ARaNet-compact that was a fifth of a
//! training step (docs/training.md, "Step time"). [`FusedAdam`] computes the same update, in
//! the same order of f32 operations, in one parallel pass, reading and writing the tensors'
//! buffers in place when Burn hands them over unshared, with moments and gradients too small to
//! move a parameter flushed to zero ([`TINY_MOMENT`]). Its state is Burn's own
//! [`AdamState`], so checkpoints written by either load into the other.

use burn::optim::{AdamState, AdaptiveMomentumState, LearningRate, ModuleOptimizer, Optimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rayon::prelude::*;

/// Elements per parallel task: below this a tensor is updated on the calling thread.
const CHUNK: usize = 1 << 15;

/// Moments below this are treated as zero, and gradients below [`TINY_GRADIENT`]: the products
/// of the update then never leave f32's normal range. A subnormal operand or result costs x86
/// a microcode assist of about a hundred cycles; the first moments of parameters whose
/// gradient has died decay by β₁ per step into that range, and there a tenth of them made the
/// update 15× slower (session 11: 278 against 18 ms for 5.4 M parameters). What is dropped
/// moves no parameter: a moment of 1e-30 is a step of lr · 1e-25 against ε = 1e-5.
const TINY_MOMENT: f32 = 1e-30;

/// Gradients below this are treated as zero, so that `g²` stays above [`TINY_MOMENT`].
const TINY_GRADIENT: f32 = 1e-15;

/// `v`, or 0 where `|v| < tiny`.
fn flush(v: f32, tiny: f32) -> f32 {
    if v.abs() < tiny { 0.0 } else { v }
}

/// Adam (β₁, β₂, ε, optional L2 weight decay added to the gradient), as Burn's `Adam`
/// defines it, applied in one pass per parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedAdam {
    /// Decay of the first moment.
    pub beta_1: f32,
    /// Decay of the second moment.
    pub beta_2: f32,
    /// Added to the root of the second moment.
    pub epsilon: f32,
    /// L2 penalty added to the gradient (`g + penalty · p`); 0 for none.
    pub weight_decay: f32,
}

impl FusedAdam {
    /// A module optimiser that applies this update to every parameter.
    pub fn init(self) -> ModuleOptimizer {
        ModuleOptimizer::from(self)
    }
}

/// The per-step scalars of one update.
#[derive(Clone, Copy)]
struct Coefficients {
    beta_1: f32,
    one_minus_beta_1: f32,
    beta_2: f32,
    one_minus_beta_2: f32,
    weight_decay: f32,
    /// `√(1 − β₂ᵗ) / (1 − β₁ᵗ)`.
    combined: f32,
    /// `ε √(1 − β₂ᵗ)`.
    epsilon: f32,
    lr: f32,
}

impl Coefficients {
    fn new(adam: &FusedAdam, time: usize, lr: LearningRate) -> Self {
        let t = i32::try_from(time).unwrap_or(i32::MAX);
        let bias_correction2_sqrt = (1.0 - adam.beta_2.powi(t)).sqrt();
        Self {
            beta_1: adam.beta_1,
            one_minus_beta_1: 1.0 - adam.beta_1,
            beta_2: adam.beta_2,
            one_minus_beta_2: 1.0 - adam.beta_2,
            weight_decay: adam.weight_decay,
            combined: bias_correction2_sqrt / (1.0 - adam.beta_1.powi(t)),
            epsilon: adam.epsilon * bias_correction2_sqrt,
            lr: lr as f32,
        }
    }

    /// Updates one run of parameters and their moments from their gradients.
    fn apply(&self, p: &mut [f32], g: &[f32], m1: &mut [f32], m2: &mut [f32]) {
        for (((p, &g), m1), m2) in p.iter_mut().zip(g).zip(m1.iter_mut()).zip(m2.iter_mut()) {
            let g = if self.weight_decay != 0.0 {
                *p * self.weight_decay + g
            } else {
                g
            };
            let g = flush(g, TINY_GRADIENT);
            *m1 = flush(*m1, TINY_MOMENT) * self.beta_1 + g * self.one_minus_beta_1;
            *m2 = flush(*m2, TINY_MOMENT) * self.beta_2 + g * g * self.one_minus_beta_2;
            let step = *m1 * self.combined / (m2.sqrt() + self.epsilon);
            *p -= step * self.lr;
        }
    }
}

/// A tensor's values as an owned f32 buffer: no copy when Burn's buffer is unshared.
fn values<const D: usize>(tensor: Tensor<D>) -> Vec<f32> {
    tensor
        .into_data()
        .try_into_vec_as::<f32>()
        .expect("every parameter of the trained models is an f32 tensor")
}

impl Optimizer for FusedAdam {
    type State<const D: usize> = AdamState<D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<D>,
        grad: Tensor<D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<D>, Option<Self::State<D>>) {
        let device = tensor.device();
        let shape = tensor.shape();
        let (time, mut m1, mut m2) = match state {
            Some(s) => (
                s.momentum.time,
                values(s.momentum.moment_1),
                values(s.momentum.moment_2),
            ),
            None => (
                0,
                vec![0.0; shape.num_elements()],
                vec![0.0; shape.num_elements()],
            ),
        };
        let mut p = values(tensor);
        let g = values(grad);
        update(
            &Coefficients::new(self, time + 1, lr),
            &mut p,
            &g,
            &mut m1,
            &mut m2,
        );
        let back = |v: Vec<f32>| Tensor::<D>::from_data(TensorData::new(v, shape.clone()), &device);
        let momentum = AdaptiveMomentumState::new(time + 1, back(m1), back(m2));
        (back(p), Some(AdamState::new(momentum)))
    }

    fn to_device<const D: usize>(mut state: Self::State<D>, device: &Device) -> Self::State<D> {
        state.momentum = state.momentum.to_device(device);
        state
    }
}

/// One Adam update of `p` and its moments, in parallel runs of [`CHUNK`] elements.
fn update(c: &Coefficients, p: &mut [f32], g: &[f32], m1: &mut [f32], m2: &mut [f32]) {
    if p.len() <= CHUNK {
        c.apply(p, g, m1, m2);
        return;
    }
    p.par_chunks_mut(CHUNK)
        .zip(g.par_chunks(CHUNK))
        .zip(m1.par_chunks_mut(CHUNK))
        .zip(m2.par_chunks_mut(CHUNK))
        .for_each(|(((p, g), m1), m2)| c.apply(p, g, m1, m2));
}

#[cfg(test)]
mod tests {
    use burn::nn::{Linear, LinearConfig};
    use burn::optim::decay::WeightDecayConfig;
    use burn::optim::{AdamConfig, GradientsParams};

    use super::*;

    /// A linear layer wide enough for the parallel path (60,000 weights) and its input.
    fn layer() -> (Linear, Tensor<2>) {
        let device = Device::flex().autodiff();
        let model = LinearConfig::new(300, 200).init(&device);
        let x: Vec<f32> = (0..1200)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect();
        (
            model,
            Tensor::from_data(TensorData::new(x, [4, 300]), &device),
        )
    }

    /// `steps` optimiser steps on a fixed loss: the weights after each, the model, the optimiser.
    fn run(
        mut optimiser: ModuleOptimizer,
        mut model: Linear,
        input: &Tensor<2>,
        steps: usize,
    ) -> (Vec<Vec<f32>>, Linear, ModuleOptimizer) {
        let mut weights = Vec::new();
        for step in 0..steps {
            let loss = model
                .forward(input.clone())
                .powf_scalar(2.0)
                .mul_scalar(1.0 + step as f32)
                .mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            model = optimiser.step(1e-3, model, grads);
            weights.push(values(model.weight.val().inner()));
        }
        (weights, model, optimiser)
    }

    fn burn_adam(weight_decay: f32) -> ModuleOptimizer {
        AdamConfig::new()
            .with_epsilon(1e-5)
            .with_weight_decay((weight_decay > 0.0).then(|| WeightDecayConfig::new(weight_decay)))
            .init()
    }

    fn fused(weight_decay: f32) -> ModuleOptimizer {
        FusedAdam {
            beta_1: 0.9,
            beta_2: 0.999,
            epsilon: 1e-5,
            weight_decay,
        }
        .init()
    }

    fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_fused_update_is_burns_adam() {
        let (model, input) = layer();
        for weight_decay in [0.0, 0.5] {
            let (want, _, _) = run(burn_adam(weight_decay), model.clone(), &input, 5);
            let (got, _, _) = run(fused(weight_decay), model.clone(), &input, 5);
            for (step, (w, g)) in want.iter().zip(&got).enumerate() {
                let diff = max_abs_diff(w, g);
                assert!(diff <= 1e-7, "step {step}, decay {weight_decay}: {diff}");
            }
            // The weights moved: the comparison is not of two unchanged layers.
            assert!(max_abs_diff(&want[0], &want[4]) > 1e-3);
        }
        // The decay is applied: with and without it the weights differ.
        let (plain, _, _) = run(fused(0.0), model.clone(), &input, 2);
        let (decayed, _, _) = run(fused(0.5), model, &input, 2);
        assert!(max_abs_diff(&plain[1], &decayed[1]) > 1e-6);
    }

    #[test]
    fn moments_too_small_to_move_a_parameter_are_flushed_to_zero() {
        let adam = Coefficients::new(
            &FusedAdam {
                beta_1: 0.9,
                beta_2: 0.999,
                epsilon: 1e-5,
                weight_decay: 0.0,
            },
            100,
            1e-3,
        );
        let subnormal = f32::MIN_POSITIVE / 4.0;
        let (mut p, g) = (vec![0.5, 0.5, 0.5], vec![0.0, subnormal, 1e-3]);
        let (mut m1, mut m2) = (vec![subnormal, 1e-31, 1e-4], vec![subnormal, 1e-31, 1e-6]);
        adam.apply(&mut p, &g, &mut m1, &mut m2);
        // Nothing tiny survives, and nothing tiny moved its parameter.
        assert_eq!((m1[0], m1[1], m2[0], m2[1]), (0.0, 0.0, 0.0, 0.0));
        assert_eq!((p[0], p[1]), (0.5, 0.5));
        // An ordinary gradient still updates as Adam does.
        assert!((m1[2] - (1e-4 * 0.9 + 1e-3 * 0.1)).abs() < 1e-9);
        assert!(p[2] < 0.5);
        assert!(
            m1.iter()
                .chain(&m2)
                .chain(&p)
                .all(|v| *v == 0.0 || v.is_normal())
        );
    }

    #[test]
    fn a_state_saved_by_burns_adam_resumes_the_fused_one() {
        let (model, input) = layer();
        let (_, model, burn) = run(burn_adam(0.0), model, &input, 3);
        let (want, _, _) = run(
            burn_adam(0.0).load_record(burn.to_record()),
            model.clone(),
            &input,
            2,
        );
        let resumed = fused(0.0).load_record(burn.to_record());
        let (got, _, _) = run(resumed, model.clone(), &input, 2);
        assert!(max_abs_diff(&want[1], &got[1]) <= 1e-7);
        // The record mattered: a fresh optimiser from the same weights goes elsewhere.
        let (fresh, _, _) = run(fused(0.0), model, &input, 2);
        assert!(max_abs_diff(&want[1], &fresh[1]) > 1e-5);
    }
}
