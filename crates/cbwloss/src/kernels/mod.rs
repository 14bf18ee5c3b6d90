//! Fused CPU kernels: the loss's hot paths with hand-written backward passes, and AdamW.
//!
//! The CbwLoss evaluates, per training step, 16 warp directions (4 scales x 2 references x 2
//! directions at batch 2, 3-frame snippets), each with a bilinear sampling of the image, the
//! depth and the flow, and a photometric error (SSIM + Charbonnier). Composed from burn's tensor
//! ops, each of those is dozens of autodiff nodes (grid_sample alone becomes gathers, a
//! scatter-add and its zero buffers in the backward), and on the CPU their bookkeeping costs more
//! than their arithmetic. Here each is one node whose forward and backward are direct loops over
//! the f32 buffers, parallel over images or image planes (rayon). [`smoothness`] does the same
//! for the edge-aware smoothness of the depth and the stem features (its differences were
//! slices whose backward zero-filled full-size buffers), [`feature_error`] for the feature
//! perception error, [`warp`] for the camera-flow warp (back-projection, rigid motion,
//! projection and in-view mask: one node per result instead of 25-odd matmuls, narrows,
//! permutes and comparisons per warp). [`adamw::FusedAdamW`] does
//! the same for the optimiser step (one pass per parameter, in place). [`pad::reflection_pad1`] (the depth
//! decoder's reflection padding: one pass each way instead of a zero buffer and five slice
//! assignments forward and back) and [`batch_norm::batch_norm`] (the encoders' batch
//! normalisation, with the ReLU that follows it where there is one: two passes each way instead
//! of a dozen) and [`elu`] (the decoder's activation: one pass each way instead of five) and
//! [`upsample::upsample_cat_pad`] (the decoder's nearest upsampling, skip concatenation and
//! padding: one pass each way instead of three) do the same for the networks. At inference the
//! batch norm (with the block's residual addition and ReLU,
//! [`batch_norm::batch_norm_add_relu`]) and the ELU write into their input's buffer when they
//! hold it alone ([`update_values`]), a convolution's fresh output.
//!
//! **Dispatch.** The callers stay generic over `B: Backend`
//! ([`crate::geometry::bilinear_sample`], [`crate::losses::photometric::photometric_error`]).
//! They hand their tensors here first; when `B` is the CPU training backend `Autodiff<Flex>`
//! ([`crate::CpuTrainBackend`]) or plain `Flex` ([`crate::CpuBackend`], validation and inference)
//! and the tensors hold f32, the fused kernel runs; for any other backend (CUDA) or dtype the
//! caller's composed reference runs. The backend test is a `TypeId` comparison through
//! [`std::any::Any`], so no extra trait bound spreads through the code.
//!
//! **Reference paths.** [`set_enabled`]`(false)` (or `CBW_FUSED=0` in the environment) makes
//! every call take the composed path; `cbw bench --no-fused` uses it to measure what the kernels
//! buy, and `tests/all/kernels.rs` compares values and gradients of both paths.

pub mod adamw;
pub mod batch_norm;
pub mod elu;
pub mod feature_error;
pub mod infer_conv;
pub mod pad;
pub mod photometric;
pub mod sample;
pub mod smoothness;
pub mod upsample;
pub mod warp;

use std::any::Any;
use std::sync::atomic::{AtomicU8, Ordering};

use burn::tensor::{backend::Backend, Tensor, TensorPrimitive};
use burn_autodiff::{
    checkpoint::{base::Checkpointer, strategy::NoCheckpointing},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
};
use burn_flex::{Flex, FlexTensor};
use rayon::prelude::*;

use crate::{CpuBackend, CpuTrainBackend};

/// 0 = not read yet, 1 = on, 2 = off.
static STATE: AtomicU8 = AtomicU8::new(0);

/// Turns the fused kernels on or off for the whole process (on by default; `CBW_FUSED=0` in the
/// environment starts with them off).
pub fn set_enabled(on: bool) {
    STATE.store(if on { 1 } else { 2 }, Ordering::Relaxed);
}

thread_local! {
    /// A per-thread override of the process-wide switch (see [`with_fused`]).
    static OVERRIDE: std::cell::Cell<Option<bool>> = const { std::cell::Cell::new(None) };
}

