//! Bilinear sampling at pixel coordinates, zero outside the image (grid_sample's bilinear mode,
//! `align_corners = true`, zero padding; the convention of [`crate::geometry::bilinear_sample`])
//! as one fused op with its backward.
//!
//! At `(x, y)` with `x0 = floor(x)`, `fx = x - x0` (same for y), the value is
//! `Σ w_ij · I(y0 + i, x0 + j)` over the four corners inside the image, `w = (1-fx)(1-fy)`,
//! `fx(1-fy)`, `(1-fx)fy`, `fx·fy`. Backward: the image gradient scatters `g·w_ij` to the
//! corners; the coordinate gradient is `Σ_c g·((1-fy)(I10 - I00) + fy(I11 - I01))` for x and
//! `Σ_c g·((1-fx)(I01 - I00) + fx(I11 - I10))` for y, with outside corners read as 0 (the
//! derivative of the composed reference; `floor` has none). Non-finite coordinates sample 0.
//!
//! **Layout.** The coordinates are read where they lie, in any strided layout: a projection
//! hands them over as its `[B, 2, H, W]` planes permuted to `[B, H, W, 2]`, and copying that
//! view to pairs cost more than the sampling itself. Each image's corners (four source offsets,
//! clamped into the image, with the weights of the corners outside set to 0) are computed once
//! into a table; the channels then run plane by plane over it, in parallel over (image, channel)
//! planes, and the coordinate gradient in parallel over (image, row block).

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, values};

/// The fused bilinear sampling when `B` is a CPU backend this module serves, both tensors
/// hold f32 and the image is not empty; otherwise the inputs come back for the composed path.
///
/// `img`: `[B, C, Hs, Ws]`; `pix`: `[B, Ho, Wo, 2]` (x, y) in pixels of `img`; returns
/// `[B, C, Ho, Wo]`, differentiable w.r.t. both.
#[allow(clippy::type_complexity)]
pub fn try_bilinear_sample<B: Backend>(
    img: Tensor<B, 4>,
    pix: Tensor<B, 4>,
) -> Result<Tensor<B, 4>, (Tensor<B, 4>, Tensor<B, 4>)> {
    let ([n, _, h, w], [np, _, _, two]) = (img.dims(), pix.dims());
    let usable = n == np
        && two == 2
        && h > 0
        && w > 0
        && img.dtype() == DType::F32
        && pix.dtype() == DType::F32;
    super::run_binary::<B, Sample>(usable, img, pix)
}

/// The fused op for [`super::run_binary`].
#[derive(Debug)]
pub(crate) struct Sample;

impl super::BinaryKernel for Sample {
    const NAME: &'static str = "cbw_bilinear_sample";

    fn forward(img: &FlexTensor, pix: &FlexTensor) -> FlexTensor {
        let di = dims4(img).expect("rank 4");
        let coords = Coords::of(pix);
        let vi = values(img).expect("f32");
        flex_tensor(
            forward_with(&vi, &coords, di),
            [di[0], di[1], coords.ho, coords.wo],
        )
    }

    fn backward(
        img: &FlexTensor,
        pix: &FlexTensor,
        grad: &FlexTensor,
        [need_img, need_pix]: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let di = dims4(img).expect("rank 4");
        let coords = Coords::of(pix);
        let (vi, vg) = (values(img).expect("f32"), values(grad).expect("f32"));
        let (gi, gp) = backward_with(&vi, &coords, &vg, di, need_img);
        (
            gi.map(|gi| flex_tensor(gi, di)),
            need_pix.then(|| flex_tensor(gp, [di[0], coords.ho, coords.wo, 2])),
        )
    }
}

/// Read access to `[n, ho, wo, 2]` sampling coordinates in whatever strided layout they have.
struct Coords<'a> {
    data: &'a [f32],
    offset: isize,
    strides: [isize; 4],
    ho: usize,
    wo: usize,
}

