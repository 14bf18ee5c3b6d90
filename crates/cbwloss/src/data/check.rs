//! `cbw data check`: validates a dataset up front and reports every problem it finds (file and
//! line where there is one), instead of stopping at the first: missing frames (gaps in the
//! numbering), unreadable images, malformed calibration, frames whose size differs from their
//! sequence's (or from the calibration's), pose files that do not match the frames, and split
//! entries whose snippet would cross a drive boundary. For DDAD: scenes the index lists that are
//! not on disk, samples with missing datums, calibration without the chosen camera (or the
//! lidar), point clouds that are not `N x C` (C >= 3) float arrays, images of the wrong size.
//!
//! Longer than 600 lines as one idea: one check per layout, each reporting in the same form.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::Serialize;

use super::{
    datasets::{
        folder_intrinsics, kitti_odom_camera, kitti_odom_intrinsics, kitti_raw_camera,
        kitti_raw_dates, kitti_raw_drive_name, kitti_raw_drives, sub_dirs, DatasetKind,
        KITTI_ODOM_TEST, KITTI_ODOM_TRAIN,
    },
    ddad::{self, DdadSplit},
    image_io,
    kitti::{read_split, read_velodyne, CalibFile},
    sequence::{list_images, read_kitti_poses, Sequence},
};
use crate::error::CbwError;

/// What `check` is asked to look at.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// Frames per snippet (for the split-file boundary check).
    pub snippet_length: usize,
    /// KITTI raw: a split file to check against the drives.
    pub split_file: Option<PathBuf>,
    /// Decode every image fully (slower; otherwise only the headers are read). For DDAD it
    /// also decides whether point clouds are decompressed or only their headers read.
    pub decode: bool,
    /// DDAD: the camera to check (`CAMERA_01` by default). KITTI odometry: `image_0` ...
    /// `image_3` (by default `image_2`, or `image_0` where a sequence has no `image_2`).
    pub camera: String,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            snippet_length: 3,
            split_file: None,
            decode: true,
            camera: ddad::DEFAULT_CAMERA.to_string(),
        }
    }
}

/// One problem found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Problem {
    /// The file or folder at fault.
    pub path: PathBuf,
    /// 1-based line, when the problem is on one.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.line {
            Some(l) => write!(f, "{}:{l}: {}", self.path.display(), self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl Problem {
    fn new(path: &Path, message: impl Into<String>) -> Self {
        Self {
            path: path.to_path_buf(),
            line: None,
            message: message.into(),
        }
    }

    /// A problem from a library error, keeping its file and line.
    pub fn from_error(fallback: &Path, e: &CbwError) -> Self {
        match e {
            CbwError::Parse {
                path,
                line,
                message,
            } => Self {
                path: path.clone(),
                line: (*line > 0).then_some(*line),
                message: message.clone(),
            },
            CbwError::Image { path, message } => Self::new(path, message.clone()),
            CbwError::Io { path, error } => Self::new(path, error.to_string()),
            other => Self::new(fallback, other.to_string()),
        }
    }
}

/// The result of a check.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CheckReport {
    /// Every problem, in the order found.
    pub problems: Vec<Problem>,
    /// Sequences (drives) looked at.
    pub sequences: usize,
    /// Frames looked at.
    pub frames: usize,
    /// Snippets the readable frames give.
    pub snippets: usize,
}

impl CheckReport {
    /// True when nothing is wrong.
    pub fn is_ok(&self) -> bool {
        self.problems.is_empty()
    }

    fn push_err(&mut self, fallback: &Path, e: &CbwError) {
        self.problems.push(Problem::from_error(fallback, e));
    }
}

/// The frame index of a file name like `0000000042.png` or `000042.png`.
fn frame_number(p: &Path) -> Option<u64> {
    p.file_stem()?.to_str()?.parse().ok()
}

