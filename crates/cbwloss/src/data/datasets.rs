//! Dataset readers: the built-in world's sequence layout, KITTI raw, KITTI odometry, DDAD, and
//! a folder (or video) of your own frames. Each reads the official layout directly, with no
//! preprocessing step, and yields [`Sequence`]s split into train / val / test.
//!
//! Longer than 600 lines as one idea: the readers of the layouts, about a third of it the layouts'
//! documentation; DDAD's reader is `ddad/`.
//!
//! # KITTI raw (`kitti-raw`)
//! ```text
//! ROOT/2011_09_26/calib_cam_to_cam.txt          P_rect_02 (intrinsics), S_rect_02 (size)
//! ROOT/2011_09_26/calib_velo_to_cam.txt         (for the velodyne ground truth)
//! ROOT/2011_09_26/2011_09_26_drive_0001_sync/image_02/data/0000000000.png ...
//! ROOT/2011_09_26/2011_09_26_drive_0001_sync/velodyne_points/data/0000000000.bin ...
//! ```
//! One sequence per drive, intrinsics per date (`P_rect_02` at the `S_rect_02` size, scaled to
//! the training size when loaded). With `split_file` (the Eigen test list), every drive it
//! names is held out as test data and never trained on (Zhou et al.'s rule for the Eigen split);
//! of the other drives, every `val_every`-th (in sorted order) is validation.
//!
//! # KITTI odometry (`kitti-odom`)
//! ```text
//! ROOT/sequences/00/image_2/000000.png ...      ROOT/sequences/00/calib.txt (P2)
//! ROOT/poses/00.txt                             ground truth, sequences 00-10
//! ```
//! The camera is `camera` (`image_0` ... `image_3`, intrinsics from `P0` ... `P3`); by default
//! the left colour camera `image_2`, or the left grey camera `image_0` where a sequence has
//! no `image_2` (grey frames become three equal channels).
//! Sequences 00-08 train, 09-10 test (the paper's protocol); poses are attached where the file
//! exists.
//!
//! # DDAD (`ddad`)
//! ```text
//! ROOT/ddad.json                                 scene_splits: "0" train, "1" val, "2" test
//! ROOT/000000/scene_<sha1>.json                  samples in time order, their datums
//! ROOT/000000/calibration/<sha1>.json            intrinsics, extrinsics per sensor
//! ROOT/000000/rgb/CAMERA_01/<timestamp>.png      ROOT/000000/point_cloud/LIDAR/<timestamp>.npz
//! ```
//! One camera (`camera`, `CAMERA_01` by default) is read; each scene is a sequence (cut where
//! the calibration changes), with the camera's ego-poses attached. The index's train scenes
//! train, its val scenes validate (and are what the paper evaluates on), its test scenes
//! test. The format and the ground truth: [`super::ddad`].
//!
//! # Folder (`folder`)
//! `ROOT` holds frames (`*.png`, `*.jpg`) directly, or one sub-folder of frames per sequence,
//! or `ROOT` is a video file (decoded by `ffmpeg`, optionally at `fps`). Intrinsics come from,
//! in the sequence folder or else `ROOT` (for a video: next to it):
//! - `cam.txt`: the 3x3 matrix in pixels at the frames' size, three rows of three numbers;
//! - `intrinsics.json`: `{"K": [[fx/W, 0, cx/W], [0, fy/H, cy/H], [0, 0, 1]]}`, normalised by
//!   the image width and height as monodepth2 writes it (its 4x4 form is accepted too).
//!
//! # Static frames
//! A camera standing still teaches nothing. For real data a frame is kept only when it differs
//! from the last kept frame by more than `static_threshold` (mean absolute grey difference in
//! [0, 1], on a 1/8 grid); a stop collapses to one frame and the snippets continue across it.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use super::sequence::sub_dirs;
use super::{
    ddad, image_io,
    kitti::{read_split, CalibFile},
    sequence::{list_images, read_cam_txt, read_kitti_poses, Sequence},
    video,
};
use crate::{
    error::{CbwError, Result},
    geometry::Intrinsics,
};

