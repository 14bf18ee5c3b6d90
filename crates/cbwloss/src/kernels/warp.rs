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
//! full-size buffer per slice. The backward of each gives the depth's gradient per pixel and
//! the pose's, summed over the pixels in f64, per (image, row) first and then in row order, so
//! it is the same on any number of threads. `K` and `K⁻¹` are data (the caller takes the
//! composed path when either is tracked); the camera's gradient holds zeros there.

use burn::tensor::{backend::Backend, DType, Tensor};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use super::{dims4, flex_tensor, optional_chunks, values};
use crate::geometry::{sample::BORDER_TOLERANCE, Warp, MIN_PROJECTED_DEPTH};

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
    let run = |kind: Output, d: Tensor<B, 4>, cam: Tensor<B, 4>| {
        let out = match kind {
            Output::Pixels => super::run_binary::<B, WarpOp<PixelsOut>>(true, d, cam),
            Output::Flow => super::run_binary::<B, WarpOp<FlowOut>>(true, d, cam),
            Output::Depth => super::run_binary::<B, WarpOp<DepthOut>>(true, d, cam),
            Output::Valid => super::run_binary::<B, WarpOp<ValidOut>>(true, d, cam),
        };
        out.ok()
    };
    Some(Warp {
        pixels: run(Output::Pixels, depth.clone(), camera.clone())?,
        flow: run(Output::Flow, depth.clone(), camera.clone())?,
        computed_depth: run(Output::Depth, depth.clone(), camera.clone())?,
        valid: run(Output::Valid, depth.clone().detach(), camera.detach())?,
    })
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

/// One image's camera, unpacked.
#[derive(Debug, Clone, Copy)]
struct Camera {
    r: [[f32; 3]; 3],
    t: [f32; 3],
    k: [[f32; 3]; 3],
    k_inv: [[f32; 3]; 3],
}

impl Camera {
    /// Image `i`'s camera from the packed `[B, 1, 1, 30]` values.
    fn of(v: &[f32], i: usize) -> Self {
        let v = &v[i * CAMERA..(i + 1) * CAMERA];
        let m = |o: usize| {
            [
                [v[o], v[o + 1], v[o + 2]],
                [v[o + 3], v[o + 4], v[o + 5]],
                [v[o + 6], v[o + 7], v[o + 8]],
            ]
        };
        Camera {
            r: [[v[0], v[1], v[2]], [v[4], v[5], v[6]], [v[8], v[9], v[10]]],
            t: [v[3], v[7], v[11]],
            k: m(12),
            k_inv: m(21),
        }
    }

    /// The projection of pixel `(x, y)` at depth `d`.
    #[inline]
    fn project(&self, x: f32, y: f32, d: f32) -> Projection {
        let (ki, r, k) = (&self.k_inv, &self.r, &self.k);
        let ray = [
            ki[0][0] * x + ki[0][1] * y + ki[0][2],
            ki[1][0] * x + ki[1][1] * y + ki[1][2],
            ki[2][0] * x + ki[2][1] * y + ki[2][2],
        ];
        let p = [ray[0] * d, ray[1] * d, ray[2] * d];
        let m = [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ];
        let c = [
            k[0][0] * m[0] + k[0][1] * m[1] + k[0][2] * m[2],
            k[1][0] * m[0] + k[1][1] * m[1] + k[1][2] * m[2],
            k[2][0] * m[0] + k[2][1] * m[1] + k[2][2] * m[2],
        ];
        let z = c[2].max(MIN_PROJECTED_DEPTH);
        Projection {
            ray,
            point: p,
            c,
            z,
            x: c[0] / z,
            y: c[1] / z,
        }
    }
}

/// What [`Camera::project`] computes for one pixel.
#[derive(Debug, Clone, Copy)]
struct Projection {
    ray: [f32; 3],
    point: [f32; 3],
    c: [f32; 3],
    /// `max(c₂, 1e-3)`.
    z: f32,
    x: f32,
    y: f32,
}

impl Projection {
    /// Back through the projection from the gradients of `p̂` (`gx`, `gy`) and of `ẑ` (`gz`):
    /// returns the depth's gradient and adds the pose's (`[R | t]` row-major) to `dpose`.
    #[inline]
    fn backward(&self, cam: &Camera, gx: f32, gy: f32, gz: f32, dpose: &mut [f64; 12]) -> f32 {
        let inv = 1.0 / self.z;
        let (k, r) = (&cam.k, &cam.r);
        // The clamp passes its gradient where c₂ >= 1e-3 (burn's clamp_min).
        let through = if self.c[2] >= MIN_PROJECTED_DEPTH {
            -(gx * self.c[0] + gy * self.c[1]) * inv * inv
        } else {
            0.0
        };
        let dc = [gx * inv, gy * inv, gz + through];
        let dm = [
            k[0][0] * dc[0] + k[1][0] * dc[1] + k[2][0] * dc[2],
            k[0][1] * dc[0] + k[1][1] * dc[1] + k[2][1] * dc[2],
            k[0][2] * dc[0] + k[1][2] * dc[1] + k[2][2] * dc[2],
        ];
        for i in 0..3 {
            for j in 0..3 {
                dpose[4 * i + j] += f64::from(dm[i] * self.point[j]);
            }
            dpose[4 * i + 3] += f64::from(dm[i]);
        }
        let dp = [
            r[0][0] * dm[0] + r[1][0] * dm[1] + r[2][0] * dm[2],
            r[0][1] * dm[0] + r[1][1] * dm[1] + r[2][1] * dm[2],
            r[0][2] * dm[0] + r[1][2] * dm[1] + r[2][2] * dm[2],
        ];
        dp[0] * self.ray[0] + dp[1] * self.ray[1] + dp[2] * self.ray[2]
    }