/// Checks one folder of frames: numbering gaps, readable images, one size (`expected` if
/// given). Returns the number of frames.
fn check_frames(
    dir: &Path,
    expected: Option<(usize, usize)>,
    snippet_length: usize,
    decode: bool,
    report: &mut CheckReport,
    progress: &(dyn Fn(usize) + Sync),
) -> Vec<PathBuf> {
    let frames = match list_images(dir) {
        Ok(f) => f,
        Err(e) => {
            report.push_err(dir, &e);
            return Vec::new();
        }
    };
    if frames.is_empty() {
        report.problems.push(Problem::new(dir, "no frames"));
        return frames;
    }
    let numbers: Vec<Option<u64>> = frames.iter().map(|f| frame_number(f)).collect();
    if numbers.iter().all(Option::is_some) {
        let nums: Vec<u64> = numbers.iter().flatten().copied().collect();
        let width = frames[0].file_stem().map(|s| s.len()).unwrap_or(6);
        let ext = frames[0]
            .extension()
            .map(|e| e.to_string_lossy().into_owned())
            .unwrap_or_else(|| "png".into());
        for pair in nums.windows(2) {
            for missing in pair[0] + 1..pair[1] {
                report.problems.push(Problem::new(
                    &dir.join(format!("{missing:0width$}.{ext}")),
                    format!(
                        "missing frame (between {:0width$} and {:0width$})",
                        pair[0], pair[1]
                    ),
                ));
            }
        }
    }
    let results: Vec<Result<(usize, usize), CbwError>> = frames
        .par_iter()
        .map(|f| {
            let r = if decode {
                image_io::read_rgb(f).map(|i| (i.height, i.width))
            } else {
                image_io::image_size(f)
            };
            progress(1);
            r
        })
        .collect();
    let mut size = expected;
    for (f, r) in frames.iter().zip(results) {
        match r {
            Ok(s) => match size {
                None => size = Some(s),
                Some(want) if want != s => report.problems.push(Problem::new(
                    f,
                    format!(
                        "image is {}x{}, expected {}x{} ({})",
                        s.0,
                        s.1,
                        want.0,
                        want.1,
                        if expected.is_some() {
                            "the calibration's size"
                        } else {
                            "the first frame's size"
                        }
                    ),
                )),
                _ => {}
            },
            Err(e) => report.push_err(f, &e),
        }
    }
    report.sequences += 1;
    report.frames += frames.len();
    report.snippets += frames.len().saturating_sub(snippet_length - 1);
    frames
}

/// Checks a sequence's `depth/` (16-bit PNGs) and `moving/` (8-bit masks): each readable (fully
/// decoded when `decode`) and of the frames' size.
fn check_ground_truth(seq: &Sequence, decode: bool, report: &mut CheckReport) {
    type Reader = fn(&Path) -> crate::error::Result<(usize, usize)>;
    let depth: Reader = |p| image_io::read_depth16(p).map(|(h, w, _)| (h, w));
    let mask: Reader = |p| image_io::read_mask(p).map(|(h, w, _)| (h, w));
    for (files, read, what) in [
        (&seq.depth, depth, "depth map"),
        (&seq.moving, mask, "moving-object mask"),
    ] {
        let Some(files) = files else { continue };
        let results: Vec<_> = files
            .par_iter()
            .map(|f| {
                if decode {
                    read(f)
                } else {
                    image_io::image_size(f)
                }
            })
            .collect();
        for (f, r) in files.iter().zip(results) {
            match r {
                Ok(size) if size != seq.size => report.problems.push(Problem::new(
                    f,
                    format!(
                        "{what} is {}x{}, the frames are {}x{}",
                        size.0, size.1, seq.size.0, seq.size.1
                    ),
                )),
                Ok(_) => {}
                Err(e) => report.push_err(f, &e),
            }
        }
    }
}

