//! KITTI raw calibration files and the velodyne ground-truth depth of the Eigen split.
//!
//! `calib_cam_to_cam.txt` and `calib_velo_to_cam.txt` are `key: numbers` lines; lines whose
//! values are not numbers (`calib_time: 09-Jan-2012 13:57:47`) are skipped, as the reference
//! readers do. The velodyne export follows monodepth2's `generate_depth_map` with
//! `vel_depth=True`: points behind the sensor (x < 0) dropped, projected with
//! `P_rect_02 · R_rect_00 · [R|T]_velo_to_cam`, the depth value is the point's velodyne x,
//! pixel indices are `round(u) − 1`, `round(v) − 1` (NumPy's round-half-to-even), points outside
//! the image (`S_rect_02`) dropped, and where several points land on one pixel the nearest is
//! kept.

use std::{collections::HashMap, path::Path};

use crate::{
    error::{CbwError, Result},
    geometry::Intrinsics,
};

/// The numeric entries of a KITTI calibration file, with the line each came from.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibFile {
    entries: HashMap<String, (usize, Vec<f64>)>,
    path: std::path::PathBuf,
}

/// Calibration keys whose values are not numbers and are skipped (`calib_time: 09-Jan-2012 13:57:47`).
const NON_NUMERIC_KEYS: [&str; 1] = ["calib_time"];

impl CalibFile {
    /// Reads `key: v1 v2 ...` lines (KITTI raw `calib_*.txt` and odometry `calib.txt`). The
    /// `calib_time` line is skipped; a line without a `:` or with a value that is not a finite
    /// number is an error naming the file and line.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
        let mut entries = HashMap::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let err = |message: String| CbwError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            };
            let Some((key, values)) = line.split_once(':') else {
                return Err(err(format!(
                    "expected `key: numbers`, found `{}`",
                    line.trim()
                )));
            };
            let key = key.trim();
            if NON_NUMERIC_KEYS.contains(&key) {
                continue;
            }
            let nums = values
                .split_whitespace()
                .map(|tok| {
                    tok.parse::<f64>()
                        .ok()
                        .filter(|v| v.is_finite())
                        .ok_or_else(|| err(format!("`{key}`: `{tok}` is not a finite number")))
                })
                .collect::<Result<Vec<f64>>>()?;
            entries.insert(key.to_string(), (i + 1, nums));
        }
        Ok(Self {
            entries,
            path: path.to_path_buf(),
        })
    }

    /// The values of `key`, which must have exactly `n` numbers (errors name the file and line).
    pub fn get(&self, key: &str, n: usize) -> Result<&[f64]> {
        let (line, v) = self.entries.get(key).ok_or_else(|| CbwError::Parse {
            path: self.path.clone(),
            line: 0,
            message: format!("no `{key}` entry"),
        })?;
        if v.len() != n {
            return Err(CbwError::Parse {
                path: self.path.clone(),
                line: *line,
                message: format!("`{key}` has {} numbers, expected {n}", v.len()),
            });
        }
        Ok(v)
    }

    /// The pinhole intrinsics of a 3x4 projection matrix entry (`P_rect_02`, `P2`).
    pub fn projection_intrinsics(&self, key: &str) -> Result<Intrinsics> {
        let p = self.get(key, 12)?;
        let (fx, fy) = (p[0], p[5]);
        if !(fx > 0.0 && fy > 0.0) {
            let line = self.entries.get(key).map(|e| e.0).unwrap_or(0);
            return Err(CbwError::Parse {
                path: self.path.clone(),
                line,
                message: format!("`{key}`: focal lengths {fx}, {fy} are not positive"),
            });
        }
        Ok(Intrinsics::new(fx, fy, p[2], p[6]))
    }
}

/// The projection from velodyne coordinates to the rectified left colour camera's image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VeloProjection {
    /// `P_rect_02 · R_rect_00 · [R|T]_velo_to_cam`, 3x4 row-major.
    pub p_velo_to_image: [[f64; 4]; 3],
    /// Image height from `S_rect_02`.
    pub height: usize,
    /// Image width from `S_rect_02`.
    pub width: usize,
}