/// Which reader a dataset needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// The sequence layout `cbw synth` writes (`train/`, `val/`, `test/` of sequence folders).
    #[default]
    Synthetic,
    /// KITTI raw (`DATE/DATE_drive_NNNN_sync/image_02/data`).
    KittiRaw,
    /// KITTI odometry (`sequences/NN/image_2`, `poses/NN.txt`).
    KittiOdom,
    /// A folder of frames (or sub-folders, or a video) with `cam.txt` or `intrinsics.json`.
    Folder,
    /// DDAD in its DGP layout (`ddad.json`, `scene_*.json`, `calibration/`, `rgb/`,
    /// `point_cloud/`).
    Ddad,
}

impl std::str::FromStr for DatasetKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "synthetic" => Ok(Self::Synthetic),
            "kitti-raw" => Ok(Self::KittiRaw),
            "kitti-odom" => Ok(Self::KittiOdom),
            "folder" => Ok(Self::Folder),
            "ddad" => Ok(Self::Ddad),
            _ => Err(format!(
                "unknown dataset `{s}`; expected synthetic, kitti-raw, kitti-odom, ddad or folder"
            )),
        }
    }
}

impl std::fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Synthetic => "synthetic",
            Self::KittiRaw => "kitti-raw",
            Self::KittiOdom => "kitti-odom",
            Self::Folder => "folder",
            Self::Ddad => "ddad",
        })
    }
}

/// How a dataset is read.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenOptions {
    /// Drop static frames below this mean grey difference (0 keeps every frame). Real data only.
    pub static_threshold: f64,
    /// KITTI raw: a split file whose drives are the test set (excluded from training).
    pub split_file: Option<PathBuf>,
    /// KITTI raw: only the frames this split file lists are trained on.
    pub train_split: Option<PathBuf>,
    /// KITTI raw: validation frames (scored against their lidar); never trained on.
    pub val_split: Option<PathBuf>,
    /// KITTI raw: every N-th remaining drive is validation (0: none).
    pub val_every: usize,
    /// Folder from a video: decode at this frame rate (`None`: every frame).
    pub fps: Option<f64>,
    /// DDAD: the camera read (`CAMERA_01`, the front camera, by default).
    pub camera: String,
}

impl Default for OpenOptions {
    fn default() -> Self {
        Self {
            static_threshold: 0.01,
            split_file: None,
            train_split: None,
            val_split: None,
            val_every: 10,
            fps: None,
            camera: ddad::DEFAULT_CAMERA.to_string(),
        }
    }
}

/// The sequences of a dataset by split.
#[derive(Debug, Clone, Default)]
pub struct Splits {
    /// Training sequences.
    pub train: Vec<Sequence>,
    /// Validation sequences (may be empty).
    pub val: Vec<Sequence>,
    /// Test sequences (may be empty).
    pub test: Vec<Sequence>,
}

/// KITTI odometry's training sequences (the paper's protocol; 09 and 10 are the test set).
pub const KITTI_ODOM_TRAIN: [&str; 9] = ["00", "01", "02", "03", "04", "05", "06", "07", "08"];
/// KITTI odometry's test sequences.
pub const KITTI_ODOM_TEST: [&str; 2] = ["09", "10"];

fn dataset_err(message: String) -> CbwError {
    CbwError::Dataset(message)
}

fn is_date_dir(p: &Path) -> bool {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
    let b = name.as_bytes();
    b.len() == 10
        && b[4] == b'_'
        && b[7] == b'_'
        && name
            .chars()
            .enumerate()
            .all(|(i, c)| i == 4 || i == 7 || c.is_ascii_digit())
}

/// The date folders of a KITTI raw root.
pub fn kitti_raw_dates(root: &Path) -> Result<Vec<PathBuf>> {
    let dates: Vec<PathBuf> = sub_dirs(root)?
        .into_iter()
        .filter(|p| is_date_dir(p))
        .collect();
    if dates.is_empty() {
        return Err(dataset_err(format!(
            "{}: no KITTI raw date folder (expected ROOT/2011_09_26/2011_09_26_drive_0001_sync/image_02/data)",
            root.display()
        )));
    }
    Ok(dates)
}

