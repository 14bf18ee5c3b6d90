//! Reflection padding by one pixel on each side (`x.pad((1, 1, 1, 1), PadMode::Reflect)`, the
//! depth decoder's before every 3x3 convolution) as one fused op with its backward.
//!
//! Composed from burn's ops the padding is a zero buffer plus five slice assignments forward and
//! as many zero buffers, slices and additions backward, each a pass over the full-resolution
//! activations; here it is one pass each way, parallel over the `N·C` planes. Output `(i, j)` of
//! `[N, C, H+2, W+2]` reads input `(r(i-1, H), r(j-1, W))` with `r(-1, n) = 1`, `r(n, n) = n-2`
//! and `r(k, n) = k` otherwise; the backward adds each output gradient into the input pixel it
//! read (border rows and columns land twice on the second and the second-to-last ones).

use std::mem::MaybeUninit;

use burn::tensor::{backend::Backend, ops::PadMode, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, values};

/// Reflection padding by 1 on every side: `[N, C, H, W]` to `[N, C, H+2, W+2]` (H, W >= 2).
/// One fused op on the CPU backends (f32), burn's composed padding elsewhere
/// ([`reflection_pad1_reference`]).
pub fn reflection_pad1<B: Backend>(x: Tensor<B, 4>) -> Tensor<B, 4> {
    let [_, _, h, w] = x.dims();
    let usable = h >= 2 && w >= 2 && x.dtype() == DType::F32;
    match super::run_unary::<B, Pad1>(usable, x) {
        Ok(p) => p,
        Err(x) => reflection_pad1_reference(x),
    }
}

/// [`reflection_pad1`] composed from burn's ops (the reference of the fused kernel): burn's
/// reflection padding for f32; for other float types the same padding from slices and
/// concatenations, because burn 0.21's padding builds its buffer in f32 whatever the input's
/// type (on Flex an f64 input panics: "dtype mismatch (expected F64, got F32)").
pub fn reflection_pad1_reference<B: Backend>(x: Tensor<B, 4>) -> Tensor<B, 4> {
    if x.dtype() == DType::F32 {
        return x.pad((1, 1, 1, 1), PadMode::Reflect);
    }
    let [_, _, h, w] = x.dims();
    let rows = Tensor::cat(
        vec![x.clone().narrow(2, 1, 1), x.clone(), x.narrow(2, h - 2, 1)],
        2,
    );
    Tensor::cat(
        vec![
            rows.clone().narrow(3, 1, 1),
            rows.clone(),
            rows.narrow(3, w - 2, 1),
        ],
        3,
    )
}

/// The fused op for [`super::run_unary`].
#[derive(Debug)]
struct Pad1;

impl super::UnaryKernel for Pad1 {
    const NAME: &'static str = "cbw_reflection_pad";

    fn forward(x: &FlexTensor) -> FlexTensor {
        let [n, c, h, w] = dims4(x).expect("rank 4");
        let v = values(x).expect("f32");
        flex_tensor(forward(&v, [n, c, h, w]), [n, c, h + 2, w + 2])
    }

    fn backward(input_dims: [usize; 4], grad: &FlexTensor) -> FlexTensor {
        let g = values(grad).expect("f32");
        flex_tensor(backward(&g, input_dims), input_dims)
    }
}

/// The input index that output index `k` (0..n+2) of a side of length `n` reads.
#[inline]
pub(crate) fn reflect(k: usize, n: usize) -> usize {
    if k == 0 {
        1
    } else if k == n + 1 {
        n - 2
    } else {
        k - 1
    }
}

/// Forward over a row-major `[n, c, h, w]` buffer; returns `[n, c, h+2, w+2]` (not zeroed
/// first: [`pad_plane`] writes every element).
pub(crate) fn forward(x: &[f32], [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    let (plane, out_plane) = (h * w, (h + 2) * (w + 2));
    let len = n * c * out_plane;
    let mut out: Vec<f32> = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(out_plane.max(1))
        .zip(x.par_chunks(plane.max(1)))
        .for_each(|(o, src)| pad_plane(src, h, w, o));
    // SAFETY: the chunks cover the first `len` elements and `pad_plane` writes each in full.
    unsafe { out.set_len(len) };
    out
}

/// One `[h, w]` plane `src` padded into `dst`, `[h + 2, w + 2]`, every element written (`h`,
/// `w` >= 2).
pub(crate) fn pad_plane(src: &[f32], h: usize, w: usize, dst: &mut [MaybeUninit<f32>]) {
    let out_w = w + 2;
    for i in 0..h + 2 {
        let row = &src[reflect(i, h) * w..][..w];
        let d = &mut dst[i * out_w..][..out_w];
        for (d, &v) in d[1..=w].iter_mut().zip(row) {
            d.write(v);
        }
        d[0].write(row[1]);
        d[w + 1].write(row[w - 2]);
    }
}

/// Backward: `grad` `[n, c, h+2, w+2]` to the input's gradient `[n, c, h, w]`.
pub(crate) fn backward(grad: &[f32], [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    let (plane, out_w) = (h * w, w + 2);
    let out_plane = (h + 2) * out_w;
    let mut gx = vec![0f32; n * c * plane];
    gx.par_chunks_mut(plane.max(1))
        .zip(grad.par_chunks(out_plane.max(1)))
        .for_each(|(d, g)| fold_plane(g, h, w, d));
    gx
}

/// One padded plane's gradient `g`, `[h + 2, w + 2]`, added into the zeroed `[h, w]` plane `d`:
/// each element into the input pixel it read, row by row.
pub(crate) fn fold_plane(g: &[f32], h: usize, w: usize, d: &mut [f32]) {
    let out_w = w + 2;
    for i in 0..h + 2 {
        let grow = &g[i * out_w..][..out_w];
        let drow = &mut d[reflect(i, h) * w..][..w];
        for (dv, gv) in drow.iter_mut().zip(&grow[1..=w]) {
            *dv += gv;
        }
        drow[1] += grow[0];
        drow[w - 2] += grow[w + 1];
    }
}
