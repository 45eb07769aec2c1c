//! Building blocks shared by every architecture: layer constructors with PyTorch's default
//! initialisation, the fused conv → BN → ReLU stage, global max pooling over points, and the
//! CBAM-style channel attention ARaNet adds to PF-Net's encoder.

use burn::module::Module;
use burn::nn::conv::{Conv1d, Conv1dConfig, Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};

/// A 2-D convolution `c_in → c_out` with the given kernel (PF-Net's point convolutions).
pub(crate) fn conv2d(c_in: usize, c_out: usize, kernel: [usize; 2], device: &Device) -> Conv2d {
    Conv2dConfig::new([c_in, c_out], kernel).init(device)
}

/// A 1×1 1-D convolution `c_in → c_out` with bias.
pub(crate) fn conv1x1(c_in: usize, c_out: usize, device: &Device) -> Conv1d {
    Conv1dConfig::new(c_in, c_out, 1).init(device)
}

/// A fully connected layer `d_in → d_out` with bias.
pub(crate) fn linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    LinearConfig::new(d_in, d_out).init(device)
}

/// Batch normalisation over `c` channels (PyTorch defaults: ε = 1e-5, momentum 0.1).
pub(crate) fn batch_norm(c: usize, device: &Device) -> BatchNorm {
    BatchNormConfig::new(c).init(device)
}

/// `W · x + b` on a channel-first `(B, C_in, N)` map: a convolution whose kernel covers all of
/// its input at each point (a 1×1 `Conv1d`/`Conv2d`, or PF-Net's (1, 3) embedding read as three
/// channels), as one batched matrix product with the weight `(C_out, C_in·k)`.
///
/// The same function as the layer's own forward; its backward is two GEMMs, where Burn's
/// convolution backward builds the weight gradient as a convolution with the output gradient
/// as its kernel (im2col, then matrix–vector products): a third of a training step
/// (docs/training.md, "Step time").
pub(crate) fn pointwise(weight: Tensor<2>, bias: Option<Tensor<1>>, x: Tensor<3>) -> Tensor<3> {
    let [c_out, _] = weight.dims();
    let y = weight.unsqueeze::<3>().matmul(x);
    match bias {
        Some(b) => y + b.reshape([1, c_out, 1]),
        None => y,
    }
}

/// A `Conv2d` with a kernel as wide as its input rows, on `(B, C_in·k, N)` ([`pointwise`]).
pub(crate) fn conv2d_pointwise(conv: &Conv2d, x: Tensor<3>) -> Tensor<3> {
    let [c_out, c_in, kh, kw] = conv.weight.dims();
    let weight = conv.weight.val().reshape([c_out, c_in * kh * kw]);
    pointwise(weight, conv.bias.as_ref().map(|b| b.val()), x)
}

/// A 1×1 `Conv1d` on `(B, C_in, N)` ([`pointwise`]).
pub(crate) fn conv1d_pointwise(conv: &Conv1d, x: Tensor<3>) -> Tensor<3> {
    let [c_out, c_in, k] = conv.weight.dims();
    let weight = conv.weight.val().reshape([c_out, c_in * k]);
    pointwise(weight, conv.bias.as_ref().map(|b| b.val()), x)
}

/// `relu(bn(conv(x)))` on a channel-first `(B, C, N)` point feature map.
pub(crate) fn conv_bn_relu(conv: &Conv2d, bn: &BatchNorm, x: Tensor<3>) -> Tensor<3> {
    relu(bn.forward(conv2d_pointwise(conv, x)))
}

/// `relu(bn(x))`, or `relu(x)` when the layer has no batch norm.
pub(crate) fn bn_relu<const D: usize>(bn: Option<&BatchNorm>, x: Tensor<D>) -> Tensor<D> {
    relu(match bn {
        Some(bn) => bn.forward(x),
        None => x,
    })
}

/// Max over points of a `(B, C, N)` map: `(B, C)`.
pub(crate) fn global_max(x: Tensor<3>) -> Tensor<2> {
    x.max_dim(2).flatten(1, 2)
}

/// CBAM channel attention `x · σ(MLP(avgpool x) + MLP(maxpool x))`, MLP `C → C/r → C` with
/// biases shared by both pooled vectors.
#[derive(Module, Debug)]
pub struct ChannelAttention {
    /// Bottleneck layer `C → C/r`.
    pub fc1: Linear,
    /// Expansion layer `C/r → C`.
    pub fc2: Linear,
}

impl ChannelAttention {
    /// Attention for `channels` channels with reduction ratio `reduction` (C/r rounded down, ≥ 1).
    pub fn new(channels: usize, reduction: usize, device: &Device) -> Self {
        let hidden = (channels / reduction.max(1)).max(1);
        Self {
            fc1: linear(channels, hidden, device),
            fc2: linear(hidden, channels, device),
        }
    }

    /// Reweights the channels of a `(B, C, N)` map.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, c, _] = x.dims();
        let avg = x.clone().mean_dim(2).reshape([b, c]);
        let max = x.clone().max_dim(2).reshape([b, c]);
        let mlp = |v: Tensor<2>| self.fc2.forward(relu(self.fc1.forward(v)));
        let weights = sigmoid(mlp(avg) + mlp(max)).reshape([b, c, 1]);
        x * weights
    }
}
