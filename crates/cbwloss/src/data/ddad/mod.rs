//! DDAD (TRI's Dense Depth for Autonomous Driving) read in place, in the layout it is released
//! in: TRI's DGP format, whose schema is the protobuf definitions of
//! [DGP](https://github.com/TRI-ML/dgp) (`dgp/proto/*.proto`) written as proto3 JSON.
//!
//! # Layout (`ddad_train_val/` as downloaded)
//! ```text
//! ROOT/ddad.json                                 the index (SceneDataset): scene_splits
//!                                                {"0": train, "1": val, "2": test} -> scene files
//! ROOT/000000/scene_<sha1>.json                  a Scene: its samples in time order, each
//!                                                naming its datums by key; the datums
//! ROOT/000000/calibration/<sha1>.json            a SampleCalibration: names, intrinsics,
//!                                                extrinsics (sensor -> vehicle) per sensor
//! ROOT/000000/rgb/CAMERA_01/<timestamp>.png      the camera datums' images
//! ROOT/000000/point_cloud/LIDAR/<timestamp>.npz  the lidar datums: array `data`, N x C floats,
//!                                                x y z (then intensity) in the lidar's frame
//! ```
//! `ROOT` may also be the index file itself, or a folder holding `ddad_train_val/ddad.json`.
//!
//! # What is read, and how (from the `.proto` files)
//! - `dataset.proto` `SceneDataset.scene_splits`: `map<int32, SceneFiles>`, the keys being
//!   `DatasetSplit` numbers (TRAIN = 0, VAL = 1, TEST = 2; TRAIN_OVERFIT = 3 is not used), the
//!   values `{"filenames": [...]}` relative to the index's folder (as DGP joins them).
//! - `scene.proto` `Scene`: `samples` (`sample.proto` `Sample`: `datum_keys`, `calibration_key`,
//!   `id`) and `data` (`Datum`: `key`, `id.name` = the sensor, `datum.image` or
//!   `datum.point_cloud` with `filename` relative to the scene folder, and `pose`). Samples are
//!   in time order in the file; snippets are consecutive samples of one scene.
//! - `sample.proto` `SampleCalibration` (`calibration/<calibration_key>.json`): parallel lists
//!   `names`, `intrinsics` (`geometry.proto` `CameraIntrinsics`: `fx, fy, cx, cy, skew` and
//!   distortion fields), `extrinsics` (`Pose`: `translation {x, y, z}`, `rotation {qx, qy, qz,
//!   qw}`, mapping the sensor's frame into the vehicle's: `x_ref = R·x_pose + t`). Sensors are
//!   matched by name ignoring case, as DGP's calibration table does. A sensor with
//!   `fx = fy = 0` (the lidar) has no camera.
//! - proto3 JSON: DGP writes the `.proto` field names (`datum_keys`); the lowerCamelCase
//!   spelling (`datumKeys`) is accepted too, as every proto3 JSON parser does. Fields holding
//!   their default value (0, "", empty) may be omitted; `null` reads as the default; numbers
//!   may be written as strings (64-bit integers always are).
//! - Point clouds (`point_cloud.proto`): DGP loads `np.load(file)['data']` and takes columns
//!   0-2 as x y z. DDAD's are `N x 4` float64 (x y z intensity); any `N x C`, `C >= 3`, float32
//!   or float64 array is read; a `point_format` that does not start with X, Y, Z is refused.
//!   DGP's structured-array variant (fields `X`, `Y`, `Z`) is not read (the error says so).
//!
//! # Camera model
//! cbw's geometry is a pinhole without skew. DGP itself builds `K` from `fx, fy, cx, cy` and
//! ignores `skew` (a "TODO: add skew" in `dgp/utils/camera.py`); we do the same and warn when
//! it is not zero. A camera with non-zero distortion coefficients (or a fisheye /
//! equirectangular flag) is refused: its frames are not pinhole images. DDAD's calibration
//! has none.
//!
//! # Ground-truth depth
//! As DGP's `get_depth_from_point_cloud` (what PackNet-SfM's DDAD evaluation and DDAD's own
//! `generate_depth_from_datum='lidar'` use): the lidar points go into the camera frame — via
//! the datums' ego-poses (`X_cam = pose_WC⁻¹ · pose_WS · X_lidar`, which accounts for the
//! vehicle moving between the lidar's and the camera's timestamps) when both datums carry a
//! pose, else via the calibration (`X_cam = ext_cam⁻¹ · ext_lidar · X_lidar`, lidar -> vehicle
//! -> camera) — and are projected with the camera's intrinsics at the image's full size
//! (1216 x 1936 for DDAD). Points with `z <= 0` are dropped; the pixel of a point is
//! `(trunc(u), trunc(v))`, as DGP's `.astype(int)`; points outside the image are dropped.
//! Where several points land on one pixel the nearest is kept (monodepth2's KITTI export
//! does the same; DGP's array assignment keeps whichever comes last). Depth is the camera's
//! `z`, in metres, 0 where no point landed. No cap here: the `ddad` protocol caps at 200 m.

