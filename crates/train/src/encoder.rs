//! The training form's per-scale point encoders ([`Convlayer`]) on the host: the forward in
//! train mode (BatchNorm on batch statistics, running statistics updated as Burn's BatchNorm
//! does) and its backward written out, for `aranet train` (docs/training.md, "Step time").
//!
//! Through Burn's tensor ops each encoder layer is a dozen ops, each a pass over a fresh
//! `(B, C, N)` map, their backward as many again, much of it on one thread. Here a layer is
//! one GEMM per sample and two passes; the backward is the same. The pooled features the
//! encoders produce enter Burn's graph as leaves ([`forward_train`]); after Burn's
//! backward, [`TrainForward::encoder_gradients`] turns their gradients into the encoder
//! parameters' gradients. The function is the module's own `forward` (parity tests against
//! PyTorch, forward and gradients, in tests/it/model_parity.rs).
//!
//! Maps are channel-first per sample, `(B, C, N)` row-major; the first layer reads the points
//! as three channels.

use burn::module::{Param, ParamId};
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, Linear};
use burn::tensor::{Device, Gradients, Tensor, TensorData};
use gemm::{Parallelism, gemm};
use rayon::prelude::*;

use aranet_models::{ChannelAttention, Convlayer, Generator, GeneratorOutput};

use super::TrainError;
use scratch::Buffer;

mod scratch;

/// A generator's forward in train mode with the encoders on the host.
pub struct TrainForward {
    /// The decoder levels, in Burn's autodiff graph.
    pub out: GeneratorOutput,
    /// Per scale: the pooled leaf, the encoder's weights as the forward read them, and what
    /// its backward needs.
    tapes: Vec<(Tensor<2>, HostEncoder, ScaleTape)>,
}

/// Gradients of the encoder parameters, by rank, for the optimiser.
#[derive(Default)]
pub struct EncoderGrads {
    /// Biases, BatchNorm γ and β.
    pub rank1: Vec<(ParamId, Tensor<1>)>,
    /// Attention MLP weights.
    pub rank2: Vec<(ParamId, Tensor<2>)>,
    /// Convolution weights.
    pub rank4: Vec<(ParamId, Tensor<4>)>,
}

/// A generator's forward in training: the encoders of the three scales (each `(B, Nᵢ, 3)`, on
/// an autodiff device) on the host, the rest in Burn's graph from their pooled features.
pub fn forward_train(
    generator: &Generator,
    scales: [Tensor<3>; 3],
) -> Result<TrainForward, TrainError> {
    let lf = &generator.latentfeature;
    let encoders = [&lf.Convlayers1, &lf.Convlayers2, &lf.Convlayers3];
    let mut tapes = Vec::with_capacity(3);
    for (layers, points) in encoders.into_iter().zip(scales) {
        let layer = layers
            .first()
            .ok_or_else(|| TrainError::Config("an encoder scale has no layers".into()))?;
        let device = points.device();
        let [b, n, _] = points.dims();
        let data = points
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .map_err(|e| TrainError::Config(format!("input points: {e:?}")))?;
        let encoder = HostEncoder::of(layer)?;
        let (pooled, tape) = encoder.forward(&data, b, n);
        encoder.update_running_stats(layer, &tape);
        let width = pooled.len() / b.max(1);
        let leaf =
            Tensor::<2>::from_data(TensorData::new(pooled, [b, width]), &device).require_grad();
        tapes.push((leaf, encoder, tape));
    }
    let pooled = tapes.iter().map(|(leaf, _, _)| leaf.clone()).collect();
    let out = generator.decode(lf.fuse(pooled));
    Ok(TrainForward { out, tapes })
}

