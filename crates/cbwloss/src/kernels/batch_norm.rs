//! Batch normalisation of `[N, C, H, W]` activations (burn's `nn::BatchNorm`, same parameters,
//! statistics and update rule) as one fused op with its backward.
//!
//! burn composes the training forward from a swap of the batch and channel axes (a copy), two
//! reductions, a subtraction, a square, a division, a multiplication and an addition, each a
//! pass over the activations, and as many again backward. Here the training forward is two
//! passes (the per-channel statistics, then the normalisation) and the backward two (the
//! per-channel sums, then the input gradient), parallel over channels and planes, with f64
//! accumulators. Forward: `y = γ·(x - μ)/sqrt(σ² + ε) + β` with the batch mean `μ` and biased
//! variance `σ²` of each channel; the running statistics move as burn's do,
//! `r ← (1 - m)·r + m·stat` (the biased variance for both). Backward, with
//! `x̂ = (x - μ)/sqrt(σ² + ε)` and `M = N·H·W`: `dβ = Σ dy`, `dγ = Σ dy·x̂`,
//! `dx = γ/sqrt(σ² + ε) · (dy - dβ/M - x̂·dγ/M)`. Inference (plain Flex, running statistics) is
//! one pass `y = x·s + t` with `s = γ/sqrt(r_var + ε)`, `t = β - r_mean·s`.

use burn::{
    nn::BatchNorm,
    tensor::{backend::Backend, DType, Tensor, TensorData},
};
use burn_autodiff::{
    checkpoint::{base::Checkpointer, strategy::NoCheckpointing},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use super::{conv, count_call, dims4, enabled, from_primitive, primitive, same, values};
use crate::{CpuBackend, CpuTrainBackend};

/// `bn.forward(x)` for `x`: `[N, C, H, W]`: fused on the CPU backends (f32; training statistics
/// on the training backend, running statistics on plain Flex), burn's module elsewhere.
pub fn batch_norm<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>) -> Tensor<B, 4> {
    fused(bn, x, false)
}

/// `relu(bn.forward(x))` for `x`: `[N, C, H, W]` (the ResNets' convolution → batch norm → ReLU),
/// the ReLU inside the same fused pass each way: forward `max(0, y)`, backward the output
/// gradient zeroed where `y <= 0` before the batch norm's own backward (the mask is recomputed
/// from the input with the forward's f32 arithmetic, so nothing more is stored).
pub fn batch_norm_relu<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>) -> Tensor<B, 4> {
    fused(bn, x, true)
}

fn fused<B: Backend>(bn: &BatchNorm<B>, x: Tensor<B, 4>, relu: bool) -> Tensor<B, 4> {
    let composed = |x: Tensor<B, 4>| {
        let y = bn.forward(x);
        if relu {
            burn::tensor::activation::relu(y)
        } else {
            y
        }
    };
    let [n, c, h, w] = x.dims();
    let usable = enabled()
        && x.dtype() == DType::F32
        && bn.gamma.val().dtype() == DType::F32
        && bn.gamma.val().dims() == [c]
        && n * h * w > 0;
    if usable && same::<B, CpuTrainBackend>() {
        count_call();
        let device = x.device();
        let (y, mean, var) = train_forward(
            conv::<_, Tensor<CpuTrainBackend, 4>>(x),
            conv::<_, Tensor<CpuTrainBackend, 1>>(bn.gamma.val()),
            conv::<_, Tensor<CpuTrainBackend, 1>>(bn.beta.val()),
            bn.epsilon,
            relu,
        );
        let m = bn.momentum;
        let moved = |running: Tensor<B, 1>, stat: &[f64]| -> Tensor<B, 1> {
            let r = running.into_data().convert::<f32>().to_vec::<f32>();
            let v: Vec<f32> = match r {
                Ok(r) if r.len() == stat.len() => r
                    .iter()
                    .zip(stat)
                    .map(|(&r, &s)| ((1.0 - m) * r as f64 + m * s) as f32)
                    .collect(),
                _ => stat.iter().map(|&s| s as f32).collect(),
            };
            Tensor::from_data(TensorData::new(v, [stat.len()]), &device)
        };
        bn.running_mean
            .update(moved(bn.running_mean.value_sync(), &mean));
        bn.running_var
            .update(moved(bn.running_var.value_sync(), &var));
        return conv(y);
    }
    if usable && same::<B, CpuBackend>() {
        if let Some((scale, shift)) = inference_affine(bn) {
            count_call();
            let x = primitive(conv::<_, Tensor<CpuBackend, 4>>(x));
            let _scope = super::scope(profile_name(relu), &x);
            let y = super::update_values(x, h * w, |p, o| {
                let (s, t) = (scale[p % c], shift[p % c]);
                for o in o {
                    *o = activate(*o * s + t, relu);
                }
            });
            return conv(from_primitive::<CpuBackend, 4>(y));
        }
    }
    composed(x)
}

