//! The photometric error `mean_c [α·clamp((1 - SSIM)/2, 0, 1) + (1 - α)·sqrt((a - b)² + ε²)]`
//! (paper eq. 5-8, the same formula as [`crate::losses::photometric`]) as one fused op.
//!
//! SSIM statistics over 3x3 windows of the reflection-padded images (`μ = E[x]`,
//! `σ = E[x²] - μ²`, `σ_ab = E[ab] - μ_a μ_b`), as the composed reference computes them.
//! Backward: with `S = n1·n2 / (d1·d2)`, the chain rule gives per-pixel coefficients for the
//! five window statistics; the transpose of the padded 3x3 box filter carries them to the
//! pixels. Both box filters run separably (three taps along the rows, then three across them).

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, values};
use crate::losses::constants::{ERF_EPSILON, SSIM_C1, SSIM_C2, SSIM_WEIGHT};

/// The fused photometric error when `B` is a CPU backend this module serves and the inputs are
/// f32 `[B, C, H, W]` with `H, W >= 2`; otherwise the inputs come back for the composed path.
///
/// `a`, `b`: `[B, C, H, W]`; returns `[B, 1, H, W]`, differentiable w.r.t. both.
#[allow(clippy::type_complexity)]
pub fn try_photometric_error<B: Backend>(
    a: Tensor<B, 4>,
    b: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let [_, _, h, w] = a.dims();
    let usable = h >= 2
        && w >= 2
        && a.dims() == b.dims()
        && a.dtype() == DType::F32
        && b.dtype() == DType::F32;
    super::run_binary::<B, Photometric>(usable, a, b)
}

/// The fused op for [`super::run_binary`].
#[derive(Debug)]
pub(crate) struct Photometric;

impl super::BinaryKernel for Photometric {
    const NAME: &'static str = "cbw_photometric_error";

    fn forward(a: &FlexTensor, b: &FlexTensor) -> FlexTensor {
        let d = dims4(a).expect("rank 4 checked by the caller");
        let (va, vb) = (
            values(a).expect("f32 checked by the caller"),
            values(b).expect("f32 checked by the caller"),
        );
        flex_tensor(forward(&va, &vb, d), [d[0], 1, d[2], d[3]])
    }

    fn backward(
        a: &FlexTensor,
        b: &FlexTensor,
        grad: &FlexTensor,
        need: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let d = dims4(a).expect("rank 4 checked by the forward");
        let (va, vb, vg) = (
            values(a).expect("f32"),
            values(b).expect("f32"),
            values(grad).expect("f32"),
        );
        let (ga, gb) = backward(&va, &vb, &vg, d, need[0]);
        (
            ga.map(|ga| flex_tensor(ga, d)),
            need[1].then(|| flex_tensor(gb, d)),
        )
    }
}

/// Reflection index into `0..n` for `i` in `-1..=n` (`n >= 2`).
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    if i < 0 {
        (-i) as usize
    } else if i as usize >= n {
        2 * n - 2 - i as usize
    } else {
        i as usize
    }
}

/// The 3-tap box sum of a reflection-padded row: `dst[x] = src[x-1] + src[x] + src[x+1]` with
/// `src[-1] = src[1]` and `src[n] = src[n-2]` (`n >= 2`).
#[inline]
fn box3_reflect(src: &[f32], dst: &mut [f32]) {
    let n = src.len();
    dst[0] = src[1] + src[0] + src[1];
    for x in 1..n - 1 {
        dst[x] = src[x - 1] + src[x] + src[x + 1];
    }
    dst[n - 1] = src[n - 2] + src[n - 1] + src[n - 2];
}

/// The transpose of [`box3_reflect`]: `dst[x] = src[x-1] + src[x] + src[x+1]` over the indices
/// inside the row, plus `src[0]` at `x = 1` and `src[n-1]` at `x = n-2` (where the reflection
/// used those pixels twice).
#[inline]
fn box3_reflect_transposed(src: &[f32], dst: &mut [f32]) {
    let n = src.len();
    dst[0] = src[0] + src[1];
    for x in 1..n - 1 {
        dst[x] = src[x - 1] + src[x] + src[x + 1];
    }
    dst[n - 1] = src[n - 2] + src[n - 1];
    dst[1] += src[0];
    dst[n - 2] += src[n - 1];
}

/// The five SSIM window statistics of one `h x w` channel pair, row by row: the 3x3 box sums
/// of the reflection-padded `a`, `b`, `a²`, `b²`, `ab`, computed separably (a 3-tap sum along
/// each row, then across three rows kept in a ring), so each pixel costs 6 sums per statistic
/// instead of 9 loads and 9 sums.
struct WindowStats {
    w: usize,
    /// Row sums of the five products for three source rows (slot = row % 3), `[3][5][w]`.
    rows: Vec<f32>,
    /// The products of one row, `[5][w]`.
    products: Vec<f32>,
}

