//! Edge-aware smoothness (paper eq. 22) on depth and on features:
//! `Σ |∂x| · e^{-|∂x I|} + |∂y| · e^{-|∂y I|}`, first differences, image gradients averaged over
//! colour channels. Depth is normalised by its per-image mean first (SPEC §9.4).

use burn::tensor::{backend::Backend, Tensor};

/// The edge-aware smoothness of `x` guided by `img`: the scalar
/// `mean(|∂x x|·e^{-|∂x I|}) + mean(|∂y x|·e^{-|∂y I|})`.
///
/// `x`: `[B, C, H, W]` (C channels averaged); `img`: `[B, Ci, H, W]` (usually the 3 colour
/// channels); returns `[1]`. On the CPU backends one fused op
/// ([`crate::kernels::smoothness`]); [`edge_aware_smoothness_reference`] is the composed path
/// every other backend takes.
pub fn edge_aware_smoothness<B: Backend>(x: Tensor<B, 4>, img: Tensor<B, 4>) -> Tensor<B, 1> {
    match crate::kernels::smoothness::try_smoothness_shares(x, img) {
        Ok(shares) => shares.sum(),
        Err((x, img)) => edge_aware_smoothness_reference(x, img).0,
    }
}

/// [`edge_aware_smoothness`] composed from burn's tensor ops (any backend), with its map:
/// returns (`[1]`, `[B, 1, H, W]`; the map's last row/column hold the one-sided terms only).
pub fn edge_aware_smoothness_reference<B: Backend>(
    x: Tensor<B, 4>,
    img: Tensor<B, 4>,
) -> (Tensor<B, 1>, Tensor<B, 4>) {
    let [b, _, h, w] = x.dims();
    let dx = |t: Tensor<B, 4>| t.clone().narrow(3, 0, w - 1) - t.narrow(3, 1, w - 1);
    let dy = |t: Tensor<B, 4>| t.clone().narrow(2, 0, h - 1) - t.narrow(2, 1, h - 1);
    let gx = dx(x.clone()).abs().mean_dim(1) * (-dx(img.clone()).abs().mean_dim(1)).exp();
    let gy = dy(x).abs().mean_dim(1) * (-dy(img).abs().mean_dim(1)).exp();
    let value = gx.clone().mean() + gy.clone().mean();
    // The padding in the maps' own float type (f64 inputs stay f64).
    let like = (&gx.device(), gx.dtype());
    let map = Tensor::cat(vec![gx, Tensor::zeros([b, 1, h, 1], like)], 3)
        + Tensor::cat(vec![gy, Tensor::zeros([b, 1, 1, w], like)], 2);
    (value, map)
}

/// Divides a depth map `[B, 1, H, W]` by its per-image mean (scale-invariant smoothness).
pub fn mean_normalised<B: Backend>(depth: Tensor<B, 4>) -> Tensor<B, 4> {
    let mean = depth.clone().mean_dims(&[1, 2, 3]);
    depth / mean.clamp_min(1e-7)
}