/// The inference affine map of `bn`, `y = x·s + t` per channel with `s = γ/sqrt(r_var + ε)`,
/// `t = β - r_mean·s` (f64, rounded to f32), from its parameters on the host; `None` when a
/// parameter is not f32 or not of the channel count.
pub(crate) fn inference_affine<B: Backend>(bn: &BatchNorm<B>) -> Option<(Vec<f32>, Vec<f32>)> {
    let host = |t: Tensor<B, 1>| t.into_data().convert::<f32>().to_vec::<f32>().ok();
    let (g, b, rm, rv) = (
        host(bn.gamma.val())?,
        host(bn.beta.val())?,
        host(bn.running_mean.value())?,
        host(bn.running_var.value())?,
    );
    let c = g.len();
    if [b.len(), rm.len(), rv.len()] != [c; 3] {
        return None;
    }
    Some(
        (0..c)
            .map(|i| {
                let s = g[i] as f64 / (rv[i] as f64 + bn.epsilon).sqrt();
                (s as f32, (b[i] as f64 - rm[i] as f64 * s) as f32)
            })
            .unzip(),
    )
}

/// `relu(bn.forward(x) + residual)` for `x`, `residual`: `[N, C, H, W]` (the end of a ResNet
/// block: its last batch norm, the shortcut and the ReLU). On plain Flex (inference, running
/// statistics) one fused pass written into `x`'s own buffer when it holds it alone (the
/// convolution's fresh output), with the same f32 arithmetic as the composed form, so the
/// values are bitwise the same; elsewhere (training, other backends) the composed form with
/// [`batch_norm`].
pub fn batch_norm_add_relu<B: Backend>(
    bn: &BatchNorm<B>,
    x: Tensor<B, 4>,
    residual: Tensor<B, 4>,
) -> Tensor<B, 4> {
    let [_, c, h, w] = x.dims();
    let usable = enabled()
        && same::<B, CpuBackend>()
        && x.dtype() == DType::F32
        && residual.dtype() == DType::F32
        && residual.dims() == x.dims()
        && bn.gamma.val().dims() == [c];
    if usable {
        if let Some((scale, shift)) = inference_affine(bn) {
            count_call();
            let x = primitive(conv::<_, Tensor<CpuBackend, 4>>(x));
            let r = primitive(conv::<_, Tensor<CpuBackend, 4>>(residual));
            let _scope = super::scope("cbw_batch_norm_add_relu", &x);
            let rv = values(&r).expect("f32");
            let plane = h * w;
            let y = super::update_values(x, plane, |p, o| {
                let (s, t) = (scale[p % c], shift[p % c]);
                let r = &rv[p * plane..][..o.len()];
                for (o, &r) in o.iter_mut().zip(r) {
                    *o = (*o * s + t + r).max(0.0);
                }
            });
            return conv(from_primitive::<CpuBackend, 4>(y));
        }
    }
    burn::tensor::activation::relu(batch_norm(bn, x) + residual)
}

