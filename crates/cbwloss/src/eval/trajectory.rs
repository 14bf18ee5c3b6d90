//! Full-trajectory evaluation, as the field's reference tools report it:
//!
//! - trajectory files: KITTI odometry (12 numbers per line, the row-major 3x4 camera-to-world
//!   matrix of each frame) and TUM (`timestamp tx ty tz qx qy qz qw` per line);
//! - the KITTI odometry devkit's `t_err` (%) and `r_err` (°/100 m): for every first frame in
//!   steps of 10 and every segment length 100, 200, ..., 800 m of ground-truth path, the relative
//!   pose error of the segment divided by its length, averaged over all segments;
//! - evo's APE after Umeyama Sim(3) alignment (`evo_ape --align --correct_scale`: translation
//!   part, RMSE and mean/median/std/min/max) and RPE between consecutive frames
//!   (`evo_rpe --delta 1`, translation in metres and rotation in degrees, on the aligned
//!   prediction).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{
    error::{CbwError, Result},
    geometry::Se3,
};

/// The largest translation a trajectory file may hold, metres (a million kilometres: past any
/// drive, and far below where squares of coordinates lose their precision).
pub const MAX_TRANSLATION: f64 = 1e9;

/// Checks that a pose read from a file is a pose: an orthonormal rotation with determinant 1
/// (to 1e-3, as files print six or more digits) and a translation within
/// [`MAX_TRANSLATION`].
fn check_pose(p: &Se3) -> std::result::Result<(), String> {
    let r = &p.r;
    let mut off = 0.0f64;
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r[i][k] * r[j][k]).sum();
            off = off.max((dot - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    if off > 1e-3 || det <= 0.0 {
        return Err(format!(
            "the rotation is not a rotation (R·Rᵀ is off the identity by {off:.3e}, det {det:.3e})"
        ));
    }
    if p.t.iter().any(|v| v.abs() > MAX_TRANSLATION) {
        return Err(format!(
            "translation ({}, {}, {}) m is beyond {MAX_TRANSLATION:e} m",
            p.t[0], p.t[1], p.t[2]
        ));
    }
    Ok(())
}

/// A trajectory file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrajectoryFormat {
    /// KITTI odometry: 12 numbers per line (row-major `[R | t]`, camera to world).
    Kitti,
    /// TUM: `timestamp tx ty tz qx qy qz qw` per line.
    Tum,
}

impl std::str::FromStr for TrajectoryFormat {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "kitti" => Ok(Self::Kitti),
            "tum" => Ok(Self::Tum),
            other => Err(format!("unknown trajectory format `{other}` (kitti, tum)")),
        }
    }
}

/// Camera-to-world poses with optional timestamps (TUM files carry them).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// One pose per frame, camera to world.
    pub poses: Vec<Se3>,
    /// Seconds, when the file had them.
    pub timestamps: Option<Vec<f64>>,
}

