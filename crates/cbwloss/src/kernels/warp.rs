//! The camera-flow warp (paper eq. 1-3, 3_4; [`crate::geometry::camera_flow_warp`]) as fused
//! ops with their backward passes.
//!
//! Per pixel `p = (x, y, 1)` with depth `d`: the ray `r = K⁻¹p`, the point `X = d·r`, the moved
//! point `X' = R·X + t`, its image `c = K·X'`, the projection `p̂ = (c₀, c₁) / max(c₂, 1e-3)`
//! and the computed depth `ẑ = c₂`. Composed from burn's ops that is three batched 3x3 matmuls
//! over `[B, 3, H·W]`, the pixel grid's creation, expansion, narrows and permutes, a clamp and
//! a division, and a dozen comparisons and logical ands for the in-view mask, 25-odd nodes per
//! warp and 20 warps per training step.
//!
//! Here each output the losses read is one node over the depth `[B, 1, H, W]` and the camera
//! `[B, 1, 1, 30]` (`[R | t]` row-major, then `K`, then `K⁻¹`, both row-major): the sampling
//! coordinates `[B, H, W, 2]` (interleaved, the layout the sampler reads), the camera flow
//! `p̂ - p` `[B, 2, H, W]`, the computed depth `[B, 1, H, W]` and the in-view mask (no gradient).
//! Each recomputes the few multiply-adds of its pixel instead of sharing a stored projection:
//! that is cheaper than the slices a shared output would need, whose backward zero-fills a
//! full-size buffer per slice. Per image the camera is composed once (in f64) into
//! `M = K·R·K⁻¹` and `K·t`, so that `c = d·(M·p) + K·t`, and along a row `M·p = a + x·b`:
//! three multiply-adds and a division per result. The backward of each gives the depth's
//! gradient per pixel (`∂c·(M·p)`) and the pose's from nine sums per (image, row) in f64
//! (`Σ ∂c·d`, `Σ ∂c·d·x`, `Σ ∂c`), added in row order, so it is the same on any number of
//! threads. `K` and `K⁻¹` are data (the caller takes the
//! composed path when either is tracked); the camera's gradient holds zeros there.

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, optional_chunks, values};
use crate::geometry::warp::{Warp, BORDER_TOLERANCE, MIN_PROJECTED_DEPTH};

/// Values per image of the packed camera: `[R | t]` (12), `K` (9), `K⁻¹` (9).
const CAMERA: usize = 30;

/// The fused camera-flow warp when `B` is a CPU backend the kernels serve, every tensor holds
/// f32 and the intrinsics take no gradient; `None` sends the caller to the composed path.
///
/// `depth`: `[B, 1, H, W]`; `k`, `k_inv`: `[B, 3, 3]`; `pose_src_to_dst`: `[B, 3, 4]`. The
/// result is the same [`Warp`] the composed path returns, differentiable w.r.t. the depth and
/// the pose.
pub fn try_camera_flow_warp<B: Backend>(
    depth: &Tensor<B, 4>,
    k: &Tensor<B, 3>,
    k_inv: &Tensor<B, 3>,
    pose_src_to_dst: &Tensor<B, 3>,
) -> Option<Warp<B>> {
    let [b, c, h, w] = depth.dims();
    let f32s = [
        depth.dtype(),
        k.dtype(),
        k_inv.dtype(),
        pose_src_to_dst.dtype(),
    ]
    .iter()
    .all(|d| *d == DType::F32);
    let usable = super::enabled()
        && super::serves::<B>()
        && f32s
        && c == 1
        && h > 0
        && w > 0
        && k.dims() == [b, 3, 3]
        && k_inv.dims() == [b, 3, 3]
        && pose_src_to_dst.dims() == [b, 3, 4]
        && !k.is_require_grad()
        && !k_inv.is_require_grad();
    if !usable {
        return None;
    }
    let camera = Tensor::cat(
        vec![
            pose_src_to_dst.clone().reshape([b, 12]),
            k.clone().reshape([b, 9]),
            k_inv.clone().reshape([b, 9]),
        ],
        1,
    )
    .reshape([b, 1, 1, CAMERA]);
    Some(Warp {
        pixels: node::<B, PixelsOut>(depth.clone(), camera.clone())?,
        flow: node::<B, FlowOut>(depth.clone(), camera.clone())?,
        computed_depth: node::<B, DepthOut>(depth.clone(), camera.clone())?,
        valid: node::<B, ValidOut>(depth.clone().detach(), camera.detach())?,
    })
}