/// The optional ReLU of the fused pass.
#[inline(always)]
fn activate(y: f32, relu: bool) -> f32 {
    if relu {
        y.max(0.0)
    } else {
        y
    }
}

/// Per-channel mean and biased variance of `[n, c, h, w]` (f64, two passes).
fn statistics(x: &[f32], [n, c, h, w]: [usize; 4]) -> (Vec<f64>, Vec<f64>) {
    let plane = h * w;
    let count = (n * plane) as f64;
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let planes = || (0..n).map(move |i| &x[(i * c + ch) * plane..][..plane]);
            let mean = planes()
                .map(|p| p.iter().map(|&v| v as f64).sum::<f64>())
                .sum::<f64>()
                / count;
            let var = planes()
                .map(|p| {
                    p.iter()
                        .map(|&v| {
                            let d = v as f64 - mean;
                            d * d
                        })
                        .sum::<f64>()
                })
                .sum::<f64>()
                / count;
            (mean, var)
        })
        .unzip()
}

/// The training forward as one autodiff node over `(x, γ, β)`; also returns the batch
/// statistics (mean, biased variance) for the running ones.
fn train_forward(
    x: Tensor<CpuTrainBackend, 4>,
    gamma: Tensor<CpuTrainBackend, 1>,
    beta: Tensor<CpuTrainBackend, 1>,
    epsilon: f64,
    relu: bool,
) -> (Tensor<CpuTrainBackend, 4>, Vec<f64>, Vec<f64>) {
    let (x, gamma, beta) = (primitive(x), primitive(gamma), primitive(beta));
    let dims = dims4(&x.primitive).unwrap_or_else(|| unreachable!("a rank-4 tensor"));
    let _scope = super::scope(profile_name(relu), &x.primitive);
    let [n, c, h, w] = dims;
    let xv = values(&x.primitive).expect("f32");
    let g = values(&gamma.primitive).expect("f32").into_owned();
    let b = values(&beta.primitive).expect("f32").into_owned();
    let (mean, var) = statistics(&xv, dims);
    let inv_std: Vec<f64> = var.iter().map(|v| 1.0 / (v + epsilon).sqrt()).collect();
    let plane = h * w;
    // y = x·s + t per channel, in f32 (the backward recomputes the ReLU's mask the same way).
    let (scale, shift): (Vec<f32>, Vec<f32>) = (0..c)
        .map(|ch| {
            let s = g[ch] as f64 * inv_std[ch];
            (s as f32, (b[ch] as f64 - mean[ch] * s) as f32)
        })
        .unzip();
    let mut out = vec![0f32; n * c * plane];
    out.par_chunks_mut(plane.max(1))
        .zip(xv.par_chunks(plane.max(1)))
        .enumerate()
        .for_each(|(p, (o, src))| {
            let (s, t) = (scale[p % c], shift[p % c]);
            for (o, &v) in o.iter_mut().zip(src) {
                *o = activate(v * s + t, relu);
            }
        });
    let y = super::flex_tensor(out, dims);
    drop(xv);
    let node = match BatchNormBackward
        .prepare::<NoCheckpointing>([x.node.clone(), gamma.node.clone(), beta.node.clone()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish(
            BatchNormState {
                x: x.primitive,
                gamma: g,
                mean: mean.clone(),
                inv_std,
                relu: relu.then_some((scale, shift)),
            },
            y,
        ),
        OpsKind::UnTracked(prep) => prep.finish(y),
    };
    (from_primitive(node), mean, var)
}

/// What the backward needs: the input, γ and the batch statistics.
#[derive(Debug, Clone)]
struct BatchNormState {
    x: FlexTensor,
    gamma: Vec<f32>,
    mean: Vec<f64>,
    inv_std: Vec<f64>,
    /// With the fused ReLU: the forward's per-channel `(s, t)`, `y = x·s + t`.
    relu: Option<(Vec<f32>, Vec<f32>)>,
}

#[derive(Debug)]
struct BatchNormBackward;

/// The fused batch norm's name in the op profile.
fn profile_name(relu: bool) -> &'static str {
    if relu {
        "cbw_batch_norm_relu"
    } else {
        "cbw_batch_norm"
    }
}

