//! Pinhole intrinsics and how they follow resize, crop and horizontal flip.

use burn::tensor::{backend::Backend, Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// Pinhole camera intrinsics in pixels: `K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (pixel centres at integers).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Intrinsics {
    /// New intrinsics from the four pinhole parameters.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// From a row-major 3x3 matrix. Returns `None` unless it has the pinhole form
    /// (zero skew, last row `0 0 1`, positive focal lengths).
    pub fn from_matrix(m: [[f64; 3]; 3]) -> Option<Self> {
        let ok = m[0][1].abs() < 1e-9
            && m[1][0].abs() < 1e-9
            && m[2][0].abs() < 1e-9
            && m[2][1].abs() < 1e-9
            && (m[2][2] - 1.0).abs() < 1e-9
            && m[0][0] > 0.0
            && m[1][1] > 0.0;
        ok.then(|| Self::new(m[0][0], m[1][1], m[0][2], m[1][2]))
    }

    /// Checks that these intrinsics can belong to an image of `size = (h, w)`: finite, focal
    /// lengths between 0.05 and 50 times the image's width (fx) and height (fy) (a fisheye to a
    /// long telephoto lens), the principal point within one image size of the image. Returns
    /// what is wrong.
    pub fn check_plausible(&self, size: (usize, usize)) -> std::result::Result<(), String> {
        let (h, w) = (size.0 as f64, size.1 as f64);
        let in_range = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo && v <= hi;
        if !in_range(self.fx, 0.05 * w, 50.0 * w) || !in_range(self.fy, 0.05 * h, 50.0 * h) {
            return Err(format!(
                "implausible focal lengths fx = {}, fy = {} for a {}x{} image (expected \
                 0.05-50 times the width and the height, in pixels)",
                self.fx, self.fy, size.0, size.1
            ));
        }
        if !in_range(self.cx, -w, 2.0 * w) || !in_range(self.cy, -h, 2.0 * h) {
            return Err(format!(
                "implausible principal point ({}, {}) for a {}x{} image",
                self.cx, self.cy, size.0, size.1
            ));
        }
        Ok(())
    }

    /// The row-major 3x3 matrix.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The closed-form inverse of `K`, row-major.
    pub fn inverse_matrix(&self) -> [[f64; 3]; 3] {
        [
            [1.0 / self.fx, 0.0, -self.cx / self.fx],
            [0.0, 1.0 / self.fy, -self.cy / self.fy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Intrinsics after resizing an image from `from = (h, w)` to `to = (h, w)`.
    ///
    /// Uses the field's convention (SfMLearner, monodepth2, and the KITTI numbers our tests pin):
    /// every row of `K` except the last is multiplied by the scale factor, `fx' = fx·sx`,
    /// `cx' = cx·sx`. (An exact half-pixel-centre model would give `cx' = (cx+0.5)·sx - 0.5`;
    /// the difference is below half a pixel and we follow the field so numbers compare.)
    pub fn resized(&self, from: (usize, usize), to: (usize, usize)) -> Self {
        let sy = to.0 as f64 / from.0 as f64;
        let sx = to.1 as f64 / from.1 as f64;
        Self::new(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)
    }

    /// Intrinsics after scaling the image by `(sy, sx)` (same convention as [`Self::resized`]).
    pub fn scaled(&self, sy: f64, sx: f64) -> Self {
        Self::new(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)
    }

    /// Intrinsics after cropping the image so that pixel `(x0, y0)` becomes the origin.
    pub fn cropped(&self, x0: f64, y0: f64) -> Self {
        Self::new(self.fx, self.fy, self.cx - x0, self.cy - y0)
    }

    /// Intrinsics after flipping an image of width `w` horizontally (`x' = w - 1 - x`).
    ///
    /// The flipped image is what a camera with `x` mirrored sees; with `fx` kept positive the
    /// principal point moves to `w - 1 - cx`. Poses of a flipped snippet mirror too (the
    /// network learns them; ground truth must be mirrored by the caller).
    pub fn flipped(&self, w: usize) -> Self {
        Self::new(self.fx, self.fy, (w as f64 - 1.0) - self.cx, self.cy)
    }

    /// `K` as a `[1, 3, 3]` tensor.
    pub fn to_tensor<B: Backend>(&self, device: &Device<B>) -> Tensor<B, 3> {
        matrix_tensor(self.matrix(), device)
    }

    /// `K^-1` as a `[1, 3, 3]` tensor.
    pub fn inverse_tensor<B: Backend>(&self, device: &Device<B>) -> Tensor<B, 3> {
        matrix_tensor(self.inverse_matrix(), device)
    }

    /// A batch of intrinsics as `(K, K^-1)`, each `[B, 3, 3]`.
    pub fn batch_tensors<B: Backend>(
        batch: &[Intrinsics],
        device: &Device<B>,
    ) -> (Tensor<B, 3>, Tensor<B, 3>) {
        let k: Vec<_> = batch.iter().map(|k| k.to_tensor::<B>(device)).collect();
        let k_inv: Vec<_> = batch
            .iter()
            .map(|k| k.inverse_tensor::<B>(device))
            .collect();
        (Tensor::cat(k, 0), Tensor::cat(k_inv, 0))
    }
}

fn matrix_tensor<B: Backend>(m: [[f64; 3]; 3], device: &Device<B>) -> Tensor<B, 3> {
    let flat: Vec<f32> = m.iter().flatten().map(|v| *v as f32).collect();
    Tensor::from_data(TensorData::new(flat, [1, 3, 3]), device)
}