impl TrainForward {
    /// The encoder parameters' gradients from Burn's gradients of a loss of [`Self::out`].
    pub fn encoder_gradients(
        &self,
        generator: &Generator,
        grads: &Gradients,
    ) -> Result<EncoderGrads, TrainError> {
        let lf = &generator.latentfeature;
        let encoders = [&lf.Convlayers1, &lf.Convlayers2, &lf.Convlayers3];
        let mut all = EncoderGrads::default();
        for (layers, (leaf, encoder, tape)) in encoders.into_iter().zip(&self.tapes) {
            let layer = layers
                .first()
                .ok_or_else(|| TrainError::Config("an encoder scale has no layers".into()))?;
            let device = leaf.device().inner();
            let d_pooled = match leaf.grad(grads) {
                Some(g) => g
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .map_err(|e| TrainError::Config(format!("pooled gradient: {e:?}")))?,
                None => vec![0.0; tape.b * tape.pooled_width()],
            };
            register(encoder.backward(tape, &d_pooled), layer, &device, &mut all);
        }
        Ok(all)
    }
}

/// One matrix operand: element (i, j) at `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// A row-major matrix with `cols` columns.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            rs: cols,
            cs: 1,
        }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self {
            data,
            rs: 1,
            cs: cols,
        }
    }
}

/// `dst (m × n, row-major) = [dst +] lhs (m × k) · rhs (k × n)`.
fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], accumulate: bool, lhs: Mat, rhs: Mat) {
    assert_eq!(dst.len(), m * n, "destination is not {m} × {n}");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    let last = |a: Mat, r: usize, c: usize| (r - 1) * a.rs + (c - 1) * a.cs;
    assert!(last(lhs, m, k) < lhs.data.len(), "left operand too short");
    assert!(last(rhs, k, n) < rhs.data.len(), "right operand too short");
    // SAFETY: `dst` holds m × n elements (row stride n, column stride 1); every lhs offset
    // i·rs + p·cs (i < m, p < k) and rhs offset p·rs + j·cs (p < k, j < n) is at most the
    // `last` asserted inside its slice. `dst` is a unique borrow, so nothing aliases it.
    unsafe {
        gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        );
    }
}

/// Values of a parameter tensor.
fn values<const D: usize>(p: &Param<Tensor<D>>) -> Result<Vec<f32>, TrainError> {
    p.val()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .map_err(|e| TrainError::Config(format!("parameter: {e:?}")))
}

/// A linear layer's weight `[in, out]` (Burn's layout) and bias.
struct Dense {
    w: Vec<f32>,
    b: Vec<f32>,
    d_in: usize,
    d_out: usize,
}

impl Dense {
    fn of(l: &Linear) -> Result<Self, TrainError> {
        let [d_in, d_out] = l.weight.dims();
        let b = match &l.bias {
            Some(b) => values(b)?,
            None => vec![0.0; d_out],
        };
        Ok(Self {
            w: values(&l.weight)?,
            b,
            d_in,
            d_out,
        })
    }

    /// Backward of [`Self::forward`] for one input `x`: adds `xᵀ dy` to `dw` and the row sums
    /// of `dy` to `db`, and returns `dy Wᵀ`.
    fn backward(
        &self,
        x: &[f32],
        dy: &[f32],
        rows: usize,
        (dw, db): (&mut [f32], &mut [f32]),
    ) -> Vec<f32> {
        let (d_in, d_out) = (self.d_in, self.d_out);
        matmul(
            d_in,
            d_out,
            rows,
            dw,
            true,
            Mat::transposed(x, d_in),
            Mat::rows(dy, d_out),
        );
        for row in dy.chunks_exact(d_out) {
            db.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
        let mut dx = vec![0.0; rows * d_in];
        matmul(
            rows,
            d_in,
            d_out,
            &mut dx,
            false,
            Mat::rows(dy, d_out),
            Mat::transposed(&self.w, d_out),
        );
        dx
    }

    /// `x (rows × in) W + b`.
    fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut y = vec![0.0; rows * self.d_out];
        matmul(
            rows,
            self.d_out,
            self.d_in,
            &mut y,
            false,
            Mat::rows(x, self.d_in),
            Mat::rows(&self.w, self.d_out),
        );
        for row in y.chunks_exact_mut(self.d_out) {
            row.iter_mut().zip(&self.b).for_each(|(v, b)| *v += b);
        }
        y
    }
}

/// One encoder layer: `relu(bn(W x + b))`, then channel attention on the last four.
struct HostLayer {
    w: Vec<f32>,
    bias: Vec<f32>,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    epsilon: f64,
    momentum: f64,
    c_in: usize,
    c_out: usize,
    attention: Option<[Dense; 2]>,
}

