//! The feature perception error `mean_c |f - f̂|` (paper eq. 13) as one fused op with its
//! backward: composed from burn's ops it is a difference, an absolute value (whose backward is
//! a sign and a product) and a channel mean over the stem features `[B, 64, H/2, W/2]`, each a
//! full pass; here one pass each way, parallel over images (forward) and (image, channel)
//! planes (backward).

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, optional_chunks, sign, values};

/// The feature perception error `mean_c |f - f̂|` (paper eq. 13, the formula of
/// [`crate::losses::feature_perception`]) as one fused op when `B` is a CPU backend this module
/// serves and both inputs are f32 of one shape; otherwise the inputs come back for the composed
/// path.
///
/// `f`, `warped`: `[B, C, h, w]`; returns `[B, 1, h, w]`, differentiable w.r.t. both
/// (`∂/∂f = σ(f - f̂) / C`, its negative for `f̂`; `σ` the sign, 0 at 0).
#[allow(clippy::type_complexity)]
pub fn try_feature_error<B: Backend>(
    f: Tensor<B, 4>,
    warped: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let usable =
        f.dims() == warped.dims() && f.dtype() == DType::F32 && warped.dtype() == DType::F32;
    super::run_binary::<B, FeatureError>(usable, f, warped)
}

/// The fused op for [`super::run_binary`].
#[derive(Debug)]
pub(crate) struct FeatureError;

impl super::BinaryKernel for FeatureError {
    const NAME: &'static str = "cbw_feature_error";

    fn forward(f: &FlexTensor, warped: &FlexTensor) -> FlexTensor {
        let [n, c, h, w] = dims4(f).expect("rank 4");
        let (vf, vw) = (values(f).expect("f32"), values(warped).expect("f32"));
        let plane = h * w;
        let mut out = vec![0f32; n * plane];
        let inv = 1.0 / c as f32;
        out.par_chunks_mut(plane.max(1))
            .enumerate()
            .take(n)
            .for_each(|(i, o)| {
                for ch in 0..c {
                    let off = (i * c + ch) * plane;
                    let (a, b) = (&vf[off..off + plane], &vw[off..off + plane]);
                    for ((o, a), b) in o.iter_mut().zip(a).zip(b) {
                        *o += (a - b).abs();
                    }
                }
                o.iter_mut().for_each(|v| *v *= inv);
            });
        flex_tensor(out, [n, 1, h, w])
    }

    fn backward(
        f: &FlexTensor,
        warped: &FlexTensor,
        grad: &FlexTensor,
        [need_f, need_w]: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let d = dims4(f).expect("rank 4");
        let [n, c, h, w] = d;
        let (vf, vw, vg) = (
            values(f).expect("f32"),
            values(warped).expect("f32"),
            values(grad).expect("f32"),
        );
        let plane = h * w;
        let inv = 1.0 / c as f32;
        // ∂/∂f per (image, channel) plane, and ∂/∂f̂ (its negative) in the same pass.
        let mut gf = need_f.then(|| vec![0f32; n * c * plane]);
        let mut gw = need_w.then(|| vec![0f32; n * c * plane]);
        optional_chunks(gf.as_mut(), n * c, plane)
            .into_par_iter()
            .zip(optional_chunks(gw.as_mut(), n * c, plane).into_par_iter())
            .enumerate()
            .for_each(|(ic, (mut of, mut ow))| {
                let i = ic / c;
                let off = ic * plane;
                let g = &vg[i * plane..(i + 1) * plane];
                let (a, b) = (&vf[off..off + plane], &vw[off..off + plane]);
                for x in 0..plane {
                    let v = g[x] * inv * sign(a[x] - b[x]);
                    if let Some(of) = of.as_deref_mut() {
                        of[x] = v;
                    }
                    if let Some(ow) = ow.as_deref_mut() {
                        ow[x] = -v;
                    }
                }
            });
        (gf.map(|g| flex_tensor(g, d)), gw.map(|g| flex_tensor(g, d)))
    }
}