impl<'a> Coords<'a> {
    /// The coordinates of a rank-4 f32 Flex tensor, read in place.
    fn of(t: &'a FlexTensor) -> Coords<'a> {
        let [_, ho, wo, _] = dims4(t).expect("rank 4");
        let s = t.layout().strides();
        Coords {
            data: t.storage::<f32>(),
            offset: t.layout().start_offset() as isize,
            strides: [s[0], s[1], s[2], s[3]],
            ho,
            wo,
        }
    }

    /// `(x, y)` of output pixel `(y, x)` of image `i`.
    #[inline]
    fn at(&self, i: usize, y: usize, x: usize) -> (f32, f32) {
        let [s0, s1, s2, s3] = self.strides;
        let k = self.offset + i as isize * s0 + y as isize * s1 + x as isize * s2;
        (self.data[k as usize], self.data[(k + s3) as usize])
    }
}

/// `floor(v)` as an integer for finite `v` (without the libm call `f32::floor` is on targets
/// without SSE4.1; values beyond `i64`'s range saturate, far outside any image either way).
#[inline]
fn floor_i64(v: f32) -> i64 {
    let t = v as i64;
    if (t as f32) > v {
        t - 1
    } else {
        t
    }
}

/// One output pixel's four corners (order 00, 10, 01, 11 as (x, y)): source offsets clamped
/// into the plane, weights (0 for corners outside the image), and the derivative coefficients
/// of the value with respect to x and y per corner (0 outside).
#[derive(Debug, Clone, Copy, Default)]
struct Tap {
    q: [u32; 4],
    w: [f32; 4],
    ax: [f32; 4],
    ay: [f32; 4],
}

impl Tap {
    /// The tap of a sample at `(x, y)` in an `h x w` plane; all zero for non-finite coordinates.
    #[inline]
    fn new(x: f32, y: f32, h: usize, w: usize) -> Tap {
        if !x.is_finite() || !y.is_finite() {
            return Tap::default();
        }
        let (x0, y0) = (floor_i64(x), floor_i64(y));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let inside_x = |xi: i64| xi >= 0 && xi < w as i64;
        let inside_y = |yi: i64| yi >= 0 && yi < h as i64;
        let clamp = |v: i64, n: usize| v.clamp(0, n as i64 - 1) as usize;
        let mut t = Tap::default();
        let corners = [(0, 0), (1, 0), (0, 1), (1, 1)];
        let w_all = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let ax_all = [-(1.0 - fy), 1.0 - fy, -fy, fy];
        let ay_all = [-(1.0 - fx), -fx, 1.0 - fx, fx];
        for (k, (dx, dy)) in corners.into_iter().enumerate() {
            let (xi, yi) = (x0 + dx, y0 + dy);
            t.q[k] = (clamp(yi, h) * w + clamp(xi, w)) as u32;
            if inside_x(xi) && inside_y(yi) {
                t.w[k] = w_all[k];
                t.ax[k] = ax_all[k];
                t.ay[k] = ay_all[k];
            }
        }
        t
    }

    /// Adds `gv` times each corner's weight to the image gradient plane `d`.
    #[inline]
    fn scatter(&self, d: &mut [f32], gv: f32) {
        for k in 0..4 {
            d[self.q[k] as usize] += gv * self.w[k];
        }
    }

    /// The sampled value's derivatives `(d/dx, d/dy)` on plane `s`.
    #[inline]
    fn slopes(&self, s: &[f32]) -> (f32, f32) {
        let (mut dx, mut dy) = (0f32, 0f32);
        for k in 0..4 {
            let v = s[self.q[k] as usize];
            dx += self.ax[k] * v;
            dy += self.ay[k] * v;
        }
        (dx, dy)
    }

