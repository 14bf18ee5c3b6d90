//! A sample's calibration: each sensor's pinhole intrinsics and its extrinsics, and a
//! cache of the calibration files a split reads.

use super::*;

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
