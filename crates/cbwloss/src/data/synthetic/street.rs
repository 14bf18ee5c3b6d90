//! World 1, the street of every number published up to issue 41: one straight street lined
//! with buildings, a speed swinging around its mean, a vehicle ahead at the camera's own
//! velocity in half the sequences, two oncoming, one crossing and three parked vehicles.
//! Nothing here may change: the published numbers are reproduced from it, draw for draw.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::parts::{building_material, vehicle};
use super::{Scene, SceneBox, SceneParams, CAMERA_HEIGHT, LEAD_VEHICLE_SHARE};
use crate::geometry::Se3;

/// Generates a world-1 sequence from its seed.
pub(super) fn generate(p: SceneParams) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let lane_x = 1.75;
    let path = street_path(&mut rng, p.frames, lane_x);
    let poses = path.poses;
    let z_end = path.end[2] + 90.0;
    let mean_speed = path.mean_speed;

    let mut boxes = Vec::new();
    // Buildings and walls on both sides.
    for side in [-1.0f64, 1.0] {
        let mut z = -15.0;
        while z < z_end {
            let len = rng.gen_range(6.0..20.0);
            let setback = rng.gen_range(6.5..10.0);
            let height = rng.gen_range(3.0..14.0);
            let depth = rng.gen_range(4.0..8.0);
            let material = building_material(&mut rng);
            let (x0, x1) = if side > 0.0 {
                (setback, setback + depth)
            } else {
                (-setback - depth, -setback)
            };
            boxes.push(SceneBox::fixed(
                [x0, CAMERA_HEIGHT - height, z],
                [x1, CAMERA_HEIGHT, z + len],
                material,
            ));
            z += len + rng.gen_range(0.0..4.0);
        }
    }
    // In about half of the sequences, a vehicle ahead at the camera's own velocity (the case
    // that defeats monodepth2's auto-mask).
    let ahead = rng.gen_range(9.0..16.0);
    let mut lead = vehicle(&mut rng, (lane_x, ahead), false, [0.0; 3], false);
    lead.follows_camera = true;
    if rng.gen_bool(LEAD_VEHICLE_SHARE) {
        boxes.push(lead);
    }
    // Oncoming traffic in the other lane.
    for _ in 0..2 {
        let z = rng.gen_range(20.0..(z_end - 30.0).max(25.0));
        let v = rng.gen_range(0.5..1.2);
        boxes.push(vehicle(
            &mut rng,
            (-lane_x, z),
            false,
            [0.0, 0.0, -v],
            false,
        ));
    }
    // A crossing vehicle: its centre passes the camera's lane at frame `fc`, far enough ahead
    // that it has left the lane (4.5 m sideways) before the camera arrives, so the two never
    // meet (a vehicle driving through the camera filled whole frames with a wall at 1 m).
    let fc = rng.gen_range(0..p.frames.max(1));
    let ratio = rng.gen_range(0.3..0.7);
    let vx = ratio * mean_speed * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
    let zc = poses[fc].t[2] + 4.5 / ratio * path.peak + rng.gen_range(3.0..10.0);
    let x_start = poses[fc].t[0] - vx * fc as f64;
    boxes.push(vehicle(
        &mut rng,
        (x_start, zc),
        true,
        [vx, 0.0, 0.0],
        false,
    ));
    // Parked (static) vehicles at the kerb.
    for _ in 0..3 {
        let z = rng.gen_range(5.0..(z_end - 20.0).max(10.0));
        let x = if rng.gen_bool(0.5) { 4.6 } else { -4.6 };
        boxes.push(vehicle(&mut rng, (x, z), false, [0.0; 3], false));
    }
    Scene {
        boxes,
        camera_to_world: poses,
        road_seed: rng.gen(),
        cross_street: None,
        light: None,
    }
}

/// The camera path of a sequence and the numbers the traffic is placed by.
struct CameraPath {
    /// `T_w_cam` of every frame.
    poses: Vec<Se3>,
    /// Where the camera would be one frame after the last (the street runs 90 m beyond).
    end: [f64; 3],
    /// The speed the traffic is scaled by (metres per frame).
    mean_speed: f64,
    /// The largest speed as a multiple of `mean_speed`.
    peak: f64,
}

/// World 1's camera path: forward with gentle turns in time, a speed swinging around its
/// mean, small pitch and roll. The draws and their order are those of the published world.
fn street_path(rng: &mut ChaCha8Rng, frames: usize, lane_x: f64) -> CameraPath {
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
