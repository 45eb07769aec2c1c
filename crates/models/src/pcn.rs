//! PCN (Yuan et al. 2018, wentaoyuan/pcn `pcn_emd.py`): a two-stage PointNet encoder, an FC
//! decoder to coarse points and a folding decoder that grows a small 2-D grid around each coarse
//! point. As in the original there is no batch norm (6,861,059 parameters at full size).
//!
//! Parameter names follow the PyTorch ports' `nn.Sequential` layout (`first_conv`,
//! `second_conv`, `mlp`, `final_conv`); Burn numbers the layers of each list 0, 1, 2 where
//! PyTorch's `Sequential` counts the ReLUs too (0, 2, 4), which the state-dict importer remaps.

use burn::config::Config;
use burn::module::Module;
use burn::nn::Linear;
use burn::nn::conv::Conv1d;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use super::ModelError;
use super::layers::{conv1x1, linear};

/// Sizes of a PCN.
#[derive(Config, Debug)]
pub struct PcnConfig {
    /// Widths of the first PointNet (3 → 128 → 256).
    #[config(default = "vec![128, 256]")]
    pub first_channels: Vec<usize>,
    /// Widths of the second PointNet (2·256 → 512 → 1024); the last is the latent size.
    #[config(default = "vec![512, 1024]")]
    pub second_channels: Vec<usize>,
    /// Hidden widths of the coarse FC decoder (1024 1024).
    #[config(default = "vec![1024, 1024]")]
    pub mlp_channels: Vec<usize>,
    /// Hidden widths of the folding decoder (512 512).
    #[config(default = "vec![512, 512]")]
    pub folding_channels: Vec<usize>,
    /// Coarse points (1024).
    #[config(default = 1024)]
    pub num_coarse: usize,
    /// Folding grid side (4: 16 fine points per coarse point).
    #[config(default = 4)]
    pub grid_size: usize,
    /// Half-extent of the folding grid (0.05).
    #[config(default = 0.05)]
    pub grid_scale: f32,
}

/// Layers from `c_in` through `widths`, as 1×1 convolutions.
fn conv_stack(c_in: usize, widths: &[usize], device: &Device) -> Vec<Conv1d> {
    let ins = std::iter::once(c_in).chain(widths.iter().copied());
    ins.zip(widths)
        .map(|(i, &o)| conv1x1(i, o, device))
        .collect()
}

/// Applies layers with a ReLU between consecutive ones (none after the last).
fn run_stack<L>(layers: &[L], x: Tensor<3>, f: impl Fn(&L, Tensor<3>) -> Tensor<3>) -> Tensor<3> {
    layers.iter().enumerate().fold(x, |x, (i, layer)| {
        let y = f(layer, x);
        if i + 1 < layers.len() { relu(y) } else { y }
    })
}

impl PcnConfig {
    /// Builds the PCN (parameters are initialised lazily, on first use).
    pub fn init(&self, device: &Device) -> Result<Pcn, ModelError> {
        let ok = self.first_channels.len() == 2
            && !self.second_channels.is_empty()
            && !self.mlp_channels.is_empty()
            && !self.folding_channels.is_empty()
            && self.num_coarse > 0
            && self.grid_size > 0;
        if !ok {
            return Err(ModelError::Config(
                "PCN needs two first-stage widths, non-empty stages, and positive sizes".into(),
            ));
        }
        let latent = *self.second_channels.last().unwrap_or(&0);
        let mut mlp_widths = self.mlp_channels.clone();
        mlp_widths.push(self.num_coarse * 3);
        let mlp_ins = std::iter::once(latent).chain(mlp_widths.iter().copied());
        let mut folding = self.folding_channels.clone();
        folding.push(3);
        Ok(Pcn {
            first_conv: conv_stack(3, &self.first_channels, device),
            second_conv: conv_stack(2 * self.first_channels[1], &self.second_channels, device),
            mlp: mlp_ins
                .zip(&mlp_widths)
                .map(|(i, &o)| linear(i, o, device))
                .collect(),
            final_conv: conv_stack(latent + 5, &folding, device),
            grid_size: self.grid_size,
            grid_scale: self.grid_scale,
        })
    }
}

/// PCN: encoder, coarse FC decoder, folding decoder.
#[derive(Module, Debug)]
pub struct Pcn {
    /// First PointNet: per-point 1×1 convolutions.
    pub first_conv: Vec<Conv1d>,
    /// Second PointNet, on per-point features ⊕ their global max.
    pub second_conv: Vec<Conv1d>,
    /// Coarse decoder: latent → coarse points × 3.
    pub mlp: Vec<Linear>,
    /// Folding decoder on grid (2) ⊕ coarse point (3) ⊕ latent.
    pub final_conv: Vec<Conv1d>,
    /// Folding grid side.
    pub grid_size: usize,
    /// Folding grid half-extent.
    pub grid_scale: f32,
}

/// PCN's two levels, `(B, points, 3)`.
#[derive(Debug, Clone)]
pub struct PcnOutput {
    /// Coarse points (1024).
    pub coarse: Tensor<3>,
    /// Folded fine points (coarse × grid², 16,384).
    pub fine: Tensor<3>,
}

impl Pcn {
    /// `(B, N, 3)` partial cloud → coarse and fine completions.
    pub fn forward(&self, points: Tensor<3>) -> PcnOutput {
        let device = points.device();
        let b = points.dims()[0];
        let conv = |l: &Conv1d, x: Tensor<3>| l.forward(x);
        let f = run_stack(&self.first_conv, points.swap_dims(1, 2), conv);
        let g = f.clone().max_dim(2).expand(f.dims());
        let f = run_stack(&self.second_conv, Tensor::cat(vec![f, g], 1), conv);
        let latent = f.max_dim(2); // (B, L, 1)
        let l = latent.dims()[1];

        let coarse = run_stack(&self.mlp, latent.clone().swap_dims(1, 2), |l, x| {
            l.forward(x)
        });
        let n_coarse = coarse.dims()[2] / 3;
        let coarse = coarse.reshape([b, n_coarse, 3]);

        let g2 = self.grid_size * self.grid_size;
        let n_fine = n_coarse * g2;
        let step = |i: usize| {
            let t = if self.grid_size > 1 {
                i as f32 / (self.grid_size - 1) as f32
            } else {
                0.5
            };
            -self.grid_scale + 2.0 * self.grid_scale * t
        };
        // Grid point r·s + c is (lin[c], lin[r]) (TensorFlow's meshgrid in `xy` order), and the
        // grid repeats for every coarse point.
        let grid: Vec<f32> = (0..2)
            .flat_map(|axis| {
                (0..g2).map(move |k| {
                    if axis == 0 {
                        k % self.grid_size
                    } else {
                        k / self.grid_size
                    }
                })
            })
            .map(step)
            .collect();
        let grid = Tensor::<2>::from_data(TensorData::new(grid, [2, g2]), &device)
            .repeat_dim(1, n_coarse)
            .unsqueeze_dim::<3>(0)
            .expand([b, 2, n_fine]);
        let centres = coarse
            .clone()
            .unsqueeze_dim::<4>(2)
            .expand([b, n_coarse, g2, 3])
            .reshape([b, n_fine, 3]);
        let feat = Tensor::cat(
            vec![
                grid,
                centres.clone().swap_dims(1, 2),
                latent.expand([b, l, n_fine]),
            ],
            1,
        );
        let offsets = run_stack(&self.final_conv, feat, conv);
        PcnOutput {
            coarse,
            fine: centres + offsets.swap_dims(1, 2),
        }
    }
}
