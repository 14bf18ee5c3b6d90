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

/// proto3 JSON readers: numbers as JSON numbers or strings, `null` as the default.
mod pj {
    use serde::{de::Error, Deserialize, Deserializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum NumberOrText {
        Number(f64),
        Text(String),
    }

    /// A `double`/`float`/integer field: a number, a decimal string, `"NaN"`, `"Infinity"`,
    /// `"-Infinity"`; `null` is 0.
    pub fn number<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        match Option::<NumberOrText>::deserialize(d)? {
            None => Ok(0.0),
            Some(NumberOrText::Number(v)) => Ok(v),
            Some(NumberOrText::Text(t)) => match t.trim() {
                "NaN" => Ok(f64::NAN),
                "Infinity" => Ok(f64::INFINITY),
                "-Infinity" => Ok(f64::NEG_INFINITY),
                s => s
                    .parse::<f64>()
                    .map_err(|_| D::Error::custom(format!("`{t}` is not a number"))),
            },
        }
    }

    /// Any field whose `null` means its default.
    pub fn or_default<'de, D, T>(d: D) -> Result<T, D::Error>
    where
        D: Deserializer<'de>,
        T: Deserialize<'de> + Default,
    {
        Ok(Option::<T>::deserialize(d)?.unwrap_or_default())
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct Vector3Json {
    #[serde(deserialize_with = "pj::number")]
    x: f64,
    #[serde(deserialize_with = "pj::number")]
    y: f64,
    #[serde(deserialize_with = "pj::number")]
    z: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct QuaternionJson {
    #[serde(deserialize_with = "pj::number")]
    qx: f64,
    #[serde(deserialize_with = "pj::number")]
    qy: f64,
    #[serde(deserialize_with = "pj::number")]
    qz: f64,
    #[serde(deserialize_with = "pj::number")]
    qw: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct PoseJson {
    #[serde(deserialize_with = "pj::or_default")]
    translation: Vector3Json,
    #[serde(deserialize_with = "pj::or_default")]
    rotation: QuaternionJson,
}

impl PoseJson {
    /// The transform; `None` for a zero (or non-finite) quaternion.
    fn to_se3(&self) -> Option<Se3> {
        let q = &self.rotation;
        let t = &self.translation;
        Se3::from_quaternion([q.qw, q.qx, q.qy, q.qz], [t.x, t.y, t.z])
    }

    /// A datum's ego-pose: `None` when absent or empty (DGP reads an empty pose as "none
    /// given": its `get_datum_pose` returns the identity for a zero quaternion).
    fn ego_pose(pose: &Option<PoseJson>) -> Option<Se3> {
        pose.as_ref().and_then(PoseJson::to_se3)
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct SceneFilesJson {
    #[serde(deserialize_with = "pj::or_default")]
    filenames: Vec<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct SceneDatasetJson {
    #[serde(alias = "sceneSplits", deserialize_with = "pj::or_default")]
    scene_splits: BTreeMap<String, SceneFilesJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct DatumIdJson {
    #[serde(deserialize_with = "pj::or_default")]
    name: String,
    /// A `google.protobuf.Timestamp`: an RFC 3339 string in proto3 JSON.
    timestamp: Option<serde_json::Value>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct ImageJson {
    #[serde(deserialize_with = "pj::or_default")]
    filename: String,
    #[serde(deserialize_with = "pj::number")]
    height: f64,
    #[serde(deserialize_with = "pj::number")]
    width: f64,
    pose: Option<PoseJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct PointCloudJson {
    #[serde(deserialize_with = "pj::or_default")]
    filename: String,
    #[serde(alias = "pointFormat", deserialize_with = "pj::or_default")]
    point_format: Vec<serde_json::Value>,
    pose: Option<PoseJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct DatumValueJson {
    image: Option<ImageJson>,
    #[serde(alias = "pointCloud")]
    point_cloud: Option<PointCloudJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct DatumJson {
    #[serde(deserialize_with = "pj::or_default")]
    id: DatumIdJson,
    #[serde(deserialize_with = "pj::or_default")]
    key: String,
    #[serde(deserialize_with = "pj::or_default")]
    datum: DatumValueJson,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct SampleJson {
    #[serde(deserialize_with = "pj::or_default")]
    id: DatumIdJson,
    #[serde(alias = "datumKeys", deserialize_with = "pj::or_default")]
    datum_keys: Vec<String>,
    #[serde(alias = "calibrationKey", deserialize_with = "pj::or_default")]
    calibration_key: String,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct SceneJson {
    #[serde(deserialize_with = "pj::or_default")]
    name: String,
    #[serde(deserialize_with = "pj::or_default")]
    samples: Vec<SampleJson>,
    #[serde(deserialize_with = "pj::or_default")]
    data: Vec<DatumJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct IntrinsicsJson {
    #[serde(deserialize_with = "pj::number")]
    fx: f64,
    #[serde(deserialize_with = "pj::number")]
    fy: f64,
    #[serde(deserialize_with = "pj::number")]
    cx: f64,
    #[serde(deserialize_with = "pj::number")]
    cy: f64,
    #[serde(deserialize_with = "pj::number")]
    skew: f64,
    /// The distortion and camera-model fields of `CameraIntrinsics` (and anything else).
    #[serde(flatten)]
    rest: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
struct CalibrationJson {
    #[serde(deserialize_with = "pj::or_default")]
    names: Vec<String>,
    #[serde(deserialize_with = "pj::or_default")]
    intrinsics: Vec<IntrinsicsJson>,
    #[serde(deserialize_with = "pj::or_default")]
    extrinsics: Vec<PoseJson>,
}

/// `CameraIntrinsics` fields that describe a non-pinhole camera when not zero (`fov` is
/// informative only and not listed).
const NON_PINHOLE_FIELDS: [&str; 21] = [
    "k1",
    "k2",
    "k3",
    "k4",
    "k5",
    "k6",
    "p1",
    "p2",
    "s1",
    "s2",
    "s3",
    "s4",
    "taux",
    "tauy",
    "alpha",
    "beta",
    "w",
    "xi",
    "fisheye",
    "equirectangular",
    "distortion",
];

fn parse_err(path: &Path, line: usize, message: impl Into<String>) -> CbwError {
    CbwError::Parse {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// Reads and parses a proto3 JSON file; a syntax or type error names the file and line.
fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
    serde_json::from_slice(&text).map_err(|e| {
        parse_err(
            path,
            e.line(),
            format!("not a DGP {what} (proto3 JSON): {e}"),
        )
    })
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
            splits.insert(id, files.filenames.iter().map(|f| base.join(f)).collect());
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

/// One sensor of a calibration file.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorCalibration {
    /// The sensor's name (`CAMERA_01`, `LIDAR`).
    pub name: String,
    /// Pinhole intrinsics at the sensor's native image size; `None` for a sensor without a
    /// camera (`fx = fy = 0`, as DGP tells them apart).
    pub intrinsics: Option<Intrinsics>,
    /// The `skew` entry (ignored, as DGP ignores it).
    pub skew: f64,
    /// Non-zero distortion / camera-model entries (`k1 = 0.1`, ...).
    pub non_pinhole: Vec<(String, f64)>,
    /// The extrinsics: the sensor's frame into the vehicle's (`x_vehicle = R·x_sensor + t`).
    pub sensor_to_vehicle: Se3,
}

/// A calibration file (`calibration/<key>.json`, a DGP `SampleCalibration`).
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The file.
    pub path: PathBuf,
    /// Its sensors, in order.
    pub sensors: Vec<SensorCalibration>,
}

impl Calibration {
    /// Reads a calibration file. Errors name it: malformed JSON, lists of different lengths,
    /// a zero or non-finite rotation quaternion, non-finite numbers.
    pub fn read(path: &Path) -> Result<Self> {
        let json: CalibrationJson = read_json(path, "calibration (SampleCalibration)")?;
        let (n, ni, ne) = (
            json.names.len(),
            json.intrinsics.len(),
            json.extrinsics.len(),
        );
        if ni != n || ne != n {
            return Err(parse_err(
                path,
                0,
                format!(
                    "{n} names, {ni} intrinsics and {ne} extrinsics: the lists must be parallel"
                ),
            ));
        }
        let mut sensors = Vec::with_capacity(n);
        for ((name, k), e) in json
            .names
            .iter()
            .zip(&json.intrinsics)
            .zip(&json.extrinsics)
        {
            let sensor_to_vehicle = e.to_se3().ok_or_else(|| {
                parse_err(
                    path,
                    0,
                    format!(
                        "{name}: extrinsics rotation {{qw: {}, qx: {}, qy: {}, qz: {}}} / \
                         translation is not a valid rotation and finite translation",
                        e.rotation.qw, e.rotation.qx, e.rotation.qy, e.rotation.qz
                    ),
                )
            })?;
            let values = [k.fx, k.fy, k.cx, k.cy, k.skew];
            if !values.iter().all(|v| v.is_finite()) {
                return Err(parse_err(
                    path,
                    0,
                    format!("{name}: intrinsics {values:?} are not all finite numbers"),
                ));
            }
            let mut non_pinhole = Vec::new();
            for field in NON_PINHOLE_FIELDS {
                let Some(v) = k.rest.get(field) else { continue };
                let value = match v {
                    serde_json::Value::Number(x) => x.as_f64(),
                    serde_json::Value::String(s) => s.trim().parse::<f64>().ok(),
                    serde_json::Value::Null => Some(0.0),
                    _ => None,
                };
                match value {
                    Some(0.0) => {}
                    Some(x) => non_pinhole.push((field.to_string(), x)),
                    // An object (a nested `distortion`) or text: not zero, so not pinhole.
                    None => non_pinhole.push((field.to_string(), f64::NAN)),
                }
            }
            if k.skew != 0.0 && k.fx > 0.0 && k.fy > 0.0 {
                tracing::warn!(
                    "{}: {name} has skew {}, which is ignored (as DGP ignores it)",
                    path.display(),
                    k.skew
                );
            }
            sensors.push(SensorCalibration {
                name: name.clone(),
                // DGP: a camera only "if intrinsic.fx > 0 and intrinsic.fy > 0".
                intrinsics: (k.fx > 0.0 && k.fy > 0.0)
                    .then(|| Intrinsics::new(k.fx, k.fy, k.cx, k.cy)),
                skew: k.skew,
                non_pinhole,
                sensor_to_vehicle,
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            sensors,
        })
    }

    /// The sensor named `name` (ignoring case); an error naming the file and listing its
    /// sensors otherwise.
    pub fn sensor(&self, name: &str) -> Result<&SensorCalibration> {
        self.sensors
            .iter()
            .find(|s| s.name.eq_ignore_ascii_case(name))
            .ok_or_else(|| {
                parse_err(
                    &self.path,
                    0,
                    format!(
                        "no calibration for {name} (it has: {})",
                        self.sensors
                            .iter()
                            .map(|s| s.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })
    }

    /// The pinhole intrinsics and camera-to-vehicle extrinsics of camera `name`. Errors name
    /// the file: no such sensor, a sensor without intrinsics, a non-pinhole camera.
    pub fn camera(&self, name: &str) -> Result<(Intrinsics, Se3)> {
        let s = self.sensor(name)?;
        let k = s.intrinsics.ok_or_else(|| {
            parse_err(
                &self.path,
                0,
                format!("{name} has no camera intrinsics (fx and fy must be positive)"),
            )
        })?;
        if !s.non_pinhole.is_empty() {
            let fields: Vec<String> = s
                .non_pinhole
                .iter()
                .map(|(f, v)| format!("{f} = {v}"))
                .collect();
            return Err(parse_err(
                &self.path,
                0,
                format!(
                    "{name} is not a pinhole camera ({}): cbw's geometry needs undistorted \
                     pinhole images",
                    fields.join(", ")
                ),
            ));
        }
        Ok((k, s.sensor_to_vehicle))
    }
}

/// What a datum's file is.
#[derive(Debug, Clone, PartialEq)]
pub enum DatumFile {
    /// An image (`datum.image`), with the size the scene declares for it (when it does).
    Image {
        /// The image file.
        path: PathBuf,
        /// `(height, width)` from the datum, when both are given.
        declared_size: Option<(usize, usize)>,
    },
    /// A point cloud (`datum.point_cloud`).
    PointCloud {
        /// The `.npz` file.
        path: PathBuf,
    },
    /// Another kind of datum (radar, file datum): not read.
    Other,
}

/// One datum of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct Datum {
    /// Its key (what samples list in `datum_keys`).
    pub key: String,
    /// The sensor (`id.name`).
    pub sensor: String,
    /// Its timestamp as written (RFC 3339), for messages.
    pub timestamp: String,
    /// Its file.
    pub file: DatumFile,
    /// The sensor's pose in the scene's world frame at the datum's time (`pose_WS`), when the
    /// datum carries one.
    pub pose: Option<Se3>,
}

/// One sample of a scene as listed in its file.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The datum keys it lists.
    pub datum_keys: Vec<String>,
    /// Its calibration's key (`calibration/<key>.json`).
    pub calibration_key: String,
    /// Its timestamp as written.
    pub timestamp: String,
}

/// A scene file (`scene_<sha1>.json`, a DGP `Scene`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The scene file.
    pub path: PathBuf,
    /// Its folder (datum files and calibration are relative to it).
    pub dir: PathBuf,
    /// The scene's name.
    pub name: String,
    /// Its samples, in time order.
    pub samples: Vec<Sample>,
    /// Its datums.
    pub datums: Vec<Datum>,
    by_key: HashMap<String, usize>,
}

/// One sample of a scene as seen by one camera (and the lidar).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSample {
    /// Index of the sample in the scene.
    pub index: usize,
    /// The sample's timestamp as written.
    pub timestamp: String,
    /// The camera's image.
    pub image: PathBuf,
    /// The image size the scene declares, when it does.
    pub declared_size: Option<(usize, usize)>,
    /// The camera's pose in the scene's world frame (camera -> world), when given.
    pub camera_pose: Option<Se3>,
    /// The lidar's point cloud, when the sample has a lidar datum.
    pub point_cloud: Option<PathBuf>,
    /// The lidar's pose in the world frame (lidar -> world), when given.
    pub lidar_pose: Option<Se3>,
    /// The calibration file.
    pub calibration: PathBuf,
}

fn timestamp_text(v: &Option<serde_json::Value>) -> String {
    match v {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
        None => String::new(),
    }
}

fn is_xyz(format: &[serde_json::Value]) -> bool {
    let name = |v: &serde_json::Value| -> Option<String> {
        match v {
            serde_json::Value::String(s) => Some(s.to_ascii_uppercase()),
            serde_json::Value::Number(n) => match n.as_u64() {
                Some(0) => Some("X".into()),
                Some(1) => Some("Y".into()),
                Some(2) => Some("Z".into()),
                _ => Some(n.to_string()),
            },
            _ => None,
        }
    };
    format.len() >= 3
        && ["X", "Y", "Z"]
            .iter()
            .zip(format)
            .all(|(want, v)| name(v).as_deref() == Some(*want))
}

impl Scene {
    /// Reads a scene file. Errors name it: malformed JSON, a datum without a file name, an
    /// image size that is not a whole number, a point format that does not start with x y z.
    pub fn read(path: &Path) -> Result<Self> {
        let json: SceneJson = read_json(path, "scene (Scene)")?;
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        let mut datums = Vec::with_capacity(json.data.len());
        let mut by_key = HashMap::with_capacity(json.data.len());
        for (i, d) in json.data.iter().enumerate() {
            let err =
                |m: String| parse_err(path, 0, format!("datum {i} ({} {}): {m}", d.id.name, d.key));
            let (file, pose) = if let Some(img) = &d.datum.image {
                if img.filename.is_empty() {
                    return Err(err("an image without a filename".into()));
                }
                let whole = |v: f64| v >= 0.0 && v.fract() == 0.0 && v < 1e9;
                if !whole(img.height) || !whole(img.width) {
                    return Err(err(format!(
                        "image size {} x {} is not a pair of whole numbers",
                        img.height, img.width
                    )));
                }
                let declared = (img.height > 0.0 && img.width > 0.0)
                    .then_some((img.height as usize, img.width as usize));
                (
                    DatumFile::Image {
                        path: dir.join(&img.filename),
                        declared_size: declared,
                    },
                    PoseJson::ego_pose(&img.pose),
                )
            } else if let Some(pc) = &d.datum.point_cloud {
                if pc.filename.is_empty() {
                    return Err(err("a point cloud without a filename".into()));
                }
                if !pc.point_format.is_empty() && !is_xyz(&pc.point_format) {
                    return Err(err(format!(
                        "point_format {:?} does not start with X, Y, Z (the columns read as x y z)",
                        pc.point_format
                    )));
                }
                (
                    DatumFile::PointCloud {
                        path: dir.join(&pc.filename),
                    },
                    PoseJson::ego_pose(&pc.pose),
                )
            } else {
                (DatumFile::Other, None)
            };
            by_key.insert(d.key.clone(), datums.len());
            datums.push(Datum {
                key: d.key.clone(),
                sensor: d.id.name.clone(),
                timestamp: timestamp_text(&d.id.timestamp),
                file,
                pose,
            });
        }
        let samples = json
            .samples
            .into_iter()
            .map(|s| Sample {
                datum_keys: s.datum_keys,
                calibration_key: s.calibration_key,
                timestamp: timestamp_text(&s.id.timestamp),
            })
            .collect();
        Ok(Self {
            path: path.to_path_buf(),
            dir,
            name: json.name,
            samples,
            datums,
            by_key,
        })
    }

    /// The datum with `key`.
    pub fn datum(&self, key: &str) -> Option<&Datum> {
        self.by_key.get(key).map(|&i| &self.datums[i])
    }

    /// The calibration file of a key.
    pub fn calibration_path(&self, key: &str) -> PathBuf {
        self.dir.join("calibration").join(format!("{key}.json"))
    }

    /// Every sample as seen by `camera` (names match ignoring case), in order; `Err` says
    /// what is wrong with a sample (a datum key the scene does not hold, no image of
    /// `camera`, no calibration key), for the caller to attach to the scene file.
    pub fn camera_samples(
        &self,
        camera: &str,
        lidar: &str,
    ) -> Vec<std::result::Result<CameraSample, String>> {
        self.samples
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let at = if s.timestamp.is_empty() {
                    format!("sample {i}")
                } else {
                    format!("sample {i} ({})", s.timestamp)
                };
                let mut image = None;
                let mut cloud = None;
                for key in &s.datum_keys {
                    let d = self.datum(key).ok_or_else(|| {
                        format!("{at}: missing datum {key} (listed in datum_keys, not in data)")
                    })?;
                    match &d.file {
                        DatumFile::Image {
                            path,
                            declared_size,
                        } if d.sensor.eq_ignore_ascii_case(camera) => {
                            image = Some((path.clone(), *declared_size, d.pose));
                        }
                        DatumFile::PointCloud { path } if d.sensor.eq_ignore_ascii_case(lidar) => {
                            cloud = Some((path.clone(), d.pose));
                        }
                        _ => {}
                    }
                }
                let (image, declared_size, camera_pose) = image.ok_or_else(|| {
                    let mut sensors: Vec<&str> = s
                        .datum_keys
                        .iter()
                        .filter_map(|k| self.datum(k))
                        .map(|d| d.sensor.as_str())
                        .collect();
                    sensors.sort_unstable();
                    sensors.dedup();
                    format!(
                        "{at}: no {camera} image datum (the sample has: {})",
                        if sensors.is_empty() {
                            "no datums".to_string()
                        } else {
                            sensors.join(", ")
                        }
                    )
                })?;
                if s.calibration_key.is_empty() {
                    return Err(format!("{at}: no calibration_key"));
                }
                Ok(CameraSample {
                    index: i,
                    timestamp: s.timestamp.clone(),
                    image,
                    declared_size,
                    camera_pose,
                    point_cloud: cloud.as_ref().map(|c| c.0.clone()),
                    lidar_pose: cloud.and_then(|c| c.1),
                    calibration: self.calibration_path(&s.calibration_key),
                })
            })
            .collect()
    }

    /// [`Self::camera_samples`], stopping at the first problem (an error naming the scene).
    pub fn camera_samples_checked(&self, camera: &str, lidar: &str) -> Result<Vec<CameraSample>> {
        self.camera_samples(camera, lidar)
            .into_iter()
            .map(|r| r.map_err(|m| parse_err(&self.path, 0, m)))
            .collect()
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

/// Checks the shape of a point-cloud array: `N x C` with `C >= 3`.
fn check_cloud_shape(path: &Path, shape: &[usize]) -> Result<(usize, usize)> {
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

/// Reads calibration files once each.
#[derive(Debug, Default)]
pub struct CalibrationCache {
    files: HashMap<PathBuf, Calibration>,
}

impl CalibrationCache {
    /// The calibration at `path`, read on first use.
    pub fn get(&mut self, path: &Path) -> Result<&Calibration> {
        if !self.files.contains_key(path) {
            let c = Calibration::read(path)?;
            self.files.insert(path.to_path_buf(), c);
        }
        self.files
            .get(path)
            .ok_or_else(|| CbwError::Dataset(format!("{}: not cached", path.display())))
    }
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
