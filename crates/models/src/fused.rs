//! The inference form of the networks: every 1×1 convolution (and PF-Net's (1, 3) point
//! embedding) as one matrix product `W (C_out × C_in) · X (C_in × N)` per sample on
//! channel-first `(B, C, N)` maps (so that max- and mean-pooling over the points reduce the
//! contiguous axis), every fully connected layer as `x W` on `(B, C)` rows, every BatchNorm
//! folded into the layer before it, ReLU applied to the product. Both kinds of layer run in
//! host kernels on every backend ([`super::pointwise`], [`super::gemv`]); the encoders keep
//! their maps in per-thread buffers and pool them in the pass that adds the bias. Reshapes,
//! concatenations and the decoder's element-wise steps stay Burn tensor ops. Built at load time
//! from a trained module, whose parameter names and weight files stay as they are; the training
//! form is untouched.
//!
//! Besides the folding, three rewrites give the same function with less work:
//! - ARaNet's channel attention `x · w` (w > 0, one weight per sample and channel) is never
//!   applied to the map: the pooled maximum is `max(x) · w`, and the next layer reads
//!   `(x · w) W = x (diag(w) W)`, a per-sample weight matrix;
//! - PCN's second PointNet reads `[f, max f]`: the global half is one product per sample,
//!   broadcast over the points, instead of one per point;
//! - PCN's folding layer reads `[grid, centre, latent]` at each of the 16,384 fine points: the
//!   latent's product (1024 of the 1029 inputs) is computed once per sample.
//!
//! Measured per backend in BENCHMARKS.md (`aranet bench --form module|fused`) and chosen in
//! docs/models.md: the fused form is what the service runs on every backend.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use burn::nn::conv::{Conv1d, Conv2d, ConvTranspose1d};
use burn::nn::{BatchNorm, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use super::ModelError;
use super::bf16::{self, Kernel, PackedColumns, PackedRows, Precision};
use super::discriminator::LocalDiscriminator;
use super::gemv::dense_forward;
use super::generator::{Convlayer, Generator, GeneratorOutput};
use super::layers::ChannelAttention;
use super::pcn::{Pcn, PcnOutput};
use super::pointwise::{self, Epilogue, Layout};

/// How a network's layers are evaluated for inference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum LayerForm {
    /// As trained: Burn's `Conv2d`/`Conv1d` on `(B, C, N)` maps, then `BatchNorm`.
    Module,
    /// Point layers as matrix products on channel-first maps, BatchNorm folded in, fully
    /// connected layers in a host kernel (the default; see the module docs).
    #[default]
    Fused,
}

impl LayerForm {
    /// Both forms, default first.
    pub const ALL: [LayerForm; 2] = [LayerForm::Fused, LayerForm::Module];

    /// The name (`fused`, `module`).
    pub fn name(self) -> &'static str {
        match self {
            LayerForm::Module => "module",
            LayerForm::Fused => "fused",
        }
    }
}

impl fmt::Display for LayerForm {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LayerForm {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LayerForm::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| ModelError::Config(format!("unknown layer form `{s}` (fused, module)")))
    }
}

/// A tensor's values as f32.
fn values<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, ModelError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::TensorData(format!("{e:?}")))
}

/// `y = x W + b` on `(B, in)` rows, `W` `[in, out]`, with a folded BatchNorm; evaluated on the
/// host by [`super::gemv`] (a fully connected layer at inference batch sizes is memory-bound).
#[derive(Debug, Clone)]
pub(crate) struct Dense {
    /// `[in, out]`, row-major (empty once the layer runs in bf16).
    weight: Arc<[f32]>,
    /// `[out]`.
    bias: Arc<[f32]>,
    dims: [usize; 2],
    /// The weight in bf16, when the layer runs in bf16 ([`Dense::into_bf16`]).
    bf16: Option<Arc<PackedColumns>>,
    device: Device,
}

