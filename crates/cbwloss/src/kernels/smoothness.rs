//! The edge-aware smoothness `mean(|∂x X|·e^{-|∂x I|}) + mean(|∂y X|·e^{-|∂y I|})` (paper eq.
//! 22, the formula of [`crate::losses::smoothness`]) as one fused op with its backward.
//!
//! `|∂x X|` at `(y, x)` is `mean_c |X[c, y, x] - X[c, y, x+1]|` (x < W-1), `|∂x I|` the same
//! over the guide image's channels; `∂y` along the rows. Composed from burn's ops each
//! difference is two slices of the input (each a zero buffer and a slice assignment in the
//! backward, at the stem features' `[B, 64, H/2, W/2]` the largest buffers of the loss), then an
//! absolute value, a channel mean, an exponential, a product and a mean, each a node of its
//! own. Here the forward is one pass that writes each pixel's share of the value,
//! `s(y, x) = gx(y, x) / (B·H·(W-1)) + gy(y, x) / (B·(H-1)·W)`, so the value is `Σ s`, and
//! the backward is one pass per input.
//!
//! **Backward.** With `kx = ∂L/∂s · e^{-|∂x I|} / (C·B·H·(W-1))` (and `ky` along y),
//! `∂L/∂X[c, y, x] = kx(y, x)·σ(d(y, x)) - kx(y, x-1)·σ(d(y, x-1)) + (the same along y)`,
//! `d` the channel's difference and `σ` its sign (0 at 0, as burn's `abs` backward). The guide
//! image's gradient has the same form with `-∂L/∂s · gx / (3·B·H·(W-1))`, computed only when
//! the image takes part in the graph (a frame is data).

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, sign, values};

/// The fused per-pixel shares of the smoothness when `B` is a CPU backend this module serves,
/// both inputs are f32, `H, W >= 2` and the guide matches `x`'s batch and size; otherwise the
/// inputs come back for the composed path.
///
/// `x`: `[B, C, H, W]`; `img`: `[B, Ci, H, W]`; returns `[B, 1, H, W]` whose sum is the
/// smoothness, differentiable w.r.t. both.
#[allow(clippy::type_complexity)]
pub fn try_smoothness_shares<B: Backend>(
    x: Tensor<B, 4>,
    img: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let ([n, _, h, w], [ni, _, hi, wi]) = (x.dims(), img.dims());
    let usable = h >= 2
        && w >= 2
        && (n, h, w) == (ni, hi, wi)
        && x.dtype() == DType::F32
        && img.dtype() == DType::F32;
    super::run_binary::<B, Smoothness>(usable, x, img)
}

/// The fused op for [`super::run_binary`].
#[derive(Debug)]
pub(crate) struct Smoothness;

impl super::BinaryKernel for Smoothness {
    const NAME: &'static str = "cbw_edge_aware_smoothness";

    fn forward(x: &FlexTensor, img: &FlexTensor) -> FlexTensor {
        let (dx, di) = (dims4(x).expect("rank 4"), dims4(img).expect("rank 4"));
        let (vx, vi) = (values(x).expect("f32"), values(img).expect("f32"));
        let p = Parts::new(&vx, &vi, dx, di[1]);
        let [n, _, h, w] = dx;
        let (nx, ny) = p.normalisers();
        let shares =
            p.ax.iter()
                .zip(&p.ex)
                .zip(p.ay.iter().zip(&p.ey))
                .map(|((ax, ex), (ay, ey))| ax * ex * nx + ay * ey * ny)
                .collect();
        flex_tensor(shares, [n, 1, h, w])
    }

    fn backward(
        x: &FlexTensor,
        img: &FlexTensor,
        grad: &FlexTensor,
        [need_x, need_img]: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let (dx, di) = (dims4(x).expect("rank 4"), dims4(img).expect("rank 4"));
        let (vx, vi, vg) = (
            values(x).expect("f32"),
            values(img).expect("f32"),
            values(grad).expect("f32"),
        );
        let p = Parts::new(&vx, &vi, dx, di[1]);
        let (nx, ny) = p.normalisers();
        let (c, ci) = (dx[1] as f32, di[1] as f32);
        let gx = need_x.then(|| {
            let kx: Vec<f32> = vg.iter().zip(&p.ex).map(|(g, e)| g * e * nx / c).collect();
            let ky: Vec<f32> = vg.iter().zip(&p.ey).map(|(g, e)| g * e * ny / c).collect();
            flex_tensor(difference_grad(&vx, &kx, &ky, dx), dx)
        });
        let gi = need_img.then(|| {
            let coef = |a: &[f32], e: &[f32], k: f32| -> Vec<f32> {
                vg.iter()
                    .zip(a.iter().zip(e))
                    .map(|(g, (a, e))| -g * a * e * k / ci)
                    .collect()
            };
            let (kx, ky) = (coef(&p.ax, &p.ex, nx), coef(&p.ay, &p.ey, ny));
            flex_tensor(difference_grad(&vi, &kx, &ky, di), di)
        });
        (gx, gi)
    }
}

