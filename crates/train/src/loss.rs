//! Losses and schedules of the training protocols, as differentiable Burn ops.
//!
//! * [`chamfer`]: PF-Net's `PointLoss` — per cloud ½(mean_P min_G ‖p−g‖² + mean_G min_P ‖g−p‖²),
//!   averaged over the batch, from pairwise squared distances computed with one batched matmul
//!   (‖a‖² + ‖b‖² − 2a·b, clamped at 0) and a min over each dimension. The trainer multiplies
//!   it by [`LOSS_SCALE`] = 100 as PF-Net does.
//! * [`bce_with_logits`]: PyTorch's `BCEWithLogitsLoss` in its stable form.
//! * [`emd_matched`]: the optional EMD term, a documented approximation: the matching is the
//!   auction EMD of [`aranet_geometry::metrics::emd`] (squared cost) computed on the detached points,
//!   and the loss is the mean squared distance of the matched pairs, differentiable in the
//!   predicted points for that fixed matching.
//! * [`pcn_alpha`]: PCN's schedule (PF-Net's is [`crate::schedule::Schedule`]).

use burn::tensor::activation::relu;
use burn::tensor::{Int, Tensor, TensorData};

use super::TrainError;
use aranet_geometry::metrics::{EmdCost, emd};
use aranet_models::{GeneratorOutput, tensor_to_clouds};

/// PF-Net multiplies every Chamfer term by 100.
pub const LOSS_SCALE: f64 = 100.0;

/// Pairwise squared distances `(B, N, M)` between `(B, N, 3)` and `(B, M, 3)`.
pub fn pairwise_sq(a: Tensor<3>, b: Tensor<3>) -> Tensor<3> {
    let a2 = (a.clone() * a.clone()).sum_dim(2); // (B, N, 1)
    let b2 = (b.clone() * b.clone()).sum_dim(2).swap_dims(1, 2); // (B, 1, M)
    let ab = a.matmul(b.swap_dims(1, 2)); // (B, N, M)
    (a2 + b2 - ab * 2.0).clamp_min(0.0)
}

/// PF-Net's symmetric squared Chamfer distance, ½(d(P→G) + d(G→P)) averaged over the batch
/// (a one-element tensor, unscaled).
pub fn chamfer(pred: Tensor<3>, gt: Tensor<3>) -> Tensor<1> {
    let d = pairwise_sq(pred, gt);
    let p_to_g = d.clone().min_dim(2).mean();
    let g_to_p = d.min_dim(1).mean();
    (p_to_g + g_to_p) * 0.5
}

/// PF-Net's multi-level reconstruction loss of a generator and its unscaled terms.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// `100 · (CD(fine) + α₁ CD(coarse) + α₂ CD(medium))`.
    pub loss: Tensor<1>,
    /// Chamfer of the fine level against the missing region.
    pub fine: Tensor<1>,
    /// Chamfer of the coarse level against its FPS subsample.
    pub coarse: Tensor<1>,
    /// Chamfer of the medium level against its FPS subsample.
    pub medium: Tensor<1>,
}

/// The reconstruction loss of `out` against the fine, coarse and medium targets, with PF-Net's
/// level weights `(α₁, α₂)` ([`crate::schedule::Schedule::alphas`]).
pub fn reconstruction(
    out: &GeneratorOutput,
    [fine, coarse, medium]: [Tensor<3>; 3],
    (a1, a2): (f64, f64),
) -> Reconstruction {
    let fine = chamfer(out.fine.clone(), fine);
    let coarse = chamfer(out.coarse.clone(), coarse);
    let medium = chamfer(out.medium.clone(), medium);
    Reconstruction {
        loss: (fine.clone() + coarse.clone() * a1 + medium.clone() * a2) * LOSS_SCALE,
        fine,
        coarse,
        medium,
    }
}

/// Mean binary cross-entropy of `logits` against a constant label (1 real, 0 fake):
/// max(x, 0) − x·y + log(1 + e^(−|x|)).
pub fn bce_with_logits<const D: usize>(logits: Tensor<D>, label: f32) -> Tensor<1> {
    let labels = logits.zeros_like() + label;
    bce_terms(logits, labels).mean()
}

/// Mean binary cross-entropy of per-sample `logits` `(B, 1)` over the samples that have a
/// label (`true` = 1); `None` when none has.
pub fn masked_bce(logits: Tensor<2>, labels: &[Option<bool>]) -> Option<Tensor<1>> {
    let labelled = labels.iter().flatten().count();
    if labelled == 0 {
        return None;
    }
    let device = logits.device();
    let column = |f: fn(&Option<bool>) -> bool| {
        let values: Vec<f32> = labels.iter().map(|l| f32::from(u8::from(f(l)))).collect();
        Tensor::<2>::from_data(TensorData::new(values, [labels.len(), 1]), &device)
    };
    let (targets, mask) = (column(|l| *l == Some(true)), column(Option::is_some));
    Some((bce_terms(logits, targets) * mask).sum() * (1.0 / labelled as f64))
}

/// BCE of each logit against its label: max(x, 0) − x·y + log(1 + e^(−|x|)).
fn bce_terms<const D: usize>(logits: Tensor<D>, labels: Tensor<D>) -> Tensor<D> {
    let softplus = logits.clone().abs().neg().exp().log1p();
    relu(logits.clone()) - logits * labels + softplus
}

