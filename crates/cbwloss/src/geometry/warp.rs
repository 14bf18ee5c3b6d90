//! What a warp gives (the projected pixels, the camera flow, the computed depth, the
//! validity mask) and the thresholds of its validity: shared by the reference warp
//! ([`super::project`]) and its fused CPU kernel ([`crate::kernels::warp`]), in a leaf module so
//! that neither imports the other for them.

use burn::tensor::{backend::Backend, Tensor};

/// Smallest depth in front of the camera that still counts as a valid projection.
pub const MIN_PROJECTED_DEPTH: f32 = 1e-3;

/// Pixels this far (in pixels) past the centre grid still count as inside, so that rounding
/// of an exact border projection (e.g. the identity warp) does not flip its validity.
pub const BORDER_TOLERANCE: f64 = 1e-3;

/// The result of warping one frame's pixel grid into another frame (all on the source grid).
#[derive(Debug, Clone)]
pub struct Warp<B: Backend> {
    /// Where each source pixel lands in the destination image, `[B, H, W, 2]` (x, y) pixels.
    pub pixels: Tensor<B, 4>,
    /// The camera flow `p̂ - p`, `[B, 2, H, W]` (eq. 3_4).
    pub flow: Tensor<B, 4>,
    /// The computed depth `ẑ` of each source point in the destination camera, `[B, 1, H, W]`.
    pub computed_depth: Tensor<B, 4>,
    /// 1 where the projection is inside the destination image and in front of it, `[B, 1, H, W]`.
    pub valid: Tensor<B, 4>,
}