/// The per-pixel factors of both directions, `[n, h, w]` each: `ax = |∂x X|` and
/// `ex = e^{-|∂x I|}` (0 and 1 in the last column, where there is no difference), `ay`, `ey`
/// along y (0 and 1 in the last row).
struct Parts {
    ax: Vec<f32>,
    ex: Vec<f32>,
    ay: Vec<f32>,
    ey: Vec<f32>,
    dims: [usize; 4],
}

impl Parts {
    fn new(x: &[f32], img: &[f32], dims: [usize; 4], ci: usize) -> Parts {
        let [n, c, h, w] = dims;
        let (ax, ay) = mean_abs_differences(x, [n, c, h, w]);
        let (gx, gy) = mean_abs_differences(img, [n, ci, h, w]);
        let decay = |g: Vec<f32>| -> Vec<f32> { g.into_iter().map(|v| (-v).exp()).collect() };
        Parts {
            ax,
            ex: decay(gx),
            ay,
            ey: decay(gy),
            dims,
        }
    }

    /// `(1 / (B·H·(W-1)), 1 / (B·(H-1)·W))`: the means' normalisers.
    fn normalisers(&self) -> (f32, f32) {
        let [n, _, h, w] = self.dims;
        (
            1.0 / (n * h * (w - 1)) as f32,
            1.0 / (n * (h - 1) * w) as f32,
        )
    }
}

/// `(mean_c |v[c, y, x] - v[c, y, x+1]|, mean_c |v[c, y, x] - v[c, y+1, x]|)` per pixel of each
/// image, `[n, h, w]` each, 0 where the neighbour is outside; in parallel over images and rows.
fn mean_abs_differences(v: &[f32], [n, c, h, w]: [usize; 4]) -> (Vec<f32>, Vec<f32>) {
    let plane = h * w;
    let mut ax = vec![0f32; n * plane];
    let mut ay = vec![0f32; n * plane];
    let inv = 1.0 / c as f32;
    ax.par_chunks_mut(w)
        .zip(ay.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (rx, ry))| {
            let (i, y) = (row / h, row % h);
            for ch in 0..c {
                let base = (i * c + ch) * plane + y * w;
                let cur = &v[base..base + w];
                for (x, d) in rx[..w - 1].iter_mut().enumerate() {
                    *d += (cur[x] - cur[x + 1]).abs();
                }
                if y + 1 < h {
                    let next = &v[base + w..base + 2 * w];
                    for ((d, a), b) in ry.iter_mut().zip(cur).zip(next) {
                        *d += (a - b).abs();
                    }
                }
            }
            rx.iter_mut().chain(ry.iter_mut()).for_each(|d| *d *= inv);
        });
    (ax, ay)
}

/// The gradient of `Σ kx·|v(y, x) - v(y, x+1)| + ky·|v(y, x) - v(y+1, x)|` w.r.t. every value
/// of `v` `[n, c, h, w]` (`kx`, `ky`: `[n, h, w]`, shared by the channels); in parallel over
/// (image, channel) planes.
fn difference_grad(v: &[f32], kx: &[f32], ky: &[f32], [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    let plane = h * w;
    let mut g = vec![0f32; n * c * plane];
    g.par_chunks_mut(plane)
        .enumerate()
        .take(n * c)
        .for_each(|(ic, out)| {
            let i = ic / c;
            let src = &v[ic * plane..(ic + 1) * plane];
            let (kx, ky) = (
                &kx[i * plane..(i + 1) * plane],
                &ky[i * plane..(i + 1) * plane],
            );
            for y in 0..h {
                let row = &src[y * w..(y + 1) * w];
                let o = &mut out[y * w..(y + 1) * w];
                let kxr = &kx[y * w..(y + 1) * w];
                for x in 0..w - 1 {
                    let t = kxr[x] * sign(row[x] - row[x + 1]);
                    o[x] += t;
                    o[x + 1] -= t;
                }
                if y + 1 < h {
                    let next = &src[(y + 1) * w..(y + 2) * w];
                    let kyr = &ky[y * w..(y + 1) * w];
                    let (o, below) = out[y * w..(y + 2) * w].split_at_mut(w);
                    for x in 0..w {
                        let t = kyr[x] * sign(row[x] - next[x]);
                        o[x] += t;
                        below[x] -= t;
                    }
                }
            }
        });
    g
}