use std::{
    collections::{BTreeMap, HashMap},
    path::{Path, PathBuf},
};

use serde::Deserialize;

use super::{image_io, sequence::Sequence};
use crate::{
    error::{CbwError, Result},
    geometry::{Intrinsics, Se3},
    io::NpyArray,
};

mod calibration;
mod lidar;
mod scene;
mod schema;

pub use calibration::*;
pub use lidar::*;
pub use scene::*;
use schema::*;

/// The camera read unless another is chosen: DDAD's front camera.
pub const DEFAULT_CAMERA: &str = "CAMERA_01";
/// The sensor name of DDAD's point cloud (the Luminar scans merged in the vehicle frame).
pub const LIDAR: &str = "LIDAR";
/// The index file's name in the released layout.
pub const INDEX_FILE: &str = "ddad.json";
/// The folder the train+val download unpacks to.
pub const TRAIN_VAL_DIR: &str = "ddad_train_val";
/// The array of a point-cloud `.npz` (DGP's `np.load(...)['data']`).
pub const POINT_CLOUD_ARRAY: &str = "data";

/// A split of the index (DGP's `DatasetSplit` numbers).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DdadSplit {
    /// `TRAIN = 0`: 150 scenes, 12 650 samples in DDAD.
    Train,
    /// `VAL = 1`: 50 scenes, 3 950 samples; the set the paper and PackNet-SfM evaluate on.
    Val,
    /// `TEST = 2`: images without ground truth (not in the train+val download).
    Test,
}

impl DdadSplit {
    /// Every split, in order.
    pub const ALL: [DdadSplit; 3] = [Self::Train, Self::Val, Self::Test];

    /// The `DatasetSplit` number (the key in `scene_splits`).
    pub fn id(self) -> i32 {
        match self {
            Self::Train => 0,
            Self::Val => 1,
            Self::Test => 2,
        }
    }

    /// The split's name (`train`, `val`, `test`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Val => "val",
            Self::Test => "test",
        }
    }
}

impl std::fmt::Display for DdadSplit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for DdadSplit {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "train" => Ok(Self::Train),
            "val" => Ok(Self::Val),
            "test" => Ok(Self::Test),
            _ => Err(format!(
                "unknown DDAD split `{s}`; expected train, val or test"
            )),
        }
    }
}

/// The dataset index (`ddad.json`, a DGP `SceneDataset`): scene files per split.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetIndex {
    /// The index file.
    pub path: PathBuf,
    /// Scene files (paths on disk) by split number, in the index's order.
    pub splits: BTreeMap<i32, Vec<PathBuf>>,
}

impl DatasetIndex {
    /// The index file of a dataset root: `ROOT` itself when it is a file, else
    /// `ROOT/ddad.json`, else `ROOT/ddad_train_val/ddad.json`.
    pub fn locate(root: &Path) -> Result<PathBuf> {
        if root.is_file() {
            return Ok(root.to_path_buf());
        }
        let candidates = [
            root.join(INDEX_FILE),
            root.join(TRAIN_VAL_DIR).join(INDEX_FILE),
        ];
        candidates
            .iter()
            .find(|p| p.is_file())
            .cloned()
            .ok_or_else(|| {
                CbwError::Dataset(format!(
                "{}: no DDAD index (looked for {} and {}; pass the folder holding ddad.json, or \
                 the index file itself)",
                root.display(),
                candidates[0].display(),
                candidates[1].display()
            ))
            })
    }

