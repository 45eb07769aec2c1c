//! PF-Net's generator (`_netG` of model_PFNet.py) and ARaNet, one module type for both.
//!
//! ARaNet is PF-Net's generator plus three switches in [`GeneratorConfig`]: channel attention
//! in every scale's encoder (`attention_reduction`), batch norm in the decoder trunk
//! (`decoder_bn`) and residual refinement of the 64 + 128 decoder points before the fine branch
//! (`refinement_channels`). With all three off the module *is* `_netG`, with its parameter
//! names (`latentfeature.Convlayers1.0.conv1.weight`, `fc1_1.weight`, `conv2_1.bias`, …).
//!
//! The model takes the three input scales as tensors (PF-Net feeds the full cloud and two
//! farthest-point subsamples of it); building the pyramid is the caller's job, with the FPS of
//! `crate::cloud`.

#![allow(non_snake_case)] // `Convlayers1..3` keep PF-Net's parameter names.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv2d, ConvTranspose1d, ConvTranspose1dConfig};
use burn::nn::{BatchNorm, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::ModelError;
use super::layers::{
    ChannelAttention, batch_norm, bn_relu, conv_bn_relu, conv1d_pointwise, conv1x1, conv2d,
    global_max, linear, pointwise,
};

/// What the fine branch predicts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OutputMode {
    /// PF-Net's output: the 512 points of the missing region only.
    MissingRegion,
    /// The whole shape: 2048 points (16 per medium point).
    Complete,
}

impl OutputMode {
    /// Points the fine branch produces in this mode.
    pub fn fine_points(self) -> usize {
        match self {
            OutputMode::MissingRegion => 512,
            OutputMode::Complete => 2048,
        }
    }
}

/// Sizes and switches of a PF-Net / ARaNet generator.
#[derive(Config, Debug)]
pub struct GeneratorConfig {
    /// Points in each input scale, finest first (PF-Net: 2048, 1024, 512).
    pub point_scales: Vec<usize>,
    /// Output channels of the six per-scale point convolutions (PF-Net: 64 64 128 256 512 1024);
    /// the last four are pooled, so the latent has the sum of the last four channels.
    pub encoder_channels: Vec<usize>,
    /// Channel-attention reduction ratio r at the last four encoder maps; `None` = PF-Net.
    pub attention_reduction: Option<usize>,
    /// Widths of the FC trunk `fc1, fc2, fc3` (PF-Net: 1024 512 256).
    pub trunk_channels: Vec<usize>,
    /// Channels of the medium branch's reshaped feature (PF-Net: 128, i.e. `fc2_1` → 128×64).
    pub medium_channels: usize,
    /// Channels of the fine branch's `conv1_1`, `conv1_2` (PF-Net: 512 256).
    pub fine_channels: Vec<usize>,
    /// Batch norm after `fc1..fc3` and `conv1_1`, `conv1_2` (PF-Net's commented-out
    /// `bn1..bn3`, `bn1_`, `bn2_`).
    pub decoder_bn: bool,
    /// Hidden widths of the residual refinement (ARaNet: 64 128); `None` = no refinement.
    pub refinement_channels: Option<Vec<usize>>,
    /// Coarse points (64).
    pub coarse_points: usize,
    /// Medium points (128), a multiple of the coarse points.
    pub medium_points: usize,
    /// Fine points (512 missing region, 2048 complete), a multiple of the medium points.
    pub fine_points: usize,
}

impl GeneratorConfig {
    /// PF-Net's `_netG(3, 1, [2048, 1024, 512], crop)` for the given output mode.
    pub fn pfnet(mode: OutputMode) -> Self {
        Self {
            point_scales: vec![2048, 1024, 512],
            encoder_channels: vec![64, 64, 128, 256, 512, 1024],
            attention_reduction: None,
            trunk_channels: vec![1024, 512, 256],
            medium_channels: 128,
            fine_channels: vec![512, 256],
            decoder_bn: false,
            refinement_channels: None,
            coarse_points: 64,
            medium_points: 128,
            fine_points: mode.fine_points(),
        }
    }

    /// ARaNet at the paper's size (`aranet-full`): PF-Net + attention (r = 2) + decoder BN +
    /// refinement 3 → 64 → 128 → 3.
    pub fn aranet_full(mode: OutputMode) -> Self {
        Self {
            attention_reduction: Some(2),
            decoder_bn: true,
            refinement_channels: Some(vec![64, 128]),
            ..Self::pfnet(mode)
        }
    }