/// One of the warp's results as one node over `depth` `[B, 1, H, W]` and the packed camera
/// `[B, 1, 1, 30]`; `None` when `B` is not a backend the kernels serve.
fn node<B: Backend, O: WarpOutput>(
    depth: Tensor<B, 4>,
    camera: Tensor<B, 4>,
) -> Option<Tensor<B, 4>> {
    super::run_binary::<B, WarpOp<O>>(true, depth, camera).ok()
}

/// Which of the warp's results a node computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Output {
    /// `p̂`, `[B, H, W, 2]`.
    Pixels,
    /// `p̂ - p`, `[B, 2, H, W]`.
    Flow,
    /// `ẑ = c₂`, `[B, 1, H, W]`.
    Depth,
    /// The in-view mask, `[B, 1, H, W]`: 1 where `p̂` is inside the centre grid (within
    /// [`BORDER_TOLERANCE`]) and `ẑ > 1e-3` (no gradient).
    Valid,
}

/// Names one of the warp's results at the type level, for [`WarpOp`].
pub(crate) trait WarpOutput: std::fmt::Debug + Send + 'static {
    /// The op profile's name.
    const NAME: &'static str;
    /// The result.
    const OUTPUT: Output;
}

macro_rules! warp_output {
    ($t:ident, $name:literal, $out:expr) => {
        #[derive(Debug)]
        pub(crate) struct $t;
        impl WarpOutput for $t {
            const NAME: &'static str = $name;
            const OUTPUT: Output = $out;
        }
    };
}
warp_output!(PixelsOut, "cbw_warp_pixels", Output::Pixels);
warp_output!(FlowOut, "cbw_warp_flow", Output::Flow);
warp_output!(DepthOut, "cbw_warp_depth", Output::Depth);
warp_output!(ValidOut, "cbw_warp_valid", Output::Valid);

/// One image's camera, unpacked and composed: per pixel `c = d·(M·p) + K·t` with
/// `M = K·R·K⁻¹`, and along a row `M·p = a + x·b` (`b` = `M`'s first column).
#[derive(Debug, Clone, Copy)]
struct Camera {
    /// `K·R·K⁻¹`, row-major.
    m: [[f32; 3]; 3],
    /// `K·t`.
    kt: [f32; 3],
    /// `K`, for the pose's gradient.
    k: [[f64; 3]; 3],
    /// `K⁻¹`, for the rays of the pose's gradient.
    k_inv: [[f64; 3]; 3],
}