/// A scale's encoder, its parameters read from the module.
struct HostEncoder {
    layers: Vec<HostLayer>,
}

/// What one layer's backward needs.
struct LayerTape {
    /// The normalised pre-activation `(Z − μ) / σ`, `(B, C, N)`.
    xhat: Buffer,
    /// `relu(γ x̂ + β)`, `(B, C, N)`.
    act: Buffer,
    /// `1 / σ` per channel.
    inv_std: Vec<f32>,
    /// Batch mean and (biased) variance per channel, for the running statistics.
    mean: Vec<f32>,
    var: Vec<f32>,
    /// Per (sample, channel): the point of the largest activation.
    argmax: Vec<usize>,
    /// Attention's saved values (layers 3–6 of ARaNet).
    attention: Option<AttentionTape>,
}

/// Channel attention's saved values, per sample.
struct AttentionTape {
    avg: Vec<f32>,
    max: Vec<f32>,
    /// Hidden pre-activations of the MLP on the average and on the maximum, `(B, H)`.
    u_avg: Vec<f32>,
    u_max: Vec<f32>,
    /// The channel weights σ(·), `(B, C)`.
    weights: Vec<f32>,
    /// The reweighted map `act · w`, the next layer's input, `(B, C, N)`.
    output: Buffer,
}

impl LayerTape {
    /// The map the next layer reads.
    fn output(&self) -> &[f32] {
        self.attention.as_ref().map_or(&self.act, |a| &a.output)
    }
}

/// A scale's saved forward.
struct ScaleTape {
    b: usize,
    n: usize,
    /// The points as three channels, `(B, 3, N)`.
    input: Vec<f32>,
    layers: Vec<LayerTape>,
}

impl ScaleTape {
    /// Width of the pooled feature: the last four layers' channels.
    fn pooled_width(&self) -> usize {
        self.layers[2..].iter().map(|l| l.inv_std.len()).sum()
    }
}

/// One layer's parameter gradients, in the layouts of the module's parameters.
struct LayerGrads {
    w: Vec<f32>,
    bias: Vec<f32>,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    /// fc1 (weight `[C, H]`, bias), fc2 (weight `[H, C]`, bias).
    attention: Option<[(Vec<f32>, Vec<f32>); 2]>,
}

impl HostEncoder {
    fn of(layer: &Convlayer) -> Result<Self, TrainError> {
        let layers = stages(layer)
            .into_iter()
            .map(|(conv, bn, ca)| {
                let [c_out, c_in, kh, kw] = conv.weight.dims();
                let bias = match &conv.bias {
                    Some(b) => values(b)?,
                    None => vec![0.0; c_out],
                };
                let attention = match ca {
                    Some(ca) => Some([Dense::of(&ca.fc1)?, Dense::of(&ca.fc2)?]),
                    None => None,
                };
                Ok(HostLayer {
                    w: values(&conv.weight)?,
                    bias,
                    gamma: values(&bn.gamma)?,
                    beta: values(&bn.beta)?,
                    epsilon: bn.epsilon,
                    momentum: bn.momentum,
                    c_in: c_in * kh * kw,
                    c_out,
                    attention,
                })
            })
            .collect::<Result<Vec<_>, TrainError>>()?;
        Ok(Self { layers })
    }

    /// `(B, N, 3)` points → the pooled features `(B, C₆ + C₅ + C₄ + C₃)` and the tape.
    fn forward(&self, points: &[f32], b: usize, n: usize) -> (Vec<f32>, ScaleTape) {
        let mut input = vec![0.0; b * 3 * n];
        for (sample, pts) in input
            .chunks_exact_mut(3 * n)
            .zip(points.chunks_exact(3 * n))
        {
            for (j, p) in pts.chunks_exact(3).enumerate() {
                for (c, &v) in p.iter().enumerate() {
                    sample[c * n + j] = v;
                }
            }
        }
        let mut tapes: Vec<LayerTape> = Vec::with_capacity(self.layers.len());
        for layer in &self.layers {
            let x = tapes.last().map_or(&input[..], |t| t.output());
            let tape = layer.forward(x, b, n);
            tapes.push(tape);
        }
        let tape = ScaleTape {
            b,
            n,
            input,
            layers: tapes,
        };
        let width = tape.pooled_width();
        let mut pooled = vec![0.0; b * width];
        for s in 0..b {
            let mut at = s * width;
            for l in tape.layers[2..].iter().rev() {
                let c = l.inv_std.len();
                for ch in 0..c {
                    let k = s * c + ch;
                    pooled[at + ch] = l.output()[k * n + l.argmax[k]];
                }
                at += c;
            }
        }
        (pooled, tape)
    }