impl Dense {
    /// From a row-major `[d_in, d_out]` matrix and bias, folding `bn` (running statistics)
    /// into both: `γ (x W + b − μ) / √(σ² + ε) + β`, computed in f64.
    fn fold(
        mut w: Vec<f32>,
        bias: Option<Vec<f32>>,
        [d_in, d_out]: [usize; 2],
        bn: Option<&BatchNorm>,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let mut b = bias.unwrap_or_else(|| vec![0.0; d_out]);
        if let Some(bn) = bn {
            let gamma = values(bn.gamma.val())?;
            let beta = values(bn.beta.val())?;
            let mean = values(bn.running_mean.value())?;
            let var = values(bn.running_var.value())?;
            if gamma.len() != d_out {
                return Err(ModelError::Config(format!(
                    "batch norm over {} channels after a layer with {d_out}",
                    gamma.len()
                )));
            }
            for o in 0..d_out {
                let s = f64::from(gamma[o]) / (f64::from(var[o]) + bn.epsilon).sqrt();
                for row in w.chunks_exact_mut(d_out) {
                    row[o] = (f64::from(row[o]) * s) as f32;
                }
                b[o] = ((f64::from(b[o]) - f64::from(mean[o])) * s + f64::from(beta[o])) as f32;
            }
        }
        Ok(Self::from_values(w, b, [d_in, d_out], device))
    }

    fn from_values(w: Vec<f32>, b: Vec<f32>, dims: [usize; 2], device: &Device) -> Self {
        Self {
            weight: w.into(),
            bias: b.into(),
            dims,
            bf16: None,
            device: device.clone(),
        }
    }

    /// The layer running in bf16 (on a kernel that has it); its f32 weights are dropped (the
    /// fully connected layers hold most of a model's bytes: PF-Net's `fc1_1` is 256 MB).
    fn into_bf16(mut self) -> Self {
        self.bf16 = Some(Arc::new(PackedColumns::new(&self.weight, self.dims)));
        self.weight = Arc::from([]);
        self
    }

    /// `x W + b` on `rows` rows of `x`.
    fn apply(&self, x: &[f32], rows: usize) -> Vec<f32> {
        match &self.bf16 {
            Some(w) => bf16::dense(x, rows, w, &self.bias),
            None => dense_forward(x, rows, &self.weight, &self.bias, self.dims),
        }
    }

    /// A `Linear` (weights already `[in, out]`) and the BN after it.
    fn linear(l: &Linear, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        let w = l.weight.val();
        let (dims, device) = (w.dims(), w.device());
        let bias = l.bias.as_ref().map(|b| values(b.val())).transpose()?;
        Self::fold(values(w)?, bias, dims, bn, &device)
    }

    /// A convolution weight `[out, in·k]` (row-major, PyTorch's layout flattened) → `[in·k, out]`.
    fn conv_weight(
        w: Vec<f32>,
        d_out: usize,
        d_in: usize,
        bias: Option<Vec<f32>>,
        bn: Option<&BatchNorm>,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let mut t = vec![0.0; w.len()];
        for o in 0..d_out {
            for i in 0..d_in {
                t[i * d_out + o] = w[o * d_in + i];
            }
        }
        Self::fold(t, bias, [d_in, d_out], bn, device)
    }

    /// A `Conv2d` that reads a whole `(1, k)` row per output — a 1×1 convolution, or PF-Net's
    /// (1, 3) embedding of one-channel (x, y, z) — and the BN after it.
    fn conv2d(c: &Conv2d, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        let w = c.weight.val();
        let ([d_out, c_in, kh, kw], device) = (w.dims(), w.device());
        if kh != 1 || (kw != 1 && c_in != 1) {
            return Err(ModelError::Config(format!(
                "only 1×1 or one-channel (1, k) convolutions fold into a matmul, got {c_in} channels, kernel ({kh}, {kw})"
            )));
        }
        let bias = c.bias.as_ref().map(|b| values(b.val())).transpose()?;
        Self::conv_weight(values(w)?, d_out, c_in * kw, bias, bn, &device)
    }

    /// A 1×1 `Conv1d` and the BN after it.
    fn conv1d(c: &Conv1d, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        let w = c.weight.val();
        let ([d_out, d_in, k], device) = (w.dims(), w.device());
        if k != 1 {
            return Err(ModelError::Config(format!(
                "only 1×1 Conv1d folds into a matmul, got kernel {k}"
            )));
        }
        let bias = c.bias.as_ref().map(|b| values(b.val())).transpose()?;
        Self::conv_weight(values(w)?, d_out, d_in, bias, bn, &device)
    }

