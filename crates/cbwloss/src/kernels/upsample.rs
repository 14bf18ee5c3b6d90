//! The depth decoder's skip join, `reflection_pad1(cat([upsample2(x), skip], 1))` (nearest 2x
//! upsampling, concatenation with the encoder's feature of that scale, reflection padding by
//! one: the input of every `upconv(i, 1)`), as one fused op with its backward.
//!
//! Composed from burn's ops it writes three full-size tensors forward (the upsampled, the
//! concatenated and the padded one) and as many backward (the padding's fold, the split, the
//! 2x2 sums). Here it is one pass each way, parallel over the output planes, and the output is
//! not zeroed first. Output plane `c < C_x` of image `b` at `(i, j)` reads `x[b, c]` at
//! `(r(i-1, 2h)/2, r(j-1, 2w)/2)`, plane `C_x + c` reads `skip[b, c]` at
//! `(r(i-1, 2h), r(j-1, 2w))`, with the reflection `r(-1, n) = 1`, `r(n, n) = n-2`,
//! `r(k, n) = k` of [`super::pad`]. The backward folds each output plane's padding back into a
//! `[2h, 2w]` plane ([`super::pad::backward`]'s rule), which is the skip's gradient, and sums
//! it over 2x2 blocks for `x`'s.

use burn::tensor::{
    backend::Backend,
    module::interpolate,
    ops::{InterpolateMode, InterpolateOptions},
    DType, Tensor,
};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::pad::{fold_plane, pad_plane, reflect};
use super::{dims4, flex_tensor, values};

/// `reflection_pad1(cat([upsample2(x), skip], 1))` for `x`: `[N, C_x, h, w]` and `skip`:
/// `[N, C_s, 2h, 2w]` (or `reflection_pad1(upsample2(x))` without one) to
/// `[N, C_x + C_s, 2h + 2, 2w + 2]`. One fused op on the CPU backends (f32), the composed
/// [`upsample_cat_pad_reference`] elsewhere. Differentiable in both inputs.
pub fn upsample_cat_pad<B: Backend>(x: Tensor<B, 4>, skip: Option<Tensor<B, 4>>) -> Tensor<B, 4> {
    let [n, _, h, w] = x.dims();
    match skip {
        Some(skip) => {
            let [sn, _, sh, sw] = skip.dims();
            let usable = x.dtype() == DType::F32
                && skip.dtype() == DType::F32
                && [sn, sh, sw] == [n, 2 * h, 2 * w]
                && h * w > 0;
            match super::run_binary::<B, UpCatPad>(usable, x, skip) {
                Ok(y) => y,
                Err((x, skip)) => upsample_cat_pad_reference(x, Some(skip)),
            }
        }
        None => {
            let usable = x.dtype() == DType::F32 && h * w > 0;
            match super::run_unary::<B, UpPad>(usable, x) {
                Ok(y) => y,
                Err(x) => upsample_cat_pad_reference(x, None),
            }
        }
    }
}

/// [`upsample_cat_pad`] composed from burn's ops (the reference of the fused kernel).
pub fn upsample_cat_pad_reference<B: Backend>(
    x: Tensor<B, 4>,
    skip: Option<Tensor<B, 4>>,
) -> Tensor<B, 4> {
    let [_, _, h, w] = x.dims();
    let up = interpolate(
        x,
        [2 * h, 2 * w],
        InterpolateOptions::new(InterpolateMode::Nearest),
    );
    let joined = match skip {
        Some(skip) => Tensor::cat(vec![up, skip], 1),
        None => up,
    };
    super::pad::reflection_pad1_reference(joined)
}

/// The fused op with a skip feature, for [`super::run_binary`].
#[derive(Debug)]
struct UpCatPad;

impl super::BinaryKernel for UpCatPad {
    const NAME: &'static str = "cbw_upsample_cat_pad";

    fn forward(x: &FlexTensor, skip: &FlexTensor) -> FlexTensor {
        let xd = dims4(x).expect("rank 4");
        let cs = dims4(skip).expect("rank 4")[1];
        let (xv, sv) = (values(x).expect("f32"), values(skip).expect("f32"));
        forward(&xv, xd, Some((&sv, cs)))
    }

    fn backward(
        x: &FlexTensor,
        skip: &FlexTensor,
        grad: &FlexTensor,
        need: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let xd = dims4(x).expect("rank 4");
        let cs = dims4(skip).expect("rank 4")[1];
        let g = values(grad).expect("f32");
        let (gx, gs) = backward(&g, xd, cs, need);
        let [n, _, h, w] = xd;
        (gx, gs.map(|gs| flex_tensor(gs, [n, cs, 2 * h, 2 * w])))
    }
}

/// The fused op without a skip feature (the decoder's finest scale), for
/// [`super::run_unary`].
#[derive(Debug)]
struct UpPad;

impl super::UnaryKernel for UpPad {
    const NAME: &'static str = "cbw_upsample_cat_pad";