    /// Burn BatchNorm's update: `running ← (1 − m) running + m · batch` (biased variance).
    fn update_running_stats(&self, layer: &Convlayer, tape: &ScaleTape) {
        let bns = stages(layer).map(|(_, bn, _)| bn);
        for ((bn, host), t) in bns.into_iter().zip(&self.layers).zip(&tape.layers) {
            let device = bn.gamma.val().device();
            let m = host.momentum;
            let blend = |running: Tensor<1>, batch: &[f32]| {
                let batch =
                    Tensor::<1>::from_data(TensorData::new(batch.to_vec(), [batch.len()]), &device);
                running
                    .mul_scalar(1.0 - m)
                    .add(batch.mul_scalar(m))
                    .detach()
            };
            let mean = blend(bn.running_mean.value_sync().to_device(&device), &t.mean);
            let var = blend(bn.running_var.value_sync().to_device(&device), &t.var);
            bn.running_mean.update(mean);
            bn.running_var.update(var);
        }
    }

    /// The parameter gradients from the pooled features' gradient `(B, width)`.
    fn backward(&self, tape: &ScaleTape, d_pooled: &[f32]) -> Vec<LayerGrads> {
        let (b, n) = (tape.b, tape.n);
        let width = tape.pooled_width();
        // Where each of the last four layers' channels sit in the pooled vector (widest first).
        let mut offsets = vec![0usize; self.layers.len()];
        let mut at = 0;
        for l in (2..self.layers.len()).rev() {
            offsets[l] = at;
            at += self.layers[l].c_out;
        }
        let mut grads = Vec::with_capacity(self.layers.len());
        let mut upstream: Option<Buffer> = None;
        for l in (0..self.layers.len()).rev() {
            let layer = &self.layers[l];
            let t = &tape.layers[l];
            let c = layer.c_out;
            let mut g = upstream.take().unwrap_or_else(|| Buffer::zeroed(b * c * n));
            if l >= 2 {
                for s in 0..b {
                    for ch in 0..c {
                        let k = s * c + ch;
                        g[k * n + t.argmax[k]] += d_pooled[s * width + offsets[l] + ch];
                    }
                }
            }
            let x = if l == 0 {
                &tape.input[..]
            } else {
                tape.layers[l - 1].output()
            };
            let (layer_grads, dx) = layer.backward(t, x, g, b, n, l > 0);
            grads.push(layer_grads);
            upstream = dx;
        }
        grads.reverse();
        grads
    }
}

/// `Σᵢ term(rows[0][i], …, rows[M−1][i])` in f64 over eight independent accumulators: one
/// running f64 sum is a chain of dependent adds, eight let the compiler keep them in vector
/// lanes (BatchNorm's statistics and sums were a quarter of a step as scalar chains).
fn lane_sum<const M: usize>(rows: [&[f32]; M], term: impl Fn([f32; M]) -> f64) -> f64 {
    let n = rows.iter().map(|r| r.len()).min().unwrap_or(0);
    let rows = rows.map(|r| &r[..n]);
    let full = n - n % LANES;
    let mut acc = [0.0f64; LANES];
    for i in (0..full).step_by(LANES) {
        let chunk = rows.map(|r| &r[i..i + LANES]);
        for (l, a) in acc.iter_mut().enumerate() {
            *a += term(chunk.map(|c| c[l]));
        }
    }
    let tail: f64 = (full..n).map(|i| term(rows.map(|r| r[i]))).sum();
    acc.iter().sum::<f64>() + tail
}

/// Accumulators of [`lane_sum`].
const LANES: usize = 8;