/// The drive folders (`*_sync`) of a KITTI raw date folder.
pub fn kitti_raw_drives(date_dir: &Path) -> Result<Vec<PathBuf>> {
    Ok(sub_dirs(date_dir)?
        .into_iter()
        .filter(|p| p.join("image_02").is_dir() || p.to_string_lossy().ends_with("_sync"))
        .collect())
}

/// The left colour camera's intrinsics and image size `(h, w)` from a date's
/// `calib_cam_to_cam.txt` (`P_rect_02`, `S_rect_02`).
pub fn kitti_raw_camera(date_dir: &Path) -> Result<(Intrinsics, (usize, usize))> {
    let calib = CalibFile::read(&date_dir.join("calib_cam_to_cam.txt"))?;
    let k = calib.projection_intrinsics("P_rect_02")?;
    let s = calib.get("S_rect_02", 2)?;
    Ok((k, (s[1].round() as usize, s[0].round() as usize)))
}

/// One KITTI raw drive as a sequence (frames of `image_02/data`).
pub fn kitti_raw_drive(drive_dir: &Path, k: Intrinsics) -> Result<Sequence> {
    let data = drive_dir.join("image_02").join("data");
    if !data.is_dir() {
        return Err(dataset_err(format!(
            "{}: no image_02/data folder",
            drive_dir.display()
        )));
    }
    Sequence::from_frames(drive_dir, list_images(&data)?, k)
}

/// `DATE/DRIVE` of a drive folder, as split files name it.
pub fn kitti_raw_drive_name(drive_dir: &Path) -> String {
    let name = |p: Option<&Path>| {
        p.and_then(|p| p.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    format!("{}/{}", name(drive_dir.parent()), name(Some(drive_dir)))
}

/// KITTI odometry's four cameras: `image_0` / `image_1` the left / right grey ones (`P0`,
/// `P1`), `image_2` / `image_3` the left / right colour ones (`P2`, `P3`).
pub const KITTI_ODOM_CAMERAS: [&str; 4] = ["image_0", "image_1", "image_2", "image_3"];

/// The KITTI odometry camera folder of a sequence that `camera` names: `image_0` ...
/// `image_3` (or `0` ... `3`); anything else (the default, DDAD's `CAMERA_01`) picks the left
/// colour camera `image_2`, or the left grey camera `image_0` where `image_2` is absent (many
/// odometry users have only the grey cameras). Errors on a name that is neither.
pub fn kitti_odom_camera(seq_dir: &Path, camera: &str) -> Result<&'static str> {
    let c = camera.trim();
    if let Some(&named) = KITTI_ODOM_CAMERAS
        .iter()
        .find(|n| **n == c || n.strip_prefix("image_") == Some(c))
    {
        return Ok(named);
    }
    if c != ddad::DEFAULT_CAMERA && !c.is_empty() {
        return Err(dataset_err(format!(
            "camera `{c}` is not a KITTI odometry camera: image_0 / image_1 (grey, left / right) \
             or image_2 / image_3 (colour, left / right)"
        )));
    }
    Ok(
        if !seq_dir.join("image_2").is_dir() && seq_dir.join("image_0").is_dir() {
            "image_0"
        } else {
            "image_2"
        },
    )
}

/// Reads the intrinsics of a KITTI odometry camera (`image_N`) from the sequence's
/// `calib.txt` (its `PN` row).
pub fn kitti_odom_intrinsics(seq_dir: &Path, camera: &str) -> Result<Intrinsics> {
    let row = format!("P{}", camera.trim_start_matches("image_"));
    CalibFile::read(&seq_dir.join("calib.txt"))?.projection_intrinsics(&row)
}

/// One KITTI odometry sequence (`ROOT/sequences/NN`) from the camera `camera` names
/// ([`kitti_odom_camera`]; grey frames are read as three equal channels), with
/// `ROOT/poses/NN.txt` when present (the poses of camera 0; the other cameras are rigidly
/// mounted beside it, so their relative motion is the same up to the small baseline).
pub fn kitti_odom_sequence(root: &Path, name: &str, camera: &str) -> Result<Sequence> {
    let dir = root.join("sequences").join(name);
    let camera = kitti_odom_camera(&dir, camera)?;
    let images = dir.join(camera);
    if !images.is_dir() {
        return Err(dataset_err(format!(
            "{}: no {camera} folder",
            dir.display()
        )));
    }
    let mut seq = Sequence::from_frames(
        &dir,
        list_images(&images)?,
        kitti_odom_intrinsics(&dir, camera)?,
    )?;
    let poses_path = root.join("poses").join(format!("{name}.txt"));
    if poses_path.exists() {
        let poses = read_kitti_poses(&poses_path)?;
        if poses.len() != seq.frames.len() {
            return Err(CbwError::Parse {
                path: poses_path,
                line: 0,
                message: format!(
                    "{} poses for the {} frames of {}",
                    poses.len(),
                    seq.frames.len(),
                    images.display()
                ),
            });
        }
        seq.poses = Some(poses);
    }
    Ok(seq)
}

/// Reads `intrinsics.json`: `{"K": 3x3 or 4x4}` normalised by width (row 0) and height (row 1).
pub fn read_intrinsics_json(path: &Path, size: (usize, usize)) -> Result<Intrinsics> {
    let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
    let err = |message: String| CbwError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    };
    #[derive(Deserialize)]
    struct File {
        #[serde(rename = "K")]
        k: Vec<Vec<f64>>,
    }
    let f: File = serde_json::from_str(&text).map_err(|e| CbwError::Parse {
        path: path.to_path_buf(),
        line: e.line(),
        message: format!("expected {{\"K\": [[fx/W, 0, cx/W], [0, fy/H, cy/H], [0, 0, 1]]}}: {e}"),
    })?;
    let n = f.k.len();
    if !(n == 3 || n == 4) || f.k.iter().any(|r| r.len() != n) {
        return Err(err(format!(
            "K must be 3x3 or 4x4, got {n} rows of lengths {:?}",
            f.k.iter().map(Vec::len).collect::<Vec<_>>()
        )));
    }
    let (h, w) = (size.0 as f64, size.1 as f64);
    let (fx, cx, fy, cy) = (f.k[0][0] * w, f.k[0][2] * w, f.k[1][1] * h, f.k[1][2] * h);
    if !(fx > 0.0 && fy > 0.0 && f.k[0][0] < 10.0 && f.k[1][1] < 10.0) {
        return Err(err(format!(
            "K[0][0] = {} and K[1][1] = {} must be positive focal lengths normalised by the \
             image size (KITTI: 0.58, 1.92); for a matrix in pixels use cam.txt",
            f.k[0][0], f.k[1][1]
        )));
    }
    Ok(Intrinsics::new(fx, fy, cx, cy))
}

