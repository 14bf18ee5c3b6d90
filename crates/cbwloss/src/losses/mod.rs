//! The CbwLoss terms (SPEC §5), one module each, and their combination ([`cbw`]).
//!
//! Every term returns its per-pixel map (for pictures) and a scalar reduced with
//! [`reduce::masked_mean`] over valid pixels.
//!
//! # Aggregation (SPEC §9.3)
//! - Means are over valid (in-view) pixels per term; a batch with no valid pixel gives 0, not NaN.
//! - Terms are summed over the reference frames of a snippet.
//! - Each of the multi-scale disparity outputs is upsampled to the input resolution before
//!   warping; the per-scale losses (photometric, DSC, depth smoothness) are averaged over scales.
//! - The feature terms use the encoder's max-resolution features once (they do not depend on
//!   the disparity scale); their warp uses the finest depth resized to the feature resolution.

pub mod cbw;
pub mod constants;
pub mod depth_structure;
pub mod feature_perception;
pub mod occlusion;
pub mod options;
pub mod photometric;
pub mod reduce;
pub mod smoothness;
pub mod weights;

pub use cbw::{
    inlier_mask, CbwLoss, DirectionMaps, LossBreakdown, LossInputs, LossOutput, TermName,
};
pub use options::{Automask, AutomaskPhase, DscEpsilon, LossConfig, SmoothnessOn};
pub use weights::{LossWeights, Preset};

pub use constants::ERF_EPSILON;

/// The robust error function `ERF(m, n) = sqrt((m - n)² + ε²)` (a Charbonnier penalty, eq. 7),
/// element-wise.
pub fn erf<B: burn::tensor::backend::Backend, const D: usize>(
    m: burn::tensor::Tensor<B, D>,
    n: burn::tensor::Tensor<B, D>,
) -> burn::tensor::Tensor<B, D> {
    let d = m - n;
    (d.clone() * d + ERF_EPSILON * ERF_EPSILON).sqrt()
}