/// Row `(sample s, channel ch)` of a `(B, C, N)` map is chunk `s·C + ch` of length N.
fn rows_mut(map: &mut [f32], n: usize) -> rayon::slice::ChunksExactMut<'_, f32> {
    map.par_chunks_exact_mut(n.max(1))
}

impl HostLayer {
    fn forward(&self, x: &[f32], b: usize, n: usize) -> LayerTape {
        let (c, k) = (self.c_out, self.c_in);
        let mut z = Buffer::reused(b * c * n);
        z.par_chunks_exact_mut(c * n)
            .zip(x.par_chunks_exact(k * n))
            .for_each(|(zs, xs)| {
                matmul(c, n, k, zs, false, Mat::rows(&self.w, k), Mat::rows(xs, n));
            });
        // Batch statistics per channel over (B, N), in f64 (two passes, as Burn's).
        let count = (b * n) as f64;
        let stats: Vec<(f64, f64)> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let row = |s: usize| &z[(s * c + ch) * n..(s * c + ch + 1) * n];
                let bias = f64::from(self.bias[ch]);
                let sum: f64 = (0..b).map(|s| lane_sum([row(s)], |[v]| f64::from(v))).sum();
                let mean = sum / count + bias;
                let shift = bias - mean;
                let sq: f64 = (0..b)
                    .map(|s| lane_sum([row(s)], |[v]| (f64::from(v) + shift).powi(2)))
                    .sum();
                (mean, sq / count)
            })
            .collect();
        let mean: Vec<f32> = stats.iter().map(|s| s.0 as f32).collect();
        let var: Vec<f32> = stats.iter().map(|s| s.1 as f32).collect();
        let inv_std: Vec<f32> = stats
            .iter()
            .map(|s| (1.0 / (s.1 + self.epsilon).sqrt()) as f32)
            .collect();
        // x̂ = (Wx + b − μ) / σ in place, then act = relu(γ x̂ + β), and each row's argmax.
        let mut act = Buffer::reused(b * c * n);
        let mut argmax = vec![0usize; b * c];
        rows_mut(&mut z, n)
            .zip(rows_mut(&mut act, n))
            .zip(argmax.par_iter_mut())
            .enumerate()
            .for_each(|(k, ((xhat, a), best))| {
                let ch = k % c;
                let shift = self.bias[ch] - mean[ch];
                let (is, g, be) = (inv_std[ch], self.gamma[ch], self.beta[ch]);
                let mut top = f32::NEG_INFINITY;
                for (j, (h, y)) in xhat.iter_mut().zip(a.iter_mut()).enumerate() {
                    *h = (*h + shift) * is;
                    *y = (g * *h + be).max(0.0);
                    if *y > top {
                        top = *y;
                        *best = j;
                    }
                }
            });
        let attention = self
            .attention
            .as_ref()
            .map(|mlp| attend(mlp, &act, &argmax, b, c, n));
        LayerTape {
            xhat: z,
            act,
            inv_std,
            mean,
            var,
            argmax,
            attention,
        }
    }

    /// Gradients of this layer's parameters and (if `need_dx`) of its input, from the
    /// gradient `g` of its output map.
    fn backward(
        &self,
        t: &LayerTape,
        x: &[f32],
        mut g: Buffer,
        b: usize,
        n: usize,
        need_dx: bool,
    ) -> (LayerGrads, Option<Buffer>) {
        let (c, k) = (self.c_out, self.c_in);
        let attention = match (&self.attention, &t.attention) {
            (Some(mlp), Some(at)) => {
                Some(attend_backward(mlp, at, &t.act, &t.argmax, &mut g, b, c, n))
            }
            _ => None,
        };
        // g is now dL/d act; through the ReLU, then BatchNorm.
        let sums: Vec<(f64, f64)> = (0..c)
            .into_par_iter()
            .map(|ch| {
                let (mut dbeta, mut dgamma) = (0.0f64, 0.0f64);
                for s in 0..b {
                    let r = (s * c + ch) * n..(s * c + ch + 1) * n;
                    let rows = [&g[r.clone()], &t.act[r.clone()], &t.xhat[r]];
                    let live = |d: f32, a: f32| if a > 0.0 { f64::from(d) } else { 0.0 };
                    dbeta += lane_sum(rows, |[d, a, _]| live(d, a));
                    dgamma += lane_sum(rows, |[d, a, h]| live(d, a) * f64::from(h));
                }
                (dbeta, dgamma)
            })
            .collect();
        let count = (b * n) as f64;
        // dZ = γ/σ · (dY − mean dY − x̂ · mean(dY x̂)), dY = g where act > 0.
        rows_mut(&mut g, n).enumerate().for_each(|(row, dz)| {
            let ch = row % c;
            let r = row * n..(row + 1) * n;
            let scale = self.gamma[ch] * t.inv_std[ch];
            let mean_dy = (sums[ch].0 / count) as f32;
            let mean_dyx = (sums[ch].1 / count) as f32;
            for ((d, &a), &h) in dz.iter_mut().zip(&t.act[r.clone()]).zip(&t.xhat[r]) {
                let dy = if a > 0.0 { *d } else { 0.0 };
                *d = scale * (dy - mean_dy - h * mean_dyx);
            }
        });
        let dz = g;
        let bias: Vec<f32> = (0..c)
            .into_par_iter()
            .map(|ch| {
                (0..b)
                    .map(|s| {
                        lane_sum([&dz[(s * c + ch) * n..(s * c + ch + 1) * n]], |[v]| {
                            f64::from(v)
                        })
                    })
                    .sum::<f64>() as f32
            })
            .collect();
        // dW = Σ_s dZ_s X_sᵀ: one partial sum per sample, added up.
        let partial: Vec<Vec<f32>> = dz
            .par_chunks_exact(c * n)
            .zip(x.par_chunks_exact(k * n))
            .map(|(dzs, xs)| {
                let mut dw = vec![0.0f32; c * k];
                matmul(
                    c,
                    k,
                    n,
                    &mut dw,
                    false,
                    Mat::rows(dzs, n),
                    Mat::transposed(xs, n),
                );
                dw
            })
            .collect();
        let mut w = vec![0.0f32; c * k];
        for p in &partial {
            w.iter_mut().zip(p).for_each(|(a, v)| *a += v);
        }
        let dx = need_dx.then(|| {
            let mut dx = Buffer::reused(b * k * n);
            dx.par_chunks_exact_mut(k * n)
                .zip(dz.par_chunks_exact(c * n))
                .for_each(|(dxs, dzs)| {
                    matmul(
                        k,
                        n,
                        c,
                        dxs,
                        false,
                        Mat::transposed(&self.w, k),
                        Mat::rows(dzs, n),
                    );
                });
            dx
        });
        let grads = LayerGrads {
            w,
            bias,
            gamma: sums.iter().map(|s| s.1 as f32).collect(),
            beta: sums.iter().map(|s| s.0 as f32).collect(),
            attention,
        };
        (grads, dx)
    }
}