    /// ARaNet's topology at a width a CPU can train (`aranet-compact`): half the encoder and
    /// trunk channels, a quarter of the fine-branch channels.
    pub fn aranet_compact(mode: OutputMode) -> Self {
        Self {
            encoder_channels: vec![32, 32, 64, 128, 256, 512],
            trunk_channels: vec![512, 256, 128],
            medium_channels: 64,
            fine_channels: vec![128, 64],
            refinement_channels: Some(vec![32, 64]),
            ..Self::aranet_full(mode)
        }
    }

    /// Length of the fused latent vector (1920 for PF-Net).
    pub fn latent_dim(&self) -> usize {
        self.encoder_channels.iter().skip(2).sum()
    }

    /// Checks that the sizes fit together.
    pub fn validate(&self) -> Result<(), ModelError> {
        let bad = |msg: String| Err(ModelError::Config(msg));
        if self.point_scales.len() != 3 || self.point_scales.contains(&0) {
            return bad(format!(
                "point_scales must be three positive sizes, got {:?}",
                self.point_scales
            ));
        }
        if self.encoder_channels.len() != 6 || self.encoder_channels.contains(&0) {
            return bad("encoder_channels must be six positive widths".into());
        }
        if self.trunk_channels.len() != 3 || self.fine_channels.len() != 2 {
            return bad("trunk_channels needs three widths, fine_channels two".into());
        }
        if let Some(r) = self.attention_reduction
            && (r == 0 || self.encoder_channels[2..].iter().any(|&c| c < r))
        {
            return bad(format!(
                "attention reduction {r} must be ≥ 1 and ≤ every attended width"
            ));
        }
        if self
            .refinement_channels
            .as_ref()
            .is_some_and(|c| c.len() != 2)
        {
            return bad("refinement_channels needs two widths".into());
        }
        if self.coarse_points == 0
            || !self.medium_points.is_multiple_of(self.coarse_points)
            || self.medium_points == 0
            || !self.fine_points.is_multiple_of(self.medium_points)
            || self.fine_points == 0
        {
            return bad(format!(
                "points must nest: coarse {} | medium {} | fine {}",
                self.coarse_points, self.medium_points, self.fine_points
            ));
        }
        Ok(())
    }

    /// Builds the generator (parameters are initialised lazily, on first use).
    pub fn init(&self, device: &Device) -> Result<Generator, ModelError> {
        self.validate()?;
        let latent = self.latent_dim();
        let [t1, t2, t3] = [
            self.trunk_channels[0],
            self.trunk_channels[1],
            self.trunk_channels[2],
        ];
        let [f1, f2] = [self.fine_channels[0], self.fine_channels[1]];
        let bn = |c: usize| self.decoder_bn.then(|| batch_norm(c, device));
        Ok(Generator {
            latentfeature: Latentfeature::new(self, device),
            fc1: linear(latent, t1, device),
            fc2: linear(t1, t2, device),
            fc3: linear(t2, t3, device),
            fc1_1: linear(t1, f1 * self.medium_points, device),
            fc2_1: linear(t2, self.medium_channels * self.coarse_points, device),
            fc3_1: linear(t3, self.coarse_points * 3, device),
            conv1_1: conv1x1(f1, f1, device),
            conv1_2: conv1x1(f1, f2, device),
            conv1_3: conv1x1(f2, 3 * self.fine_points / self.medium_points, device),
            conv2_1: conv1x1(
                self.medium_channels,
                3 * self.medium_points / self.coarse_points,
                device,
            ),
            bn1: bn(t1),
            bn2: bn(t2),
            bn3: bn(t3),
            bn1_: bn(f1),
            bn2_: bn(f2),
            refine: self
                .refinement_channels
                .as_ref()
                .map(|c| Refinement::new(c[0], c[1], device)),
        })
    }
}