impl Trajectory {
    /// Reads a trajectory file; `format: None` guesses from the first data line (8 numbers =
    /// TUM, 12 = KITTI). Malformed lines are errors naming the file and line.
    pub fn read(path: &Path, format: Option<TrajectoryFormat>) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
        let mut poses = Vec::new();
        let mut stamps = Vec::new();
        let mut format = format;
        for (i, line) in text.lines().enumerate() {
            let trimmed = line.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let parse_err = |message: String| CbwError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            };
            let nums: Vec<f64> = trimmed
                .split_whitespace()
                .map(|t| {
                    t.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| parse_err(format!("`{t}` is not a finite number")))
                })
                .collect::<Result<_>>()?;
            let fmt = *format.get_or_insert(match nums.len() {
                8 => TrajectoryFormat::Tum,
                _ => TrajectoryFormat::Kitti,
            });
            match fmt {
                TrajectoryFormat::Kitti => {
                    let v: [f64; 12] = nums.as_slice().try_into().map_err(|_| {
                        parse_err(format!(
                            "a KITTI pose line has 12 numbers, this one has {}",
                            nums.len()
                        ))
                    })?;
                    let pose = Se3::from_row_major_3x4(&v);
                    check_pose(&pose).map_err(parse_err)?;
                    poses.push(pose);
                }
                TrajectoryFormat::Tum => {
                    if nums.len() != 8 {
                        return Err(parse_err(format!(
                            "a TUM line has 8 numbers (timestamp tx ty tz qx qy qz qw), this one has {}",
                            nums.len()
                        )));
                    }
                    let q = [nums[7], nums[4], nums[5], nums[6]];
                    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if norm.is_nan() || norm <= 1e-9 {
                        return Err(parse_err("the quaternion is zero".into()));
                    }
                    if let Some(&last) = stamps.last() {
                        if nums[0] <= last {
                            return Err(parse_err(format!(
                                "timestamp {} is not after the previous line's {last} (a TUM \
                                 trajectory's timestamps increase)",
                                nums[0]
                            )));
                        }
                    }
                    stamps.push(nums[0]);
                    let pose = Se3 {
                        r: quaternion_to_rotation(q.map(|v| v / norm)),
                        t: [nums[1], nums[2], nums[3]],
                    };
                    check_pose(&pose).map_err(parse_err)?;
                    poses.push(pose);
                }
            }
        }
        if poses.is_empty() {
            return Err(CbwError::Parse {
                path: path.to_path_buf(),
                line: 0,
                message: "no poses in the file".into(),
            });
        }
        Ok(Self {
            timestamps: (format == Some(TrajectoryFormat::Tum)).then_some(stamps),
            poses,
        })
    }

    /// Writes the trajectory atomically (temporary file, then rename). TUM lines use the
    /// stored timestamps, or the frame index times `frame_period` seconds.
    pub fn write(&self, path: &Path, format: TrajectoryFormat, frame_period: f64) -> Result<()> {
        let mut out = String::new();
        for (i, p) in self.poses.iter().enumerate() {
            match format {
                TrajectoryFormat::Kitti => {
                    let v = p.to_row_major_3x4();
                    let line: Vec<String> = v.iter().map(|x| format!("{x:.9e}")).collect();
                    out.push_str(&line.join(" "));
                }
                TrajectoryFormat::Tum => {
                    let ts = self
                        .timestamps
                        .as_ref()
                        .and_then(|t| t.get(i).copied())
                        .unwrap_or(i as f64 * frame_period);
                    let [w, x, y, z] = rotation_to_quaternion(&p.r);
                    out.push_str(&format!(
                        "{ts:.6} {:.9} {:.9} {:.9} {x:.9} {y:.9} {z:.9} {w:.9}",
                        p.t[0], p.t[1], p.t[2]
                    ));
                }
            }
            out.push('\n');
        }
        crate::io::write_atomic(path, out.as_bytes())
    }
}

