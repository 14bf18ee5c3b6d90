//! One sequence folder (see the layout in [`crate::data`]): frames, intrinsics, and optional
//! ground truth.

use std::path::{Path, PathBuf};

use crate::{
    error::{CbwError, Result},
    geometry::{Intrinsics, Se3},
};

/// A sequence of frames with its intrinsics and optional ground truth.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// The sequence folder.
    pub dir: PathBuf,
    /// The frame images, in order.
    pub frames: Vec<PathBuf>,
    /// Intrinsics at the images' native size.
    pub intrinsics: Intrinsics,
    /// The images' native size `(h, w)` (every frame has it; the intrinsics refer to it).
    pub size: (usize, usize),
    /// Camera-to-world poses, one per frame, when `poses.txt` exists.
    pub poses: Option<Vec<Se3>>,
    /// Ground-truth depth PNGs, one per frame, when `depth/` exists.
    pub depth: Option<Vec<PathBuf>>,
    /// Moving-object masks, one per frame, when `moving/` exists.
    pub moving: Option<Vec<PathBuf>>,
}

fn is_image(p: &Path) -> bool {
    matches!(
        p.extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref(),
        Some("png" | "jpg" | "jpeg")
    )
}

/// Sorted sub-folders of `dir`.
pub fn sub_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| CbwError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    out.sort();
    Ok(out)
}

/// The image files of a folder, sorted by name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| CbwError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file() && is_image(p))
        .collect();
    out.sort();
    Ok(out)
}

/// Parses `cam.txt`: a 3x3 intrinsics matrix in pixels, three rows of three numbers.
pub fn read_cam_txt(path: &Path) -> Result<Intrinsics> {
    let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let nums = parse_numbers(path, i + 1, line)?;
        if nums.len() != 3 {
            return Err(CbwError::Parse {
                path: path.to_path_buf(),
                line: i + 1,
                message: format!(
                    "expected 3 numbers per row of the 3x3 matrix, found {}",
                    nums.len()
                ),
            });
        }
        rows.push([nums[0], nums[1], nums[2]]);
    }
    if rows.len() != 3 {
        return Err(CbwError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message: format!(
                "expected 3 rows of a 3x3 intrinsics matrix, found {}",
                rows.len()
            ),
        });
    }
    Intrinsics::from_matrix([rows[0], rows[1], rows[2]]).ok_or_else(|| CbwError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message: "not a pinhole intrinsics matrix [[fx,0,cx],[0,fy,cy],[0,0,1]] with fx, fy > 0"
            .into(),
    })
}

/// Writes `cam.txt`.
pub fn write_cam_txt(path: &Path, k: &Intrinsics) -> Result<()> {
    let m = k.matrix();
    let text: String = m
        .iter()
        .map(|r| format!("{:.6} {:.6} {:.6}\n", r[0], r[1], r[2]))
        .collect();
    crate::io::write_atomic(path, text.as_bytes())
}

/// Parses whitespace-separated numbers on one line, naming the file and line on error.
pub fn parse_numbers(path: &Path, line_no: usize, line: &str) -> Result<Vec<f64>> {
    line.split_whitespace()
        .map(|tok| {
            tok.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| CbwError::Parse {
                    path: path.to_path_buf(),
                    line: line_no,
                    message: format!("`{tok}` is not a finite number"),
                })
        })
        .collect()
}

/// Reads a KITTI odometry pose file: one row-major 3x4 `[R | t]` (12 numbers) per line.
pub fn read_kitti_poses(path: &Path) -> Result<Vec<Se3>> {
    use crate::eval::trajectory::{Trajectory, TrajectoryFormat};
    Ok(Trajectory::read(path, Some(TrajectoryFormat::Kitti))?.poses)
}

/// Writes a KITTI odometry pose file.
pub fn write_kitti_poses(path: &Path, poses: &[Se3]) -> Result<()> {
    let text: String = poses
        .iter()
        .map(|p| {
            let v = p.to_row_major_3x4();
            let s: Vec<String> = v.iter().map(|x| format!("{x:.9e}")).collect();
            s.join(" ") + "\n"
        })
        .collect();
    crate::io::write_atomic(path, text.as_bytes())
}

