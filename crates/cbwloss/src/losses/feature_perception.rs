//! Feature perception error (paper eq. 13): the mean absolute difference between a frame's
//! encoder features and the other frame's features warped onto its grid. No extra network.

use burn::tensor::{backend::Backend, Tensor};

/// The per-pixel feature error `mean_c |f - f̂|`.
///
/// `features`, `warped`: `[B, C, h, w]`; returns `[B, 1, h, w]`. On the CPU backends one fused
/// op ([`crate::kernels::feature_error::try_feature_error`]); [`feature_error_reference`] is the
/// composed path every other backend takes.
pub fn feature_error<B: Backend>(features: Tensor<B, 4>, warped: Tensor<B, 4>) -> Tensor<B, 4> {
    match crate::kernels::feature_error::try_feature_error(features, warped) {
        Ok(err) => err,
        Err((features, warped)) => feature_error_reference(features, warped),
    }
}

/// [`feature_error`] composed from burn's tensor ops (any backend).
pub fn feature_error_reference<B: Backend>(
    features: Tensor<B, 4>,
    warped: Tensor<B, 4>,
) -> Tensor<B, 4> {
    (features - warped).abs().mean_dim(1)
}