/// The intrinsics of a folder of frames: `cam.txt` or `intrinsics.json` in `dirs` (first hit).
pub fn folder_intrinsics(dirs: &[&Path], size: (usize, usize)) -> Result<Intrinsics> {
    for d in dirs {
        let cam = d.join("cam.txt");
        if cam.exists() {
            return read_cam_txt(&cam);
        }
        let json = d.join("intrinsics.json");
        if json.exists() {
            return read_intrinsics_json(&json, size);
        }
    }
    Err(dataset_err(format!(
        "{}: no cam.txt (3x3 intrinsics in pixels) or intrinsics.json (normalised K) found",
        dirs.first()
            .map(|d| d.display().to_string())
            .unwrap_or_default()
    )))
}

/// Where a video's frames are decoded (a cache under the system's temporary folder, keyed by
/// the video's path, size, modification time and frame rate).
pub fn video_cache_dir(video: &Path, fps: Option<f64>) -> PathBuf {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    video.hash(&mut h);
    if let Ok(m) = std::fs::metadata(video) {
        m.len().hash(&mut h);
        if let Ok(t) = m.modified() {
            t.hash(&mut h);
        }
    }
    fps.map(f64::to_bits).hash(&mut h);
    std::env::temp_dir().join(format!("cbw-video-{:016x}", h.finish()))
}

