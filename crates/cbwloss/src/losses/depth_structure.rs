//! Depth structure difference (paper eq. 17-18), adaptive weights (eq. aw) and the depth
//! structure consistency loss (eq. 20).
//!
//! For ref->tgt, on the target grid (SPEC §9.2): `ẑ` is the target point's depth computed in the
//! reference camera, `d` the reference depth sampled at the target's projection `p̂`.

use burn::tensor::{backend::Backend, Tensor};

use super::erf;

/// `depth_diff = ERF(ẑ, d) / (ẑ + d)`, per pixel. Equal depths give `ε / (2d)`.
///
/// `computed`: `[B, 1, H, W]`; `sampled`: `[B, 1, H, W]`; returns `[B, 1, H, W]`.
/// Where `ẑ + d <= 0` (a point behind the camera, already invalid) the denominator is clamped.
pub fn depth_diff<B: Backend>(computed: Tensor<B, 4>, sampled: Tensor<B, 4>) -> Tensor<B, 4> {
    let sum = (computed.clone() + sampled.clone()).clamp_min(1e-3);
    erf(computed, sampled) / sum
}

/// [`depth_diff`] with ε in units of the scene's depth scale: `sqrt((ẑ - d)² + (ε·m)²) / (ẑ + d)`
/// with `m` the per-image mean depth `[B, 1, 1, 1]` (no gradient). Scaling every depth by `s`
/// leaves it unchanged, as the photometric terms are; with the paper's absolute ε, equal depths
/// give `ε / (2d)`, which falls as the whole scene is predicted farther away.
pub fn depth_diff_relative<B: Backend>(
    computed: Tensor<B, 4>,
    sampled: Tensor<B, 4>,
    scale: Tensor<B, 4>,
) -> Tensor<B, 4> {
    let sum = (computed.clone() + sampled.clone()).clamp_min(1e-3);
    let d = computed - sampled;
    let eps = scale.detach() * super::ERF_EPSILON;
    (d.clone() * d + eps.clone() * eps).sqrt() / sum
}

/// [`depth_diff`] with ε in units of the two depths' own mean: `sqrt((ẑ - d)² + (ε·(ẑ + d)/2)²)
/// / (ẑ + d)`, i.e. a Charbonnier of the relative difference `(ẑ - d)/(ẑ + d)`. Equal depths
/// give `ε / 2` at any depth, so the term no longer pushes depth up, and pushes near depths
/// hardest, as the paper's absolute ε does (`ε / (2d)`, whose pull in log depth is largest
/// where `d` is smallest); scaling both depths leaves it unchanged. Shapes as [`depth_diff`].
pub fn depth_diff_local<B: Backend>(computed: Tensor<B, 4>, sampled: Tensor<B, 4>) -> Tensor<B, 4> {
    let sum = (computed.clone() + sampled.clone()).clamp_min(1e-3);
    let d = computed - sampled;
    let eps = sum.clone() * (0.5 * super::ERF_EPSILON);
    (d.clone() * d + eps.clone() * eps).sqrt() / sum
}

/// Adaptive weights `W_aw = 1 - λ_aw·depth_diff`. `diff`: `[B, 1, H, W]`.
pub fn adaptive_weights<B: Backend>(diff: Tensor<B, 4>, lambda_aw: f64) -> Tensor<B, 4> {
    -(diff * lambda_aw) + 1.0
}