/// Channel attention on `act` `(B, C, N)`: `w = σ(MLP(avg) + MLP(max))`, output `act · w`.
fn attend(
    mlp: &[Dense; 2],
    act: &[f32],
    argmax: &[usize],
    b: usize,
    c: usize,
    n: usize,
) -> AttentionTape {
    let avg: Vec<f32> = act
        .par_chunks_exact(n)
        .map(|row| (lane_sum([row], |[v]| f64::from(v)) / n as f64) as f32)
        .collect();
    let max: Vec<f32> = (0..b * c).map(|k| act[k * n + argmax[k]]).collect();
    let [fc1, fc2] = mlp;
    let u_avg = fc1.forward(&avg, b);
    let u_max = fc1.forward(&max, b);
    let relu = |u: &[f32]| u.iter().map(|&v| v.max(0.0)).collect::<Vec<f32>>();
    let s_avg = fc2.forward(&relu(&u_avg), b);
    let s_max = fc2.forward(&relu(&u_max), b);
    let weights: Vec<f32> = s_avg
        .iter()
        .zip(&s_max)
        .map(|(a, m)| 1.0 / (1.0 + (-(a + m)).exp()))
        .collect();
    let mut output = Buffer::reused(act.len());
    rows_mut(&mut output, n)
        .zip(act.par_chunks_exact(n.max(1)))
        .zip(weights.par_iter())
        .for_each(|((row, a), &w)| row.iter_mut().zip(a).for_each(|(v, &a)| *v = a * w));
    AttentionTape {
        avg,
        max,
        u_avg,
        u_max,
        weights,
        output,
    }
}