/// One scale's point encoder (`Convlayer`): Conv2d(1, C₁, (1, 3)) then five 1×1 convolutions,
/// each with BN and ReLU; the last four maps are max-pooled and concatenated (widest first).
/// ARaNet's channel attention (`ca3..ca6`) reweights the last four maps before they are pooled
/// and passed on.
#[derive(Module, Debug)]
pub struct Convlayer {
    /// Point embedding over (x, y, z): kernel (1, 3).
    pub conv1: Conv2d,
    /// 1×1 convolution.
    pub conv2: Conv2d,
    /// 1×1 convolution to the first pooled map (128 channels in PF-Net).
    pub conv3: Conv2d,
    /// 1×1 convolution (256).
    pub conv4: Conv2d,
    /// 1×1 convolution (512).
    pub conv5: Conv2d,
    /// 1×1 convolution (1024).
    pub conv6: Conv2d,
    /// BN after `conv1`.
    pub bn1: BatchNorm,
    /// BN after `conv2`.
    pub bn2: BatchNorm,
    /// BN after `conv3`.
    pub bn3: BatchNorm,
    /// BN after `conv4`.
    pub bn4: BatchNorm,
    /// BN after `conv5`.
    pub bn5: BatchNorm,
    /// BN after `conv6`.
    pub bn6: BatchNorm,
    /// Channel attention on the `conv3` map (ARaNet only).
    pub ca3: Option<ChannelAttention>,
    /// Channel attention on the `conv4` map.
    pub ca4: Option<ChannelAttention>,
    /// Channel attention on the `conv5` map.
    pub ca5: Option<ChannelAttention>,
    /// Channel attention on the `conv6` map.
    pub ca6: Option<ChannelAttention>,
}

impl Convlayer {
    fn new(config: &GeneratorConfig, device: &Device) -> Self {
        let c = &config.encoder_channels;
        let ca = |i: usize| {
            config
                .attention_reduction
                .map(|r| ChannelAttention::new(c[i], r, device))
        };
        Self {
            conv1: conv2d(1, c[0], [1, 3], device),
            conv2: conv2d(c[0], c[1], [1, 1], device),
            conv3: conv2d(c[1], c[2], [1, 1], device),
            conv4: conv2d(c[2], c[3], [1, 1], device),
            conv5: conv2d(c[3], c[4], [1, 1], device),
            conv6: conv2d(c[4], c[5], [1, 1], device),
            bn1: batch_norm(c[0], device),
            bn2: batch_norm(c[1], device),
            bn3: batch_norm(c[2], device),
            bn4: batch_norm(c[3], device),
            bn5: batch_norm(c[4], device),
            bn6: batch_norm(c[5], device),
            ca3: ca(2),
            ca4: ca(3),
            ca5: ca(4),
            ca6: ca(5),
        }
    }

    /// `(B, N, 3)` points → `(B, C₆ + C₅ + C₄ + C₃)` pooled features.
    pub fn forward(&self, points: Tensor<3>) -> Tensor<2> {
        let attend = |ca: &Option<ChannelAttention>, x: Tensor<3>| match ca {
            Some(ca) => ca.forward(x),
            None => x,
        };
        // The (1, 3) embedding reads each point's x, y, z as three channels.
        let x = conv_bn_relu(&self.conv1, &self.bn1, points.swap_dims(1, 2));
        let x = conv_bn_relu(&self.conv2, &self.bn2, x);
        let x3 = attend(&self.ca3, conv_bn_relu(&self.conv3, &self.bn3, x));
        let x4 = attend(&self.ca4, conv_bn_relu(&self.conv4, &self.bn4, x3.clone()));
        let x5 = attend(&self.ca5, conv_bn_relu(&self.conv5, &self.bn5, x4.clone()));
        let x6 = attend(&self.ca6, conv_bn_relu(&self.conv6, &self.bn6, x5.clone()));
        Tensor::cat(
            vec![
                global_max(x6),
                global_max(x5),
                global_max(x4),
                global_max(x3),
            ],
            1,
        )
    }
}

/// The multi-scale encoder (`Latentfeature`): one [`Convlayer`] per scale, the three pooled
/// vectors stacked `(B, 3, L)` and fused by a 1×1 Conv1d(3, 1) + BN + ReLU into `(B, L)`.
#[derive(Module, Debug)]
pub struct Latentfeature {
    /// Encoder of the finest scale (a one-element list, as PF-Net's `nn.ModuleList`).
    pub Convlayers1: Vec<Convlayer>,
    /// Encoder of the middle scale.
    pub Convlayers2: Vec<Convlayer>,
    /// Encoder of the coarsest scale.
    pub Convlayers3: Vec<Convlayer>,
    /// Scale fusion, 1×1 over the three stacked scales.
    pub conv1: Conv1d,
    /// BN of the fused latent.
    pub bn1: BatchNorm,
}