/// Mean squared distance between `pred` and `gt` (equal sizes) under the auction-EMD matching
/// of the detached points (one-element tensor, unscaled).
pub fn emd_matched(pred: Tensor<3>, gt: Tensor<3>) -> Result<Tensor<1>, TrainError> {
    let [b, n, _] = pred.dims();
    let device = pred.device();
    let p = tensor_to_clouds(pred.clone().detach().inner())?;
    let g = tensor_to_clouds(gt.clone().detach().inner())?;
    let mut index: Vec<i64> = Vec::with_capacity(b * n * 3);
    for (p, g) in p.iter().zip(&g) {
        let m = emd(p, g, EmdCost::SquaredEuclidean)?;
        index.extend(m.assignment.iter().flat_map(|&j| [j as i64; 3]));
    }
    let index = Tensor::<3, Int>::from_data(TensorData::new(index, [b, n, 3]), &device);
    let matched = gt.gather(1, index);
    let diff = pred - matched;
    Ok((diff.clone() * diff).sum_dim(2).mean())
}

/// PCN's weight of the fine term at global `step`: 0.01, then 0.1 from 10k, 0.5 from 20k and
/// 1.0 from 50k steps (pcn's train.py boundaries).
pub fn pcn_alpha(step: u64) -> f64 {
    match step {
        0..10_000 => 0.01,
        10_000..20_000 => 0.1,
        20_000..50_000 => 0.5,
        _ => 1.0,
    }
}

/// Reads a one-element tensor.
pub fn scalar(t: Tensor<1>) -> Result<f64, TrainError> {
    let v = t
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| TrainError::Data(format!("loss tensor: {e:?}")))?;
    v.first()
        .map(|&x| f64::from(x))
        .ok_or_else(|| TrainError::Data("empty loss tensor".into()))
}

/// Exact squared Chamfer of two point lists, for checking [`chamfer`].
#[cfg(test)]
fn chamfer_reference(
    p: &[aranet_geometry::cloud::Point],
    g: &[aranet_geometry::cloud::Point],
) -> f64 {
    let d = |a: &aranet_geometry::cloud::Point, b: &aranet_geometry::cloud::Point| {
        f64::from(aranet_geometry::cloud::dist_sq(a, b))
    };
    let one = |x: &[aranet_geometry::cloud::Point], y: &[aranet_geometry::cloud::Point]| {
        x.iter()
            .map(|a| y.iter().map(|b| d(a, b)).fold(f64::INFINITY, f64::min))
            .sum::<f64>()
            / x.len() as f64
    };
    0.5 * (one(p, g) + one(g, p))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::stack;
    use aranet_geometry::cloud::Point;
    use burn::tensor::Device;

    fn cloud(n: usize, seed: u32) -> Vec<Point> {
        (0..n)
            .map(|i| {
                let t = (i as f32 + seed as f32 * 0.37) * 0.7;
                [t.sin(), (t * 1.3).cos(), (t * 0.1).sin() * 0.5]
            })
            .collect()
    }

    #[test]
    fn chamfer_matches_the_exhaustive_definition_and_has_gradients() {
        let device = Device::flex().autodiff();
        let (p, g) = (cloud(37, 1), cloud(23, 2));
        let pt = stack(&[&p], &device).require_grad();
        let gt = stack(&[&g], &device);
        let loss = chamfer(pt.clone(), gt);
        let value = scalar(loss.clone()).unwrap();
        let want = chamfer_reference(&p, &g);
        assert!(
            (value - want).abs() < 1e-5 * want.max(1e-3),
            "{value} vs {want}"
        );
        let grads = loss.backward();
        let grad = pt.grad(&grads).expect("gradient");
        assert!(grad.abs().sum().into_scalar::<f32>() > 0.0);
    }

    #[test]
    fn bce_and_emd_terms() {
        let device = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 2.0], [2, 1]), &device);
        let real = scalar(bce_with_logits(x.clone(), 1.0)).unwrap();
        let want = (2f64.ln() + (1.0 + (-2f64).exp()).ln()) / 2.0;
        assert!((real - want).abs() < 1e-6);
        let p = cloud(16, 3);
        let shifted: Vec<Point> = p.iter().rev().map(|q| [q[0] + 0.1, q[1], q[2]]).collect();
        let e = emd_matched(stack(&[&p], &device), stack(&[&shifted], &device)).unwrap();
        assert!((scalar(e).unwrap() - 0.01).abs() < 1e-4);
    }

    #[test]
    fn the_masked_bce_averages_the_labelled_samples_only() {
        let device = Device::flex();
        let x = Tensor::<2>::from_data(TensorData::new(vec![0.0f32, 2.0, -1.0], [3, 1]), &device);
        // Sample 0 labelled holed, sample 1 unlabelled, sample 2 complete.
        let bce = masked_bce(x.clone(), &[Some(true), None, Some(false)]).unwrap();
        let softplus = |z: f64| (1.0 + z.exp()).ln();
        let want = (softplus(-0.0) + softplus(-1.0)) / 2.0;
        assert!((scalar(bce).unwrap() - want).abs() < 1e-6);
        assert!(masked_bce(x, &[None, None, None]).is_none());
    }

    #[test]
    fn pcn_schedule_follows_its_boundaries() {
        assert_eq!(pcn_alpha(9_999), 0.01);
        assert_eq!(pcn_alpha(50_000), 1.0);
    }
}