    fn forward(x: &FlexTensor) -> FlexTensor {
        let xd = dims4(x).expect("rank 4");
        let xv = values(x).expect("f32");
        forward(&xv, xd, None)
    }

    fn backward(input_dims: [usize; 4], grad: &FlexTensor) -> FlexTensor {
        let g = values(grad).expect("f32");
        backward(&g, input_dims, 0, [true, false])
            .0
            .unwrap_or_else(|| unreachable!("x's gradient was asked for"))
    }
}

/// Forward over row-major buffers: `x` `[n, cx, h, w]`, the skip `[n, cs, 2h, 2w]` with its
/// channel count; returns the `[n, cx + cs, 2h + 2, 2w + 2]` tensor.
fn forward(x: &[f32], [n, cx, h, w]: [usize; 4], skip: Option<(&[f32], usize)>) -> FlexTensor {
    let cs = skip.map_or(0, |(_, cs)| cs);
    let c = cx + cs;
    let (uh, uw) = (2 * h, 2 * w);
    let (out_w, out_plane) = (uw + 2, (uh + 2) * (uw + 2));
    let len = n * c * out_plane;
    let mut out: Vec<f32> = Vec::with_capacity(len);
    out.spare_capacity_mut()[..len]
        .par_chunks_mut(out_plane)
        .enumerate()
        .for_each(|(p, o)| {
            let (b, ch) = (p / c, p % c);
            if ch < cx {
                let src = &x[(b * cx + ch) * h * w..][..h * w];
                for i in 0..uh + 2 {
                    let row = &src[reflect(i, uh) / 2 * w..][..w];
                    let dst = &mut o[i * out_w..][..out_w];
                    for (pair, &v) in dst[1..=uw].chunks_exact_mut(2).zip(row) {
                        pair[0].write(v);
                        pair[1].write(v);
                    }
                    // Padded columns 0 and 2w + 1 read upsampled 1 and 2w - 2: x's 0 and w - 1.
                    dst[0].write(row[0]);
                    dst[uw + 1].write(row[w - 1]);
                }
            } else {
                let (sv, _) = skip.unwrap_or_else(|| unreachable!("cs > 0 only with a skip"));
                let src = &sv[(b * cs + ch - cx) * uh * uw..][..uh * uw];
                pad_plane(src, uh, uw, o);
            }
        });
    // SAFETY: the chunks cover the first `len` elements, and each plane is written in full:
    // an x plane's `uh + 2` rows of `uw + 2` (columns 1..=uw a pair per x column, and the two
    // border columns) by the loop, a skip plane by `pad_plane`.
    unsafe { out.set_len(len) };
    flex_tensor(out, [n, c, uh + 2, uw + 2])
}

/// Backward: `grad` `[n, cx + cs, 2h + 2, 2w + 2]` to `x`'s gradient `[n, cx, h, w]` and the
/// skip's `[n, cs, 2h, 2w]` (each when `need` asks for it; the skip's as a plain vector).
fn backward(
    grad: &[f32],
    [n, cx, h, w]: [usize; 4],
    cs: usize,
    need: [bool; 2],
) -> (Option<FlexTensor>, Option<Vec<f32>>) {
    let c = cx + cs;
    let (uh, uw) = (2 * h, 2 * w);
    let out_plane = (uh + 2) * (uw + 2);
    // The padding folded back into one zeroed `[uh, uw]` plane `d`, in `pad::backward`'s order
    // (so the sums round as the composed path's do).
    let fold = |g: &[f32], d: &mut [f32]| fold_plane(g, uh, uw, d);
    let gx = need[0].then(|| {
        let mut gx = vec![0f32; n * cx * h * w];
        gx.par_chunks_mut(h * w).enumerate().for_each_init(
            || vec![0f32; uh * uw],
            |folded, (p, d)| {
                let (b, ch) = (p / cx, p % cx);
                folded.fill(0.0);
                fold(&grad[(b * c + ch) * out_plane..][..out_plane], folded);
                for (a, drow) in d.chunks_mut(w).enumerate() {
                    let (r0, r1) = (
                        &folded[2 * a * uw..][..uw],
                        &folded[(2 * a + 1) * uw..][..uw],
                    );
                    // The order of burn's nearest-upsampling backward (row by row).
                    for (t, dv) in drow.iter_mut().enumerate() {
                        *dv = r0[2 * t] + r0[2 * t + 1] + r1[2 * t] + r1[2 * t + 1];
                    }
                }
            },
        );
        flex_tensor(gx, [n, cx, h, w])
    });
    let gs = (need[1] && cs > 0).then(|| {
        let mut gs = vec![0f32; n * cs * uh * uw];
        gs.par_chunks_mut(uh * uw).enumerate().for_each(|(p, d)| {
            let (b, ch) = (p / cs, p % cs);
            fold(&grad[(b * c + cx + ch) * out_plane..][..out_plane], d);
        });
        gs
    });
    (gx, gs)
}
