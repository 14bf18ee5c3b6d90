//! Multi-view geometry (SPEC §2, §4; paper eq. 1-3).
//!
//! # Conventions (stated once here; each is pinned by a test)
//! - **Pixels**: (x, y), x right, y down; pixel *centres* sit at integer coordinates, so the
//!   image spans x in `[-0.5, W - 0.5]` and the centre pixel grid is `0..W`.
//! - **Camera frame**: x right, y down, z forward (KITTI). `K = [[fx,0,cx],[0,fy,cy],[0,0,1]]`.
//! - **Poses**: a pose vector is `(tx, ty, tz, rx, ry, rz)`, rotation `R = Rx(rx)·Ry(ry)·Rz(rz)`.
//!   `T_tgt_to_ref` maps a point in the target camera frame into the reference camera frame:
//!   `X_ref = R·X_tgt + t`. Names always carry the direction (`tgt_to_ref`, `ref_to_tgt`).
//! - **Sampling**: bilinear, zero padding, `align_corners = true` in grid_sample's sense, which is
//!   exactly "pixel centres at integers": normalised `xn = 2·x/(W-1) - 1`.
//! - **Validity**: a projection is valid when it lands inside the centre grid
//!   (`0 <= x <= W-1`, `0 <= y <= H-1`) and in front of the camera (`z > 1e-3`).
//! - **Depth vs disparity**: networks output a sigmoid `x`; depth = `1 / (10·x + 0.01)`.

pub mod camera;
pub mod project;
pub mod sample;
pub mod se3;
pub mod warp;

pub use camera::Intrinsics;
pub use project::{
    backproject, camera_flow_warp, camera_flow_warp_reference, pixel_grid, project,
    transform_points,
};
pub use sample::{bilinear_sample, bilinear_sample_reference, in_view_mask, pixels_to_grid};
pub use se3::{invert_pose, pose_vec_to_mat, Se3};
pub use warp::{Warp, MIN_PROJECTED_DEPTH};
