//! The camera's path through a sequence: world 1's street and world 2's driver.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::geometry::Se3;

/// The camera path of a sequence and the numbers the traffic is placed by.
pub(super) struct CameraPath {
    /// `T_w_cam` of every frame.
    pub(super) poses: Vec<Se3>,
    /// Where the camera would be one frame after the last (the street runs 90 m beyond).
    pub(super) end: [f64; 3],
    /// The speed the traffic is scaled by (metres per frame).
    pub(super) mean_speed: f64,
    /// The largest speed as a multiple of `mean_speed`.
    pub(super) peak: f64,
}

/// World 1's camera path: forward with gentle turns in time, a speed swinging around its
/// mean, small pitch and roll. The draws and their order are those of the published world.
pub(super) fn street_path(rng: &mut ChaCha8Rng, frames: usize, lane_x: f64) -> CameraPath {
    let speed = rng.gen_range(0.5..1.0); // mean metres per frame (KITTI: ~1 m at 10 Hz)
                                         // The speed varies (accelerating, braking), so that no constant motion fits a snippet.
    let speed_amp = rng.gen_range(0.15..0.4);
    let speed_period = rng.gen_range(20.0..45.0);
    let yaw_amp = rng.gen_range(0.02..0.1);
    let yaw_period = rng.gen_range(30.0..90.0);
    let phase = rng.gen_range(0.0..std::f64::consts::TAU);
    let speed_phase = rng.gen_range(0.0..std::f64::consts::TAU);
    let mut pos = [lane_x, 0.0, 0.0];
    let mut poses = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = f as f64;
        let v = speed
            * (1.0 + speed_amp * (std::f64::consts::TAU * t / speed_period + speed_phase).sin());
        let yaw = yaw_amp * (std::f64::consts::TAU * t / yaw_period + phase).sin();
        let pitch = 0.01 * (0.37 * t + phase).sin();
        let roll = 0.008 * (0.23 * t + 2.0 * phase).sin();
        let r = Se3::from_vec([0.0, 0.0, 0.0, pitch, yaw, roll]).r;
        poses.push(Se3 { r, t: pos });
        pos[0] += v * yaw.sin();
        pos[2] += v * yaw.cos();
    }
    CameraPath {
        poses,
        end: pos,
        mean_speed: speed,
        peak: 1.0 + speed_amp,
    }
}

/// Most a driver speeds up in one frame (metres per frame per frame: 4 m/s² at 10 Hz).
const MAX_ACCELERATION: f64 = 0.04;
/// Most a driver slows down in one frame (6 m/s² at 10 Hz).
const MAX_DECELERATION: f64 = 0.06;

/// World 2's camera path: a driver's speed, following a target that changes every 15-50
/// frames (a fifth of the segments a stop of 8-25 frames, never the first; a fifth slow
/// traffic; the rest cruising around the sequence's cruise speed, with a slow swing) within a
/// car's acceleration and braking; the heading changes with
/// the distance driven (a standing car does not turn) and the camera shakes only as it moves.
pub(super) fn driving_path(rng: &mut ChaCha8Rng, frames: usize, lane_x: f64) -> CameraPath {
    let cruise = rng.gen_range(0.6..1.4); // metres per frame: 6-14 m/s at 10 Hz
    let yaw_wavelength = rng.gen_range(40.0..120.0); // metres
                                                     // The heading swings so that the camera drifts at most about 0.8 m sideways in its lane
                                                     // (a drift of A·L/π for a swing of A radians over L metres).
    let yaw_amp = rng.gen_range(0.2..0.4) * std::f64::consts::TAU / yaw_wavelength;
    let phase = rng.gen_range(0.0..std::f64::consts::TAU);
    // Within a segment the driver does not hold the speed exactly: a slow swing of 4-12 %.
    let wobble = rng.gen_range(0.04..0.12);
    let wobble_period = rng.gen_range(20.0..45.0); // frames
    let mut targets = Vec::with_capacity(frames + 50);
    while targets.len() < frames {
        // The sequence starts on the move; a stop (braking, waiting) is 8-25 frames.
        let kind = if targets.is_empty() {
            rng.gen_range(0.2..1.0)
        } else {
            rng.gen_range(0.0..1.0)
        };
        let (target, len) = if kind < 0.2 {
            (0.0, rng.gen_range(8..25))
        } else if kind < 0.4 {
            (cruise * rng.gen_range(0.2..0.5), rng.gen_range(15..50))
        } else {
            (cruise * rng.gen_range(0.8..1.25), rng.gen_range(15..50))
        };
        targets.extend(std::iter::repeat_n(target, len));
    }
    let mut v: f64 = targets.first().copied().unwrap_or(cruise);
    let (mut pos, mut driven, mut top) = ([lane_x, 0.0, 0.0], 0.0, 0.0f64);
    let mut poses = Vec::with_capacity(frames);
    for (f, &target) in targets.iter().enumerate().take(frames) {
        let t = f as f64;
        let yaw = yaw_amp * (std::f64::consts::TAU * driven / yaw_wavelength + phase).sin();
        let shake = (v / cruise).min(1.0);
        let pitch = 0.01 * shake * (0.37 * t + phase).sin();
        let roll = 0.008 * shake * (0.23 * t + 2.0 * phase).sin();
        let r = Se3::from_vec([0.0, 0.0, 0.0, pitch, yaw, roll]).r;
        poses.push(Se3 { r, t: pos });
        let target =
            target * (1.0 + wobble * (std::f64::consts::TAU * t / wobble_period + phase).sin());
        v = (v + (target - v).clamp(-MAX_DECELERATION, MAX_ACCELERATION)).max(0.0);
        top = top.max(v);
        driven += v;
        pos[0] += v * yaw.sin();
        pos[2] += v * yaw.cos();
    }
    CameraPath {
        poses,
        end: pos,
        mean_speed: cruise,
        peak: (top / cruise).max(1.0),
    }
}