impl Latentfeature {
    fn new(config: &GeneratorConfig, device: &Device) -> Self {
        Self {
            Convlayers1: vec![Convlayer::new(config, device)],
            Convlayers2: vec![Convlayer::new(config, device)],
            Convlayers3: vec![Convlayer::new(config, device)],
            conv1: conv1x1(3, 1, device),
            bn1: batch_norm(1, device),
        }
    }

    /// Three `(B, Nᵢ, 3)` scales → `(B, L)` latent.
    pub fn forward(&self, scales: [Tensor<3>; 3]) -> Tensor<2> {
        let [s1, s2, s3] = scales;
        let pooled = [
            (&self.Convlayers1, s1),
            (&self.Convlayers2, s2),
            (&self.Convlayers3, s3),
        ]
        .into_iter()
        .flat_map(|(layers, x)| layers.iter().map(move |l| l.forward(x.clone())))
        .collect();
        self.fuse(pooled)
    }

    /// The scales' pooled features, each `(B, L)`, finest first → the fused `(B, L)` latent.
    pub fn fuse(&self, pooled: Vec<Tensor<2>>) -> Tensor<2> {
        let stacked: Tensor<3> = Tensor::cat(
            pooled
                .into_iter()
                .map(|f| f.unsqueeze_dim::<3>(1))
                .collect(),
            1,
        );
        let fused = relu(self.bn1.forward(conv1d_pointwise(&self.conv1, stacked)));
        fused.flatten(1, 2)
    }
}

/// ARaNet's residual refinement of the decoder points: transposed conv 3 → H₁, 1×1 H₁ → H₂,
/// 1×1 H₂ → 3, BN + ReLU after the first two; the output is an offset ΔP added to P.
#[derive(Module, Debug)]
pub struct Refinement {
    /// Lifts coordinates to H₁ features (kernel 1).
    pub deconv: ConvTranspose1d,
    /// BN after `deconv`.
    pub bn1: BatchNorm,
    /// 1×1 H₁ → H₂.
    pub conv1: Conv1d,
    /// BN after `conv1`.
    pub bn2: BatchNorm,
    /// 1×1 H₂ → 3: the offsets.
    pub conv2: Conv1d,
}

impl Refinement {
    fn new(h1: usize, h2: usize, device: &Device) -> Self {
        Self {
            deconv: ConvTranspose1dConfig::new([3, h1], 1).init(device),
            bn1: batch_norm(h1, device),
            conv1: conv1x1(h1, h2, device),
            bn2: batch_norm(h2, device),
            conv2: conv1x1(h2, 3, device),
        }
    }

    /// `(B, P, 3)` points → `(B, P, 3)` points + offsets.
    pub fn forward(&self, points: Tensor<3>) -> Tensor<3> {
        let x = points.clone().swap_dims(1, 2);
        // A kernel-1 transposed convolution is `Wᵀ x` with its `(C_in, C_out, 1)` weight.
        let [c_in, c_out, _] = self.deconv.weight.dims();
        let lift = self.deconv.weight.val().reshape([c_in, c_out]).transpose();
        let x = pointwise(lift, self.deconv.bias.as_ref().map(|b| b.val()), x);
        let x = relu(self.bn1.forward(x));
        let x = relu(self.bn2.forward(conv1d_pointwise(&self.conv1, x)));
        points + conv1d_pointwise(&self.conv2, x).swap_dims(1, 2)
    }
}

/// PF-Net's `_netG` (all switches off) or ARaNet; field names are `_netG`'s.
#[derive(Module, Debug)]
pub struct Generator {
    /// Multi-scale encoder.
    pub latentfeature: Latentfeature,
    /// Trunk L → T₁.
    pub fc1: Linear,
    /// Trunk T₁ → T₂.
    pub fc2: Linear,
    /// Trunk T₂ → T₃.
    pub fc3: Linear,
    /// Fine branch T₁ → F₁ × medium points.
    pub fc1_1: Linear,
    /// Medium branch T₂ → M × coarse points.
    pub fc2_1: Linear,
    /// Coarse head T₃ → coarse points × 3.
    pub fc3_1: Linear,
    /// Fine branch 1×1 F₁ → F₁.
    pub conv1_1: Conv1d,
    /// Fine branch 1×1 F₁ → F₂.
    pub conv1_2: Conv1d,
    /// Fine branch 1×1 F₂ → 3 × fine points per medium point.
    pub conv1_3: Conv1d,
    /// Medium branch 1×1 M → 3 × medium points per coarse point.
    pub conv2_1: Conv1d,
    /// Decoder BN after `fc1` (ARaNet).
    pub bn1: Option<BatchNorm>,
    /// Decoder BN after `fc2`.
    pub bn2: Option<BatchNorm>,
    /// Decoder BN after `fc3`.
    pub bn3: Option<BatchNorm>,
    /// Decoder BN after `conv1_1`.
    pub bn1_: Option<BatchNorm>,
    /// Decoder BN after `conv1_2`.
    pub bn2_: Option<BatchNorm>,
    /// Residual refinement of coarse + medium points (ARaNet).
    pub refine: Option<Refinement>,
}

