//! The photometric error `mean_c [α·clamp((1 - SSIM)/2, 0, 1) + (1 - α)·sqrt((a - b)² + ε²)]`
//! (paper eq. 5-8, the same formula as [`crate::losses::photometric`]) as one fused op.
//!
//! SSIM statistics over 3x3 windows of the reflection-padded images (`μ = E[x]`,
//! `σ = E[x²] - μ²`, `σ_ab = E[ab] - μ_a μ_b`), as the composed reference computes them.
//! Backward: with `S = n1·n2 / (d1·d2)`, the chain rule gives per-pixel coefficients for the
//! five window statistics; the transpose of the padded 3x3 box filter (a scatter into the padded
//! plane, then the reflected border folded back) carries them to the pixels.

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, values};
use crate::losses::photometric::{SSIM_C1, SSIM_C2, SSIM_WEIGHT};
use crate::losses::ERF_EPSILON;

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

    fn backward(a: &FlexTensor, b: &FlexTensor, grad: &FlexTensor) -> (FlexTensor, FlexTensor) {
        let d = dims4(a).expect("rank 4 checked by the forward");
        let (va, vb, vg) = (
            values(a).expect("f32"),
            values(b).expect("f32"),
            values(grad).expect("f32"),
        );
        let (ga, gb) = backward(&va, &vb, &vg, d);
        (flex_tensor(ga, d), flex_tensor(gb, d))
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

/// The reflection-padded copy of one `h x w` plane, `(h + 2) x (w + 2)`.
fn pad_reflect(src: &[f32], h: usize, w: usize, out: &mut Vec<f32>) {
    out.clear();
    for y in -1..=h as isize {
        let row = &src[reflect(y, h) * w..][..w];
        out.push(row[1]);
        out.extend_from_slice(row);
        out.push(row[w - 2]);
    }
}

/// Window statistics of one pixel: `(μa, μb, E[a²], E[b²], E[ab])` over its padded 3x3 window.
#[inline]
fn stats(pa: &[f32], pb: &[f32], pw: usize, y: usize, x: usize) -> [f32; 5] {
    let mut s = [0f32; 5];
    for dy in 0..3 {
        let r = (y + dy) * pw + x;
        for dx in 0..3 {
            let (u, v) = (pa[r + dx], pb[r + dx]);
            s[0] += u;
            s[1] += v;
            s[2] += u * u;
            s[3] += v * v;
            s[4] += u * v;
        }
    }
    s.map(|v| v / 9.0)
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
            let (mut pa, mut pb) = (Vec::new(), Vec::new());
            for ch in 0..c {
                let off = (i * c + ch) * plane;
                let (sa, sb) = (&a[off..off + plane], &b[off..off + plane]);
                pad_reflect(sa, h, w, &mut pa);
                pad_reflect(sb, h, w, &mut pb);
                for y in 0..h {
                    for x in 0..w {
                        let s = stats(&pa, &pb, w + 2, y, x);
                        let dssim = ssim_parts(&s).0.clamp(0.0, 1.0);
                        let d = sa[y * w + x] - sb[y * w + x];
                        o[y * w + x] += alpha * dssim + (1.0 - alpha) * (d * d + eps2).sqrt();
                    }
                }
            }
            let inv = 1.0 / c as f32;
            o.iter_mut().for_each(|v| *v *= inv);
        });
    out
}

/// Backward over row-major buffers: `grad` `[n, 1, h, w]` to `(da, db)`, each `[n, c, h, w]`.
pub(crate) fn backward(
    a: &[f32],
    b: &[f32],
    grad: &[f32],
    [n, c, h, w]: [usize; 4],
) -> (Vec<f32>, Vec<f32>) {
    let plane = h * w;
    let (pw, ph) = (w + 2, h + 2);
    let (alpha, eps2) = (SSIM_WEIGHT as f32, (ERF_EPSILON * ERF_EPSILON) as f32);
    let mut ga = vec![0f32; n * c * plane];
    let mut gb = vec![0f32; n * c * plane];
    ga.par_chunks_mut((c * plane).max(1))
        .zip(gb.par_chunks_mut((c * plane).max(1)))
        .enumerate()
        .take(n)
        .for_each(|(i, (ga, gb))| {
            let g = &grad[i * plane..(i + 1) * plane];
            let (mut pa, mut pb) = (Vec::new(), Vec::new());
            // Padded accumulators of the coefficients of μa, μb, E[a²] (= that of E[b²]), E[ab].
            let mut acc = vec![[0f32; 4]; ph * pw];
            for ch in 0..c {
                let off = (i * c + ch) * plane;
                let (sa, sb) = (&a[off..off + plane], &b[off..off + plane]);
                let (da, db) = (
                    &mut ga[ch * plane..][..plane],
                    &mut gb[ch * plane..][..plane],
                );
                pad_reflect(sa, h, w, &mut pa);
                pad_reflect(sb, h, w, &mut pb);
                acc.iter_mut().for_each(|v| *v = [0.0; 4]);
                let k_ssim = -alpha * 0.5 / c as f32;
                let k_erf = (1.0 - alpha) / c as f32;
                for y in 0..h {
                    for x in 0..w {
                        let p = y * w + x;
                        let gp = g[p];
                        let d = sa[p] - sb[p];
                        let e = gp * k_erf * d / (d * d + eps2).sqrt();
                        da[p] += e;
                        db[p] -= e;
                        let s = stats(&pa, &pb, pw, y, x);
                        let (raw, n1, n2, d1, d2) = ssim_parts(&s);
                        if !(0.0..=1.0).contains(&raw) {
                            continue;
                        }
                        let big_g = gp * k_ssim;
                        let inv = 1.0 / (d1 * d2);
                        let ssim = n1 * n2 * inv;
                        let (sn1, sn2, sd1, sd2) = (n2 * inv, n1 * inv, -ssim / d1, -ssim / d2);
                        let [ma, mb, _, _, _] = s;
                        let cma = big_g * 2.0 * (mb * (sn1 - sn2) + ma * (sd1 - sd2));
                        let cmb = big_g * 2.0 * (ma * (sn1 - sn2) + mb * (sd1 - sd2));
                        let ce2 = big_g * sd2;
                        let cab = big_g * 2.0 * sn2;
                        for dy in 0..3 {
                            let r = (y + dy) * pw + x;
                            for slot in &mut acc[r..r + 3] {
                                slot[0] += cma;
                                slot[1] += cmb;
                                slot[2] += ce2;
                                slot[3] += cab;
                            }
                        }
                    }
                }
                // Fold the padded plane back onto the pixels (the reflection's transpose).
                for yy in 0..ph {
                    let sy = reflect(yy as isize - 1, h);
                    for xx in 0..pw {
                        let sx = reflect(xx as isize - 1, w);
                        let q = sy * w + sx;
                        let [cma, cmb, ce2, cab] = acc[yy * pw + xx];
                        let (u, v) = (sa[q], sb[q]);
                        da[q] += (cma + 2.0 * u * ce2 + v * cab) / 9.0;
                        db[q] += (cmb + 2.0 * v * ce2 + u * cab) / 9.0;
                    }
                }
            }
        });
    (ga, gb)
}