    /// A kernel-1 `ConvTranspose1d` (weight `[in, out, 1]`, already `[in, out]`) and its BN.
    fn conv_transpose1d(c: &ConvTranspose1d, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        let w = c.weight.val();
        let ([d_in, d_out, k], device) = (w.dims(), w.device());
        if k != 1 || c.groups != 1 {
            return Err(ModelError::Config(format!(
                "only kernel-1 ConvTranspose1d folds into a matmul, got kernel {k}"
            )));
        }
        let bias = c.bias.as_ref().map(|b| values(b.val())).transpose()?;
        Self::fold(values(w)?, bias, [d_in, d_out], bn, &device)
    }

    /// `x W + b` on `[rows, in]`.
    fn forward(&self, x: Tensor<2>) -> Result<Tensor<2>, ModelError> {
        let rows = x.dims()[0];
        let out = self.apply(&values(x)?, rows);
        Ok(Tensor::from_data(
            TensorData::new(out, [rows, self.dims[1]]),
            &self.device,
        ))
    }
}

/// A point-wise layer on channel-first maps: `y = W x + b` on `(B, C_in, N)`, `W` `[out, in]`
/// (PyTorch's own layout), with a folded BatchNorm; evaluated on the host by
/// [`super::pointwise`].
#[derive(Debug, Clone)]
pub(crate) struct PointConv {
    /// `[out, in]`, row-major.
    weight: Arc<[f32]>,
    /// `[out]`.
    bias: Arc<[f32]>,
    d_out: usize,
    d_in: usize,
    /// The weight in bf16, when the layer runs in bf16 ([`PointConv::into_bf16`]).
    bf16: Option<Arc<PackedRows>>,
}

impl PointConv {
    /// The same layer as a [`Dense`] (`[in, out]`), transposed.
    fn new(d: Dense) -> Self {
        let [d_in, d_out] = d.dims;
        let w = &d.weight;
        let mut t = vec![0.0; w.len()];
        for i in 0..d_in {
            for o in 0..d_out {
                t[o * d_in + i] = w[i * d_out + o];
            }
        }
        Self::from_values(t, d.bias.to_vec(), [d_out, d_in])
    }

    fn from_values(w: Vec<f32>, b: Vec<f32>, [d_out, d_in]: [usize; 2]) -> Self {
        Self {
            weight: w.into(),
            bias: b.into(),
            d_out,
            d_in,
            bf16: None,
        }
    }

    /// The layer running in bf16 (on a kernel that has it) on channel-first maps.
    fn into_bf16(mut self) -> Self {
        self.bf16 = Some(Arc::new(PackedRows::new(
            &self.weight,
            [self.d_out, self.d_in],
        )));
        self
    }

    fn conv2d(c: &Conv2d, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        Ok(Self::new(Dense::conv2d(c, bn)?))
    }

    fn conv1d(c: &Conv1d, bn: Option<&BatchNorm>) -> Result<Self, ModelError> {
        Ok(Self::new(Dense::conv1d(c, bn)?))
    }

    /// Splits the input channels at `at`: `W x = W[:, ..at] x[..at] + W[:, at..] x[at..]`;
    /// the bias goes with the first part.
    fn split_inputs(&self, at: usize) -> (PointConv, PointConv) {
        let (mut left, mut right) = (Vec::new(), Vec::new());
        for row in self.weight.chunks_exact(self.d_in) {
            left.extend_from_slice(&row[..at]);
            right.extend_from_slice(&row[at..]);
        }
        (
            Self::from_values(left, self.bias.to_vec(), [self.d_out, at]),
            Self::from_values(right, vec![0.0; self.d_out], [self.d_out, self.d_in - at]),
        )
    }

    /// One sample into a reusable buffer: `out` is resized to `d_out × n`, then filled by
    /// [`Self::sample_into`].
    fn sample(
        &self,
        x: &[f32],
        layout: Layout,
        n: usize,
        scale: Option<(&[f32], &mut Vec<f32>)>,
        out: &mut Vec<f32>,
        epilogue: Epilogue<'_>,
    ) {
        out.resize(self.d_out * n, 0.0);
        self.sample_into(x, layout, n, scale, out, epilogue);
    }

