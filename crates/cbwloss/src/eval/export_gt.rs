//! Ground-truth exports: one float32 `.npy` depth map per frame of a KITTI raw split (velodyne,
//! monodepth2's export) or per sample of a DDAD split (the lidar projected into one camera at
//! the image's full size), written into a folder that appears whole or not at all.

use std::{collections::HashMap, path::Path, path::PathBuf};

use crate::{
    data::{
        ddad::{self, DdadSplit, GroundTruthSample},
        kitti,
    },
    error::{CbwError, Result},
    io::{write_atomic, NpyArray},
};

/// Writes `count` maps (`map(i)` for `i` in `0..count`) as `OUT/000000.npy`, ... and the
/// `extra` text files next to them, into `OUT.partial` first; `OUT` is replaced only once
/// every file is written (a failure removes `OUT.partial`). `progress(done)` is called after
/// each map. Returns `count`.
pub fn write_map_folder(
    out: &Path,
    count: usize,
    mut map: impl FnMut(usize) -> Result<NpyArray>,
    extra: &[(&str, String)],
    mut progress: impl FnMut(usize),
) -> Result<usize> {
    let write = |tmp: &Path| -> Result<usize> {
        for i in 0..count {
            map(i)?.write(&tmp.join(format!("{i:06}.npy")))?;
            progress(i + 1);
        }
        for (name, text) in extra {
            write_atomic(&tmp.join(name), text.as_bytes())?;
        }
        Ok(count)
    };
    let publish = |tmp: &Path| -> Result<()> {
        if out.exists() {
            std::fs::remove_dir_all(out).map_err(|e| CbwError::io(out, e))?;
        }
        std::fs::rename(tmp, out).map_err(|e| CbwError::io(out, e))
    };
    crate::io::write_dir_via(&out.with_extension("partial"), write, publish)
}

/// One frame of a KITTI raw split to export: its date's calibration folder and its scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KittiScan {
    /// `RAW/DATE`, holding `calib_cam_to_cam.txt` and `calib_velo_to_cam.txt`.
    pub calib_dir: PathBuf,
    /// `RAW/DATE/DRIVE/velodyne_points/data/NNNNNNNNNN.bin`.
    pub velodyne: PathBuf,
}

/// The scans of every line of a KITTI raw split file (`DATE/DRIVE FRAME [l|r]`), in split
/// order. A missing scan is an error naming the split line; an empty split is an error too.
pub fn kitti_scans(raw: &Path, split: &Path) -> Result<Vec<KittiScan>> {
    let entries = kitti::read_split(split)?;
    if entries.is_empty() {
        return Err(CbwError::Dataset(format!(
            "{}: no frames listed",
            split.display()
        )));
    }
    entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let velodyne = raw
                .join(&e.drive)
                .join("velodyne_points/data")
                .join(format!("{:010}.bin", e.frame));
            if !velodyne.is_file() {
                return Err(CbwError::Dataset(format!(
                    "{} line {}: missing velodyne scan {}",
                    split.display(),
                    i + 1,
                    velodyne.display()
                )));
            }
            Ok(KittiScan {
                calib_dir: raw.join(e.date()),
                velodyne,
            })
        })
        .collect()
}

/// The velodyne ground truth of `scans` ([`kitti_scans`]) into `out`, one map per scan in
/// order: velodyne x as depth, projected as monodepth2's `export_gt_depth.py` does
/// ([`kitti::VeloProjection`]).
pub fn export_kitti(scans: &[KittiScan], out: &Path, progress: impl FnMut(usize)) -> Result<usize> {
    let mut projections: HashMap<PathBuf, kitti::VeloProjection> = HashMap::new();
    write_map_folder(
        out,
        scans.len(),
        |i| {
            let s = &scans[i];
            if !projections.contains_key(&s.calib_dir) {
                let p = kitti::VeloProjection::from_calib_dir(&s.calib_dir)?;
                projections.insert(s.calib_dir.clone(), p);
            }
            let proj = &projections[&s.calib_dir];
            Ok(NpyArray {
                shape: vec![proj.height, proj.width],
                data: proj.depth_map(&kitti::read_velodyne(&s.velodyne)?),
            })
        },
        &[],
        progress,
    )
}

/// The samples of a DDAD split with the lidar projected into `camera`, every input resolved
/// and every point cloud checked to exist first (so a bad one stops the export before anything
/// is written). An empty split is an error naming the index.
pub fn ddad_samples(
    index: &ddad::DatasetIndex,
    split: DdadSplit,
    camera: &str,
) -> Result<Vec<GroundTruthSample>> {
    let samples = ddad::ground_truth_samples(index, split, camera)?;
    if samples.is_empty() {
        return Err(CbwError::Dataset(format!(
            "{}: the {split} split lists no scenes with samples",
            index.path.display()
        )));
    }
    if let Some(s) = samples.iter().find(|s| !s.point_cloud.is_file()) {
        return Err(CbwError::Dataset(format!(
            "{}: sample {}: missing point cloud {}",
            s.scene.display(),
            s.sample.index,
            s.point_cloud.display()
        )));
    }
    Ok(samples)
}

/// The lidar ground truth of `samples` ([`ddad_samples`]) into `out`, in order, with
/// `files.txt` naming each map's image (relative to the folder of the index they came from).
pub fn export_ddad(
    index: &ddad::DatasetIndex,
    samples: &[GroundTruthSample],
    out: &Path,
    progress: impl FnMut(usize),
) -> Result<usize> {
    let base = index.path.parent().unwrap_or(Path::new("."));
    let files: String = samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let image = s.sample.image.strip_prefix(base).unwrap_or(&s.sample.image);
            format!("{i:06} {}\n", image.display())
        })
        .collect();
    write_map_folder(
        out,
        samples.len(),
        |i| {
            let s = &samples[i];
            Ok(NpyArray {
                shape: vec![s.projection.height, s.projection.width],
                data: s.depth_map()?,
            })
        },
        &[("files.txt", files)],
        progress,
    )
}
