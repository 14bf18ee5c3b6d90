//! Camera-flow occlusion masks (paper eq. 9-10, with SPEC §9.1: `M_occ = 1` where the flows
//! *disagree*, as in UnFlow).
//!
//! For the ref->tgt direction: `u_b` is the backward camera flow on the target grid and `û_f`
//! the forward flow sampled at the target's projections `p̂`. A consistent static pixel has
//! `u_b + û_f ≈ 0`. The pixel is occluded when
//! `‖u_b + û_f‖² ≥ α1·(‖u_b‖² + ‖û_f‖²) + α2`.

use burn::tensor::{backend::Backend, Tensor};

/// α1 of eq. 9-10.
pub const OCCLUSION_ALPHA1: f64 = 0.01;
/// α2 of eq. 9-10 (pixels²).
pub const OCCLUSION_ALPHA2: f64 = 0.5;

/// The occlusion mask, 1 at occluded pixels, 0 elsewhere (no gradient: it is a hard test).
///
/// `flow`: `[B, 2, H, W]`; `other_sampled`: the opposite flow sampled at this flow's
/// projections, `[B, 2, H, W]`; returns `[B, 1, H, W]`.
pub fn occlusion_mask<B: Backend>(flow: Tensor<B, 4>, other_sampled: Tensor<B, 4>) -> Tensor<B, 4> {
    let flow = flow.detach();
    let other = other_sampled.detach();
    let sq = |t: Tensor<B, 4>| (t.clone() * t).sum_dim(1);
    let mismatch = sq(flow.clone() + other.clone());
    let bound = (sq(flow) + sq(other)) * OCCLUSION_ALPHA1 + OCCLUSION_ALPHA2;
    mismatch.greater_equal(bound).float()
}

/// `M_valid = 1 - λ_occ·M_occ` (eq. 13M). `occluded`: `[B, 1, H, W]`.
pub fn valid_weight<B: Backend>(occluded: Tensor<B, 4>, lambda_occ: f64) -> Tensor<B, 4> {
    -(occluded * lambda_occ) + 1.0
}
