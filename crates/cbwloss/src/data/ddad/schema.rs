//! DGP's proto3 JSON, as serde types: the index, scenes, samples, datums, poses and
//! calibrations (the `.proto` field names, read as the module above describes), and the readers
//! that name the file in their errors.

use super::*;

/// proto3 JSON readers: numbers as JSON numbers or strings, `null` as the default.
pub(super) mod pj {
    use serde::{de::Error, Deserialize, Deserializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    pub(super) enum NumberOrText {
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
pub(super) struct Vector3Json {
    #[serde(deserialize_with = "pj::number")]
    pub(super) x: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) y: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) z: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct QuaternionJson {
    #[serde(deserialize_with = "pj::number")]
    pub(super) qx: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) qy: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) qz: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) qw: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct PoseJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) translation: Vector3Json,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) rotation: QuaternionJson,
}

impl PoseJson {
    /// The transform; `None` for a zero (or non-finite) quaternion.
    pub(super) fn to_se3(&self) -> Option<Se3> {
        let q = &self.rotation;
        let t = &self.translation;
        Se3::from_quaternion([q.qw, q.qx, q.qy, q.qz], [t.x, t.y, t.z])
    }

    /// A datum's ego-pose: `None` when absent or empty (proto3 JSON writes a default `Pose`
    /// as `{}`, all zeros, and DGP reads it as "none given"). A pose with a translation but
    /// a zero or non-finite rotation quaternion is an error: it is no pose, and reading it as
    /// none would move the ground truth silently. A zero translation with a valid rotation is
    /// a pose (proto3 leaves zero fields out, so `translation: {}` is (0, 0, 0)).
    pub(super) fn ego_pose(pose: &Option<PoseJson>) -> std::result::Result<Option<Se3>, String> {
        let Some(p) = pose else {
            return Ok(None);
        };
        let (q, t) = (&p.rotation, &p.translation);
        let zero_rotation = [q.qw, q.qx, q.qy, q.qz].iter().all(|v| *v == 0.0);
        if zero_rotation && [t.x, t.y, t.z].iter().all(|v| *v == 0.0) {
            return Ok(None);
        }
        p.to_se3().map(Some).ok_or_else(|| {
            format!(
                "pose rotation {{qw: {}, qx: {}, qy: {}, qz: {}}} is not a rotation (a zero or \
                 non-finite quaternion), with translation ({}, {}, {})",
                q.qw, q.qx, q.qy, q.qz, t.x, t.y, t.z
            )
        })
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct SceneFilesJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) filenames: Vec<String>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct SceneDatasetJson {
    #[serde(alias = "sceneSplits", deserialize_with = "pj::or_default")]
    pub(super) scene_splits: BTreeMap<String, SceneFilesJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct DatumIdJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) name: String,
    /// A `google.protobuf.Timestamp`: an RFC 3339 string in proto3 JSON.
    pub(super) timestamp: Option<serde_json::Value>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct ImageJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) filename: String,
    #[serde(deserialize_with = "pj::number")]
    pub(super) height: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) width: f64,
    pub(super) pose: Option<PoseJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct PointCloudJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) filename: String,
    #[serde(alias = "pointFormat", deserialize_with = "pj::or_default")]
    pub(super) point_format: Vec<serde_json::Value>,
    pub(super) pose: Option<PoseJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct DatumValueJson {
    pub(super) image: Option<ImageJson>,
    #[serde(alias = "pointCloud")]
    pub(super) point_cloud: Option<PointCloudJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct DatumJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) id: DatumIdJson,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) key: String,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) datum: DatumValueJson,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct SampleJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) id: DatumIdJson,
    #[serde(alias = "datumKeys", deserialize_with = "pj::or_default")]
    pub(super) datum_keys: Vec<String>,
    #[serde(alias = "calibrationKey", deserialize_with = "pj::or_default")]
    pub(super) calibration_key: String,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct SceneJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) name: String,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) samples: Vec<SampleJson>,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) data: Vec<DatumJson>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct IntrinsicsJson {
    #[serde(deserialize_with = "pj::number")]
    pub(super) fx: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) fy: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) cx: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) cy: f64,
    #[serde(deserialize_with = "pj::number")]
    pub(super) skew: f64,
    /// The distortion and camera-model fields of `CameraIntrinsics` (and anything else).
    #[serde(flatten)]
    pub(super) rest: BTreeMap<String, serde_json::Value>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default)]
pub(super) struct CalibrationJson {
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) names: Vec<String>,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) intrinsics: Vec<IntrinsicsJson>,
    #[serde(deserialize_with = "pj::or_default")]
    pub(super) extrinsics: Vec<PoseJson>,
}

/// `CameraIntrinsics` fields that describe a non-pinhole camera when not zero (`fov` is
/// informative only and not listed).
pub(super) const NON_PINHOLE_FIELDS: [&str; 21] = [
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

pub(super) fn parse_err(path: &Path, line: usize, message: impl Into<String>) -> CbwError {
    CbwError::Parse {
        path: path.to_path_buf(),
        line,
        message: message.into(),
    }
}

/// Reads and parses a proto3 JSON file; a syntax or type error names the file and line.
pub(super) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
    serde_json::from_slice(&text).map_err(|e| {
        parse_err(
            path,
            e.line(),
            format!("not a DGP {what} (proto3 JSON): {e}"),
        )
    })
}
