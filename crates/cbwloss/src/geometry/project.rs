//! Back-projection, rigid transformation, projection and camera flow (paper eq. 1-3, 3_4).

use burn::tensor::{backend::Backend, Device, Tensor, TensorData};

use super::{
    sample::in_view_mask,
    warp::{Warp, MIN_PROJECTED_DEPTH},
};

/// The homogeneous pixel grid `(x, y, 1)` of an `(h, w)` image, `[1, 3, h·w]`, row-major
/// (index `y·w + x`), pixel centres at integers. Created with the dtype of `like`.
pub fn pixel_grid<B: Backend>(
    h: usize,
    w: usize,
    device: &Device<B>,
    dtype: burn::tensor::DType,
) -> Tensor<B, 3> {
    let n = h * w;
    let mut data = Vec::with_capacity(3 * n);
    data.extend((0..n).map(|i| (i % w) as f32));
    data.extend((0..n).map(|i| (i / w) as f32));
    data.extend(std::iter::repeat_n(1.0f32, n));
    Tensor::from_data(TensorData::new(data, [1, 3, n]), (device, dtype))
}

/// Back-projects a depth map to 3-D points in its camera frame (eq. 1): `X = d·K^-1·[x, y, 1]`.
///
/// `depth`: `[B, 1, H, W]`; `k_inv`: `[B, 3, 3]`; returns `[B, 3, H·W]`.
pub fn backproject<B: Backend>(depth: Tensor<B, 4>, k_inv: Tensor<B, 3>) -> Tensor<B, 3> {
    let [b, _, h, w] = depth.dims();
    let grid = pixel_grid::<B>(h, w, &depth.device(), depth.dtype());
    let rays = k_inv.matmul(grid.expand([b, 3, h * w])); // [B, 3, N]
    rays * depth.reshape([b, 1, h * w])
}

/// Applies a rigid transform (eq. 2): `X' = R·X + t`.
///
/// `points`: `[B, 3, N]`; `pose`: `[B, 3, 4]` = `[R | t]`; returns `[B, 3, N]`.
pub fn transform_points<B: Backend>(points: Tensor<B, 3>, pose: Tensor<B, 3>) -> Tensor<B, 3> {
    let r = pose.clone().narrow(2, 0, 3);
    let t = pose.narrow(2, 3, 1);
    r.matmul(points) + t
}

/// Projects 3-D points with `K` (eq. 3): returns the pixel coordinates `[B, 2, N]` and the depth
/// `z` `[B, 1, N]`. The division uses `max(z, 1e-3)` so points behind the camera stay finite;
/// [`in_view_mask`] marks them invalid.
pub fn project<B: Backend>(points: Tensor<B, 3>, k: Tensor<B, 3>) -> (Tensor<B, 3>, Tensor<B, 3>) {
    let cam = k.matmul(points); // [B, 3, N]
    let z = cam.clone().narrow(1, 2, 1);
    let xy = cam.narrow(1, 0, 2) / z.clone().clamp_min(MIN_PROJECTED_DEPTH);
    (xy, z)
}

/// Warps the pixel grid of a source frame with its depth into a destination frame.
///
/// With the target's depth and `T_tgt_to_ref` this gives the **backward camera flow** `u_b` and
/// the coordinates at which `I_ref` is sampled to synthesise `Î_tgt`; with the reference's depth
/// and `T_ref_to_tgt` it gives the **forward camera flow** `u_f`.
///
/// `depth`: `[B, 1, H, W]`; `k`, `k_inv`: `[B, 3, 3]`; `pose_src_to_dst`: `[B, 3, 4]`.
/// The destination image has the same size `(H, W)`.
///
/// On the CPU backends this is fused ops ([`crate::kernels::warp`]);
/// [`camera_flow_warp_reference`] is the composed path every other backend takes.
pub fn camera_flow_warp<B: Backend>(
    depth: Tensor<B, 4>,
    k: Tensor<B, 3>,
    k_inv: Tensor<B, 3>,
    pose_src_to_dst: Tensor<B, 3>,
) -> Warp<B> {
    crate::kernels::warp::try_camera_flow_warp(&depth, &k, &k_inv, &pose_src_to_dst)
        .unwrap_or_else(|| camera_flow_warp_reference(depth, k, k_inv, pose_src_to_dst))
}

/// [`camera_flow_warp`] composed from burn's tensor ops (any backend).
pub fn camera_flow_warp_reference<B: Backend>(
    depth: Tensor<B, 4>,
    k: Tensor<B, 3>,
    k_inv: Tensor<B, 3>,
    pose_src_to_dst: Tensor<B, 3>,
) -> Warp<B> {
    let [b, _, h, w] = depth.dims();
    let points = backproject(depth.clone(), k_inv);
    let moved = transform_points(points, pose_src_to_dst);
    let (xy, z) = project(moved, k);
    let grid = pixel_grid::<B>(h, w, &depth.device(), depth.dtype()).narrow(1, 0, 2);
    let flow = (xy.clone() - grid).reshape([b, 2, h, w]);
    let pixels = xy.reshape([b, 2, h, w]).permute([0, 2, 3, 1]);
    let computed_depth = z.reshape([b, 1, h, w]);
    let valid = in_view_mask(pixels.clone(), computed_depth.clone(), h, w);
    Warp {
        pixels,
        flow,
        computed_depth,
        valid,
    }
}
