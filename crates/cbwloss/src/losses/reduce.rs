//! Reductions shared by every loss term.

use burn::tensor::{backend::Backend, Tensor};

/// Mean of `map` over the pixels where `mask` is 1: `Σ map·mask / max(Σ mask, 1)`.
///
/// `map`: `[B, C, H, W]`; `mask`: `[B, 1, H, W]` (broadcast over channels; the count includes
/// channels). An all-zero mask gives 0, never NaN. Returns `[1]`.
pub fn masked_mean<B: Backend>(map: Tensor<B, 4>, mask: Tensor<B, 4>) -> Tensor<B, 1> {
    let [_, c, _, _] = map.dims();
    let num = (map * mask.clone()).sum();
    let den = (mask.sum() * c as f64).clamp_min(1.0);
    num / den
}