impl VeloProjection {
    /// From a drive date's calibration folder (`calib_cam_to_cam.txt`, `calib_velo_to_cam.txt`).
    pub fn from_calib_dir(dir: &Path) -> Result<Self> {
        let cam = CalibFile::read(&dir.join("calib_cam_to_cam.txt"))?;
        let velo = CalibFile::read(&dir.join("calib_velo_to_cam.txt"))?;
        let r = velo.get("R", 9)?;
        let t = velo.get("T", 3)?;
        let rect = cam.get("R_rect_00", 9)?;
        let p = cam.get("P_rect_02", 12)?;
        let size = cam.get("S_rect_02", 2)?;
        let mut velo_to_cam = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                velo_to_cam[i][j] = r[i * 3 + j];
            }
            velo_to_cam[i][3] = t[i];
        }
        velo_to_cam[3][3] = 1.0;
        let mut rect4 = [[0.0; 4]; 4];
        for i in 0..3 {
            for j in 0..3 {
                rect4[i][j] = rect[i * 3 + j];
            }
        }
        rect4[3][3] = 1.0;
        let rect_velo = mat4_mul(&rect4, &velo_to_cam);
        let mut out = [[0.0; 4]; 3];
        for (i, row) in out.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..4).map(|k| p[i * 4 + k] * rect_velo[k][j]).sum();
            }
        }
        Ok(Self {
            p_velo_to_image: out,
            width: size[0] as usize,
            height: size[1] as usize,
        })
    }

    /// The depth map (`height·width`, metres, 0 = no point) of velodyne points `[x, y, z, _]`.
    pub fn depth_map(&self, points: &[[f32; 4]]) -> Vec<f32> {
        let (h, w) = (self.height, self.width);
        let mut depth = vec![0.0f32; h * w];
        let mut hit = vec![false; h * w];
        let p = &self.p_velo_to_image;
        for pt in points.iter().filter(|pt| pt[0] >= 0.0) {
            let v = [pt[0] as f64, pt[1] as f64, pt[2] as f64, 1.0];
            let proj = [0, 1, 2].map(|i| (0..4).map(|k| p[i][k] * v[k]).sum::<f64>());
            let (u, vv) = (proj[0] / proj[2], proj[1] / proj[2]);
            let (x, y) = (u.round_ties_even() - 1.0, vv.round_ties_even() - 1.0);
            if !(x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64) {
                continue;
            }
            let i = y as usize * w + x as usize;
            let d = pt[0];
            if !hit[i] || d < depth[i] {
                depth[i] = d;
                hit[i] = true;
            }
        }
        depth.iter_mut().for_each(|d| *d = d.max(0.0));
        depth
    }
}

fn mat4_mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            out[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}

/// Reads a velodyne scan: little-endian f32 quadruples `x y z reflectance`.
pub fn read_velodyne(path: &Path) -> Result<Vec<[f32; 4]>> {
    let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
    if bytes.len() % 16 != 0 {
        return Err(CbwError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message: format!(
                "{} bytes is not a whole number of 16-byte points (x y z reflectance as f32)",
                bytes.len()
            ),
        });
    }
    Ok(bytes
        .chunks_exact(16)
        .map(|c| {
            [0, 1, 2, 3]
                .map(|k| f32::from_le_bytes([c[4 * k], c[4 * k + 1], c[4 * k + 2], c[4 * k + 3]]))
        })
        .collect())
}

/// One line of a KITTI split file (`2011_09_26/2011_09_26_drive_0002_sync 0000000069 l`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitEntry {
    /// The drive folder relative to the raw root (`DATE/DATE_drive_NNNN_sync`).
    pub drive: String,
    /// The frame index.
    pub frame: usize,
    /// The camera side (`l` = image_02, `r` = image_03).
    pub side: char,
    /// 1-based line of the split file it came from.
    pub line: usize,
}

impl SplitEntry {
    /// The drive's date folder (`2011_09_26`).
    pub fn date(&self) -> &str {
        self.drive.split('/').next().unwrap_or(&self.drive)
    }
}

/// Reads a split file; malformed lines are errors naming the file and line.
pub fn read_split(path: &Path) -> Result<Vec<SplitEntry>> {
    let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let parts: Vec<&str> = line.split_whitespace().collect();
        if parts.is_empty() {
            continue;
        }
        let err = |message: String| CbwError::Parse {
            path: path.to_path_buf(),
            line: i + 1,
            message,
        };
        if parts.len() < 2 {
            return Err(err(format!(
                "expected `DATE/DRIVE FRAME [l|r]`, found `{}`",
                line.trim()
            )));
        }
        let frame = parts[1]
            .parse::<usize>()
            .map_err(|_| err(format!("`{}` is not a frame index", parts[1])))?;
        let side = match parts.get(2).copied().unwrap_or("l") {
            "l" => 'l',
            "r" => 'r',
            other => return Err(err(format!("camera side `{other}` is not l or r"))),
        };
        out.push(SplitEntry {
            drive: parts[0].to_string(),
            frame,
            side,
            line: i + 1,
        });
    }
    Ok(out)
}