    /// Reads an index file. Errors name it: malformed JSON, a split key that is not a number.
    pub fn read(path: &Path) -> Result<Self> {
        let json: SceneDatasetJson = read_json(path, "dataset index (SceneDataset)")?;
        let base = path.parent().unwrap_or(Path::new("."));
        let mut splits = BTreeMap::new();
        for (key, files) in json.scene_splits {
            let id: i32 = key.trim().parse().map_err(|_| {
                parse_err(
                    path,
                    0,
                    format!(
                        "scene_splits key `{key}` is not a DatasetSplit number (0 train, 1 val, \
                         2 test)"
                    ),
                )
            })?;
            let scenes = files
                .filenames
                .iter()
                .map(|f| {
                    crate::io::path_within(base, f)
                        .map_err(|m| parse_err(path, 0, format!("scene_splits `{key}`: {m}")))
                })
                .collect::<Result<Vec<_>>>()?;
            for (i, scene) in scenes.iter().enumerate() {
                if scenes[..i].contains(scene) {
                    return Err(parse_err(
                        path,
                        0,
                        format!(
                            "scene_splits `{key}` lists {} twice (its maps would be counted \
                             twice)",
                            scene.display()
                        ),
                    ));
                }
            }
            splits.insert(id, scenes);
        }
        Ok(Self {
            path: path.to_path_buf(),
            splits,
        })
    }

    /// [`Self::locate`] then [`Self::read`].
    pub fn open(root: &Path) -> Result<Self> {
        Self::read(&Self::locate(root)?)
    }

    /// The scene files of a split (empty when the index has none).
    pub fn scenes(&self, split: DdadSplit) -> &[PathBuf] {
        self.splits
            .get(&split.id())
            .map(Vec::as_slice)
            .unwrap_or(&[])
    }
}

/// The number of samples of every scene an index lists (for a progress bar; 0 for what
/// cannot be read).
pub fn count_samples(root: &Path) -> usize {
    #[derive(Deserialize)]
    struct Samples {
        #[serde(default, deserialize_with = "pj::or_default")]
        samples: Vec<serde::de::IgnoredAny>,
    }
    let Ok(index) = DatasetIndex::open(root) else {
        return 0;
    };
    index
        .splits
        .values()
        .flatten()
        .filter_map(|p| std::fs::read(p).ok())
        .filter_map(|b| serde_json::from_slice::<Samples>(&b).ok())
        .map(|s| s.samples.len())
        .sum()
}

/// The sequences of one camera of a scene: its samples in order, cut where the calibration
/// key changes (a sequence has one set of intrinsics), with the camera's poses (camera ->
/// world) attached when every sample carries one.
pub fn scene_sequences(scene: &Scene, camera: &str) -> Result<Vec<Sequence>> {
    let samples = scene.camera_samples_checked(camera, LIDAR)?;
    let mut cache = CalibrationCache::default();
    let mut out = Vec::new();
    for run in samples.chunk_by(|a, b| a.calibration == b.calibration) {
        let calib = cache.get(&run[0].calibration)?;
        let (k, _) = calib.camera(camera)?;
        let size = image_io::image_size(&run[0].image)?;
        k.check_plausible(size).map_err(|m| {
            parse_err(
                &calib.path,
                0,
                format!(
                    "{camera} for {} ({}x{}): {m}",
                    run[0].image.display(),
                    size.0,
                    size.1
                ),
            )
        })?;
        let dir = scene.dir.join("rgb").join(camera);
        let frames = run.iter().map(|s| s.image.clone()).collect();
        let mut seq = Sequence::from_frames(&dir, frames, k)?;
        seq.poses = run.iter().map(|s| s.camera_pose).collect();
        out.push(seq);
    }
    Ok(out)
}

/// The sequences of `camera` in every scene of a split (scenes in the index's order). A
/// scene the index lists but that is not on disk is an error naming the index.
pub fn split_sequences(
    index: &DatasetIndex,
    split: DdadSplit,
    camera: &str,
) -> Result<Vec<Sequence>> {
    let mut out = Vec::new();
    for path in index.scenes(split) {
        out.extend(scene_sequences(
            &open_listed_scene(index, split, path)?,
            camera,
        )?);
    }
    Ok(out)
}

/// Reads a scene the index lists; a missing file is an error naming the index.
pub fn open_listed_scene(index: &DatasetIndex, split: DdadSplit, path: &Path) -> Result<Scene> {
    if !path.is_file() {
        return Err(parse_err(
            &index.path,
            0,
            format!(
                "the {split} split lists {}, which is not on disk",
                path.display()
            ),
        ));
    }
    Scene::read(path)
}
