//! AdamW as one pass over each parameter, updating the parameter and both moments in place.
//!
//! Burn's `AdamW` builds every update from about a dozen whole-tensor ops (each a new buffer):
//! on the CPU that is a third of a small model's optimiser time in allocation and memory
//! traffic. [`FusedAdamW`] keeps burn's formula and state record exactly (so checkpoints are the
//! same files) and, on Flex with f32 tensors, runs it as one loop, parallel over chunks, writing
//! into the parameter and moment buffers when they are not shared (a copy otherwise). Any other
//! backend, dtype or AMSGrad state goes to burn's `AdamW`.
//!
//! The update (burn 0.21's `AdamW`, step `t` counted from 1):
//! `m = β1·m + (1-β1)·g`, `v = β2·v + (1-β2)·g²`,
//! `p = p·(1 - lr·λ) - lr · (m / (1-β1^t)) / (sqrt(v / (1-β2^t)) + ε)`.

use burn::{
    optim::{AdamW, AdamWConfig, AdamWState, AdaptiveMomentumState, LearningRate, SimpleOptimizer},
    tensor::{backend::Backend, DType, Device, Tensor},
};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{conv, from_primitive, primitive, same, values};
use crate::CpuBackend;

/// AdamW with burn's semantics and state, fused on the CPU (see the module docs).
#[derive(Clone, Debug)]
pub struct FusedAdamW {
    hyper: AdamWHyper,
}

#[derive(Clone, Copy, Debug)]
struct AdamWHyper {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    weight_decay: f32,
}

impl FusedAdamW {
    /// AdamW with these hyper-parameters (no AMSGrad, no cautious weight decay).
    pub fn new(beta_1: f32, beta_2: f32, epsilon: f32, weight_decay: f32) -> Self {
        Self {
            hyper: AdamWHyper {
                beta_1,
                beta_2,
                epsilon,
                weight_decay,
            },
        }
    }

    /// Burn's `AdamW` with the same hyper-parameters (the reference path).
    pub fn reference(&self) -> AdamW {
        let h = self.hyper;
        AdamWConfig::new()
            .with_beta_1(h.beta_1)
            .with_beta_2(h.beta_2)
            .with_epsilon(h.epsilon)
            .with_weight_decay(h.weight_decay)
            .build()
    }
}

impl<B: Backend> SimpleOptimizer<B> for FusedAdamW {
    type State<const D: usize> = AdamWState<B, D>;

    fn step<const D: usize>(
        &self,
        lr: LearningRate,
        tensor: Tensor<B, D>,
        grad: Tensor<B, D>,
        state: Option<Self::State<D>>,
    ) -> (Tensor<B, D>, Option<Self::State<D>>) {
        let usable = super::enabled()
            && same::<B, CpuBackend>()
            && tensor.dtype() == DType::F32
            && grad.dtype() == DType::F32
            && state.as_ref().is_none_or(|s| {
                s.momentum.max_moment_2.is_none()
                    && s.momentum.moment_1.dtype() == DType::F32
                    && s.momentum.moment_2.dtype() == DType::F32
            });
        if !usable {
            return SimpleOptimizer::<B>::step(&self.reference(), lr, tensor, grad, state);
        }
        super::count_call();
        let (p, s) = step_flex::<D>(self.hyper, lr, conv(tensor), conv(grad), state.map(conv));
        (conv(p), Some(conv(s)))
    }

    fn to_device<const D: usize>(state: Self::State<D>, device: &Device<B>) -> Self::State<D> {
        <AdamW as SimpleOptimizer<B>>::to_device(state, device)
    }
}

/// The buffer of `t` for writing: itself when unshared and contiguous, else a copy.
fn writable(t: FlexTensor) -> FlexTensor {
    let c = t.to_contiguous();
    drop(t); // when `c` is `t` itself, its buffer is now unshared
    let mut t = c;
    if t.try_storage_mut::<f32>().is_some() && t.as_slice::<f32>().is_some() {
        return t;
    }
    let shape = t.layout().shape().clone();
    let data = values(&t).map(|v| v.into_owned()).unwrap_or_default();
    FlexTensor::from_data(burn::tensor::TensorData::new(data, shape))
}