impl WindowStats {
    fn new(w: usize) -> WindowStats {
        WindowStats {
            w,
            rows: vec![0.0; 15 * w],
            products: vec![0.0; 5 * w],
        }
    }

    /// Fills the ring slot of source row `r`.
    fn load_row(&mut self, a: &[f32], b: &[f32], r: usize) {
        let w = self.w;
        let (ra, rb) = (&a[r * w..][..w], &b[r * w..][..w]);
        let (p0, rest) = self.products.split_at_mut(w);
        let (p1, rest) = rest.split_at_mut(w);
        let (p2, rest) = rest.split_at_mut(w);
        let (p3, p4) = rest.split_at_mut(w);
        for x in 0..w {
            let (u, v) = (ra[x], rb[x]);
            p0[x] = u;
            p1[x] = v;
            p2[x] = u * u;
            p3[x] = v * v;
            p4[x] = u * v;
        }
        let slot = &mut self.rows[(r % 3) * 5 * w..][..5 * w];
        for k in 0..5 {
            box3_reflect(&self.products[k * w..][..w], &mut slot[k * w..][..w]);
        }
    }

    /// Runs `f(y, x, stats)` over every pixel in row-major order, `stats` =
    /// `[μa, μb, E[a²], E[b²], E[ab]]` of its padded 3x3 window.
    fn for_each(
        &mut self,
        a: &[f32],
        b: &[f32],
        h: usize,
        mut f: impl FnMut(usize, usize, [f32; 5]),
    ) {
        let w = self.w;
        self.load_row(a, b, 0);
        self.load_row(a, b, 1);
        for y in 0..h {
            if y >= 1 && y + 1 < h {
                self.load_row(a, b, y + 1);
            }
            let (up, dn) = (reflect(y as isize - 1, h), reflect(y as isize + 1, h));
            let slot = |r: usize| (r % 3) * 5 * w;
            let (su, sm, sd) = (slot(up), slot(y), slot(dn));
            for x in 0..w {
                let mut s = [0f32; 5];
                for (k, v) in s.iter_mut().enumerate() {
                    let i = k * w + x;
                    *v = (self.rows[su + i] + self.rows[sm + i] + self.rows[sd + i]) / 9.0;
                }
                f(y, x, s);
            }
        }
    }
}

/// `(raw dssim, n1, n2, d1, d2)` of one pixel's statistics.
#[inline]
fn ssim_parts(s: &[f32; 5]) -> (f32, f32, f32, f32, f32) {
    let [ma, mb, eaa, ebb, eab] = *s;
    let (c1, c2) = (SSIM_C1 as f32, SSIM_C2 as f32);
    let n1 = 2.0 * ma * mb + c1;
    let n2 = 2.0 * (eab - ma * mb) + c2;
    let d1 = ma * ma + mb * mb + c1;
    let d2 = (eaa - ma * ma) + (ebb - mb * mb) + c2;
    ((1.0 - n1 * n2 / (d1 * d2)) * 0.5, n1, n2, d1, d2)
}

