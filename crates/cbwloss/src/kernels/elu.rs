//! ELU (α = 1), `x` for `x > 0` and `e^x - 1` otherwise (the depth decoder's activation,
//! [`crate::models::elu`]), as one fused op with its backward.
//!
//! The composed form `relu(x) + exp(min(x, 0)) - 1` is five passes forward (a ReLU, a clamp, an
//! exponential, an addition, a subtraction) and as many backward, where burn's exponential
//! recomputes `e^x` from its input. Here the forward is one pass (the exponential, a
//! vectorisable polynomial, [`exp_nonpositive`], only used where `x <= 0`) and keeps its
//! output `y`; the backward is one pass `dx = dy·(y > 0 ? 1 : y + 1)`,
//! `y + 1 = e^x` on the negative side. Both are split over rayon threads in fixed chunks, so
//! the result does not depend on the thread count.

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_autodiff::{
    checkpoint::{base::Checkpointer, strategy::NoCheckpointing},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use super::{conv, count_call, enabled, from_primitive, primitive, same, scope, values};
use crate::{CpuBackend, CpuTrainBackend};

/// Elements per parallel task.
const CHUNK: usize = 1 << 15;

/// `e^x` for `x <= 0` without a library call, so a loop over it vectorises: Cephes' `expf`
/// (range reduction `x = n·ln 2 + r` with `n` rounded by the 1.5·2²³ trick, a degree-5
/// polynomial for `e^r` on `|r| <= ln 2 / 2`, `2^n` assembled in the exponent bits). Within
/// 2 ulp of `f32::exp` on `[-87, 0]`; inputs below -87 give `e^-87` (~1.6e-38), whose
/// `e^x - 1` is -1 in f32 as the exact value's is.
#[inline(always)]
pub(crate) fn exp_nonpositive(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2^23
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 0.0);
    let n = (x * LOG2E + ROUND) - ROUND; // round(x / ln 2), an integer in [-126, 0]
    let r = x - n * C1 - n * C2;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    e * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// The fused ELU when `B` is a CPU backend this module serves and `x` holds f32; otherwise
/// `x` comes back for the composed path. Any shape; differentiable.
pub fn try_elu<B: Backend, const D: usize>(x: Tensor<B, D>) -> Result<Tensor<B, D>, Tensor<B, D>> {
    if !(enabled() && x.dtype() == DType::F32) {
        return Err(x);
    }
    if same::<B, CpuTrainBackend>() {
        count_call();
        let x = primitive(conv::<_, Tensor<CpuTrainBackend, D>>(x));
        let out = match EluBackward
            .prepare::<NoCheckpointing>([x.node.clone()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let y = forward(x.primitive);
                prep.finish(y.clone(), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward(x.primitive)),
        };
        return Ok(conv(from_primitive::<CpuTrainBackend, D>(out)));
    }
    if same::<B, CpuBackend>() {
        count_call();
        let x = primitive(conv::<_, Tensor<CpuBackend, D>>(x));
        return Ok(conv(from_primitive::<CpuBackend, D>(forward(x))));
    }
    Err(x)
}

/// `elu(x)` of an f32 Flex tensor, contiguous, in `x`'s shape: written into `x`'s own buffer
/// when it holds it alone (a convolution's fresh output; the backward needs only `y`).
fn forward(x: FlexTensor) -> FlexTensor {
    let _scope = scope("cbw_elu", &x);
    super::update_values(x, CHUNK, |_, y| {
        for y in y {
            let x = *y;
            let e = exp_nonpositive(x) - 1.0;
            *y = if x > 0.0 { x } else { e };
        }
    })
}

/// The autodiff node of the fused ELU: keeps the output.
#[derive(Debug)]
struct EluBackward;

impl Backward<Flex, 1> for EluBackward {
    type State = FlexTensor;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let Some(node) = node_x else {
            return;
        };
        let y = ops.state;
        let dx = {
            let _scope = scope("cbw_elu", &y);
            let (vy, vg) = (values(&y).expect("f32"), values(&grad).expect("f32"));
            let mut dx = vec![0f32; vy.len()];
            dx.par_chunks_mut(CHUNK)
                .zip(vy.par_chunks(CHUNK).zip(vg.par_chunks(CHUNK)))
                .for_each(|(dx, (y, g))| {
                    for ((dx, &y), &g) in dx.iter_mut().zip(y).zip(g) {
                        *dx = if y > 0.0 { g } else { g * (y + 1.0) };
                    }
                });
            FlexTensor::from_data(burn::tensor::TensorData::new(
                dx,
                y.layout().shape().clone(),
            ))
        };
        grads.register::<Flex>(node.id, dx);
    }
}