/// Attention's backward: turns `g` (dL/d output) into dL/d act in place and returns the MLP's
/// gradients (fc1 weight `[C, H]` and bias, fc2 weight `[H, C]` and bias).
#[allow(clippy::too_many_arguments)]
fn attend_backward(
    mlp: &[Dense; 2],
    at: &AttentionTape,
    act: &[f32],
    argmax: &[usize],
    g: &mut [f32],
    b: usize,
    c: usize,
    n: usize,
) -> [(Vec<f32>, Vec<f32>); 2] {
    let [fc1, fc2] = mlp;
    let h = fc1.d_out;
    // dw = Σ_n g · act; ds = dw · w (1 − w).
    let ds: Vec<f32> = g
        .par_chunks_exact(n)
        .zip(act.par_chunks_exact(n))
        .zip(at.weights.par_iter())
        .map(|((gr, ar), &w)| {
            let dw = lane_sum([gr, ar], |[a, v]| f64::from(a) * f64::from(v));
            dw as f32 * w * (1.0 - w)
        })
        .collect();
    // Through fc2, then fc1, each applied to the average and to the maximum with shared
    // weights: s = relu(v W₁ + b₁) W₂ + b₂, summed over v ∈ {avg, max}.
    let (mut fc2_w, mut fc2_b) = (vec![0.0f32; h * c], vec![0.0f32; c]);
    let (mut fc1_w, mut fc1_b) = (vec![0.0f32; c * h], vec![0.0f32; h]);
    let mut through = |v: &[f32], u: &[f32]| {
        let hidden: Vec<f32> = u.iter().map(|&x| x.max(0.0)).collect();
        let dh = fc2.backward(&hidden, &ds, b, (&mut fc2_w, &mut fc2_b));
        let du: Vec<f32> = dh
            .iter()
            .zip(u)
            .map(|(&d, &x)| if x > 0.0 { d } else { 0.0 })
            .collect();
        fc1.backward(v, &du, b, (&mut fc1_w, &mut fc1_b))
    };
    let d_avg = through(&at.avg, &at.u_avg);
    let d_max = through(&at.max, &at.u_max);
    // dL/d act = g · w + d_avg / N + d_max at the argmax.
    let inv_n = 1.0 / n as f32;
    rows_mut(g, n).enumerate().for_each(|(k, row)| {
        let w = at.weights[k];
        let spread = d_avg[k] * inv_n;
        row.iter_mut().for_each(|v| *v = *v * w + spread);
        row[argmax[k]] += d_max[k];
    });
    [(fc1_w, fc1_b), (fc2_w, fc2_b)]
}

/// One encoder layer's modules: its convolution, BatchNorm and (layers 3–6 of ARaNet)
/// channel attention.
type Stage<'a> = (&'a Conv2d, &'a BatchNorm, Option<&'a ChannelAttention>);

/// The six layers of a scale's encoder, first to last.
fn stages(layer: &Convlayer) -> [Stage<'_>; 6] {
    [
        (&layer.conv1, &layer.bn1, None),
        (&layer.conv2, &layer.bn2, None),
        (&layer.conv3, &layer.bn3, layer.ca3.as_ref()),
        (&layer.conv4, &layer.bn4, layer.ca4.as_ref()),
        (&layer.conv5, &layer.bn5, layer.ca5.as_ref()),
        (&layer.conv6, &layer.bn6, layer.ca6.as_ref()),
    ]
}

