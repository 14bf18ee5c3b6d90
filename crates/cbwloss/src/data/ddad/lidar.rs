//! The lidar: point clouds read from their `.npz`, moved into a camera's frame and
//! projected into ground-truth depth maps (DGP's projection, the nearest point kept).

use super::*;

/// Checks the shape of a point-cloud array: `N x C` with `C >= 3`.
pub(super) fn check_cloud_shape(path: &Path, shape: &[usize]) -> Result<(usize, usize)> {
    match shape {
        [n, c] if *c >= 3 => Ok((*n, *c)),
        s => Err(parse_err(
            path,
            0,
            format!(
                "point cloud `{POINT_CLOUD_ARRAY}` has shape {s:?}; expected N x C with C >= 3 \
                 (x y z first)"
            ),
        )),
    }
}

/// Reads a point cloud `.npz`: the `x y z` columns of its `data` array. Errors name the file.
pub fn read_point_cloud(path: &Path) -> Result<Vec<[f32; 3]>> {
    let a = NpyArray::read_npz(path, POINT_CLOUD_ARRAY)?;
    let (_, c) = check_cloud_shape(path, &a.shape)?;
    Ok(a.data.chunks_exact(c).map(|r| [r[0], r[1], r[2]]).collect())
}

/// The `(N, C)` shape of a point cloud `.npz` from its header only (checked as
/// [`read_point_cloud`] would, without decompressing the points).
pub fn point_cloud_shape(path: &Path) -> Result<(usize, usize)> {
    check_cloud_shape(path, &NpyArray::npz_shape(path, POINT_CLOUD_ARRAY)?)
}

/// The transform of lidar points into the camera's frame for one sample: through the
/// datums' ego-poses when both carry one (`pose_WC⁻¹ · pose_WS`, as DGP and PackNet-SfM),
/// else through the calibration (`ext_camera⁻¹ · ext_lidar`: lidar -> vehicle -> camera).
pub fn lidar_to_camera(
    sample: &CameraSample,
    calibration: &Calibration,
    camera: &str,
    lidar: &str,
) -> Result<Se3> {
    if let (Some(cam), Some(lid)) = (sample.camera_pose, sample.lidar_pose) {
        return Ok(cam.inverse().compose(&lid));
    }
    let (_, cam_to_vehicle) = calibration.camera(camera)?;
    let lidar_to_vehicle = calibration.sensor(lidar)?.sensor_to_vehicle;
    Ok(cam_to_vehicle.inverse().compose(&lidar_to_vehicle))
}

/// Projects lidar points into one camera image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LidarProjection {
    /// The camera's intrinsics at the image's full size.
    pub intrinsics: Intrinsics,
    /// Lidar frame -> camera frame.
    pub lidar_to_camera: Se3,
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
}

impl LidarProjection {
    /// The pixel `(row, column)` and depth (the camera's z, metres) of one lidar point, or
    /// `None` when it is behind the camera (`z <= 0`), outside the image, or not finite.
    /// The pixel is `(trunc(v), trunc(u))`, as DGP's `.astype(int)`.
    pub fn project(&self, point: [f64; 3]) -> Option<(usize, usize, f64)> {
        let [x, y, z] = self.lidar_to_camera.apply(point);
        // `z <= 0` or NaN: behind the camera (or no point at all).
        if z.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        let k = &self.intrinsics;
        let u = k.fx * x / z + k.cx;
        let v = k.fy * y / z + k.cy;
        if !(u.is_finite() && v.is_finite()) {
            return None;
        }
        // Truncation toward zero (NumPy's astype(int)): u in (-1, 0) lands in column 0.
        let (col, row) = (u.trunc(), v.trunc());
        (col >= 0.0 && row >= 0.0 && col < self.width as f64 && row < self.height as f64)
            .then_some((row as usize, col as usize, z))
    }

    /// The depth map (`height·width`, row-major, metres, 0 = no point) of `points` (lidar
    /// frame): each point projected, the nearest kept per pixel.
    pub fn depth_map(&self, points: &[[f32; 3]]) -> Vec<f32> {
        let mut depth = vec![0.0f32; self.height * self.width];
        for p in points {
            let Some((row, col, z)) = self.project([p[0] as f64, p[1] as f64, p[2] as f64]) else {
                continue;
            };
            let d = &mut depth[row * self.width + col];
            let z = z as f32;
            if *d == 0.0 || z < *d {
                *d = z;
            }
        }
        depth
    }
}

/// One frame of ground truth: a camera sample with its point cloud and projection.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruthSample {
    /// The scene file.
    pub scene: PathBuf,
    /// The sample.
    pub sample: CameraSample,
    /// The point cloud.
    pub point_cloud: PathBuf,
    /// Its projection into the camera at the image's full size.
    pub projection: LidarProjection,
}

impl GroundTruthSample {
    /// The depth map (`height·width`, metres, 0 = no point): the point cloud read and projected.
    pub fn depth_map(&self) -> Result<Vec<f32>> {
        Ok(self
            .projection
            .depth_map(&read_point_cloud(&self.point_cloud)?))
    }
}

/// The ground-truth samples of `camera` in a split, in the index's scene order and each
/// scene's sample order (the order `cbw eval export-gt` numbers them in). The image size is
/// read from each image's header. Errors name the file: a scene not on disk, a sample without
/// the camera or the lidar, a calibration without them.
pub fn ground_truth_samples(
    index: &DatasetIndex,
    split: DdadSplit,
    camera: &str,
) -> Result<Vec<GroundTruthSample>> {
    let mut out = Vec::new();
    for path in index.scenes(split) {
        let scene = open_listed_scene(index, split, path)?;
        // What `cbw data check` refuses, the ground truth refuses (headers only: no decoding).
        let mut report = crate::data::check::CheckReport::default();
        crate::data::check::check_ddad_scene(&scene, split, camera, 1, false, &mut report, &|_| {});
        if let Some(problem) = report.problems.first() {
            return Err(CbwError::Dataset(format!(
                "{problem}{}",
                match report.problems.len() {
                    1 => String::new(),
                    n => format!(" (and {} more: `cbw data check` lists them)", n - 1),
                }
            )));
        }
        let mut cache = CalibrationCache::default();
        for s in scene.camera_samples_checked(camera, LIDAR)? {
            let cloud = s.point_cloud.clone().ok_or_else(|| {
                parse_err(
                    &scene.path,
                    0,
                    format!(
                        "sample {} ({}): no {LIDAR} point cloud for the ground truth",
                        s.index, s.timestamp
                    ),
                )
            })?;
            let calib = cache.get(&s.calibration)?;
            let (k, _) = calib.camera(camera)?;
            let (height, width) = image_io::image_size(&s.image)?;
            let projection = LidarProjection {
                intrinsics: k,
                lidar_to_camera: lidar_to_camera(&s, calib, camera, LIDAR)?,
                height,
                width,
            };
            out.push(GroundTruthSample {
                scene: scene.path.clone(),
                sample: s,
                point_cloud: cloud,
                projection,
            });
        }
    }
    Ok(out)
}
