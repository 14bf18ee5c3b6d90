//! Bilinear sampling in pixel coordinates with an explicit validity mask.
//!
//! Convention (see the module docs of [`crate::geometry`]): pixel centres at integers, which is
//! grid_sample's `align_corners = true`; zero padding outside the image.

use burn::tensor::{
    backend::Backend,
    ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode},
    Tensor,
};

use super::MIN_PROJECTED_DEPTH;

/// Converts pixel coordinates to grid_sample's normalised coordinates.
///
/// `pix`: `[B, Ho, Wo, 2]` (x, y) in pixels of an image of size `(h, w)`; returns the same shape
/// with `xn = 2·x/(w-1) - 1`, `yn = 2·y/(h-1) - 1`. Requires `h, w >= 2`.
pub fn pixels_to_grid<B: Backend>(pix: Tensor<B, 4>, h: usize, w: usize) -> Tensor<B, 4> {
    let x = pix.clone().narrow(3, 0, 1) * (2.0 / (w as f64 - 1.0)) - 1.0;
    let y = pix.narrow(3, 1, 1) * (2.0 / (h as f64 - 1.0)) - 1.0;
    Tensor::cat(vec![x, y], 3)
}

/// Samples `img` bilinearly at pixel coordinates `pix`, zero outside the image.
///
/// `img`: `[B, C, Hs, Ws]`; `pix`: `[B, Ho, Wo, 2]` (x, y) in pixels of `img`;
/// returns `[B, C, Ho, Wo]`. Differentiable w.r.t. both the image and the coordinates.
///
/// On the CPU backends this is one fused op ([`crate::kernels::sample`]);
/// [`bilinear_sample_reference`] is the composed path every other backend takes.
pub fn bilinear_sample<B: Backend>(img: Tensor<B, 4>, pix: Tensor<B, 4>) -> Tensor<B, 4> {
    match crate::kernels::sample::try_bilinear_sample(img, pix) {
        Ok(out) => out,
        Err((img, pix)) => bilinear_sample_reference(img, pix),
    }
}

/// [`bilinear_sample`] composed from burn's `grid_sample_2d` (any backend).
pub fn bilinear_sample_reference<B: Backend>(img: Tensor<B, 4>, pix: Tensor<B, 4>) -> Tensor<B, 4> {
    let [_, _, h, w] = img.dims();
    let grid = pixels_to_grid(pix, h, w);
    img.grid_sample_2d(
        grid,
        GridSampleOptions::new(InterpolateMode::Bilinear)
            .with_padding_mode(GridSamplePaddingMode::Zeros)
            .with_align_corners(true),
    )
}

pub use super::warp::BORDER_TOLERANCE;

/// The validity mask of a projection: 1 where `pix` lands inside the centre grid of an
/// `(h, w)` image and the projected depth is in front of the camera, else 0.
///
/// `pix`: `[B, Ho, Wo, 2]`; `z`: `[B, 1, Ho, Wo]`; returns `[B, 1, Ho, Wo]` (no gradient).
pub fn in_view_mask<B: Backend>(
    pix: Tensor<B, 4>,
    z: Tensor<B, 4>,
    h: usize,
    w: usize,
) -> Tensor<B, 4> {
    let pix = pix.detach();
    let x = pix.clone().narrow(3, 0, 1).permute([0, 3, 1, 2]);
    let y = pix.narrow(3, 1, 1).permute([0, 3, 1, 2]);
    let inside_x = x
        .clone()
        .greater_equal_elem(-BORDER_TOLERANCE)
        .bool_and(x.lower_equal_elem(w as f64 - 1.0 + BORDER_TOLERANCE));
    let inside_y = y
        .clone()
        .greater_equal_elem(-BORDER_TOLERANCE)
        .bool_and(y.lower_equal_elem(h as f64 - 1.0 + BORDER_TOLERANCE));
    let front = z.detach().greater_elem(MIN_PROJECTED_DEPTH);
    inside_x.bool_and(inside_y).bool_and(front).float()
}