/// Hands one scale's layer gradients to `all` under their parameters' ids, in the shapes of
/// the parameters, on `device`.
fn register(grads: Vec<LayerGrads>, layer: &Convlayer, device: &Device, all: &mut EncoderGrads) {
    let rank1 = |v: Vec<f32>| {
        let len = v.len();
        Tensor::<1>::from_data(TensorData::new(v, [len]), device)
    };
    for ((conv, bn, ca), g) in stages(layer).into_iter().zip(grads) {
        let shape = conv.weight.dims();
        all.rank4.push((
            conv.weight.id,
            Tensor::<4>::from_data(TensorData::new(g.w, shape), device),
        ));
        if let Some(b) = &conv.bias {
            all.rank1.push((b.id, rank1(g.bias)));
        }
        all.rank1.push((bn.gamma.id, rank1(g.gamma)));
        all.rank1.push((bn.beta.id, rank1(g.beta)));
        if let (Some(ca), Some(mlp)) = (ca, g.attention) {
            for (fc, (w, b)) in [&ca.fc1, &ca.fc2].into_iter().zip(mlp) {
                let shape = fc.weight.dims();
                all.rank2.push((
                    fc.weight.id,
                    Tensor::<2>::from_data(TensorData::new(w, shape), device),
                ));
                if let Some(bias) = &fc.bias {
                    all.rank1.push((bias.id, rank1(b)));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use aranet_models::GeneratorConfig;
    use burn::tensor::Distribution;

    /// Every encoder parameter's gradient of `Σ fine` for fixed weights and points.
    fn gradients(g: &Generator, scales: &[Tensor<3>; 3]) -> Vec<Vec<f32>> {
        let forward = forward_train(g, scales.clone()).unwrap();
        let grads = forward.out.fine.clone().sum().backward();
        let all = forward.encoder_gradients(g, &grads).unwrap();
        let flat = |d: TensorData| d.convert::<f32>().try_to_vec::<f32>().unwrap();
        let mut out: Vec<Vec<f32>> = all
            .rank1
            .into_iter()
            .map(|(_, t)| flat(t.into_data()))
            .collect();
        out.extend(all.rank2.into_iter().map(|(_, t)| flat(t.into_data())));
        out.extend(all.rank4.into_iter().map(|(_, t)| flat(t.into_data())));
        out
    }

    #[test]
    fn recycled_buffers_do_not_leak_into_the_gradients() {
        let device = Device::flex().autodiff();
        let config = GeneratorConfig {
            point_scales: vec![256, 128, 64],
            encoder_channels: vec![8, 8, 16, 16, 32, 32],
            attention_reduction: Some(2),
            trunk_channels: vec![64, 32, 32],
            medium_channels: 8,
            fine_channels: vec![16, 8],
            decoder_bn: true,
            refinement_channels: Some(vec![8, 16]),
            coarse_points: 16,
            medium_points: 32,
            fine_points: 64,
        };
        let g = config.init(&device).unwrap();
        let scales = [256, 128, 64]
            .map(|n| Tensor::<3>::random([2, n, 3], Distribution::Uniform(-1.0, 1.0), &device));
        let first = gradients(&g, &scales);
        // Every map the next pass asks for now comes from a buffer full of NaN.
        let poison: Vec<Buffer> = (0..64)
            .map(|_| {
                let mut b = Buffer::reused(2 * 32 * 256);
                b.fill(f32::NAN);
                b
            })
            .collect();
        drop(poison);
        let second = gradients(&g, &scales);
        assert_eq!(first.len(), second.len());
        for (a, b) in first.iter().zip(&second) {
            assert!(
                b.iter().all(|v| v.is_finite()),
                "a stale value reached a gradient"
            );
            assert_eq!(a, b);
        }
    }

    #[test]
    fn lane_sums_equal_the_plain_sums() {
        for n in [0, 1, 7, 8, 9, 100, 2048] {
            let a: Vec<f32> = (0..n).map(|i| (i as f32 * 0.37).sin()).collect();
            let b: Vec<f32> = (0..n).map(|i| (i as f32 * 1.3).cos()).collect();
            let plain: f64 = a
                .iter()
                .zip(&b)
                .map(|(&x, &y)| f64::from(x) * f64::from(y))
                .sum();
            let lanes = lane_sum([&a, &b], |[x, y]| f64::from(x) * f64::from(y));
            assert!(
                (plain - lanes).abs() <= 1e-12 * (1.0 + plain.abs()),
                "{n}: {plain} {lanes}"
            );
            assert_eq!(lane_sum([&a], |_| 1.0), n as f64);
        }
    }
}