/// Forward over row-major `[n, c, h, w]` buffers; returns `[n, 1, h, w]`.
pub(crate) fn forward(a: &[f32], b: &[f32], [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    let plane = h * w;
    let (alpha, eps2) = (SSIM_WEIGHT as f32, (ERF_EPSILON * ERF_EPSILON) as f32);
    let mut out = vec![0f32; n * plane];
    out.par_chunks_mut(plane.max(1))
        .enumerate()
        .take(n)
        .for_each(|(i, o)| {
            let mut stats = WindowStats::new(w);
            for ch in 0..c {
                let off = (i * c + ch) * plane;
                let (sa, sb) = (&a[off..off + plane], &b[off..off + plane]);
                stats.for_each(sa, sb, h, |y, x, s| {
                    let p = y * w + x;
                    let dssim = ssim_parts(&s).0.clamp(0.0, 1.0);
                    let d = sa[p] - sb[p];
                    o[p] += alpha * dssim + (1.0 - alpha) * (d * d + eps2).sqrt();
                });
            }
            let inv = 1.0 / c as f32;
            o.iter_mut().for_each(|v| *v *= inv);
        });
    out
}

/// Backward over row-major buffers: `grad` `[n, 1, h, w]` to `(da, db)`, each `[n, c, h, w]`,
/// in parallel over (image, channel) planes. `da` only when `need_a` (the target frame is data:
/// its coefficient plane and buffer are skipped).
///
/// Per pixel the chain rule gives the coefficients of its window's statistics; the transpose
/// of "reflection-pad, then 3x3 box sum" (separable: [`box3_reflect_transposed`] along the
/// rows, then across them) carries them back to the pixels.
pub(crate) fn backward(
    a: &[f32],
    b: &[f32],
    grad: &[f32],
    [n, c, h, w]: [usize; 4],
    need_a: bool,
) -> (Option<Vec<f32>>, Vec<f32>) {
    let plane = h * w;
    let (alpha, eps2) = (SSIM_WEIGHT as f32, (ERF_EPSILON * ERF_EPSILON) as f32);
    let k_ssim = -alpha * 0.5 / c as f32;
    let k_erf = (1.0 - alpha) / c as f32;
    let mut ga = need_a.then(|| vec![0f32; n * c * plane]);
    let mut gb = vec![0f32; n * c * plane];
    super::optional_chunks(ga.as_mut(), n * c, plane)
        .into_par_iter()
        .zip(gb.par_chunks_mut(plane.max(1)))
        .enumerate()
        .take(n * c)
        .for_each(|(ic, (mut da, db))| {
            let i = ic / c;
            let g = &grad[i * plane..(i + 1) * plane];
            let off = ic * plane;
            let (sa, sb) = (&a[off..off + plane], &b[off..off + plane]);
            // Coefficients of μa, μb, E[a²] (= that of E[b²]) and E[ab] per pixel, `[4][h*w]`.
            let mut coef = vec![0f32; 4 * plane];
            let mut stats = WindowStats::new(w);
            stats.for_each(sa, sb, h, |y, x, s| {
                let p = y * w + x;
                let gp = g[p];
                let d = sa[p] - sb[p];
                let e = gp * k_erf * d / (d * d + eps2).sqrt();
                if let Some(da) = da.as_deref_mut() {
                    da[p] = e;
                }
                db[p] = -e;
                let (raw, n1, n2, d1, d2) = ssim_parts(&s);
                if !(0.0..=1.0).contains(&raw) {
                    return;
                }
                let big_g = gp * k_ssim;
                let inv = 1.0 / (d1 * d2);
                let ssim = n1 * n2 * inv;
                let (sn1, sn2, sd1, sd2) = (n2 * inv, n1 * inv, -ssim / d1, -ssim / d2);
                let [ma, mb, _, _, _] = s;
                coef[p] = big_g * 2.0 * (mb * (sn1 - sn2) + ma * (sd1 - sd2));
                coef[plane + p] = big_g * 2.0 * (ma * (sn1 - sn2) + mb * (sd1 - sd2));
                coef[2 * plane + p] = big_g * sd2;
                coef[3 * plane + p] = big_g * 2.0 * sn2;
            });
            // The transposed box filter, along the rows then across them (μa's coefficients
            // only feed `da`).
            let first = if da.is_some() { 0 } else { 1 };
            let mut row = vec![0f32; w];
            for k in first..4 {
                let ck = &mut coef[k * plane..][..plane];
                for r in ck.chunks_exact_mut(w) {
                    box3_reflect_transposed(r, &mut row);
                    r.copy_from_slice(&row);
                }
            }
            let mut folded = vec![0f32; 4 * plane];
            for k in first..4 {
                let (ck, fk) = (
                    &coef[k * plane..][..plane],
                    &mut folded[k * plane..][..plane],
                );
                for y in 0..h {
                    let dst = &mut fk[y * w..][..w];
                    dst.copy_from_slice(&ck[y * w..][..w]);
                    let mut add = |r: usize| {
                        dst.iter_mut()
                            .zip(&ck[r * w..][..w])
                            .for_each(|(d, v)| *d += v);
                    };
                    if y >= 1 {
                        add(y - 1);
                    }
                    if y + 1 < h {
                        add(y + 1);
                    }
                    if y == 1 {
                        add(0);
                    }
                    if y + 2 == h {
                        add(h - 1);
                    }
                }
            }
            let (fma, rest) = folded.split_at(plane);
            let (fmb, rest) = rest.split_at(plane);
            let (fe2, fab) = rest.split_at(plane);
            if let Some(da) = da {
                for q in 0..plane {
                    let (u, v) = (sa[q], sb[q]);
                    da[q] += (fma[q] + 2.0 * u * fe2[q] + v * fab[q]) / 9.0;
                }
            }
            for q in 0..plane {
                let (u, v) = (sa[q], sb[q]);
                db[q] += (fmb[q] + 2.0 * v * fe2[q] + u * fab[q]) / 9.0;
            }
        });
    (ga, gb)
}