fn step_flex<const D: usize>(
    h: AdamWHyper,
    lr: LearningRate,
    tensor: Tensor<CpuBackend, D>,
    grad: Tensor<CpuBackend, D>,
    state: Option<AdamWState<CpuBackend, D>>,
) -> (Tensor<CpuBackend, D>, AdamWState<CpuBackend, D>) {
    let shape = tensor.shape();
    let n = shape.num_elements();
    let (time, m, v) = match state {
        Some(s) => (
            s.momentum.time + 1,
            Some(primitive(s.momentum.moment_1)),
            Some(primitive(s.momentum.moment_2)),
        ),
        None => (1, None, None),
    };
    let zeros = || FlexTensor::zeros(shape.clone(), DType::F32);
    let mut p = writable(primitive(tensor));
    let mut m = writable(m.unwrap_or_else(zeros));
    let mut v = writable(v.unwrap_or_else(zeros));
    let g = primitive(grad);
    let g = values(&g).expect("f32 checked by the caller");

    let (b1, b2) = (h.beta_1, h.beta_2);
    let (f1, f2) = (1.0 - b1, 1.0 - b2);
    let c1 = 1f32 - b1.powi(time as i32);
    let c2 = 1f32 - b2.powi(time as i32);
    let decay = (1.0 - lr * h.weight_decay as f64) as f32;
    let lr = lr as f32;
    let eps = h.epsilon;
    const CHUNK: usize = 1 << 14;
    let ps = p.try_storage_mut::<f32>().expect("writable");
    let ms = m.try_storage_mut::<f32>().expect("writable");
    let vs = v.try_storage_mut::<f32>().expect("writable");
    ps[..n]
        .par_chunks_mut(CHUNK)
        .zip(ms[..n].par_chunks_mut(CHUNK))
        .zip(vs[..n].par_chunks_mut(CHUNK))
        .zip(g[..n].par_chunks(CHUNK))
        .for_each(|(((p, m), v), g)| {
            for i in 0..p.len() {
                let gi = g[i];
                // On the first step the moments are zeros, so this is exactly burn's `g·(1-β)`.
                let (mi, vi) = (m[i] * b1 + gi * f1, v[i] * b2 + gi * gi * f2);
                m[i] = mi;
                v[i] = vi;
                let delta = (mi / c1) / ((vi / c2).sqrt() + eps);
                p[i] = p[i] * decay - delta * lr;
            }
        });
    let state = AdamWState::new(AdaptiveMomentumState {
        time,
        moment_1: from_primitive(m),
        moment_2: from_primitive(v),
        max_moment_2: None,
    });
    (from_primitive(p), state)
}

/// `avg·d + w·(1 - d)`, the weight average's update ([`crate::train::WeightAverage`]): on Flex
/// with f32 tensors one parallel pass written into `avg`'s buffer when it is not shared (a copy
/// otherwise); burn's composed ops elsewhere. `avg`, `w`: the same shape.
pub fn blend<B: Backend, const D: usize>(
    avg: Tensor<B, D>,
    w: Tensor<B, D>,
    d: f64,
) -> Tensor<B, D> {
    let usable = super::enabled()
        && same::<B, CpuBackend>()
        && avg.dtype() == DType::F32
        && w.dtype() == DType::F32
        && avg.shape() == w.shape();
    if !usable {
        return avg.mul_scalar(d) + w.mul_scalar(1.0 - d);
    }
    super::count_call();
    let n = avg.shape().num_elements();
    let mut a = writable(primitive(conv::<_, Tensor<CpuBackend, D>>(avg)));
    let w = primitive(conv::<_, Tensor<CpuBackend, D>>(w));
    let wv = values(&w).expect("f32 checked above");
    let (d, e) = (d as f32, (1.0 - d) as f32);
    const CHUNK: usize = 1 << 14;
    let av = a.try_storage_mut::<f32>().expect("writable");
    av[..n]
        .par_chunks_mut(CHUNK)
        .zip(wv[..n].par_chunks(CHUNK))
        .for_each(|(a, w)| {
            for (a, &w) in a.iter_mut().zip(w) {
                *a = *a * d + w * e;
            }
        });
    conv(from_primitive::<CpuBackend, D>(a))
}