fn folder_sequences(root: &Path, fps: Option<f64>) -> Result<Vec<Sequence>> {
    if root.is_file() && video::is_video(root) {
        let cache = video_cache_dir(root, fps);
        let done = cache.join(".complete");
        let frames = if done.exists() {
            list_images(&cache)?
        } else {
            let tmp = cache.with_extension("partial");
            let _ = std::fs::remove_dir_all(&tmp);
            video::decode_video(root, &tmp, fps)?;
            let _ = std::fs::remove_dir_all(&cache);
            std::fs::rename(&tmp, &cache).map_err(|e| CbwError::io(&cache, e))?;
            crate::io::write_atomic(&done, b"")?;
            list_images(&cache)?
        };
        let size = image_io::image_size(&frames[0])?;
        let parent = root.parent().unwrap_or(Path::new("."));
        let k = folder_intrinsics(&[parent], size)?;
        return Ok(vec![Sequence::from_frames(&cache, frames, k)?]);
    }
    if !root.is_dir() {
        return Err(dataset_err(format!(
            "{}: no such folder (or video file)",
            root.display()
        )));
    }
    let here = list_images(root)?;
    let dirs: Vec<PathBuf> = if here.is_empty() {
        sub_dirs(root)?
    } else {
        vec![root.to_path_buf()]
    };
    let mut out = Vec::new();
    for d in dirs {
        let frames = list_images(&d)?;
        if frames.is_empty() {
            continue;
        }
        let size = image_io::image_size(&frames[0])?;
        let k = folder_intrinsics(&[d.as_path(), root], size)?;
        out.push(Sequence::from_frames(&d, frames, k)?);
    }
    if out.is_empty() {
        return Err(dataset_err(format!(
            "{}: no frames (PNG or JPEG) in the folder or its sub-folders",
            root.display()
        )));
    }
    Ok(out)
}

/// The KITTI frame number of a frame file (`0000000042.png` -> 42).
fn frame_number(path: &Path) -> Result<usize> {
    path.file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| {
            dataset_err(format!(
                "{}: not a KITTI frame name (expected a number, e.g. 0000000042.png)",
                path.display()
            ))
        })
}

/// The runs of consecutive frames of `seq` (by KITTI frame number) that `keep` accepts, each
/// as a sequence of its own: a frame left out is never bridged by a snippet.
fn consecutive_runs(seq: &Sequence, keep: impl Fn(usize) -> bool) -> Result<Vec<Sequence>> {
    let numbers = seq
        .frames
        .iter()
        .map(|f| frame_number(f))
        .collect::<Result<Vec<_>>>()?;
    let mut runs: Vec<Vec<usize>> = Vec::new();
    for (i, &n) in numbers.iter().enumerate() {
        if !keep(n) {
            continue;
        }
        match runs.last_mut() {
            Some(run) if run.last().is_some_and(|&j| numbers[j] + 1 == n) => run.push(i),
            _ => runs.push(vec![i]),
        }
    }
    Ok(runs.iter().map(|r| seq.select(r)).collect())
}

/// Every drive a split file names must exist under the KITTI raw root (an error naming the
/// file and line otherwise), so that a typo does not silently train on nothing.
fn check_split_drives(
    root: &Path,
    file: &Path,
    entries: &[super::kitti::SplitEntry],
) -> Result<()> {
    for e in entries {
        let images = root.join(&e.drive).join("image_02").join("data");
        if !images.is_dir() {
            return Err(CbwError::Parse {
                path: file.to_path_buf(),
                line: e.line,
                message: format!("no drive `{}` under {}", e.drive, root.display()),
            });
        }
    }
    Ok(())
}

/// The frames of `frames` to keep: the first, then each that differs from the last kept one by
/// more than `threshold` (mean absolute grey difference on a 1/8 grid). `threshold <= 0` keeps
/// all.
pub fn non_static_frames(frames: &[PathBuf], threshold: f64) -> Result<Vec<usize>> {
    if threshold <= 0.0 || frames.len() < 2 {
        return Ok((0..frames.len()).collect());
    }
    let thumbs: Vec<Result<Vec<f32>>> = frames.par_iter().map(|f| grey_thumbnail(f)).collect();
    let thumbs = thumbs.into_iter().collect::<Result<Vec<_>>>()?;
    let mut keep = vec![0];
    for i in 1..thumbs.len() {
        let last = &thumbs[*keep.last().unwrap_or(&0)];
        let cur = &thumbs[i];
        let n = cur.len().min(last.len()).max(1);
        let diff: f64 = cur
            .iter()
            .zip(last)
            .map(|(a, b)| (a - b).abs() as f64)
            .sum::<f64>()
            / n as f64;
        if diff > threshold {
            keep.push(i);
        }
    }
    Ok(keep)
}