    /// One sample: `out` (`d_out × n`) `= epilogue(W' x + b)`, `W' = W diag(scale)` when a
    /// per-input-channel `scale` is given (built in `scaled`).
    fn sample_into(
        &self,
        x: &[f32],
        layout: Layout,
        n: usize,
        scale: Option<(&[f32], &mut Vec<f32>)>,
        out: &mut [f32],
        epilogue: Epilogue<'_>,
    ) {
        let dims = [self.d_out, self.d_in];
        let channel_first = layout == Layout::channel_first(n);
        match (&self.bf16, scale) {
            (Some(w), None) if channel_first => bf16::product(w, x, n, out),
            (Some(_), Some((s, _))) if channel_first => {
                bf16::product_scaled(&self.weight, dims, s, x, n, out)
            }
            (_, Some((s, scaled))) => {
                scaled.clear();
                for row in self.weight.chunks_exact(self.d_in) {
                    scaled.extend(row.iter().zip(s).map(|(w, s)| w * s));
                }
                pointwise::product(scaled, dims, x, layout, n, out);
            }
            (_, None) => pointwise::product(&self.weight, dims, x, layout, n, out),
        }
        pointwise::finish(out, &self.bias, n, epilogue);
    }

    /// `W x + b` on `(B, in, N)` → `(B, out, N)`.
    fn forward(&self, x: Tensor<3>) -> Result<Tensor<3>, ModelError> {
        self.map(x, false)
    }

    /// `ReLU(W x + b)` on `(B, in, N)` → `(B, out, N)`, the ReLU fused into the bias pass.
    fn forward_relu(&self, x: Tensor<3>) -> Result<Tensor<3>, ModelError> {
        self.map(x, true)
    }

    fn map(&self, x: Tensor<3>, relu: bool) -> Result<Tensor<3>, ModelError> {
        let ([b, d_in, n], device) = (x.dims(), x.device());
        if d_in != self.d_in {
            return Err(ModelError::Config(format!(
                "a point layer over {} channels got {d_in}",
                self.d_in
            )));
        }
        let x = values(x)?;
        let mut y = vec![0.0; b * self.d_out * n];
        // With no points there is no sample to read (and `y` stays empty).
        let samples = x.chunks_exact((d_in * n).max(1));
        for (sample, out) in samples.zip(y.chunks_exact_mut((self.d_out * n).max(1))) {
            let layout = Layout::channel_first(n);
            let epilogue = if relu {
                Epilogue::Relu
            } else {
                Epilogue::Linear
            };
            self.sample_into(sample, layout, n, None, out, epilogue);
        }
        Ok(Tensor::from_data(
            TensorData::new(y, [b, self.d_out, n]),
            &device,
        ))
    }
}

/// Channel attention's weights `σ(MLP(avg) + MLP(max))` from one sample's pooled vectors.
#[derive(Debug, Clone)]
struct Attention {
    fc1: Dense,
    fc2: Dense,
}

impl Attention {
    fn new(ca: &ChannelAttention) -> Result<Self, ModelError> {
        Ok(Self {
            fc1: Dense::linear(&ca.fc1, None)?,
            fc2: Dense::linear(&ca.fc2, None)?,
        })
    }

    /// The shared MLP runs on both vectors as two rows of one product.
    fn weights(&self, avg: &[f32], max: &[f32]) -> Vec<f32> {
        let rows: Vec<f32> = avg.iter().chain(max).copied().collect();
        let mut hidden = self.fc1.apply(&rows, 2);
        hidden.iter_mut().for_each(|v| *v = v.max(0.0));
        let out = self.fc2.apply(&hidden, 2);
        let (a, m) = out.split_at(out.len() / 2);
        a.iter()
            .zip(m)
            .map(|(a, m)| 1.0 / (1.0 + (-(a + m)).exp()))
            .collect()
    }
}

/// A worker thread's buffers for [`Encoder::forward`], kept between calls so that a forward
/// allocates (and page-faults) nothing once the thread has run one.
#[derive(Debug, Default)]
struct EncoderScratch {
    /// The layer's input and output maps, swapped after each layer.
    maps: [Vec<f32>; 2],
    /// `W diag(w)` of the layer after an attention block.
    scaled: Vec<f32>,
    max: Vec<f32>,
    sum: Vec<f32>,
}

thread_local! {
    static ENCODER_SCRATCH: std::cell::RefCell<EncoderScratch> =
        std::cell::RefCell::new(EncoderScratch::default());
}

