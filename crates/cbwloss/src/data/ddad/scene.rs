//! A scene file: its samples in time order, their datums (images, point clouds, poses) and
//! each camera sample with the files it names.

use super::*;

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

pub(super) fn timestamp_text(v: &Option<serde_json::Value>) -> String {
    match v {
        Some(serde_json::Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
        None => String::new(),
    }
}

pub(super) fn is_xyz(format: &[serde_json::Value]) -> bool {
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
                        path: crate::io::path_within(&dir, &img.filename).map_err(err)?,
                        declared_size: declared,
                    },
                    PoseJson::ego_pose(&img.pose).map_err(err)?,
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
                        path: crate::io::path_within(&dir, &pc.filename).map_err(err)?,
                    },
                    PoseJson::ego_pose(&pc.pose).map_err(err)?,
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
        let mut samples = self
            .samples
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
                let key = &s.calibration_key;
                let plain = key
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_'));
                if !plain {
                    return Err(format!(
                        "{at}: calibration_key `{}` is not a plain name (it names \
                         calibration/KEY.json inside the scene's folder)",
                        key.escape_debug()
                    ));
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
            .collect::<Vec<_>>();
        // A sample listed twice (its image again) would give every map twice.
        let mut first: HashMap<PathBuf, usize> = HashMap::new();
        for r in samples.iter_mut() {
            let Ok(s) = r else { continue };
            if let Some(&j) = first.get(&s.image) {
                *r = Err(format!(
                    "sample {} ({}): its {camera} image {} is sample {j}'s too (a sample listed \
                     twice)",
                    s.index,
                    s.timestamp,
                    s.image.display()
                ));
            } else {
                first.insert(s.image.clone(), s.index);
            }
        }
        samples
    }

    /// [`Self::camera_samples`], stopping at the first problem (an error naming the scene); a
    /// scene without samples is one, as `cbw data check` reports it.
    pub fn camera_samples_checked(&self, camera: &str, lidar: &str) -> Result<Vec<CameraSample>> {
        if self.samples.is_empty() {
            return Err(parse_err(&self.path, 0, "no samples"));
        }
        self.camera_samples(camera, lidar)
            .into_iter()
            .map(|r| r.map_err(|m| parse_err(&self.path, 0, m)))
            .collect()
    }
}