impl Camera {
    /// Image `i`'s camera from the packed `[B, 1, 1, 30]` values.
    fn of(v: &[f32], i: usize) -> Self {
        let v: Vec<f64> = v[i * CAMERA..(i + 1) * CAMERA]
            .iter()
            .map(|&x| f64::from(x))
            .collect();
        let mat = |o: usize| {
            [
                [v[o], v[o + 1], v[o + 2]],
                [v[o + 3], v[o + 4], v[o + 5]],
                [v[o + 6], v[o + 7], v[o + 8]],
            ]
        };
        let r = [[v[0], v[1], v[2]], [v[4], v[5], v[6]], [v[8], v[9], v[10]]];
        let t = [v[3], v[7], v[11]];
        let (k, k_inv) = (mat(12), mat(21));
        let mul = |a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]| {
            let mut c = [[0f64; 3]; 3];
            for (i, row) in c.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = (0..3).map(|l| a[i][l] * b[l][j]).sum();
                }
            }
            c
        };
        let m = mul(&mul(&k, &r), &k_inv);
        let kt: [f64; 3] = std::array::from_fn(|i| (0..3).map(|l| k[i][l] * t[l]).sum());
        Camera {
            m: m.map(|row| row.map(|x| x as f32)),
            kt: kt.map(|x| x as f32),
            k,
            k_inv,
        }
    }

    /// Row `y`'s `(a, b)`: `M·(x, y, 1) = a + x·b`.
    fn row(&self, y: f32) -> Row {
        let m = &self.m;
        Row {
            a: [
                m[0][1] * y + m[0][2],
                m[1][1] * y + m[1][2],
                m[2][1] * y + m[2][2],
            ],
            b: [m[0][0], m[1][0], m[2][0]],
            kt: self.kt,
        }
    }
}

/// One row of one image: see [`Camera::row`].
#[derive(Debug, Clone, Copy)]
struct Row {
    a: [f32; 3],
    b: [f32; 3],
    kt: [f32; 3],
}

impl Row {
    /// `M·p` and `c = d·M·p + K·t` of pixel `x` of the row at depth `d`.
    #[inline(always)]
    fn project(&self, x: f32, d: f32) -> ([f32; 3], [f32; 3]) {
        let q = [
            self.a[0] + x * self.b[0],
            self.a[1] + x * self.b[1],
            self.a[2] + x * self.b[2],
        ];
        let c = [
            d * q[0] + self.kt[0],
            d * q[1] + self.kt[1],
            d * q[2] + self.kt[2],
        ];
        (q, c)
    }
}

/// `max(c₂, 1e-3)`: the depth `p̂` divides by.
#[inline(always)]
fn clamped(c2: f32) -> f32 {
    c2.max(MIN_PROJECTED_DEPTH)
}

/// Whether `(x, y)` lies inside the centre grid of an `(h, w)` image and `c₂` in front of the
/// camera ([`crate::geometry::in_view_mask`]).
#[inline(always)]
fn in_view(x: f32, y: f32, c2: f32, hi_x: f32, hi_y: f32) -> bool {
    let lo = -BORDER_TOLERANCE as f32;
    x >= lo && x <= hi_x && y >= lo && y <= hi_y && c2 > MIN_PROJECTED_DEPTH
}

/// One forward task's output: image, row, the row (or the flow's x plane row) and the flow's y
/// plane row.
type OutputRow<'a> = (usize, usize, &'a mut [f32], Option<&'a mut [f32]>);

/// The fused op of one of the warp's results for [`super::run_binary`]: `x` the depth
/// `[B, 1, H, W]`, `y` the packed camera `[B, 1, 1, 30]`.
#[derive(Debug)]
pub(crate) struct WarpOp<O>(std::marker::PhantomData<O>);

impl<O: WarpOutput> super::BinaryKernel for WarpOp<O> {
    const NAME: &'static str = O::NAME;