/// One scale's encoder in the fused form.
#[derive(Debug, Clone)]
struct Encoder {
    convs: Vec<PointConv>,
    attention: Vec<Option<Attention>>,
}

impl Encoder {
    fn new(l: &Convlayer) -> Result<Self, ModelError> {
        let convs = [
            (&l.conv1, &l.bn1),
            (&l.conv2, &l.bn2),
            (&l.conv3, &l.bn3),
            (&l.conv4, &l.bn4),
            (&l.conv5, &l.bn5),
            (&l.conv6, &l.bn6),
        ]
        .into_iter()
        .map(|(c, bn)| PointConv::conv2d(c, Some(bn)))
        .collect::<Result<_, _>>()?;
        let attention = [&l.ca3, &l.ca4, &l.ca5, &l.ca6]
            .into_iter()
            .map(|ca| ca.as_ref().map(Attention::new).transpose())
            .collect::<Result<_, _>>()?;
        Ok(Self { convs, attention })
    }

    /// `(B, N, 3)` → `(B, C₆ + C₅ + C₄ + C₃)`, as `Convlayer::forward`.
    fn forward(&self, points: Tensor<3>) -> Result<Tensor<2>, ModelError> {
        let ([b, n, _], device) = (points.dims(), points.device());
        if n == 0 {
            return Err(ModelError::Config(
                "an encoder needs at least one point".into(),
            ));
        }
        let points = values(points)?;
        let width: usize = self.convs[2..].iter().map(|c| c.d_out).sum();
        let mut pooled = vec![0.0; b * width];
        let mut scratch = ENCODER_SCRATCH.with(|s| s.take());
        for (sample, out) in points
            .chunks_exact(n * 3)
            .zip(pooled.chunks_exact_mut(width))
        {
            self.sample(sample, n, &mut scratch, out);
        }
        ENCODER_SCRATCH.with(|s| s.replace(scratch));
        Ok(Tensor::from_data(
            TensorData::new(pooled, [b, width]),
            &device,
        ))
    }

    /// One sample's `(N, 3)` points → its pooled features, last layer first.
    fn sample(&self, points: &[f32], n: usize, s: &mut EncoderScratch, pooled: &mut [f32]) {
        let [x, y] = &mut s.maps;
        self.convs[0].sample(points, Layout::point_list(), n, None, x, Epilogue::Relu);
        self.convs[1].sample(x, Layout::channel_first(n), n, None, y, Epilogue::Relu);
        std::mem::swap(x, y);
        let mut scale: Option<Vec<f32>> = None;
        let mut end = pooled.len();
        for (conv, attention) in self.convs[2..].iter().zip(&self.attention) {
            let c = conv.d_out;
            s.max.resize(c, 0.0);
            s.sum.resize(c, 0.0);
            let pool = Epilogue::ReluPool {
                max: &mut s.max,
                sum: &mut s.sum,
            };
            let scaled = scale.as_deref().map(|w| (w, &mut s.scaled));
            conv.sample(x, Layout::channel_first(n), n, scaled, y, pool);
            std::mem::swap(x, y);
            let slot = &mut pooled[end - c..end];
            end -= c;
            scale = match attention {
                Some(a) => {
                    let avg: Vec<f32> = s.sum.iter().map(|v| v / n as f32).collect();
                    let w = a.weights(&avg, &s.max);
                    for ((p, m), w) in slot.iter_mut().zip(&s.max).zip(&w) {
                        *p = m * w;
                    }
                    Some(w)
                }
                None => {
                    slot.copy_from_slice(&s.max);
                    None
                }
            };
        }
    }
}

/// Centres `(B, P, 3)` plus conv offsets `(B, 3k, P)` → `(B, P·k, 3)`, as the generator's.
fn grow(centres: Tensor<3>, offsets: Tensor<3>) -> Tensor<3> {
    let [b, p, _] = centres.dims();
    let k = offsets.dims()[1] / 3;
    let grown = offsets.swap_dims(1, 2).reshape([b, p, k, 3]) + centres.unsqueeze_dim(2);
    grown.reshape([b, p * k, 3])
}

