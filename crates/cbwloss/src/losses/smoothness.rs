//! Edge-aware smoothness (paper eq. 22) on depth and on features:
//! `Σ |∂x| · e^{-|∂x I|} + |∂y| · e^{-|∂y I|}`, first differences, image gradients averaged over
//! colour channels. Depth is normalised by its per-image mean first (SPEC §9.4).

use burn::tensor::{backend::Backend, Tensor};

/// The edge-aware smoothness of `x` guided by `img`: returns the scalar
/// `mean(|∂x x|·e^{-|∂x I|}) + mean(|∂y x|·e^{-|∂y I|})` and its map.
///
/// `x`: `[B, C, H, W]` (C channels averaged); `img`: `[B, 3, H, W]`;
/// returns (`[1]`, `[B, 1, H, W]`, last row/column of the map are the one-sided terms only).
pub fn edge_aware_smoothness<B: Backend>(
    x: Tensor<B, 4>,
    img: Tensor<B, 4>,
) -> (Tensor<B, 1>, Tensor<B, 4>) {
    let [b, _, h, w] = x.dims();
    let dx = |t: Tensor<B, 4>| t.clone().narrow(3, 0, w - 1) - t.narrow(3, 1, w - 1);
    let dy = |t: Tensor<B, 4>| t.clone().narrow(2, 0, h - 1) - t.narrow(2, 1, h - 1);
    let gx = dx(x.clone()).abs().mean_dim(1) * (-dx(img.clone()).abs().mean_dim(1)).exp();
    let gy = dy(x).abs().mean_dim(1) * (-dy(img).abs().mean_dim(1)).exp();
    let value = gx.clone().mean() + gy.clone().mean();
    let device = gx.device();
    let map = Tensor::cat(vec![gx, Tensor::zeros([b, 1, h, 1], &device)], 3)
        + Tensor::cat(vec![gy, Tensor::zeros([b, 1, 1, w], &device)], 2);
    (value, map)
}

/// Divides a depth map `[B, 1, H, W]` by its per-image mean (scale-invariant smoothness).
pub fn mean_normalised<B: Backend>(depth: Tensor<B, 4>) -> Tensor<B, 4> {
    let mean = depth.clone().mean_dims(&[1, 2, 3]);
    depth / mean.clamp_min(1e-7)
}
