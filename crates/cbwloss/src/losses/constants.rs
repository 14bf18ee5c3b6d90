//! The photometric error's constants (paper eq. 5-8), in a leaf module: the loss
//! ([`super::photometric`]) and its fused CPU kernel ([`crate::kernels::photometric`]) both read
//! them, and neither imports the other for them.

/// Weight of the SSIM part (α, eq. 8).
pub const SSIM_WEIGHT: f64 = 0.85;
/// SSIM stabiliser `c1 = 0.01²`.
pub const SSIM_C1: f64 = 0.01 * 0.01;
/// SSIM stabiliser `c2 = 0.03²`.
pub const SSIM_C2: f64 = 0.03 * 0.03;
/// ε of the robust error function `ERF(m, n) = sqrt((m - n)² + ε²)` (eq. 7).
pub const ERF_EPSILON: f64 = 0.01;
