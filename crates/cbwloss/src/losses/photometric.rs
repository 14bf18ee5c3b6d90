//! Photometric error (paper eq. 5-8): `α·(1 - SSIM)/2 + (1 - α)·ERF`, averaged over channels.

use burn::tensor::{backend::Backend, module::avg_pool2d, Tensor};

use super::erf;

pub use super::constants::{SSIM_C1, SSIM_C2, SSIM_WEIGHT};

/// Structural dissimilarity `clamp((1 - SSIM(a, b)) / 2, 0, 1)` over 3x3 neighbourhoods
/// (reflection padding, so the map keeps the input size).
///
/// `a`, `b`: `[B, C, H, W]` with `H, W >= 2`; returns `[B, C, H, W]`.
pub fn dssim<B: Backend>(a: Tensor<B, 4>, b: Tensor<B, 4>) -> Tensor<B, 4> {
    let pool = |x: Tensor<B, 4>| {
        avg_pool2d(
            crate::kernels::pad::reflection_pad1_reference(x),
            [3, 3],
            [1, 1],
            [0, 0],
            true,
            false,
        )
    };
    let mu_a = pool(a.clone());
    let mu_b = pool(b.clone());
    let sigma_a = pool(a.clone() * a.clone()) - mu_a.clone() * mu_a.clone();
    let sigma_b = pool(b.clone() * b.clone()) - mu_b.clone() * mu_b.clone();
    let sigma_ab = pool(a * b) - mu_a.clone() * mu_b.clone();
    let num = (mu_a.clone() * mu_b.clone() * 2.0 + SSIM_C1) * (sigma_ab * 2.0 + SSIM_C2);
    let den = (mu_a.clone() * mu_a + mu_b.clone() * mu_b + SSIM_C1) * (sigma_a + sigma_b + SSIM_C2);
    ((-(num / den) + 1.0) * 0.5).clamp(0.0, 1.0)
}

/// The per-pixel photometric error `L_photo(a, b)`, averaged over colour channels.
///
/// `a`, `b`: `[B, 3, H, W]`; returns `[B, 1, H, W]`. Identical images give `(1 - α)·ε`.
///
/// On the CPU backends this is one fused op ([`crate::kernels::photometric`]);
/// [`photometric_error_reference`] is the composed path every other backend takes.
pub fn photometric_error<B: Backend>(a: Tensor<B, 4>, b: Tensor<B, 4>) -> Tensor<B, 4> {
    match crate::kernels::photometric::try_photometric_error(a, b) {
        Ok(out) => out,
        Err((a, b)) => photometric_error_reference(a, b),
    }
}

/// [`photometric_error`] composed from burn's tensor ops (any backend).
pub fn photometric_error_reference<B: Backend>(a: Tensor<B, 4>, b: Tensor<B, 4>) -> Tensor<B, 4> {
    let structural = dssim(a.clone(), b.clone());
    let robust = erf(a, b);
    (structural * SSIM_WEIGHT + robust * (1.0 - SSIM_WEIGHT)).mean_dim(1)
}
