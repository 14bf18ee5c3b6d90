//! Bilinear sampling at pixel coordinates, zero outside the image (grid_sample's bilinear mode,
//! `align_corners = true`, zero padding; the convention of [`crate::geometry::bilinear_sample`])
//! as one fused op with its backward.
//!
//! At `(x, y)` with `x0 = floor(x)`, `fx = x - x0` (same for y), the value is
//! `Σ w_ij · I(y0 + i, x0 + j)` over the four corners inside the image, `w = (1-fx)(1-fy)`,
//! `fx(1-fy)`, `(1-fx)fy`, `fx·fy`. Backward: the image gradient scatters `g·w_ij` to the
//! corners; the coordinate gradient is `Σ_c g·((1-fy)(I10 - I00) + fy(I11 - I01))` for x and
//! `Σ_c g·((1-fx)(I01 - I00) + fx(I11 - I10))` for y, with outside corners read as 0 (the
//! derivative of the composed reference; `floor` has none). Non-finite coordinates sample 0.

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, values};

/// The fused bilinear sampling when `B` is a CPU backend this module serves and both tensors
/// hold f32; otherwise the inputs come back for the composed path.
///
/// `img`: `[B, C, Hs, Ws]`; `pix`: `[B, Ho, Wo, 2]` (x, y) in pixels of `img`; returns
/// `[B, C, Ho, Wo]`, differentiable w.r.t. both.
#[allow(clippy::type_complexity)]
pub fn try_bilinear_sample<B: Backend>(
    img: Tensor<B, 4>,
    pix: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let ([n, ..], [np, _, _, two]) = (img.dims(), pix.dims());
    let usable = n == np && two == 2 && img.dtype() == DType::F32 && pix.dtype() == DType::F32;
    super::run_binary::<B, Sample>(usable, img, pix)
}

/// The fused op for [`super::run_binary`].
#[derive(Debug)]
struct Sample;

impl super::BinaryKernel for Sample {
    const NAME: &'static str = "cbw_bilinear_sample";

    fn forward(img: &FlexTensor, pix: &FlexTensor) -> FlexTensor {
        let di = dims4(img).expect("rank 4");
        let dp = dims4(pix).expect("rank 4");
        let (vi, vp) = (values(img).expect("f32"), values(pix).expect("f32"));
        flex_tensor(
            forward(&vi, &vp, di, [dp[1], dp[2]]),
            [di[0], di[1], dp[1], dp[2]],
        )
    }

    fn backward(img: &FlexTensor, pix: &FlexTensor, grad: &FlexTensor) -> (FlexTensor, FlexTensor) {
        let di = dims4(img).expect("rank 4");
        let dp = dims4(pix).expect("rank 4");
        let (vi, vp, vg) = (
            values(img).expect("f32"),
            values(pix).expect("f32"),
            values(grad).expect("f32"),
        );
        let (gi, gp) = backward(&vi, &vp, &vg, di, [dp[1], dp[2]]);
        (flex_tensor(gi, di), flex_tensor(gp, dp))
    }
}

/// The four corners of a sample (order 00, 10, 01, 11 as (x, y)): flat source offsets (`None`
/// outside the image), their weights, and the fractions `(fx, fy)`.
type Corners = ([Option<usize>; 4], [f32; 4], f32, f32);

/// The [`Corners`] of a sample at `(x, y)`; `None` for non-finite coordinates.
#[inline]
fn corners(x: f32, y: f32, h: usize, w: usize) -> Option<Corners> {
    if !x.is_finite() || !y.is_finite() {
        return None;
    }
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let at = |xi: i64, yi: i64| {
        (xi >= 0 && yi >= 0 && (xi as usize) < w && (yi as usize) < h)
            .then(|| yi as usize * w + xi as usize)
    };
    Some((
        [
            at(x0, y0),
            at(x0 + 1, y0),
            at(x0, y0 + 1),
            at(x0 + 1, y0 + 1),
        ],
        [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ],
        fx,
        fy,
    ))
}

/// Forward over row-major buffers: `img` `[n, c, h, w]`, `pix` `[n, ho, wo, 2]`; returns
/// `[n, c, ho, wo]`.
pub(crate) fn forward(
    img: &[f32],
    pix: &[f32],
    [n, c, h, w]: [usize; 4],
    [ho, wo]: [usize; 2],
) -> Vec<f32> {
    let (plane, out_plane) = (h * w, ho * wo);
    let mut out = vec![0f32; n * c * out_plane];
    out.par_chunks_mut((c * out_plane).max(1))
        .enumerate()
        .take(n)
        .for_each(|(i, o)| {
            let src = &img[i * c * plane..(i + 1) * c * plane];
            let coords = &pix[i * out_plane * 2..(i + 1) * out_plane * 2];
            for p in 0..out_plane {
                let Some((idx, wt, _, _)) = corners(coords[2 * p], coords[2 * p + 1], h, w) else {
                    continue;
                };
                for ch in 0..c {
                    let s = &src[ch * plane..(ch + 1) * plane];
                    let mut v = 0.0;
                    for k in 0..4 {
                        if let Some(q) = idx[k] {
                            v += wt[k] * s[q];
                        }
                    }
                    o[ch * out_plane + p] = v;
                }
            }
        });
    out
}

/// Backward over row-major buffers: `grad` `[n, c, ho, wo]` to `(d img, d pix)`.
pub(crate) fn backward(
    img: &[f32],
    pix: &[f32],
    grad: &[f32],
    [n, c, h, w]: [usize; 4],
    [ho, wo]: [usize; 2],
) -> (Vec<f32>, Vec<f32>) {
    let (plane, out_plane) = (h * w, ho * wo);
    let mut gi = vec![0f32; n * c * plane];
    let mut gp = vec![0f32; n * out_plane * 2];
    gi.par_chunks_mut((c * plane).max(1))
        .zip(gp.par_chunks_mut((out_plane * 2).max(1)))
        .enumerate()
        .take(n)
        .for_each(|(i, (gi, gp))| {
            let src = &img[i * c * plane..(i + 1) * c * plane];
            let coords = &pix[i * out_plane * 2..(i + 1) * out_plane * 2];
            let g = &grad[i * c * out_plane..(i + 1) * c * out_plane];
            for p in 0..out_plane {
                let Some((idx, wt, fx, fy)) = corners(coords[2 * p], coords[2 * p + 1], h, w)
                else {
                    continue;
                };
                let (mut gx, mut gy) = (0f32, 0f32);
                for ch in 0..c {
                    let gv = g[ch * out_plane + p];
                    let s = &src[ch * plane..(ch + 1) * plane];
                    let d = &mut gi[ch * plane..(ch + 1) * plane];
                    let mut v = [0f32; 4];
                    for k in 0..4 {
                        if let Some(q) = idx[k] {
                            v[k] = s[q];
                            d[q] += gv * wt[k];
                        }
                    }
                    gx += gv * ((1.0 - fy) * (v[1] - v[0]) + fy * (v[3] - v[2]));
                    gy += gv * ((1.0 - fx) * (v[2] - v[0]) + fx * (v[3] - v[1]));
                }
                gp[2 * p] = gx;
                gp[2 * p + 1] = gy;
            }
        });
    (gi, gp)
}