    /// Whether `p̂` lands inside the centre grid of an `(h, w)` image and in front of the
    /// camera ([`crate::geometry::in_view_mask`]).
    #[inline]
    fn in_view(&self, h: usize, w: usize) -> bool {
        let lo = -BORDER_TOLERANCE as f32;
        let (hi_x, hi_y) = (
            (w as f64 - 1.0 + BORDER_TOLERANCE) as f32,
            (h as f64 - 1.0 + BORDER_TOLERANCE) as f32,
        );
        self.x >= lo
            && self.x <= hi_x
            && self.y >= lo
            && self.y <= hi_y
            && self.c[2] > MIN_PROJECTED_DEPTH
    }
}

/// The fused op of one of the warp's results for [`super::run_binary`]: `x` the depth
/// `[B, 1, H, W]`, `y` the packed camera `[B, 1, 1, 30]`.
#[derive(Debug)]
pub(crate) struct WarpOp<O>(std::marker::PhantomData<O>);

impl<O: WarpOutput> super::BinaryKernel for WarpOp<O> {
    const NAME: &'static str = O::NAME;

    fn forward(depth: &FlexTensor, camera: &FlexTensor) -> FlexTensor {
        let [n, _, h, w] = dims4(depth).expect("rank 4");
        let (vd, vc) = (values(depth).expect("f32"), values(camera).expect("f32"));
        let channels = if O::OUTPUT == Output::Pixels || O::OUTPUT == Output::Flow {
            2
        } else {
            1
        };
        let mut out = vec![0f32; n * channels * h * w];
        // One task per (image, row): its `channels` output rows (interleaved pairs for the
        // pixels, one row per channel plane otherwise).
        let rows: Vec<(usize, usize, Vec<&mut [f32]>)> = match O::OUTPUT {
            Output::Pixels => out
                .chunks_mut(2 * w)
                .enumerate()
                .map(|(k, row)| (k / h, k % h, vec![row]))
                .collect(),
            Output::Flow => {
                let mut rows = Vec::with_capacity(n * h);
                for (i, image) in out.chunks_mut(2 * h * w).enumerate() {
                    let (px, py) = image.split_at_mut(h * w);
                    for (y, (rx, ry)) in px.chunks_mut(w).zip(py.chunks_mut(w)).enumerate() {
                        rows.push((i, y, vec![rx, ry]));
                    }
                }
                rows
            }
            Output::Depth | Output::Valid => out
                .chunks_mut(w)
                .enumerate()
                .map(|(k, row)| (k / h, k % h, vec![row]))
                .collect(),
        };
        rows.into_par_iter().for_each(|(i, y, mut row)| {
            let cam = Camera::of(&vc, i);
            let d = &vd[(i * h + y) * w..(i * h + y + 1) * w];
            let yf = y as f32;
            for (x, &dv) in d.iter().enumerate() {
                let p = cam.project(x as f32, yf, dv);
                match O::OUTPUT {
                    Output::Pixels => {
                        row[0][2 * x] = p.x;
                        row[0][2 * x + 1] = p.y;
                    }
                    Output::Flow => {
                        row[0][x] = p.x - x as f32;
                        row[1][x] = p.y - yf;
                    }
                    Output::Depth => row[0][x] = p.c[2],
                    Output::Valid => row[0][x] = if p.in_view(h, w) { 1.0 } else { 0.0 },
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
        let plane = h * w;
        let mut gd = need_depth.then(|| vec![0f32; n * plane]);
        let mut partials = vec![[0f64; 12]; n * h];
        optional_chunks(gd.as_mut(), n * h, w)
            .into_par_iter()
            .zip(partials.par_iter_mut())
            .enumerate()
            .for_each(|(k, (mut gd_row, dpose))| {
                let (i, y) = (k / h, k % h);
                let cam = Camera::of(&vc, i);
                let d = &vd[(i * h + y) * w..(i * h + y + 1) * w];
                for (x, &dv) in d.iter().enumerate() {
                    let (gx, gy, gz) = match O::OUTPUT {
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
                    let p = cam.project(x as f32, y as f32, dv);
                    let dd = p.backward(&cam, gx, gy, gz, dpose);
                    if let Some(row) = gd_row.as_deref_mut() {
                        row[x] = dd;
                    }
                }
            });
        let gc = need_camera.then(|| {
            let mut gc = vec![0f32; n * CAMERA];
            for i in 0..n {
                let mut sum = [0f64; 12];
                for part in &partials[i * h..(i + 1) * h] {
                    for (s, v) in sum.iter_mut().zip(part) {
                        *s += v;
                    }
                }
                for (g, s) in gc[i * CAMERA..i * CAMERA + 12].iter_mut().zip(sum) {
                    *g = s as f32;
                }
            }
            flex_tensor(gc, [n, 1, 1, CAMERA])
        });
        (gd.map(|g| flex_tensor(g, dims)), gc)
    }
}
