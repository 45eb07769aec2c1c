//! PF-Net's local discriminator (`_netlocalD` of model_PFNet.py): scores how real a predicted
//! point set looks. Four point convolutions (BN + ReLU), the last three maps max-pooled and
//! concatenated (448), then FC 448 → 256 → 128 → 16 → 1 with BN + ReLU between.

use burn::config::Config;
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, Linear};
use burn::tensor::{Device, Tensor};

use super::ModelError;
use super::layers::{batch_norm, bn_relu, conv_bn_relu, conv2d, global_max, linear};

/// Widths of the local discriminator.
#[derive(Config, Debug)]
pub struct DiscriminatorConfig {
    /// Output channels of `conv1..conv4` (PF-Net: 64 64 128 256).
    #[config(default = "vec![64, 64, 128, 256]")]
    pub conv_channels: Vec<usize>,
    /// Widths of `fc1..fc3` (PF-Net: 256 128 16); `fc4` maps the last to one logit.
    #[config(default = "vec![256, 128, 16]")]
    pub fc_channels: Vec<usize>,
}

impl DiscriminatorConfig {
    /// Builds the discriminator (parameters are initialised lazily, on first use).
    pub fn init(&self, device: &Device) -> Result<LocalDiscriminator, ModelError> {
        let (c, f) = (&self.conv_channels, &self.fc_channels);
        if c.len() != 4 || f.len() != 3 || c.contains(&0) || f.contains(&0) {
            return Err(ModelError::Config(
                "the discriminator needs four positive conv widths and three FC widths".into(),
            ));
        }
        Ok(LocalDiscriminator {
            conv1: conv2d(1, c[0], [1, 3], device),
            conv2: conv2d(c[0], c[1], [1, 1], device),
            conv3: conv2d(c[1], c[2], [1, 1], device),
            conv4: conv2d(c[2], c[3], [1, 1], device),
            bn1: batch_norm(c[0], device),
            bn2: batch_norm(c[1], device),
            bn3: batch_norm(c[2], device),
            bn4: batch_norm(c[3], device),
            fc1: linear(c[1] + c[2] + c[3], f[0], device),
            fc2: linear(f[0], f[1], device),
            fc3: linear(f[1], f[2], device),
            fc4: linear(f[2], 1, device),
            bn_1: batch_norm(f[0], device),
            bn_2: batch_norm(f[1], device),
            bn_3: batch_norm(f[2], device),
        })
    }
}

/// `_netlocalD`, with its parameter names.
#[derive(Module, Debug)]
pub struct LocalDiscriminator {
    /// Point embedding over (x, y, z): kernel (1, 3).
    pub conv1: Conv2d,
    /// 1×1 convolution, pooled (64).
    pub conv2: Conv2d,
    /// 1×1 convolution, pooled (128).
    pub conv3: Conv2d,
    /// 1×1 convolution, pooled (256).
    pub conv4: Conv2d,
    /// BN after `conv1`.
    pub bn1: BatchNorm,
    /// BN after `conv2`.
    pub bn2: BatchNorm,
    /// BN after `conv3`.
    pub bn3: BatchNorm,
    /// BN after `conv4`.
    pub bn4: BatchNorm,
    /// FC 448 → 256.
    pub fc1: Linear,
    /// FC 256 → 128.
    pub fc2: Linear,
    /// FC 128 → 16.
    pub fc3: Linear,
    /// FC 16 → 1: the logit.
    pub fc4: Linear,
    /// BN after `fc1`.
    pub bn_1: BatchNorm,
    /// BN after `fc2`.
    pub bn_2: BatchNorm,
    /// BN after `fc3`.
    pub bn_3: BatchNorm,
}

impl LocalDiscriminator {
    /// `(B, N, 3)` points → `(B, 1)` logits (real > 0); apply a sigmoid for a probability.
    pub fn forward(&self, points: Tensor<3>) -> Tensor<2> {
        let x = conv_bn_relu(&self.conv1, &self.bn1, points.swap_dims(1, 2));
        let x64 = conv_bn_relu(&self.conv2, &self.bn2, x);
        let x128 = conv_bn_relu(&self.conv3, &self.bn3, x64.clone());
        let x256 = conv_bn_relu(&self.conv4, &self.bn4, x128.clone());
        let x = Tensor::cat(vec![global_max(x256), global_max(x128), global_max(x64)], 1);
        let x = bn_relu(Some(&self.bn_1), self.fc1.forward(x));
        let x = bn_relu(Some(&self.bn_2), self.fc2.forward(x));
        let x = bn_relu(Some(&self.bn_3), self.fc3.forward(x));
        self.fc4.forward(x)
    }
}