    /// The sampled value of plane `s`.
    #[inline]
    fn sample(&self, s: &[f32]) -> f32 {
        let v = |k: usize| s[self.q[k] as usize];
        self.w[0] * v(0) + self.w[1] * v(1) + self.w[2] * v(2) + self.w[3] * v(3)
    }
}

/// The taps of every output pixel of every image, `[n, ho * wo]`, in parallel over images.
fn taps(coords: &Coords, n: usize, h: usize, w: usize) -> Vec<Tap> {
    assert!(
        h * w <= u32::MAX as usize,
        "a sampled plane of {h}x{w} exceeds the u32 offsets of the fused kernel"
    );
    let (ho, wo) = (coords.ho, coords.wo);
    let mut t = vec![Tap::default(); n * ho * wo];
    t.par_chunks_mut(wo.max(1))
        .enumerate()
        .take(n * ho)
        .for_each(|(r, row)| {
            let (i, y) = (r / ho, r % ho);
            for (x, tap) in row.iter_mut().enumerate() {
                let (px, py) = coords.at(i, y, x);
                *tap = Tap::new(px, py, h, w);
            }
        });
    t
}

/// Forward: `img` `[n, c, h, w]` sampled at `coords` `[n, ho, wo, 2]`; returns
/// `[n, c, ho, wo]`.
fn forward_with(img: &[f32], coords: &Coords, [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    let (plane, out_plane) = (h * w, coords.ho * coords.wo);
    let mut out = vec![0f32; n * c * out_plane];
    if c < TABLE_MIN_CHANNELS {
        // Few channels: each pixel's tap is computed where it is used, in parallel over images.
        out.par_chunks_mut((c * out_plane).max(1))
            .enumerate()
            .take(n)
            .for_each(|(i, o)| {
                let src = &img[i * c * plane..(i + 1) * c * plane];
                for y in 0..coords.ho {
                    for x in 0..coords.wo {
                        let (px, py) = coords.at(i, y, x);
                        let tap = Tap::new(px, py, h, w);
                        let p = y * coords.wo + x;
                        for ch in 0..c {
                            o[ch * out_plane + p] = tap.sample(&src[ch * plane..][..plane]);
                        }
                    }
                }
            });
        return out;
    }
    let taps = taps(coords, n, h, w);
    per_plane(&mut out, out_plane, c, &taps, out_plane, |ic, t, o| {
        let s = &img[ic * plane..(ic + 1) * plane];
        for (v, tap) in o.iter_mut().zip(t) {
            *v = tap.sample(s);
        }
    });
    out
}

/// Runs `f(ic, taps of ic's image, plane ic of dst)` over the `dst.len() / len` planes of
/// `dst` (each `len` long; `c` channels per image) in parallel; `taps` holds `out_plane` taps
/// per image.
fn per_plane(
    dst: &mut [f32],
    len: usize,
    c: usize,
    taps: &[Tap],
    out_plane: usize,
    f: impl Fn(usize, &[Tap], &mut [f32]) + Sync,
) {
    dst.par_chunks_mut(len.max(1))
        .enumerate()
        .for_each(|(ic, d)| {
            let i = ic / c;
            f(ic, &taps[i * out_plane..(i + 1) * out_plane], d)
        });
}

/// From this many channels on, the taps are computed once into a table and the channels run
/// plane by plane over it (parallel over planes); with fewer, the table's memory traffic costs
/// more than recomputing each pixel's tap where it is used.
const TABLE_MIN_CHANNELS: usize = 8;

/// Output rows per task of the coordinate gradient.
const ROWS_PER_TASK: usize = 8;

/// Backward: `grad` `[n, c, ho, wo]` to `(d img [n, c, h, w], d pix [n, ho, wo, 2])`; the
/// image gradient only when `need_img` (a sampled frame is data and takes none).
fn backward_with(
    img: &[f32],
    coords: &Coords,
    grad: &[f32],
    [n, c, h, w]: [usize; 4],
    need_img: bool,
) -> (Option<Vec<f32>>, Vec<f32>) {
    let (ho, wo) = (coords.ho, coords.wo);
    let (plane, out_plane) = (h * w, ho * wo);
    if c < TABLE_MIN_CHANNELS {
        return backward_inline(img, coords, grad, [n, c, h, w], need_img);
    }
    let taps = taps(coords, n, h, w);
    // The image gradient: each (image, channel) plane scatters its own output pixels.
    let gi = need_img.then(|| {
        let mut gi = vec![0f32; n * c * plane];
        per_plane(&mut gi, plane, c, &taps, out_plane, |ic, t, d| {
            let g = &grad[ic * out_plane..(ic + 1) * out_plane];
            for (&gv, tap) in g.iter().zip(t) {
                tap.scatter(d, gv);
            }
        });
        gi
    });
    // The coordinate gradient: blocks of output rows, summing over the channels.
    let mut gp = vec![0f32; n * out_plane * 2];
    let block = ROWS_PER_TASK * wo;
    let blocks_per_image = ho.div_ceil(ROWS_PER_TASK);
    let mut chunks: Vec<(usize, usize, &mut [f32])> = Vec::with_capacity(n * blocks_per_image);
    for (i, image) in gp.chunks_mut((out_plane * 2).max(1)).enumerate().take(n) {
        for (b, chunk) in image.chunks_mut((block * 2).max(1)).enumerate() {
            chunks.push((i, b * block, chunk));
        }
    }
    chunks.into_par_iter().for_each(|(i, start, gp)| {
        let len = gp.len() / 2;
        let t = &taps[i * out_plane + start..][..len];
        for ch in 0..c {
            let s = &img[(i * c + ch) * plane..][..plane];
            let g = &grad[(i * c + ch) * out_plane + start..][..len];
            for ((pair, &gv), tap) in gp.chunks_exact_mut(2).zip(g).zip(t) {
                let (dx, dy) = tap.slopes(s);
                pair[0] += gv * dx;
                pair[1] += gv * dy;
            }
        }
    });
    (gi, gp)
}

/// [`backward_with`] for few channels: per image in parallel, each pixel's tap computed once
/// and used for every channel's scatter (when `need_img`) and the coordinate gradient.
fn backward_inline(
    img: &[f32],
    coords: &Coords,
    grad: &[f32],
    [n, c, h, w]: [usize; 4],
    need_img: bool,
) -> (Option<Vec<f32>>, Vec<f32>) {
    let (ho, wo) = (coords.ho, coords.wo);
    let (plane, out_plane) = (h * w, ho * wo);
    let mut gi = need_img.then(|| vec![0f32; n * c * plane]);
    let mut gp = vec![0f32; n * out_plane * 2];
    gp.par_chunks_mut((out_plane * 2).max(1))
        .zip(super::optional_chunks(gi.as_mut(), n, c * plane).into_par_iter())
        .enumerate()
        .take(n)
        .for_each(|(i, (gp, mut gi))| {
            let src = &img[i * c * plane..(i + 1) * c * plane];
            let g = &grad[i * c * out_plane..(i + 1) * c * out_plane];
            for y in 0..ho {
                for x in 0..wo {
                    let (px, py) = coords.at(i, y, x);
                    let tap = Tap::new(px, py, h, w);
                    let p = y * wo + x;
                    let (mut gx, mut gy) = (0f32, 0f32);
                    for ch in 0..c {
                        let gv = g[ch * out_plane + p];
                        let s = &src[ch * plane..][..plane];
                        if let Some(gi) = gi.as_deref_mut() {
                            tap.scatter(&mut gi[ch * plane..][..plane], gv);
                        }
                        let (dx, dy) = tap.slopes(s);
                        gx += gv * dx;
                        gy += gv * dy;
                    }
                    gp[2 * p] = gx;
                    gp[2 * p + 1] = gy;
                }
            }
        });
    (gi, gp)
}