/// Total number of image files `check` will read (for a progress bar); `camera` as in
/// [`CheckOptions::camera`].
pub fn count_frames(kind: DatasetKind, root: &Path, camera: &str) -> usize {
    let count = |d: &Path| list_images(d).map(|v| v.len()).unwrap_or(0);
    match kind {
        DatasetKind::KittiRaw => kitti_raw_dates(root)
            .unwrap_or_default()
            .iter()
            .flat_map(|d| kitti_raw_drives(d).unwrap_or_default())
            .map(|d| count(&d.join("image_02").join("data")))
            .sum(),
        DatasetKind::KittiOdom => sub_dirs(&root.join("sequences"))
            .unwrap_or_default()
            .iter()
            .map(|d| count(&d.join(kitti_odom_camera(d, camera).unwrap_or("image_2"))))
            .sum(),
        DatasetKind::Folder => {
            let here = count(root);
            if here > 0 {
                here
            } else {
                sub_dirs(root)
                    .unwrap_or_default()
                    .iter()
                    .map(|d| count(d))
                    .sum()
            }
        }
        DatasetKind::Synthetic => ["train", "val", "test"]
            .iter()
            .flat_map(|s| sub_dirs(&root.join(s)).unwrap_or_default())
            .map(|d| count(&d.join("image")))
            .sum(),
        DatasetKind::Ddad => ddad::count_samples(root),
    }
}

/// Checks a dataset and lists every problem. `progress(n)` is called as frames are read.
pub fn check(
    kind: DatasetKind,
    root: &Path,
    opts: &CheckOptions,
    progress: &(dyn Fn(usize) + Sync),
) -> CheckReport {
    let mut report = CheckReport::default();
    if !root.exists() {
        report
            .problems
            .push(Problem::new(root, "no such dataset folder"));
        return report;
    }
    let l = opts.snippet_length.max(1);
    match kind {
        DatasetKind::KittiRaw => check_kitti_raw(root, opts, &mut report, progress),
        DatasetKind::Ddad => check_ddad(root, opts, &mut report, progress),
        DatasetKind::KittiOdom => {
            let seq_root = root.join("sequences");
            let dirs = match sub_dirs(&seq_root) {
                Ok(d) => d,
                Err(e) => {
                    report.push_err(&seq_root, &e);
                    return report;
                }
            };
            for d in dirs {
                let name = d
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let camera = match kitti_odom_camera(&d, &opts.camera) {
                    Ok(c) => c,
                    Err(e) => {
                        report.push_err(&d, &e);
                        continue;
                    }
                };
                if let Err(e) = kitti_odom_intrinsics(&d, camera) {
                    report.push_err(&d.join("calib.txt"), &e);
                }
                let images = d.join(camera);
                if !images.is_dir() {
                    report
                        .problems
                        .push(Problem::new(&d, format!("no {camera} folder")));
                    continue;
                }
                let frames = check_frames(&images, None, l, opts.decode, &mut report, progress);
                let poses = root.join("poses").join(format!("{name}.txt"));
                if poses.exists() {
                    match read_kitti_poses(&poses) {
                        Ok(p) if p.len() != frames.len() => report.problems.push(Problem::new(
                            &poses,
                            format!("{} poses for {} frames", p.len(), frames.len()),
                        )),
                        Ok(_) => {}
                        Err(e) => report.push_err(&poses, &e),
                    }
                } else if KITTI_ODOM_TRAIN.contains(&name.as_str())
                    || KITTI_ODOM_TEST.contains(&name.as_str())
                {
                    tracing::info!("{}: no ground-truth poses", poses.display());
                }
            }
        }
        DatasetKind::Folder if root.is_file() => {
            // A video: decoded (in-process for H.264 in MP4 / MOV, else by ffmpeg) into the
            // cache training reads, and its frames checked; a video that needs ffmpeg where
            // there is none gives the problem training would meet.
            if !super::video::is_video(root) {
                report.problems.push(Problem::new(
                    root,
                    "is a file, not a folder of frames or a video (.mp4, .mov, .avi, .mkv, ...)",
                ));
                return report;
            }
            let opts_open = super::datasets::OpenOptions {
                static_threshold: 0.0,
                ..Default::default()
            };
            match super::datasets::open(DatasetKind::Folder, root, &opts_open) {
                Ok(splits) => {
                    for s in &splits.train {
                        check_frames(&s.dir, None, l, opts.decode, &mut report, progress);
                    }
                }
                Err(e) => report.push_err(root, &e),
            }
        }
        DatasetKind::Folder => {
            let here = list_images(root).unwrap_or_default();
            let dirs = if here.is_empty() {
                sub_dirs(root).unwrap_or_default()
            } else {
                vec![root.to_path_buf()]
            };
            for d in dirs {
                let frames = check_frames(&d, None, l, opts.decode, &mut report, progress);
                if let Some(f) = frames.first() {
                    if let Ok(size) = image_io::image_size(f) {
                        if let Err(e) = folder_intrinsics(&[d.as_path(), root], size) {
                            report.push_err(&d, &e);
                        }
                    }
                }
            }
            if report.sequences == 0 && report.problems.is_empty() {
                report.problems.push(Problem::new(
                    root,
                    "no frames in the folder or its sub-folders",
                ));
            }
        }
        DatasetKind::Synthetic => {
            for split in ["train", "val", "test"] {
                let d = root.join(split);
                if !d.is_dir() {
                    if split == "train" {
                        report.problems.push(Problem::new(&d, "no train/ folder"));
                    }
                    continue;
                }
                for s in sub_dirs(&d).unwrap_or_default() {
                    let frames = check_frames(
                        &s.join("image"),
                        None,
                        l,
                        opts.decode,
                        &mut report,
                        progress,
                    );
                    if frames.is_empty() {
                        continue;
                    }
                    match Sequence::open(&s) {
                        Ok(seq) => check_ground_truth(&seq, opts.decode, &mut report),
                        Err(e) => report.push_err(&s, &e),
                    }
                }
            }
        }
    }
    report
}

