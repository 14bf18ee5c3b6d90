//! Rigid transforms: pose vector <-> matrix with `R = Rx·Ry·Rz` (eq. 2), closed-form inverse.
//!
//! Two forms: batched tensors for training (`[B, 6]` vectors, `[B, 3, 4]` matrices) and the
//! plain [`Se3`] (f64) for ground truth, trajectories and the synthetic world.

use burn::tensor::{backend::Backend, Tensor};
use serde::{Deserialize, Serialize};

/// Converts pose vectors `(tx, ty, tz, rx, ry, rz)` `[B, 6]` to matrices `[R | t]` `[B, 3, 4]`
/// with `R = Rx(rx)·Ry(ry)·Rz(rz)`.
pub fn pose_vec_to_mat<B: Backend>(vec: Tensor<B, 2>) -> Tensor<B, 3> {
    let [b, _] = vec.dims();
    let t = vec.clone().narrow(1, 0, 3).reshape([b, 3, 1]);
    let angle = |i: usize| vec.clone().narrow(1, 3 + i, 1); // [B, 1]
    let (rx, ry, rz) = (angle(0), angle(1), angle(2));
    let zero = rx.zeros_like();
    let one = zero.clone() + 1.0;
    let mat = |e: [Tensor<B, 2>; 9]| Tensor::cat(e.to_vec(), 1).reshape([b, 3, 3]);
    let (cx, sx) = (rx.clone().cos(), rx.sin());
    let (cy, sy) = (ry.clone().cos(), ry.sin());
    let (cz, sz) = (rz.clone().cos(), rz.sin());
    let z = || zero.clone();
    let o = || one.clone();
    let r_x = mat([o(), z(), z(), z(), cx.clone(), -sx.clone(), z(), sx, cx]);
    let r_y = mat([cy.clone(), z(), sy.clone(), z(), o(), z(), -sy, z(), cy]);
    let r_z = mat([cz.clone(), -sz.clone(), z(), sz, cz, z(), z(), z(), o()]);
    let r = r_x.matmul(r_y).matmul(r_z);
    Tensor::cat(vec![r, t], 2)
}

/// Closed-form inverse of rigid transforms (the paper's "Cinv"): `[R | t]^-1 = [Rᵀ | -Rᵀ·t]`.
///
/// `pose`: `[B, 3, 4]`; returns `[B, 3, 4]`.
pub fn invert_pose<B: Backend>(pose: Tensor<B, 3>) -> Tensor<B, 3> {
    let r_t = pose.clone().narrow(2, 0, 3).swap_dims(1, 2);
    let t = pose.narrow(2, 3, 1);
    let t_inv = -r_t.clone().matmul(t);
    Tensor::cat(vec![r_t, t_inv], 2)
}

/// A rigid transform in f64: `X' = r·X + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Se3 {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
}

impl Default for Se3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Se3 {
    /// The identity transform.
    pub fn identity() -> Self {
        Self {
            r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            t: [0.0; 3],
        }
    }

    /// From a pose vector `(tx, ty, tz, rx, ry, rz)`, `R = Rx·Ry·Rz`.
    pub fn from_vec(v: [f64; 6]) -> Self {
        let (sx, cx) = v[3].sin_cos();
        let (sy, cy) = v[4].sin_cos();
        let (sz, cz) = v[5].sin_cos();
        let rx = [[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]];
        let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
        let rz = [[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]];
        Self {
            r: mat3_mul(&mat3_mul(&rx, &ry), &rz),
            t: [v[0], v[1], v[2]],
        }
    }

    /// From a rotation quaternion `(qw, qx, qy, qz)` (Hamilton convention, as DGP's
    /// `geometry.proto` and pyquaternion use it: `X' = q·X·q⁻¹`) and a translation. The
    /// quaternion is normalised first (as pyquaternion does before building a matrix); `None`
    /// when it is zero or not finite.
    pub fn from_quaternion(q: [f64; 4], t: [f64; 3]) -> Option<Self> {
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !(n.is_finite() && n > 1e-12 && t.iter().all(|v| v.is_finite())) {
            return None;
        }
        let [w, x, y, z] = q.map(|v| v / n);
        let r = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        Some(Self { r, t })
    }

    /// Back to a pose vector `(tx, ty, tz, rx, ry, rz)` with `R = Rx·Ry·Rz`
    /// (`ry` in `[-π/2, π/2]`).
    pub fn to_vec(&self) -> [f64; 6] {
        // R = Rx·Ry·Rz gives r[0][2] = sin(ry), r[0][0] = cy·cz, r[0][1] = -cy·sz,
        // r[1][2] = -sx·cy, r[2][2] = cx·cy.
        let r = &self.r;
        let ry = r[0][2].clamp(-1.0, 1.0).asin();
        let rx = (-r[1][2]).atan2(r[2][2]);
        let rz = (-r[0][1]).atan2(r[0][0]);
        [self.t[0], self.t[1], self.t[2], rx, ry, rz]
    }

    /// The closed-form inverse `[Rᵀ | -Rᵀ·t]`.
    pub fn inverse(&self) -> Self {
        let rt = transpose(&self.r);
        let t = mat3_vec(&rt, &self.t);
        Self {
            r: rt,
            t: [-t[0], -t[1], -t[2]],
        }
    }

    /// Composition `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Se3) -> Self {
        let t = mat3_vec(&self.r, &other.t);
        Self {
            r: mat3_mul(&self.r, &other.r),
            t: [t[0] + self.t[0], t[1] + self.t[1], t[2] + self.t[2]],
        }
    }

    /// Applies the transform to a point.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let q = mat3_vec(&self.r, &p);
        [q[0] + self.t[0], q[1] + self.t[1], q[2] + self.t[2]]
    }

    /// The 3x4 matrix `[R | t]` row-major, as one line of a KITTI odometry pose file.
    pub fn to_row_major_3x4(&self) -> [f64; 12] {
        let mut out = [0.0; 12];
        for i in 0..3 {
            out[i * 4..i * 4 + 3].copy_from_slice(&self.r[i]);
            out[i * 4 + 3] = self.t[i];
        }
        out
    }

    /// From 12 row-major numbers `[R | t]` (a KITTI odometry pose line).
    pub fn from_row_major_3x4(v: &[f64; 12]) -> Self {
        let mut r = [[0.0; 3]; 3];
        let mut t = [0.0; 3];
        for i in 0..3 {
            r[i].copy_from_slice(&v[i * 4..i * 4 + 3]);
            t[i] = v[i * 4 + 3];
        }
        Self { r, t }
    }

    /// Rotation angle in radians.
    pub fn rotation_angle(&self) -> f64 {
        let tr = self.r[0][0] + self.r[1][1] + self.r[2][2];
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
    }

    /// Translation norm.
    pub fn translation_norm(&self) -> f64 {
        self.t.iter().map(|v| v * v).sum::<f64>().sqrt()
    }
}

fn mat3_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

fn mat3_vec(a: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}

fn transpose(a: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [a[0][i], a[1][i], a[2][i]])
}