/// Runs `f` with the fused kernels on or off for the calling thread only (the op dispatch
/// happens on the thread that builds the graph), whatever the process-wide switch says; tests
/// use it to compare both paths while other tests run.
pub fn with_fused<R>(on: bool, f: impl FnOnce() -> R) -> R {
    let previous = OVERRIDE.with(|o| o.replace(Some(on)));
    let result = f();
    OVERRIDE.with(|o| o.set(previous));
    result
}

/// Whether the fused kernels are used (see [`set_enabled`], [`with_fused`]).
pub fn enabled() -> bool {
    if let Some(on) = OVERRIDE.with(|o| o.get()) {
        return on;
    }
    match STATE.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            let on = std::env::var("CBW_FUSED").map_or(true, |v| v.trim() != "0");
            set_enabled(on);
            on
        }
    }
}

thread_local! {
    static CALLS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many fused passes (forward ops and optimiser steps) the calling thread dispatched
/// (tests use it to prove which path was taken; per thread, so tests running in parallel do
/// not count each other's calls).
pub fn fused_calls() -> u64 {
    CALLS.with(|c| c.get())
}

pub(crate) fn count_call() {
    CALLS.with(|c| c.set(c.get() + 1));
}

/// The sign, 0 at 0 (burn's `abs` backward).
#[inline]
pub(crate) fn sign(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// A gradient buffer that may be skipped, split into `count` chunks of `len` values for a
/// parallel loop: `Some` chunks of `v`, or `count` `None`s when the gradient is not needed.
pub(crate) fn optional_chunks(
    v: Option<&mut Vec<f32>>,
    count: usize,
    len: usize,
) -> Vec<Option<&mut [f32]>> {
    match v {
        Some(v) => v.chunks_mut(len.max(1)).map(Some).collect(),
        None => (0..count).map(|_| None).collect(),
    }
}

/// Whether the backend types `B` and `T` are the same type.
pub(crate) fn same<B: 'static, T: 'static>() -> bool {
    std::any::TypeId::of::<B>() == std::any::TypeId::of::<T>()
}

/// Whether `B` is a backend the fused kernels serve (the CPU training backend or plain Flex).
pub fn serves<B: 'static>() -> bool {
    same::<B, CpuTrainBackend>() || same::<B, CpuBackend>()
}

/// Moves `v` into type `T`; only called after [`same`] said that `S` is `T`.
pub(crate) fn conv<S: 'static, T: 'static>(v: S) -> T {
    let mut slot = Some(v);
    (&mut slot as &mut dyn Any)
        .downcast_mut::<Option<T>>()
        .and_then(Option::take)
        .unwrap_or_else(|| unreachable!("conv is only called on identical types"))
}

/// The f32 values of a Flex tensor in row-major order: borrowed when the tensor is contiguous,
/// else one contiguous copy (kept as a Flex tensor, so the values are copied once).
pub(crate) fn values(t: &FlexTensor) -> Option<Values<'_>> {
    if let Some(s) = t.as_slice::<f32>() {
        if s.len() == t.layout().num_elements() {
            return Some(Values::Borrowed(s));
        }
    }
    let c = t.to_contiguous();
    c.as_slice::<f32>()?;
    Some(Values::Copied(c))
}

/// What [`values`] returns: a tensor's f32 values in row-major order.
pub(crate) enum Values<'a> {
    /// The tensor's own buffer.
    Borrowed(&'a [f32]),
    /// A contiguous copy of a strided tensor.
    Copied(FlexTensor),
}

impl Values<'_> {
    /// The values as an owned vector (one copy).
    pub(crate) fn into_owned(self) -> Vec<f32> {
        self.to_vec()
    }
}

impl std::ops::Deref for Values<'_> {
    type Target = [f32];

    fn deref(&self) -> &[f32] {
        match self {
            Values::Borrowed(s) => s,
            Values::Copied(t) => t
                .as_slice::<f32>()
                .unwrap_or_else(|| unreachable!("checked when the copy was made")),
        }
    }
}

/// Opens a scope of burn-flex's op profile (`cbw bench --profile-ops`) for a fused kernel, keyed
/// by the shape of its first input, so the profile names the kernels' time instead of counting
/// it outside the backend's ops. Free when the profile is off (one relaxed atomic load).
pub(crate) fn scope(name: &'static str, t: &FlexTensor) -> burn_flex::profile::Scope {
    burn_flex::profile::Scope::new(name, || burn_flex::profile::shape_of(t))
}