fn check_kitti_raw(
    root: &Path,
    opts: &CheckOptions,
    report: &mut CheckReport,
    progress: &(dyn Fn(usize) + Sync),
) {
    let dates = match kitti_raw_dates(root) {
        Ok(d) => d,
        Err(e) => {
            report.push_err(root, &e);
            return;
        }
    };
    let l = opts.snippet_length.max(1);
    // Drive name -> frame count, for the split check.
    let mut drives_seen: Vec<(String, Vec<PathBuf>)> = Vec::new();
    for date in dates {
        let camera = match kitti_raw_camera(&date) {
            Ok(c) => Some(c),
            Err(e) => {
                report.push_err(&date.join("calib_cam_to_cam.txt"), &e);
                None
            }
        };
        let velo_calib = date.join("calib_velo_to_cam.txt");
        if velo_calib.exists() {
            match CalibFile::read(&velo_calib) {
                Ok(c) => {
                    for (key, n) in [("R", 9), ("T", 3)] {
                        if let Err(e) = c.get(key, n) {
                            report.push_err(&velo_calib, &e);
                        }
                    }
                }
                Err(e) => report.push_err(&velo_calib, &e),
            }
        }
        for drive in kitti_raw_drives(&date).unwrap_or_default() {
            let data = drive.join("image_02").join("data");
            if !data.is_dir() {
                report
                    .problems
                    .push(Problem::new(&drive, "no image_02/data folder"));
                continue;
            }
            let frames = check_frames(&data, camera.map(|c| c.1), l, opts.decode, report, progress);
            let velo = drive.join("velodyne_points").join("data");
            if velo.is_dir() {
                if let Ok(rd) = std::fs::read_dir(&velo) {
                    let mut scans: Vec<PathBuf> = rd
                        .filter_map(|e| e.ok().map(|e| e.path()))
                        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
                        .collect();
                    scans.sort();
                    for s in scans {
                        if let Err(e) = read_velodyne(&s) {
                            report.push_err(&s, &e);
                        }
                    }
                }
            }
            drives_seen.push((kitti_raw_drive_name(&drive), frames));
        }
    }
    if let Some(split) = &opts.split_file {
        let entries = match read_split(split) {
            Ok(e) => e,
            Err(e) => {
                report.push_err(split, &e);
                return;
            }
        };
        let half = l / 2;
        for entry in &entries {
            let problem = |message: String| Problem {
                path: split.clone(),
                line: Some(entry.line),
                message,
            };
            let Some((_, frames)) = drives_seen.iter().find(|(n, _)| *n == entry.drive) else {
                report.problems.push(problem(format!(
                    "drive {} is not in the dataset",
                    entry.drive
                )));
                continue;
            };
            let numbers: Vec<u64> = frames.iter().filter_map(|f| frame_number(f)).collect();
            let f = entry.frame as u64;
            if !numbers.contains(&f) {
                report.problems.push(problem(format!(
                    "frame {} of {} is not in the dataset",
                    entry.frame, entry.drive
                )));
                continue;
            }
            let (first, last) = (
                numbers.iter().min().copied().unwrap_or(0),
                numbers.iter().max().copied().unwrap_or(0),
            );
            if f < first + half as u64 || f + half as u64 > last {
                report.problems.push(problem(format!(
                    "the {l}-frame snippet around frame {} crosses the boundary of {} (frames {first}-{last})",
                    entry.frame, entry.drive
                )));
            }
        }
    }
}