impl Backward<Flex, 3> for BatchNormBackward {
    type State = BatchNormState;

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_g, node_b] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let s = ops.state;
        let dims = dims4(&s.x).unwrap_or_else(|| unreachable!("a rank-4 tensor"));
        let _scope = super::scope(profile_name(s.relu.is_some()), &s.x);
        let (dx, dgamma, dbeta) = backward(
            &values(&s.x).expect("f32"),
            &values(&grad).expect("f32"),
            &s.gamma,
            &s.mean,
            &s.inv_std,
            s.relu.as_ref().map(|(a, b)| (a.as_slice(), b.as_slice())),
            dims,
        );
        let c = dims[1];
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, super::flex_tensor(dx, dims));
        }
        let vec1 = |v: Vec<f32>| FlexTensor::from_data(TensorData::new(v, [c]));
        if let Some(node) = node_g {
            grads.register::<Flex>(node.id, vec1(dgamma));
        }
        if let Some(node) = node_b {
            grads.register::<Flex>(node.id, vec1(dbeta));
        }
    }
}

/// The backward over row-major buffers: `(dx, dγ, dβ)`. With `relu = Some((s, t))` the output
/// gradient first passes the ReLU: zero where the forward's `x·s + t <= 0`.
pub(crate) fn backward(
    x: &[f32],
    dy: &[f32],
    gamma: &[f32],
    mean: &[f64],
    inv_std: &[f64],
    relu: Option<(&[f32], &[f32])>,
    [n, c, h, w]: [usize; 4],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let plane = h * w;
    let count = (n * plane) as f64;
    // The output gradient after the optional ReLU (zero where the forward's x·s + t <= 0),
    // evaluated inside both passes rather than stored.
    let passed = |ch: usize, g: f32, v: f32| match relu {
        Some((s, t)) if v * s[ch] + t[ch] > 0.0 => g,
        Some(_) => 0.0,
        None => g,
    };
    // Σ dy and Σ dy·x̂ per channel.
    let (sum_dy, sum_dy_xhat): (Vec<f64>, Vec<f64>) = (0..c)
        .into_par_iter()
        .map(|ch| {
            let (mut a, mut b) = (0f64, 0f64);
            for i in 0..n {
                let o = (i * c + ch) * plane;
                for (&g, &v) in dy[o..o + plane].iter().zip(&x[o..o + plane]) {
                    let g = passed(ch, g, v);
                    a += g as f64;
                    b += g as f64 * (v as f64 - mean[ch]) * inv_std[ch];
                }
            }
            (a, b)
        })
        .unzip();
    let mut dx = vec![0f32; n * c * plane];
    dx.par_chunks_mut(plane.max(1))
        .enumerate()
        .for_each(|(p, d)| {
            let ch = p % c;
            let o = p * plane;
            let k = gamma[ch] as f64 * inv_std[ch];
            let (mdy, mdyx) = (sum_dy[ch] / count, sum_dy_xhat[ch] / count);
            for ((d, &g), &v) in d.iter_mut().zip(&dy[o..o + plane]).zip(&x[o..o + plane]) {
                let g = passed(ch, g, v);
                let xhat = (v as f64 - mean[ch]) * inv_std[ch];
                *d = (k * (g as f64 - mdy - xhat * mdyx)) as f32;
            }
        });
    (
        dx,
        sum_dy_xhat.iter().map(|&v| v as f32).collect(),
        sum_dy.iter().map(|&v| v as f32).collect(),
    )
}