impl Sequence {
    /// Opens a sequence folder; checks that the optional ground truth covers every frame.
    pub fn open(dir: &Path) -> Result<Sequence> {
        let image_dir = dir.join("image");
        if !image_dir.is_dir() {
            return Err(CbwError::Dataset(format!(
                "{}: no `image/` folder (expected the sequence layout: cam.txt, image/*.png)",
                dir.display()
            )));
        }
        let frames = list_images(&image_dir)?;
        if frames.is_empty() {
            return Err(CbwError::Dataset(format!(
                "{}: no frames",
                image_dir.display()
            )));
        }
        let cam = dir.join("cam.txt");
        let intrinsics = read_cam_txt(&cam)?;
        let size = super::image_io::image_size(&frames[0])?;
        intrinsics
            .check_plausible(size)
            .map_err(|message| CbwError::Parse {
                path: cam,
                line: 0,
                message,
            })?;
        let poses_path = dir.join("poses.txt");
        let poses = if poses_path.exists() {
            let p = read_kitti_poses(&poses_path)?;
            if p.len() != frames.len() {
                return Err(CbwError::Parse {
                    path: poses_path,
                    line: 0,
                    message: format!("{} poses for {} frames", p.len(), frames.len()),
                });
            }
            Some(p)
        } else {
            None
        };
        let per_frame = |sub: &str| -> Result<Option<Vec<PathBuf>>> {
            let d = dir.join(sub);
            if !d.is_dir() {
                return Ok(None);
            }
            let files: Vec<PathBuf> = frames
                .iter()
                .map(|f| {
                    d.join(f.file_name().unwrap_or_default())
                        .with_extension("png")
                })
                .collect();
            if let Some(missing) = files.iter().find(|f| !f.exists()) {
                return Err(CbwError::Dataset(format!(
                    "missing {sub} file {}",
                    missing.display()
                )));
            }
            Ok(Some(files))
        };
        Ok(Sequence {
            dir: dir.to_path_buf(),
            depth: per_frame("depth")?,
            moving: per_frame("moving")?,
            frames,
            intrinsics,
            size,
            poses,
        })
    }

    /// A sequence of frames without ground truth; `size` is read from the first frame.
    ///
    /// Errors: no frames, an unreadable first frame.
    pub fn from_frames(dir: &Path, frames: Vec<PathBuf>, intrinsics: Intrinsics) -> Result<Self> {
        let first = frames
            .first()
            .ok_or_else(|| CbwError::Dataset(format!("{}: no frames", dir.display())))?;
        let size = super::image_io::image_size(first)?;
        intrinsics
            .check_plausible(size)
            .map_err(|m| CbwError::Dataset(format!("{}: the calibration: {m}", dir.display())))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            frames,
            intrinsics,
            size,
            poses: None,
            depth: None,
            moving: None,
        })
    }

    /// The sequence's name in messages: its folder and the names of its first and last frames,
    /// e.g. `.../drive_0000_sync (frames 0000000050..0000000077, 28)`, so that two parts of one
    /// folder (a split file's runs of consecutive frames) can be told apart.
    pub fn label(&self) -> String {
        let stem = |p: &PathBuf| {
            p.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        match (self.frames.first(), self.frames.last()) {
            (Some(a), Some(b)) => format!(
                "{} (frames {}..{}, {})",
                self.dir.display(),
                stem(a),
                stem(b),
                self.frames.len()
            ),
            _ => format!("{} (no frames)", self.dir.display()),
        }
    }

    /// The sequence restricted to the frames at `keep` (in order), ground truth included.
    pub fn select(&self, keep: &[usize]) -> Self {
        let pick = |v: &Vec<PathBuf>| keep.iter().map(|&i| v[i].clone()).collect::<Vec<_>>();
        Self {
            dir: self.dir.clone(),
            frames: pick(&self.frames),
            intrinsics: self.intrinsics,
            size: self.size,
            poses: self
                .poses
                .as_ref()
                .map(|p| keep.iter().map(|&i| p[i]).collect()),
            depth: self.depth.as_ref().map(pick),
            moving: self.moving.as_ref().map(pick),
        }
    }

    /// The sequence folders of a split folder, sorted by name.
    pub fn open_split(split_dir: &Path) -> Result<Vec<Sequence>> {
        if !split_dir.is_dir() {
            return Err(CbwError::Dataset(format!(
                "{}: no such folder",
                split_dir.display()
            )));
        }
        sub_dirs(split_dir)?
            .iter()
            .map(|d| Sequence::open(d))
            .collect()
    }
}