/// The largest stride [`motion_stride`] gives.
pub const MAX_MOTION_STRIDE: usize = 8;

/// The frame stride that gives a sequence's snippets enough motion: the smallest `k` in
/// `1..=max_stride` whose median mean-absolute grey difference between frames `k` apart (on the
/// 1/8 grid of the static-frame filter) reaches `min_difference`, or `max_stride` when none
/// does; 1 when `min_difference <= 0` or the sequence is too short to measure.
///
/// A slow car in traffic changes the picture little from one frame to the next (KITTI raw's
/// shared drive: median 0.038 at stride 1, 0.073 at stride 3), a car at 12 m/s a lot (the
/// grey odometry snippet: 0.104 at stride 1).
pub fn motion_stride(frames: &[PathBuf], min_difference: f64, max_stride: usize) -> Result<usize> {
    if min_difference <= 0.0 || frames.len() < 3 {
        return Ok(1);
    }
    let thumbs: Vec<Result<Vec<f32>>> = frames.par_iter().map(|f| grey_thumbnail(f)).collect();
    let thumbs = thumbs.into_iter().collect::<Result<Vec<_>>>()?;
    let max_stride = max_stride.max(1);
    for k in 1..=max_stride {
        if k >= thumbs.len() {
            return Ok(k.saturating_sub(1).max(1));
        }
        let mut diffs: Vec<f64> = (0..thumbs.len() - k)
            .map(|i| {
                let (a, b) = (&thumbs[i], &thumbs[i + k]);
                let n = a.len().min(b.len()).max(1);
                a.iter()
                    .zip(b)
                    .map(|(x, y)| (x - y).abs() as f64)
                    .sum::<f64>()
                    / n as f64
            })
            .collect();
        diffs.sort_by(f64::total_cmp);
        if diffs[diffs.len() / 2] >= min_difference {
            return Ok(k);
        }
    }
    Ok(max_stride)
}

fn grey_thumbnail(path: &Path) -> Result<Vec<f32>> {
    let img = image_io::read_rgb(path)?;
    let (h, w) = (img.height, img.width);
    let n = h * w;
    let mut out = Vec::with_capacity(n / 64 + 1);
    for y in (0..h).step_by(8) {
        for x in (0..w).step_by(8) {
            let i = y * w + x;
            out.push(0.299 * img.data[i] + 0.587 * img.data[n + i] + 0.114 * img.data[2 * n + i]);
        }
    }
    Ok(out)
}

fn drop_static(seqs: Vec<Sequence>, threshold: f64) -> Result<Vec<Sequence>> {
    seqs.into_iter()
        .map(|s| {
            let keep = non_static_frames(&s.frames, threshold)?;
            if keep.len() < s.frames.len() {
                tracing::info!(
                    "{}: {} of {} frames kept (static frames dropped)",
                    s.label(),
                    keep.len(),
                    s.frames.len()
                );
                Ok(s.select(&keep))
            } else {
                Ok(s)
            }
        })
        .collect()
}