/// `f(index, chunk)` over the f32 values of `x` in consecutive chunks of `chunk` elements (the
/// last may be shorter), in parallel, and `x` with the new values. In place when `x` holds its
/// buffer alone and is contiguous (an op's fresh output: no allocation and no second buffer);
/// otherwise on a contiguous copy, so `x`'s other holders keep their values. Each chunk is
/// computed alone at a fixed boundary, so the result does not depend on the thread count.
pub(crate) fn update_values(
    mut x: FlexTensor,
    chunk: usize,
    f: impl Fn(usize, &mut [f32]) + Sync + Send,
) -> FlexTensor {
    let span = x.layout().contiguous_offsets();
    let (start, end) = match span {
        Some(span) if x.is_unique() && x.dtype() == burn::tensor::DType::F32 => span,
        _ => {
            let shape = x.layout().shape().clone();
            let v = values(&x)
                .unwrap_or_else(|| unreachable!("an f32 tensor, checked by the callers"))
                .into_owned();
            x = FlexTensor::from_data(burn::tensor::TensorData::new(v, shape));
            (0, x.layout().num_elements())
        }
    };
    let data = x
        .try_storage_mut::<f32>()
        .unwrap_or_else(|| unreachable!("held alone: checked or just made"));
    data[start..end]
        .par_chunks_mut(chunk.max(1))
        .enumerate()
        .for_each(|(i, c)| f(i, c));
    x
}

/// A contiguous f32 Flex tensor of `shape` holding `data`.
pub(crate) fn flex_tensor(data: Vec<f32>, shape: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(burn::tensor::TensorData::new(data, shape))
}

/// The shape of a rank-4 Flex tensor.
pub(crate) fn dims4(t: &FlexTensor) -> Option<[usize; 4]> {
    let s = t.layout().shape();
    (s.num_dims() == 4).then(|| [s[0], s[1], s[2], s[3]])
}

/// The float primitive of a tensor (quantized tensors are not used by this crate).
pub(crate) fn primitive<B: burn::tensor::backend::Backend, const D: usize>(
    t: Tensor<B, D>,
) -> B::FloatTensorPrimitive {
    t.into_primitive().tensor()
}

/// A tensor from its float primitive.
pub(crate) fn from_primitive<B: burn::tensor::backend::Backend, const D: usize>(
    p: B::FloatTensorPrimitive,
) -> Tensor<B, D> {
    Tensor::from_primitive(TensorPrimitive::Float(p))
}

/// A fused op of two rank-4 inputs on Flex f32 tensors: its forward and its backward.
pub(crate) trait BinaryKernel: std::fmt::Debug + Send + 'static {
    /// The kernel's name in the op profile (`cbw_...`).
    const NAME: &'static str;
    /// The output of `(x, y)`.
    fn forward(x: &FlexTensor, y: &FlexTensor) -> FlexTensor;
    /// The gradients `(dx, dy)` from the output's gradient; `need[k]` says whether input `k`
    /// takes part in the graph (a kernel may skip, and return `None` for, a gradient nobody
    /// reads: the frames the losses sample are data).
    fn backward(
        x: &FlexTensor,
        y: &FlexTensor,
        grad: &FlexTensor,
        need: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>);
}

/// The autodiff node of a [`BinaryKernel`]: keeps both inputs for the backward.
#[derive(Debug)]
struct KernelBackward<K>(std::marker::PhantomData<K>);

impl<K: BinaryKernel> Backward<Flex, 2> for KernelBackward<K> {
    type State = (FlexTensor, FlexTensor);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_y] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        let (x, y) = ops.state;
        let need = [node_x.is_some(), node_y.is_some()];
        let (gx, gy) = {
            let _scope = scope(K::NAME, &x);
            K::backward(&x, &y, &grad, need)
        };
        if let (Some(node), Some(gx)) = (node_x, gx) {
            grads.register::<Flex>(node.id, gx);
        }
        if let (Some(node), Some(gy)) = (node_y, gy) {
            grads.register::<Flex>(node.id, gy);
        }
    }
}