/// Rotation matrix of a unit quaternion `[w, x, y, z]`.
pub fn quaternion_to_rotation(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Unit quaternion `[w, x, y, z]` (w >= 0) of a rotation matrix (Shepperd's method).
pub fn rotation_to_quaternion(r: &[[f64; 3]; 3]) -> [f64; 4] {
    let tr = r[0][0] + r[1][1] + r[2][2];
    let q = if tr > 0.0 {
        let s = (tr + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [
            (r[2][1] - r[1][2]) / s,
            0.25 * s,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [
            (r[0][2] - r[2][0]) / s,
            (r[0][1] + r[1][0]) / s,
            0.25 * s,
            (r[1][2] + r[2][1]) / s,
        ]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [
            (r[1][0] - r[0][1]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    let q = q.map(|v| v / n);
    if q[0] < 0.0 {
        q.map(|v| -v)
    } else {
        q
    }
}

/// The KITTI devkit's averaged segment errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KittiOdometryErrors {
    /// Mean translation error over all segments, percent of the segment length.
    pub t_err_percent: f64,
    /// Mean rotation error over all segments, degrees per 100 m.
    pub r_err_deg_per_100m: f64,
    /// Number of segments averaged.
    pub segments: usize,
}

/// The devkit's segment lengths, metres.
pub const KITTI_SEGMENT_LENGTHS: [f64; 8] =
    [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];
/// The devkit's step between first frames.
pub const KITTI_STEP_FRAMES: usize = 10;

/// KITTI odometry devkit errors (`evaluate_odometry.cpp`: `calcSequenceErrors`) of a predicted
/// trajectory against the ground truth (same number of frames). `None` when the ground-truth
/// path is shorter than the shortest segment (100 m).
pub fn kitti_odometry_errors(gt: &[Se3], pred: &[Se3]) -> Option<KittiOdometryErrors> {
    if gt.len() != pred.len() || gt.len() < 2 {
        return None;
    }
    let mut dist = vec![0.0; gt.len()];
    for i in 1..gt.len() {
        let d: f64 = (0..3)
            .map(|k| (gt[i].t[k] - gt[i - 1].t[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        dist[i] = dist[i - 1] + d;
    }
    let (mut t_sum, mut r_sum, mut n) = (0.0, 0.0, 0usize);
    for first in (0..gt.len()).step_by(KITTI_STEP_FRAMES) {
        for &len in &KITTI_SEGMENT_LENGTHS {
            let Some(last) = (first..gt.len()).find(|&i| dist[i] > dist[first] + len) else {
                continue;
            };
            let delta_gt = gt[first].inverse().compose(&gt[last]);
            let delta_pred = pred[first].inverse().compose(&pred[last]);
            let err = delta_pred.inverse().compose(&delta_gt);
            // The devkit's rotationError: acos(clamp((trace - 1) / 2, -1, 1)).
            r_sum += err.rotation_angle() / len;
            t_sum += err.translation_norm() / len;
            n += 1;
        }
    }
    (n > 0).then(|| KittiOdometryErrors {
        t_err_percent: 100.0 * t_sum / n as f64,
        r_err_deg_per_100m: (r_sum / n as f64).to_degrees() * 100.0,
        segments: n,
    })
}

/// A similarity transform `x -> s·R·x + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    /// Scale.
    pub scale: f64,
    /// Rotation and translation.
    pub rt: Se3,
}

impl Sim3 {
    /// Applies the transform to a point.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let r = self.rt.r;
        [0, 1, 2]
            .map(|i| self.scale * (r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2]) + self.rt.t[i])
    }

    /// Applies the transform to a camera-to-world pose (rotation composed, position mapped).
    pub fn apply_pose(&self, p: &Se3) -> Se3 {
        let r = self
            .rt
            .compose(&Se3 {
                r: p.r,
                t: [0.0; 3],
            })
            .r;
        Se3 {
            r,
            t: self.apply(p.t),
        }
    }
}

/// The least-squares similarity mapping `source` onto `target` (Umeyama 1991, the alignment of
/// evo's `--align --correct_scale`): minimises `Σ ‖target_i − (s·R·source_i + t)‖²`. The
/// rotation comes from Horn's quaternion method (the top eigenvector of the 4x4 matrix built
/// from the cross-covariance, which is always a proper rotation, as Umeyama's reflection-
/// corrected SVD is); the scale is `tr(Rᵀ·Σ) / σ²_source`. `None` for fewer than 3 points or a
/// degenerate source.
pub fn umeyama_sim3(source: &[[f64; 3]], target: &[[f64; 3]]) -> Option<Sim3> {
    let n = source.len();
    if n < 3 || target.len() != n {
        return None;
    }
    let mean = |v: &[[f64; 3]]| {
        let mut m = [0.0; 3];
        for p in v {
            for k in 0..3 {
                m[k] += p[k] / n as f64;
            }
        }
        m
    };
    let (mx, my) = (mean(source), mean(target));
    // cov[a][b] = mean((y - my)_a (x - mx)_b), Umeyama's Σ_xy with x = source, y = target.
    let mut cov = [[0.0; 3]; 3];
    let mut var_x = 0.0;
    for (x, y) in source.iter().zip(target) {
        let dx = [0, 1, 2].map(|k| x[k] - mx[k]);
        let dy = [0, 1, 2].map(|k| y[k] - my[k]);
        for a in 0..3 {
            for b in 0..3 {
                cov[a][b] += dy[a] * dx[b] / n as f64;
            }
        }
        var_x += dx.iter().map(|v| v * v).sum::<f64>() / n as f64;
    }
    if var_x.is_nan() || var_x <= 1e-300 {
        return None;
    }
    // Horn: with S[a][b] = Σ dx_a dy_b = cov[b][a].
    let s = |a: usize, b: usize| cov[b][a];
    let nmat = [
        [
            s(0, 0) + s(1, 1) + s(2, 2),
            s(1, 2) - s(2, 1),
            s(2, 0) - s(0, 2),
            s(0, 1) - s(1, 0),
        ],
        [
            s(1, 2) - s(2, 1),
            s(0, 0) - s(1, 1) - s(2, 2),
            s(0, 1) + s(1, 0),
            s(2, 0) + s(0, 2),
        ],
        [
            s(2, 0) - s(0, 2),
            s(0, 1) + s(1, 0),
            -s(0, 0) + s(1, 1) - s(2, 2),
            s(1, 2) + s(2, 1),
        ],
        [
            s(0, 1) - s(1, 0),
            s(2, 0) + s(0, 2),
            s(1, 2) + s(2, 1),
            -s(0, 0) - s(1, 1) + s(2, 2),
        ],
    ];
    let (values, vectors) = jacobi_eigen4(nmat);
    let top = (0..4).max_by(|&a, &b| values[a].total_cmp(&values[b]))?;
    let q = [0, 1, 2, 3].map(|k| vectors[k][top]);
    let r = quaternion_to_rotation(q);
    // tr(Rᵀ Σ) = Σ_ab R_ab Σ_ab.
    let trace: f64 = (0..3)
        .flat_map(|a| (0..3).map(move |b| (a, b)))
        .map(|(a, b)| r[a][b] * cov[a][b])
        .sum();
    let scale = trace / var_x;
    let rmx = [0, 1, 2].map(|i| (0..3).map(|k| r[i][k] * mx[k]).sum::<f64>());
    let t = [0, 1, 2].map(|i| my[i] - scale * rmx[i]);
    Some(Sim3 {
        scale,
        rt: Se3 { r, t },
    })
}

/// Eigen-decomposition of a symmetric 4x4 matrix by cyclic Jacobi rotations:
/// `(eigenvalues, eigenvectors as columns)`.
#[allow(clippy::needless_range_loop)] // the rotation updates read two indices at once
fn jacobi_eigen4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _sweep in 0..100 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).map(move |j| (i, j)))
            .filter(|(i, j)| i != j)
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let scale: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum::<f64>() + off;
        if off <= 1e-30 * scale.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q].abs() < 1e-300 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..4 {
                    let (akp, akq) = (a[k][p], a[k][q]);
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for k in 0..4 {
                    let (apk, aqk) = (a[p][k], a[q][k]);
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

/// Summary statistics of an error series, as evo prints them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    /// Root mean square.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
}

impl ErrorStats {
    /// Statistics of a non-empty list of errors.
    pub fn of(errors: &[f64]) -> Option<Self> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let mean = errors.iter().sum::<f64>() / n;
        Some(Self {
            rmse: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            mean,
            median: crate::eval::depth_metrics::median(&mut errors.to_vec()),
            std: (errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n).sqrt(),
            min: errors.iter().copied().fold(f64::INFINITY, f64::min),
            max: errors.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
    }
}

/// Full-trajectory scores of a prediction against ground truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryScores {
    /// Frames compared.
    pub frames: usize,
    /// The Sim(3) scale applied to the prediction.
    pub sim3_scale: f64,
    /// Position error after Sim(3) alignment, metres.
    pub ate: ErrorStats,
    /// Frame-to-frame translation error of the aligned prediction, metres.
    pub rpe_trans: ErrorStats,
    /// Frame-to-frame rotation error, degrees.
    pub rpe_rot_deg: ErrorStats,
    /// KITTI devkit errors of the Sim(3)-aligned prediction, when the path is >= 100 m.
    pub kitti: Option<KittiOdometryErrors>,
}

/// Scores a predicted trajectory against ground truth (same number of frames, >= 3).
pub fn score_trajectory(gt: &[Se3], pred: &[Se3]) -> Result<TrajectoryScores> {
    if gt.len() != pred.len() {
        return Err(CbwError::Invalid(format!(
            "ground truth has {} poses, prediction {}",
            gt.len(),
            pred.len()
        )));
    }
    let gt_pos: Vec<[f64; 3]> = gt.iter().map(|p| p.t).collect();
    let moves = gt_pos
        .iter()
        .any(|p| (0..3).any(|k| (p[k] - gt_pos[0][k]).abs() > 1e-9));
    if !gt_pos.is_empty() && !moves {
        return Err(CbwError::Invalid(
            "the ground truth never moves (every position is the first): a scale-aligned \
             error needs a path to align to"
                .into(),
        ));
    }
    let pred_pos: Vec<[f64; 3]> = pred.iter().map(|p| p.t).collect();
    let sim = umeyama_sim3(&pred_pos, &gt_pos).ok_or_else(|| {
        CbwError::Invalid(
            "cannot align the trajectories: fewer than 3 poses or a prediction that does not move"
                .into(),
        )
    })?;
    let aligned: Vec<Se3> = pred.iter().map(|p| sim.apply_pose(p)).collect();
    let ate: Vec<f64> = aligned
        .iter()
        .zip(gt)
        .map(|(a, g)| {
            (0..3)
                .map(|k| (a.t[k] - g.t[k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let mut rpe_t = Vec::new();
    let mut rpe_r = Vec::new();
    for i in 0..gt.len() - 1 {
        let dg = gt[i].inverse().compose(&gt[i + 1]);
        let dp = aligned[i].inverse().compose(&aligned[i + 1]);
        let e = dg.inverse().compose(&dp);
        rpe_t.push(e.translation_norm());
        rpe_r.push(e.rotation_angle().to_degrees());
    }
    let stats = |v: &[f64]| {
        ErrorStats::of(v).ok_or_else(|| CbwError::Invalid("no poses to compare".into()))
    };
    Ok(TrajectoryScores {
        frames: gt.len(),
        sim3_scale: sim.scale,
        ate: stats(&ate)?,
        rpe_trans: stats(&rpe_t)?,
        rpe_rot_deg: stats(&rpe_r)?,
        kitti: kitti_odometry_errors(gt, &aligned),
    })
}