/// The decoder levels of one forward pass, each `(B, points, 3)`.
#[derive(Debug, Clone)]
pub struct GeneratorOutput {
    /// The fused latent `(B, L)` the decoder read.
    pub latent: Tensor<2>,
    /// Coarse points (64).
    pub coarse: Tensor<3>,
    /// Medium points (128), before refinement.
    pub medium: Tensor<3>,
    /// Coarse + medium points after residual refinement (192; ARaNet only).
    pub refined: Option<Tensor<3>>,
    /// Fine points (512 missing region or 2048 complete).
    pub fine: Tensor<3>,
}

/// Centres `(B, P, 3)` plus conv offsets `(B, 3k, P)` → `(B, P·k, 3)`: k points around each
/// centre, PF-Net's `pc1_xyz_expand + pc2_xyz` step.
fn grow(centres: Tensor<3>, offsets: Tensor<3>) -> Tensor<3> {
    let [b, p, _] = centres.dims();
    let k = offsets.dims()[1] / 3;
    let grown = offsets.swap_dims(1, 2).reshape([b, p, k, 3]) + centres.unsqueeze_dim(2);
    grown.reshape([b, p * k, 3])
}

impl Generator {
    /// Forward pass on the three input scales (each `(B, Nᵢ, 3)`, finest first).
    pub fn forward(&self, scales: [Tensor<3>; 3]) -> GeneratorOutput {
        self.decode(self.latentfeature.forward(scales))
    }

    /// The decoder levels from the fused latent `(B, L)`.
    pub fn decode(&self, latent: Tensor<2>) -> GeneratorOutput {
        let x1 = bn_relu(self.bn1.as_ref(), self.fc1.forward(latent.clone()));
        let x2 = bn_relu(self.bn2.as_ref(), self.fc2.forward(x1.clone()));
        let x3 = bn_relu(self.bn3.as_ref(), self.fc3.forward(x2.clone()));
        let b = x3.dims()[0];

        let coarse_flat = self.fc3_1.forward(x3);
        let n_coarse = coarse_flat.dims()[1] / 3;
        let coarse = coarse_flat.reshape([b, n_coarse, 3]);

        let medium_feat = relu(self.fc2_1.forward(x2));
        let m_in = medium_feat.dims()[1] / n_coarse;
        let medium_offsets =
            conv1d_pointwise(&self.conv2_1, medium_feat.reshape([b, m_in, n_coarse]));
        let medium = grow(coarse.clone(), medium_offsets);
        let n_medium = medium.dims()[1];

        let fine_feat = relu(self.fc1_1.forward(x1));
        let f_in = fine_feat.dims()[1] / n_medium;
        let fine_feat = fine_feat.reshape([b, f_in, n_medium]);
        let fine_feat = bn_relu(
            self.bn1_.as_ref(),
            conv1d_pointwise(&self.conv1_1, fine_feat),
        );
        let fine_feat = bn_relu(
            self.bn2_.as_ref(),
            conv1d_pointwise(&self.conv1_2, fine_feat),
        );
        let fine_offsets = conv1d_pointwise(&self.conv1_3, fine_feat);

        let (refined, centres) = match &self.refine {
            Some(refine) => {
                let refined = refine.forward(Tensor::cat(vec![coarse.clone(), medium.clone()], 1));
                let centres = refined.clone().narrow(1, n_coarse, n_medium);
                (Some(refined), centres)
            }
            None => (None, medium.clone()),
        };
        GeneratorOutput {
            latent,
            coarse,
            medium,
            refined,
            fine: grow(centres, fine_offsets),
        }
    }
}