/// Runs kernel `K` when `usable` (the caller's shape and dtype checks) and `B` is the CPU
/// training backend (as one autodiff node) or plain Flex; otherwise hands the inputs back.
#[allow(clippy::type_complexity)]
pub(crate) fn run_binary<B: Backend, K: BinaryKernel>(
    usable: bool,
    x: Tensor<B, 4>,
    y: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let usable = usable && enabled();
    if usable && same::<B, CpuTrainBackend>() {
        count_call();
        let (x, y) = (
            primitive(conv::<_, Tensor<CpuTrainBackend, 4>>(x)),
            primitive(conv::<_, Tensor<CpuTrainBackend, 4>>(y)),
        );
        let out = match KernelBackward::<K>(std::marker::PhantomData)
            .prepare::<NoCheckpointing>([x.node.clone(), y.node.clone()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward_binary::<K>(&x.primitive, &y.primitive);
                prep.finish((x.primitive, y.primitive), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(forward_binary::<K>(&x.primitive, &y.primitive))
            }
        };
        return Ok(conv(from_primitive::<CpuTrainBackend, 4>(out)));
    }
    if usable && same::<B, CpuBackend>() {
        count_call();
        let (x, y) = (
            primitive(conv::<_, Tensor<CpuBackend, 4>>(x)),
            primitive(conv::<_, Tensor<CpuBackend, 4>>(y)),
        );
        return Ok(conv(from_primitive::<CpuBackend, 4>(forward_binary::<K>(
            &x, &y,
        ))));
    }
    Err((x, y))
}

/// `K`'s forward inside its profile scope.
fn forward_binary<K: BinaryKernel>(x: &FlexTensor, y: &FlexTensor) -> FlexTensor {
    let _scope = scope(K::NAME, x);
    K::forward(x, y)
}

/// `K`'s forward inside its profile scope.
fn forward_unary<K: UnaryKernel>(x: &FlexTensor) -> FlexTensor {
    let _scope = scope(K::NAME, x);
    K::forward(x)
}

/// A fused op of one rank-4 input on Flex f32 tensors whose backward needs only the input's
/// shape: its forward and its backward.
pub(crate) trait UnaryKernel: std::fmt::Debug + Send + 'static {
    /// The kernel's name in the op profile (`cbw_...`).
    const NAME: &'static str;
    /// The output of `x`.
    fn forward(x: &FlexTensor) -> FlexTensor;
    /// The input's gradient from the output's gradient (`input_dims`: the input's shape).
    fn backward(input_dims: [usize; 4], grad: &FlexTensor) -> FlexTensor;
}

/// The autodiff node of a [`UnaryKernel`]: keeps the input's shape for the backward.
#[derive(Debug)]
struct UnaryKernelBackward<K>(std::marker::PhantomData<K>);

impl<K: UnaryKernel> Backward<Flex, 1> for UnaryKernelBackward<K> {
    type State = [usize; 4];

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let grad = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node_x {
            let gx = {
                let _scope = scope(K::NAME, &grad);
                K::backward(ops.state, &grad)
            };
            grads.register::<Flex>(node.id, gx);
        }
    }
}

/// Runs kernel `K` when `usable` (the caller's shape and dtype checks) and `B` is the CPU
/// training backend (as one autodiff node) or plain Flex; otherwise hands the input back.
pub(crate) fn run_unary<B: Backend, K: UnaryKernel>(
    usable: bool,
    x: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, Tensor<B, 4>> {
    let usable = usable && enabled();
    if usable && same::<B, CpuTrainBackend>() {
        count_call();
        let x = primitive(conv::<_, Tensor<CpuTrainBackend, 4>>(x));
        let dims = dims4(&x.primitive).unwrap_or_else(|| unreachable!("a rank-4 tensor"));
        let out = match UnaryKernelBackward::<K>(std::marker::PhantomData)
            .prepare::<NoCheckpointing>([x.node.clone()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let out = forward_unary::<K>(&x.primitive);
                prep.finish(dims, out)
            }
            OpsKind::UnTracked(prep) => prep.finish(forward_unary::<K>(&x.primitive)),
        };
        return Ok(conv(from_primitive::<CpuTrainBackend, 4>(out)));
    }
    if usable && same::<B, CpuBackend>() {
        count_call();
        let x = primitive(conv::<_, Tensor<CpuBackend, 4>>(x));
        return Ok(conv(from_primitive::<CpuBackend, 4>(forward_unary::<K>(
            &x,
        ))));
    }
    Err(x)
}