/// PF-Net / ARaNet's generator in the fused form; same function as [`Generator::forward`].
#[derive(Debug, Clone)]
pub struct FusedGenerator {
    encoders: Vec<Encoder>,
    /// Scale fusion (Conv1d(3, 1) + BN) folded to three weights and a bias.
    fuse: [f32; 3],
    fuse_bias: f32,
    fc1: Dense,
    fc2: Dense,
    fc3: Dense,
    fc1_1: Dense,
    fc2_1: Dense,
    fc3_1: Dense,
    conv1_1: PointConv,
    conv1_2: PointConv,
    conv1_3: PointConv,
    conv2_1: PointConv,
    refine: Option<[PointConv; 3]>,
    medium_channels: usize,
    fine_channels: usize,
    precision: Precision,
}

impl FusedGenerator {
    /// Folds a trained generator (BatchNorm running statistics) into the fused form.
    pub fn new(g: &Generator) -> Result<Self, ModelError> {
        let lf = &g.latentfeature;
        let encoders = [&lf.Convlayers1, &lf.Convlayers2, &lf.Convlayers3]
            .into_iter()
            .flatten()
            .map(Encoder::new)
            .collect::<Result<Vec<_>, _>>()?;
        if encoders.len() != 3 {
            return Err(ModelError::Config(
                "the generator needs three scale encoders".into(),
            ));
        }
        let fuse = Dense::conv1d(&lf.conv1, Some(&lf.bn1))?;
        let (w, fuse_bias) = (&fuse.weight, &fuse.bias);
        let conv2_1 = PointConv::conv1d(&g.conv2_1, None)?;
        let conv1_1 = PointConv::conv1d(&g.conv1_1, g.bn1_.as_ref())?;
        let refine = match &g.refine {
            Some(r) => Some([
                PointConv::new(Dense::conv_transpose1d(&r.deconv, Some(&r.bn1))?),
                PointConv::conv1d(&r.conv1, Some(&r.bn2))?,
                PointConv::conv1d(&r.conv2, None)?,
            ]),
            None => None,
        };
        Ok(Self {
            encoders,
            fuse: [w[0], w[1], w[2]],
            fuse_bias: fuse_bias[0],
            fc1: Dense::linear(&g.fc1, g.bn1.as_ref())?,
            fc2: Dense::linear(&g.fc2, g.bn2.as_ref())?,
            fc3: Dense::linear(&g.fc3, g.bn3.as_ref())?,
            fc1_1: Dense::linear(&g.fc1_1, None)?,
            fc2_1: Dense::linear(&g.fc2_1, None)?,
            fc3_1: Dense::linear(&g.fc3_1, None)?,
            medium_channels: conv2_1.d_in,
            fine_channels: conv1_1.d_in,
            conv1_1,
            conv1_2: PointConv::conv1d(&g.conv1_2, g.bn2_.as_ref())?,
            conv1_3: PointConv::conv1d(&g.conv1_3, None)?,
            conv2_1,
            refine,
            precision: Precision::F32,
        })
    }

    /// The generator with its encoders' point-wise layers (all but the (x, y, z) embedding)
    /// and its fully connected layers in `precision`, on `kernel`: f32 where the kernel has
    /// no bf16 ([`Kernel::effective`]). The decoder's point layers and the attention MLPs
    /// (a few thousand multiply-adds each) stay f32.
    pub fn with_precision(mut self, precision: Precision, kernel: Kernel) -> Self {
        self.precision = kernel.effective(precision);
        if self.precision == Precision::Bf16 {
            for encoder in &mut self.encoders {
                for conv in encoder.convs.iter_mut().skip(1) {
                    *conv = conv.clone().into_bf16();
                }
            }
            for fc in [
                &mut self.fc1,
                &mut self.fc2,
                &mut self.fc3,
                &mut self.fc1_1,
                &mut self.fc2_1,
                &mut self.fc3_1,
            ] {
                *fc = fc.clone().into_bf16();
            }
        }
        self
    }