/// Opens a dataset of `kind` at `root`.
pub fn open(kind: DatasetKind, root: &Path, opts: &OpenOptions) -> Result<Splits> {
    if !root.exists() {
        return Err(dataset_err(format!(
            "{}: no such dataset folder",
            root.display()
        )));
    }
    match kind {
        DatasetKind::Synthetic => open_sequence_layout(root),
        DatasetKind::KittiRaw => {
            let test_drives: Vec<String> = match &opts.split_file {
                Some(f) => {
                    let mut d: Vec<String> = read_split(f)?.into_iter().map(|e| e.drive).collect();
                    d.sort();
                    d.dedup();
                    d
                }
                None => Vec::new(),
            };
            let listed = |f: &Option<PathBuf>| -> Result<Option<Vec<(String, usize)>>> {
                f.as_ref()
                    .map(|f| {
                        let entries = read_split(f)?;
                        check_split_drives(root, f, &entries)?;
                        Ok(entries.into_iter().map(|e| (e.drive, e.frame)).collect())
                    })
                    .transpose()
            };
            let train_frames = listed(&opts.train_split)?;
            let val_frames = listed(&opts.val_split)?.unwrap_or_default();
            let mut rest = Vec::new();
            let mut test = Vec::new();
            for date in kitti_raw_dates(root)? {
                let drives = kitti_raw_drives(&date)?;
                if drives.is_empty() {
                    continue;
                }
                let (k, size) = kitti_raw_camera(&date)?;
                for d in drives {
                    let mut seq = kitti_raw_drive(&d, k)?;
                    if seq.size != size {
                        // Intrinsics follow the image if the calibration's size disagrees.
                        seq.intrinsics = k.resized(size, seq.size);
                    }
                    let name = kitti_raw_drive_name(&d);
                    if test_drives.contains(&name) {
                        test.push(seq);
                    } else if train_frames.is_none() && val_frames.is_empty() {
                        rest.push(seq);
                    } else {
                        let keep = |frame: usize| {
                            let key = (name.clone(), frame);
                            train_frames.as_ref().is_none_or(|t| t.contains(&key))
                                && !val_frames.contains(&key)
                        };
                        rest.extend(consecutive_runs(&seq, keep)?);
                    }
                }
            }
            let (mut train, mut val) = (Vec::new(), Vec::new());
            for (i, s) in rest.into_iter().enumerate() {
                if opts.val_every > 0 && (i + 1) % opts.val_every == 0 {
                    val.push(s);
                } else {
                    train.push(s);
                }
            }
            Ok(Splits {
                train: drop_static(train, opts.static_threshold)?,
                val: drop_static(val, opts.static_threshold)?,
                test,
            })
        }
        DatasetKind::KittiOdom => {
            let seq_root = root.join("sequences");
            if !seq_root.is_dir() {
                return Err(dataset_err(format!(
                    "{}: no sequences/ folder (expected ROOT/sequences/NN/image_2 or image_0)",
                    root.display()
                )));
            }
            let present = |names: &[&str]| -> Result<Vec<Sequence>> {
                names
                    .iter()
                    .filter(|n| seq_root.join(n).is_dir())
                    .map(|n| kitti_odom_sequence(root, n, &opts.camera))
                    .collect()
            };
            Ok(Splits {
                train: drop_static(present(&KITTI_ODOM_TRAIN)?, opts.static_threshold)?,
                val: Vec::new(),
                test: present(&KITTI_ODOM_TEST)?,
            })
        }
        DatasetKind::Folder => Ok(Splits {
            train: drop_static(folder_sequences(root, opts.fps)?, opts.static_threshold)?,
            val: Vec::new(),
            test: Vec::new(),
        }),
        DatasetKind::Ddad => {
            let index = ddad::DatasetIndex::open(root)?;
            let split = |s| ddad::split_sequences(&index, s, &opts.camera);
            Ok(Splits {
                train: drop_static(split(ddad::DdadSplit::Train)?, opts.static_threshold)?,
                val: drop_static(split(ddad::DdadSplit::Val)?, opts.static_threshold)?,
                test: split(ddad::DdadSplit::Test)?,
            })
        }
    }
}

/// The sequence layout (the built-in world, or your own data written the same way): `train/`,
/// `val/`, `test/` of sequence folders, or a bare folder of sequences, or one sequence.
pub fn open_sequence_layout(root: &Path) -> Result<Splits> {
    let split = |name: &str| -> Result<Vec<Sequence>> {
        let d = root.join(name);
        if d.is_dir() {
            Sequence::open_split(&d)
        } else {
            Ok(Vec::new())
        }
    };
    let train = if root.join("train").is_dir() {
        split("train")?
    } else if root.join("image").is_dir() {
        vec![Sequence::open(root)?]
    } else {
        Sequence::open_split(root)?
    };
    Ok(Splits {
        train,
        val: split("val")?,
        test: split("test")?,
    })
}