fn check_ddad(
    root: &Path,
    opts: &CheckOptions,
    report: &mut CheckReport,
    progress: &(dyn Fn(usize) + Sync),
) {
    let index = match ddad::DatasetIndex::open(root) {
        Ok(i) => i,
        Err(e) => {
            report.push_err(root, &e);
            return;
        }
    };
    if index.splits.values().all(Vec::is_empty) {
        report
            .problems
            .push(Problem::new(&index.path, "the index lists no scenes"));
    }
    let camera = opts.camera.as_str();
    let l = opts.snippet_length.max(1);
    for split in DdadSplit::ALL {
        for scene_path in index.scenes(split) {
            let scene = match ddad::open_listed_scene(&index, split, scene_path) {
                Ok(s) => s,
                Err(e) => {
                    report.push_err(scene_path, &e);
                    continue;
                }
            };
            check_ddad_scene(&scene, split, camera, l, opts.decode, report, progress);
        }
    }
}

/// The checks of one DDAD scene, shared by `cbw data check` and the readers of the ground
/// truth (so no command accepts what another refuses): its samples, the calibrations, the
/// images' sizes against the scene and the intrinsics' plausibility, the point clouds.
pub(crate) fn check_ddad_scene(
    scene: &ddad::Scene,
    split: DdadSplit,
    camera: &str,
    snippet_length: usize,
    decode: bool,
    report: &mut CheckReport,
    progress: &(dyn Fn(usize) + Sync),
) {
    let mut samples = Vec::new();
    for s in scene.camera_samples(camera, ddad::LIDAR) {
        match s {
            Ok(s) => samples.push(s),
            Err(m) => report.problems.push(Problem::new(&scene.path, m)),
        }
    }
    if scene.samples.is_empty() {
        report
            .problems
            .push(Problem::new(&scene.path, "no samples"));
    }
    // The val split is what depth is evaluated on: its ground truth needs the lidar.
    if split == DdadSplit::Val {
        for s in samples.iter().filter(|s| s.point_cloud.is_none()) {
            report.problems.push(Problem::new(
                &scene.path,
                format!(
                    "sample {} ({}): no {} point cloud (the val split's ground truth needs it)",
                    s.index,
                    s.timestamp,
                    ddad::LIDAR
                ),
            ));
        }
    }
    // Each calibration once: the camera (and the lidar, where a sample has a point cloud).
    let mut calibrations: Vec<(PathBuf, Option<ddad::Calibration>)> = Vec::new();
    for s in &samples {
        if calibrations.iter().any(|(p, _)| *p == s.calibration) {
            continue;
        }
        let calib = match ddad::Calibration::read(&s.calibration) {
            Ok(c) => {
                if let Err(e) = c.camera(camera) {
                    report.push_err(&s.calibration, &e);
                }
                let needs_lidar = samples
                    .iter()
                    .any(|t| t.calibration == s.calibration && t.point_cloud.is_some());
                if needs_lidar {
                    if let Err(e) = c.sensor(ddad::LIDAR) {
                        report.push_err(&s.calibration, &e);
                    }
                }
                Some(c)
            }
            Err(e) => {
                report.push_err(&s.calibration, &e);
                None
            }
        };
        calibrations.push((s.calibration.clone(), calib));
    }
    // Images: readable, the size the scene declares, one size per scene, plausible intrinsics.
    let sizes: Vec<Result<(usize, usize), CbwError>> = samples
        .par_iter()
        .map(|s| {
            let r = if !s.image.is_file() {
                Err(CbwError::Image {
                    path: s.image.clone(),
                    message: format!(
                        "missing image (sample {} of {})",
                        s.index,
                        scene.path.display()
                    ),
                })
            } else if decode {
                image_io::read_rgb(&s.image).map(|i| (i.height, i.width))
            } else {
                image_io::image_size(&s.image)
            };
            progress(1);
            r
        })
        .collect();
    let mut first: Option<(usize, usize)> = None;
    let mut plausible_checked: Vec<PathBuf> = Vec::new();
    for (s, r) in samples.iter().zip(sizes) {
        let size = match r {
            Ok(size) => size,
            Err(e) => {
                report.push_err(&s.image, &e);
                continue;
            }
        };
        if let Some(want) = s.declared_size.filter(|d| *d != size) {
            report.problems.push(Problem::new(
                &s.image,
                format!(
                    "image is {}x{}, the scene declares {}x{}",
                    size.0, size.1, want.0, want.1
                ),
            ));
        } else if let Some(want) = first.filter(|f| *f != size) {
            report.problems.push(Problem::new(
                &s.image,
                format!(
                    "image is {}x{}, expected {}x{} (the scene's first frame's size)",
                    size.0, size.1, want.0, want.1
                ),
            ));
        }
        first.get_or_insert(size);
        if !plausible_checked.contains(&s.calibration) {
            plausible_checked.push(s.calibration.clone());
            let calib = calibrations
                .iter()
                .find(|(p, _)| *p == s.calibration)
                .and_then(|(_, c)| c.as_ref());
            if let Some(Ok((k, _))) = calib.map(|c| c.camera(camera)) {
                if let Err(m) = k.check_plausible(size) {
                    report.problems.push(Problem::new(
                        &s.calibration,
                        format!("{camera} for a {}x{} image: {m}", size.0, size.1),
                    ));
                }
            }
        }
    }
    // Point clouds: an `N x C` float array named `data` (decompressed when decoding).
    type CloudShape<'a> = (&'a PathBuf, Result<(usize, usize), CbwError>);
    let clouds: Vec<CloudShape> = samples
        .par_iter()
        .filter_map(|s| s.point_cloud.as_ref())
        .map(|p| {
            let r = if !p.is_file() {
                Err(CbwError::Dataset("missing point cloud".into()))
            } else if decode {
                ddad::read_point_cloud(p).map(|pts| (pts.len(), 3))
            } else {
                ddad::point_cloud_shape(p)
            };
            (p, r)
        })
        .collect();
    for (p, r) in clouds {
        match r {
            Ok(_) => {}
            Err(CbwError::Dataset(m)) => report.problems.push(Problem::new(p, m)),
            Err(e) => report.push_err(p, &e),
        }
    }
    report.sequences += 1;
    report.frames += samples.len();
    report.snippets += samples.len().saturating_sub(snippet_length - 1);
}