    /// The precision the layers run in.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    /// Forward pass on the three input scales (each `(B, Nᵢ, 3)`, finest first).
    pub fn forward(&self, scales: [Tensor<3>; 3]) -> Result<GeneratorOutput, ModelError> {
        let mut latent: Option<Tensor<2>> = None;
        for ((encoder, x), a) in self.encoders.iter().zip(scales).zip(self.fuse) {
            let f = encoder.forward(x)?.mul_scalar(a);
            latent = Some(match latent {
                Some(l) => l + f,
                None => f,
            });
        }
        let latent = latent.ok_or_else(|| ModelError::Config("no encoder".into()))?;
        let latent = relu(latent.add_scalar(self.fuse_bias));
        let x1 = relu(self.fc1.forward(latent.clone())?);
        let x2 = relu(self.fc2.forward(x1.clone())?);
        let x3 = relu(self.fc3.forward(x2.clone())?);
        let b = x3.dims()[0];

        let coarse_flat = self.fc3_1.forward(x3)?;
        let n_coarse = coarse_flat.dims()[1] / 3;
        let coarse = coarse_flat.reshape([b, n_coarse, 3]);

        let medium_feat = relu(self.fc2_1.forward(x2)?);
        let len = medium_feat.dims()[1];
        let medium_feat =
            medium_feat.reshape([b, self.medium_channels, len / self.medium_channels]);
        let medium = grow(coarse.clone(), self.conv2_1.forward(medium_feat)?);
        let n_medium = medium.dims()[1];

        let fine_feat = relu(self.fc1_1.forward(x1)?);
        let fine_feat = fine_feat.reshape([b, self.fine_channels, n_medium]);
        let fine_feat = self.conv1_1.forward_relu(fine_feat)?;
        let fine_feat = self.conv1_2.forward_relu(fine_feat)?;
        let fine_offsets = self.conv1_3.forward(fine_feat)?;

        let (refined, centres) = match &self.refine {
            Some([deconv, conv1, conv2]) => {
                let points = Tensor::cat(vec![coarse.clone(), medium.clone()], 1);
                let x = deconv.forward_relu(points.clone().swap_dims(1, 2))?;
                let x = conv1.forward_relu(x)?;
                let refined = points + conv2.forward(x)?.swap_dims(1, 2);
                let centres = refined.clone().narrow(1, n_coarse, n_medium);
                (Some(refined), centres)
            }
            None => (None, medium.clone()),
        };
        Ok(GeneratorOutput {
            latent,
            coarse,
            medium,
            refined,
            fine: grow(centres, fine_offsets),
        })
    }
}

/// PF-Net's local discriminator in the fused form; same function as
/// [`LocalDiscriminator::forward`].
#[derive(Debug, Clone)]
pub struct FusedDiscriminator {
    convs: [PointConv; 4],
    fcs: [Dense; 4],
}

impl FusedDiscriminator {
    /// Folds a trained discriminator into the fused form.
    pub fn new(d: &LocalDiscriminator) -> Result<Self, ModelError> {
        Ok(Self {
            convs: [
                PointConv::conv2d(&d.conv1, Some(&d.bn1))?,
                PointConv::conv2d(&d.conv2, Some(&d.bn2))?,
                PointConv::conv2d(&d.conv3, Some(&d.bn3))?,
                PointConv::conv2d(&d.conv4, Some(&d.bn4))?,
            ],
            fcs: [
                Dense::linear(&d.fc1, Some(&d.bn_1))?,
                Dense::linear(&d.fc2, Some(&d.bn_2))?,
                Dense::linear(&d.fc3, Some(&d.bn_3))?,
                Dense::linear(&d.fc4, None)?,
            ],
        })
    }

    /// `(B, N, 3)` points → `(B, 1)` logits.
    pub fn forward(&self, points: Tensor<3>) -> Result<Tensor<2>, ModelError> {
        let b = points.dims()[0];
        let pool = |x: &Tensor<3>| x.clone().max_dim(2).reshape([b, x.dims()[1]]);
        let x = self.convs[0].forward_relu(points.swap_dims(1, 2))?;
        let x64 = self.convs[1].forward_relu(x)?;
        let x128 = self.convs[2].forward_relu(x64.clone())?;
        let x256 = self.convs[3].forward_relu(x128.clone())?;
        let x = Tensor::cat(vec![pool(&x256), pool(&x128), pool(&x64)], 1);
        let x = relu(self.fcs[0].forward(x)?);
        let x = relu(self.fcs[1].forward(x)?);
        let x = relu(self.fcs[2].forward(x)?);
        self.fcs[3].forward(x)
    }
}