    fn forward(depth: &FlexTensor, camera: &FlexTensor) -> FlexTensor {
        let [n, _, h, w] = dims4(depth).expect("rank 4");
        let (vd, vc) = (values(depth).expect("f32"), values(camera).expect("f32"));
        let cams: Vec<Camera> = (0..n).map(|i| Camera::of(&vc, i)).collect();
        let (hi_x, hi_y) = (
            (w as f64 - 1.0 + BORDER_TOLERANCE) as f32,
            (h as f64 - 1.0 + BORDER_TOLERANCE) as f32,
        );
        let two = matches!(O::OUTPUT, Output::Pixels | Output::Flow);
        let mut out = vec![0f32; n * if two { 2 } else { 1 } * h * w];
        // One task per (image, row): its output rows (interleaved pairs for the pixels, one
        // row per channel plane otherwise).
        let rows: Vec<OutputRow<'_>> = match O::OUTPUT {
            Output::Pixels => out
                .chunks_mut(2 * w)
                .enumerate()
                .map(|(k, row)| (k / h, k % h, row, None))
                .collect(),
            Output::Flow => {
                let mut rows = Vec::with_capacity(n * h);
                for (i, image) in out.chunks_mut(2 * h * w).enumerate() {
                    let (px, py) = image.split_at_mut(h * w);
                    for (y, (rx, ry)) in px.chunks_mut(w).zip(py.chunks_mut(w)).enumerate() {
                        rows.push((i, y, rx, Some(ry)));
                    }
                }
                rows
            }
            Output::Depth | Output::Valid => out
                .chunks_mut(w)
                .enumerate()
                .map(|(k, row)| (k / h, k % h, row, None))
                .collect(),
        };
        rows.into_par_iter().for_each(|(i, y, row, second)| {
            let yf = y as f32;
            let r = cams[i].row(yf);
            let d = &vd[(i * h + y) * w..(i * h + y + 1) * w];
            match O::OUTPUT {
                Output::Pixels => {
                    for (x, (&dv, o)) in d.iter().zip(row.chunks_exact_mut(2)).enumerate() {
                        let (_, c) = r.project(x as f32, dv);
                        let z = clamped(c[2]);
                        o[0] = c[0] / z;
                        o[1] = c[1] / z;
                    }
                }
                Output::Flow => {
                    let ry = second.expect("the flow's second plane");
                    for (x, ((&dv, ox), oy)) in d.iter().zip(row).zip(ry).enumerate() {
                        let xf = x as f32;
                        let (_, c) = r.project(xf, dv);
                        let z = clamped(c[2]);
                        *ox = c[0] / z - xf;
                        *oy = c[1] / z - yf;
                    }
                }
                Output::Depth => {
                    for (x, (&dv, o)) in d.iter().zip(row).enumerate() {
                        *o = r.project(x as f32, dv).1[2];
                    }
                }
                Output::Valid => {
                    for (x, (&dv, o)) in d.iter().zip(row).enumerate() {
                        let (_, c) = r.project(x as f32, dv);
                        let z = clamped(c[2]);
                        let inside = in_view(c[0] / z, c[1] / z, c[2], hi_x, hi_y);
                        *o = if inside { 1.0 } else { 0.0 };
                    }
                }
            }
        });
        let shape = match O::OUTPUT {
            Output::Pixels => [n, h, w, 2],
            Output::Flow => [n, 2, h, w],
            Output::Depth | Output::Valid => [n, 1, h, w],
        };
        flex_tensor(out, shape)
    }

    fn backward(
        depth: &FlexTensor,
        camera: &FlexTensor,
        grad: &FlexTensor,
        [need_depth, need_camera]: [bool; 2],
    ) -> (Option<FlexTensor>, Option<FlexTensor>) {
        let dims = dims4(depth).expect("rank 4");
        let [n, _, h, w] = dims;
        if O::OUTPUT == Output::Valid {
            // A mask: its gradient is zero everywhere (the node is built on detached inputs).
            return (
                need_depth.then(|| flex_tensor(vec![0.0; n * h * w], dims)),
                need_camera.then(|| flex_tensor(vec![0.0; n * CAMERA], [n, 1, 1, CAMERA])),
            );
        }
        let (vd, vc, vg) = (
            values(depth).expect("f32"),
            values(camera).expect("f32"),
            values(grad).expect("f32"),
        );
        let cams: Vec<Camera> = (0..n).map(|i| Camera::of(&vc, i)).collect();
        let plane = h * w;
        let mut gd = need_depth.then(|| vec![0f32; n * plane]);
        // Per (image, row): Σ dc·d, Σ dc·d·x and Σ dc, the sums the pose's gradient is made of
        // (left at zero when the camera takes no gradient).
        let mut partials = vec![[0f64; 9]; n * h];
        optional_chunks(gd.as_mut(), n * h, w)
            .into_par_iter()
            .zip(partials.par_iter_mut())
            .enumerate()
            .for_each(|(k, (mut gd_row, sums))| {
                let (i, y) = (k / h, k % h);
                let r = cams[i].row(y as f32);
                let d = &vd[(i * h + y) * w..(i * h + y + 1) * w];
                let grad_at = |x: usize| match O::OUTPUT {
                    Output::Pixels => {
                        let o = (i * plane + y * w + x) * 2;
                        (vg[o], vg[o + 1], 0.0)
                    }
                    Output::Flow => {
                        let o = i * 2 * plane + y * w + x;
                        (vg[o], vg[o + plane], 0.0)
                    }
                    Output::Depth | Output::Valid => (0.0, 0.0, vg[i * plane + y * w + x]),
                };
                let mut acc = [0f64; 9];
                for (x, &dv) in d.iter().enumerate() {
                    let (gx, gy, gz) = grad_at(x);
                    let xf = x as f32;
                    let (q, c) = r.project(xf, dv);
                    let z = clamped(c[2]);
                    let inv = 1.0 / z;
                    // The clamp passes its gradient where c₂ >= 1e-3 (burn's clamp_min).
                    let through = if c[2] >= MIN_PROJECTED_DEPTH {
                        -(gx * c[0] + gy * c[1]) * inv * inv
                    } else {
                        0.0
                    };
                    let dc = [gx * inv, gy * inv, gz + through];
                    if let Some(row) = gd_row.as_deref_mut() {
                        row[x] = dc[0] * q[0] + dc[1] * q[1] + dc[2] * q[2];
                    }
                    if !need_camera {
                        continue;
                    }
                    for l in 0..3 {
                        let v = f64::from(dc[l]);
                        let vd = v * f64::from(dv);
                        acc[l] += vd;
                        acc[3 + l] += vd * f64::from(xf);
                        acc[6 + l] += v;
                    }
                }
                *sums = acc;
            });
        let gc = need_camera.then(|| {
            let mut gc = vec![0f32; n * CAMERA];
            for (i, cam) in cams.iter().enumerate() {
                // Over the rows, in row order: A_l = Σ dc_l·d, Y_l = Σ dc_l·d·y,
                // X_l = Σ dc_l·d·x, s_l = Σ dc_l.
                let (mut a, mut yy, mut xx, mut s) = ([0f64; 3], [0f64; 3], [0f64; 3], [0f64; 3]);
                for (y, part) in partials[i * h..(i + 1) * h].iter().enumerate() {
                    for l in 0..3 {
                        a[l] += part[l];
                        yy[l] += part[l] * y as f64;
                        xx[l] += part[3 + l];
                        s[l] += part[6 + l];
                    }
                }
                // With the ray r = K⁻¹(x, y, 1): S_lj = Σ dc_l·d·r_j, then through c = K·X':
                // ∂R_kj = Σ_l K_lk·S_lj and ∂t_k = Σ_l K_lk·s_l.
                let ki = &cam.k_inv;
                let big_s: [[f64; 3]; 3] = std::array::from_fn(|l| {
                    std::array::from_fn(|j| ki[j][0] * xx[l] + ki[j][1] * yy[l] + ki[j][2] * a[l])
                });
                let g = &mut gc[i * CAMERA..i * CAMERA + 12];
                for kk in 0..3 {
                    for j in 0..3 {
                        let v: f64 = (0..3).map(|l| cam.k[l][kk] * big_s[l][j]).sum();
                        g[4 * kk + j] = v as f32;
                    }
                    let v: f64 = (0..3).map(|l| cam.k[l][kk] * s[l]).sum();
                    g[4 * kk + 3] = v as f32;
                }
            }
            flex_tensor(gc, [n, 1, 1, CAMERA])
        });
        (gd.map(|g| flex_tensor(g, dims)), gc)
    }
}