/// PCN in the fused form; same function as [`Pcn::forward`].
#[derive(Debug, Clone)]
pub struct FusedPcn {
    first: Vec<PointConv>,
    /// The second PointNet's first layer, split: per-point half, global half.
    second_point: PointConv,
    second_global: PointConv,
    second_rest: Vec<PointConv>,
    mlp: Vec<Dense>,
    /// The folding layer's first layer, split: grid + centre (5 inputs), latent.
    final_point: PointConv,
    final_latent: PointConv,
    final_rest: Vec<PointConv>,
    /// The folding grid, `[1, 2, grid²]`.
    grid: Tensor<3>,
}

/// Applies layers with a ReLU between consecutive ones (none after the last).
fn chain(layers: &[PointConv], x: Tensor<3>) -> Result<Tensor<3>, ModelError> {
    layers.iter().enumerate().try_fold(x, |x, (i, l)| {
        if i + 1 < layers.len() {
            l.forward_relu(x)
        } else {
            l.forward(x)
        }
    })
}

impl FusedPcn {
    /// Converts a PCN (no BN) into the fused form.
    pub fn new(p: &Pcn) -> Result<Self, ModelError> {
        let convs = |layers: &[Conv1d]| -> Result<Vec<PointConv>, ModelError> {
            layers.iter().map(|c| PointConv::conv1d(c, None)).collect()
        };
        let first = convs(&p.first_conv)?;
        let mut second = convs(&p.second_conv)?;
        let mut fold = convs(&p.final_conv)?;
        let half = first.last().map_or(0, |l| l.d_out);
        if second.is_empty() || fold.is_empty() {
            return Err(ModelError::Config("PCN needs non-empty stages".into()));
        }
        let (second_point, second_global) = second.remove(0).split_inputs(half);
        let (final_point, final_latent) = fold.remove(0).split_inputs(5);
        let s = p.grid_size;
        let step = |i: usize| {
            let t = if s > 1 {
                i as f32 / (s - 1) as f32
            } else {
                0.5
            };
            -p.grid_scale + 2.0 * p.grid_scale * t
        };
        // Grid point r·s + c is (lin[c], lin[r]), as `Pcn::forward`.
        let grid: Vec<f32> = (0..2)
            .flat_map(|axis| (0..s * s).map(move |k| if axis == 0 { k % s } else { k / s }))
            .map(step)
            .collect();
        let device = p.final_conv[0].weight.device();
        Ok(Self {
            first,
            second_point,
            second_global,
            second_rest: second,
            mlp: p
                .mlp
                .iter()
                .map(|l| Dense::linear(l, None))
                .collect::<Result<_, _>>()?,
            final_point,
            final_latent,
            final_rest: fold,
            grid: Tensor::from_data(TensorData::new(grid, [1, 2, s * s]), &device),
        })
    }

    /// `(B, N, 3)` partial cloud → coarse and fine completions.
    pub fn forward(&self, points: Tensor<3>) -> Result<PcnOutput, ModelError> {
        let b = points.dims()[0];
        let f = chain(&self.first, points.swap_dims(1, 2))?;
        let g = self.second_global.forward(f.clone().max_dim(2))?;
        let mut x = self.second_point.forward(f)? + g;
        if !self.second_rest.is_empty() {
            x = chain(&self.second_rest, relu(x))?;
        }
        let latent = x.max_dim(2); // (B, L, 1)
        let l = latent.dims()[1];

        let mut coarse = latent.clone().reshape([b, l]);
        for (i, layer) in self.mlp.iter().enumerate() {
            coarse = layer.forward(coarse)?;
            if i + 1 < self.mlp.len() {
                coarse = relu(coarse);
            }
        }
        let n_coarse = coarse.dims()[1] / 3;
        let coarse = coarse.reshape([b, n_coarse, 3]);

        let g2 = self.grid.dims()[2];
        let n_fine = n_coarse * g2;
        let centres = coarse
            .clone()
            .unsqueeze_dim::<4>(2)
            .expand([b, n_coarse, g2, 3])
            .reshape([b, n_fine, 3]);
        let grid = self
            .grid
            .clone()
            .repeat_dim(2, n_coarse)
            .expand([b, 2, n_fine]);
        let rows = Tensor::cat(vec![grid, centres.clone().swap_dims(1, 2)], 1);
        let mut y = self.final_point.forward(rows)? + self.final_latent.forward(latent)?;
        if !self.final_rest.is_empty() {
            y = chain(&self.final_rest, relu(y))?;
        }
        Ok(PcnOutput {
            coarse,
            fine: centres + y.swap_dims(1, 2),
        })
    }
}
