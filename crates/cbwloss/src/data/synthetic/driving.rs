//! World 2, the driving world: a driver's stop-and-go speed, a turn into a cross street at a
//! T-junction in [`TURN_SHARE`] of the sequences, streets of different widths with gaps,
//! trees and poles, textured traffic on both streets, pedestrians on the pavements, and a sun
//! of its own per sequence (direction, strength, colour, cast shadows).
//!
//! Every moving thing and every parked car is placed so that it never comes nearer than
//! [`CLEARANCE`] to the camera (candidates that would are drawn again, deterministically).

use std::f64::consts::{FRAC_PI_2, TAU};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::parts::{building_material, rand_color, vehicle};
use super::{Light, Material, Scene, SceneBox, SceneParams, CAMERA_HEIGHT, LEAD_VEHICLE_SHARE};
use crate::geometry::Se3;

/// The camera's lane: metres right of the street's centre line.
const LANE_X: f64 = 1.75;
/// Most a driver speeds up in one frame (metres per frame per frame: 4 m/s² at 10 Hz).
pub const MAX_ACCELERATION: f64 = 0.04;
/// Most a driver slows down in one frame (6 m/s² at 10 Hz).
pub const MAX_DECELERATION: f64 = 0.06;
/// The braking a driver plans with when slowing for a turn (3.5 m/s²).
const PLANNED_DECELERATION: f64 = 0.035;
/// The sideways acceleration a driver allows in a turn (3 m/s² at 10 Hz): the speed through
/// a turn of radius R is at most `sqrt(a·R)` (0.41-0.60 m per frame, 2.4-4.3° a frame).
const TURN_LATERAL_ACCELERATION: f64 = 0.03;
/// Share of the sequences that turn into a cross street (when they drive far enough).
pub const TURN_SHARE: f64 = 0.4;
/// Nearest any vehicle or pedestrian comes to the camera's centre, metres (a point 2 m away
/// is at a depth of at least 1.4 m within the KITTI-like field of view).
pub const CLEARANCE: f64 = 2.0;
/// Draws of a moving or parked object before it is left out.
const PLACEMENT_TRIES: usize = 20;

/// A turn into a cross street: straight on along z for `start` metres, then a quarter circle
/// of `radius` to the right (`dir` = 1) or the left (-1), then straight on along ±x.
#[derive(Debug, Clone, Copy)]
struct Turn {
    dir: f64,
    start: f64,
    radius: f64,
}

impl Turn {
    fn arc(&self) -> f64 {
        self.radius * FRAC_PI_2
    }

    /// The z of the cross street's centre line: the camera ends in its right-hand lane.
    fn cross_z(&self) -> f64 {
        self.start + self.radius + self.dir * LANE_X
    }
}

/// The route's centre line after `s` metres: the position `(x, z)` and the heading (yaw about
/// the y axis; 0 along +z, positive towards +x).
fn route(turn: Option<Turn>, s: f64) -> ([f64; 2], f64) {
    let Some(t) = turn else {
        return ([LANE_X, s], 0.0);
    };
    if s <= t.start {
        ([LANE_X, s], 0.0)
    } else if s <= t.start + t.arc() {
        let theta = (s - t.start) / t.radius;
        (
            [
                LANE_X + t.dir * t.radius * (1.0 - theta.cos()),
                t.start + t.radius * theta.sin(),
            ],
            t.dir * theta,
        )
    } else {
        let on = s - t.start - t.arc();
        (
            [LANE_X + t.dir * (t.radius + on), t.start + t.radius],
            t.dir * FRAC_PI_2,
        )
    }
}

/// The distance driven by every frame and the speed each frame was reached with.
struct Drive {
    /// Metres driven at each frame.
    s: Vec<f64>,
    /// The speed of the step into each frame (metres per frame; the first: the initial speed).
    v: Vec<f64>,
}

/// Follows the target speeds within a car's acceleration and braking, slowing to the turn's
/// speed in time for it.
fn drive(targets: &[f64], frames: usize, wobble: impl Fn(f64) -> f64, turn: Option<Turn>) -> Drive {
    let mut v = targets.first().copied().unwrap_or(0.0);
    let mut s = 0.0;
    let mut out = Drive {
        s: Vec::with_capacity(frames),
        v: Vec::with_capacity(frames),
    };
    for (f, &target) in targets.iter().enumerate().take(frames) {
        out.s.push(s);
        out.v.push(v);
        let mut target = target * wobble(f as f64);
        if let Some(t) = turn {
            let v_turn = (TURN_LATERAL_ACCELERATION * t.radius).sqrt();
            let braking = (v * v - v_turn * v_turn).max(0.0) / (2.0 * PLANNED_DECELERATION);
            if s < t.start + t.arc() && s + v + braking >= t.start {
                target = target.min(v_turn);
            }
        }
        v = (v + (target - v).clamp(-MAX_DECELERATION, MAX_ACCELERATION)).max(0.0);
        s += v;
    }
    out
}

/// World 2's camera path: a driver's speed, following a target that changes every 15-50
/// frames (a fifth of the segments a stop of 8-25 frames, never the first; a fifth slow
/// traffic; the rest cruising around the sequence's cruise speed, with a slow swing), within a
/// car's acceleration and braking; a sideways swing of 0.2-0.4 m in the lane with the
/// distance driven (a standing car does not turn), straightened out before a turn; the nose
/// dipping as the car brakes; shake only while it moves.
struct Path {
    poses: Vec<Se3>,
    turn: Option<Turn>,
    /// Where the street ahead ends up: the last position plus 90 m along the last heading.
    end: [f64; 2],
    cruise: f64,
    /// The highest speed as a multiple of `cruise`.
    peak: f64,
}

fn driving_path(rng: &mut ChaCha8Rng, frames: usize) -> Path {
    let cruise = rng.gen_range(0.6..1.4); // metres per frame: 6-14 m/s at 10 Hz
    let swing_wavelength = rng.gen_range(40.0..120.0); // metres
    let swing = rng.gen_range(0.2..0.4); // metres
    let phase = rng.gen_range(0.0..TAU);
    // Within a segment the driver does not hold the speed exactly: a slow swing of 4-12 %.
    let wobble_amp = rng.gen_range(0.04..0.12);
    let wobble_period = rng.gen_range(20.0..45.0); // frames
    let wobble = |t: f64| 1.0 + wobble_amp * (TAU * t / wobble_period + phase).sin();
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
    // Where the turn starts is drawn on the distance the driver would cover without it.
    let straight = drive(&targets, frames, wobble, None);
    let distance = straight.s.last().copied().unwrap_or(0.0);
    let turn_draw = rng.gen_range(0.0..1.0);
    let right = rng.gen_bool(0.5);
    let radius = if right {
        rng.gen_range(5.5..8.0)
    } else {
        rng.gen_range(9.0..12.0)
    };
    let start = rng.gen_range(0.15..0.55) * distance;
    let turn = (distance > 12.0 && turn_draw < TURN_SHARE).then_some(Turn {
        dir: if right { 1.0 } else { -1.0 },
        start,
        radius,
    });
    let Drive { s, v } = drive(&targets, frames, wobble, turn);
    // The sideways swing, faded out over the 15 m before a turn.
    let lateral = |s: f64| {
        let fade = turn.map_or(1.0, |t| ((t.start - 5.0 - s) / 10.0).clamp(0.0, 1.0));
        let fade = fade * fade * (3.0 - 2.0 * fade);
        swing * fade * (TAU * s / swing_wavelength + phase).sin()
    };
    let pose_at = |s: f64| {
        let ([x, z], heading) = route(turn, s);
        let off = lateral(s);
        // The heading follows the swing's slope.
        let slope = (lateral(s + 0.01) - lateral(s - 0.01)) / 0.02;
        let pos = [x + off * heading.cos(), 0.0, z - off * heading.sin()];
        (pos, heading + slope.atan())
    };
    let mut poses = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = f as f64;
        let (pos, yaw) = pose_at(s[f]);
        let shake = (v[f] / cruise).min(1.0);
        // The nose dips as the car brakes (and lifts as it speeds up): 0.5 rad per m/frame².
        let dip = if f > 0 && v[f] > 0.0 {
            0.5 * (v[f] - v[f - 1])
        } else {
            0.0
        };
        let pitch = 0.01 * shake * (0.37 * t + phase).sin() + dip;
        let roll = 0.008 * shake * (0.23 * t + 2.0 * phase).sin();
        let r = Se3::from_vec([0.0, 0.0, 0.0, 0.0, yaw, 0.0])
            .compose(&Se3::from_vec([0.0, 0.0, 0.0, pitch, 0.0, roll]))
            .r;
        poses.push(Se3 { r, t: pos });
    }
    let last = s.last().copied().unwrap_or(0.0);
    let ([x, z], heading) = route(turn, last);
    let top = v.iter().copied().fold(0.0, f64::max);
    Path {
        poses,
        turn,
        end: [x + 90.0 * heading.sin(), z + 90.0 * heading.cos()],
        cruise,
        peak: (top / cruise).max(1.0),
    }
}

/// Which street a row of buildings lines.
#[derive(Clone, Copy)]
enum Street {
    /// The street the camera starts on (along z, centre line x = 0).
    Main,
    /// The cross street of a turn (along x, centre line at this z).
    Cross(f64),
}

/// A row of buildings along `street` from `from` to `to` metres along it, on `side` (+1: +x of
/// the main street, +z of the cross street), at least `setback` metres from the centre line:
/// 6-20 m long, 3-22 m high, with a gap (a side street, an open lot) of 12-30 m now and then.
fn building_row(
    rng: &mut ChaCha8Rng,
    boxes: &mut Vec<SceneBox>,
    street: Street,
    side: f64,
    (from, to): (f64, f64),
    setback: f64,
) {
    let mut a = from;
    while a < to {
        let len = rng.gen_range(6.0..20.0f64).min(to - a);
        let set = setback + rng.gen_range(0.0..1.5);
        let height = rng.gen_range(3.0..22.0);
        let depth = rng.gen_range(4.0..8.0);
        let material = building_material(rng);
        if len > 2.0 {
            let (c0, c1) = if side > 0.0 {
                (set, set + depth)
            } else {
                (-set - depth, -set)
            };
            let top = CAMERA_HEIGHT - height;
            let (min, max) = match street {
                Street::Main => ([c0, top, a], [c1, CAMERA_HEIGHT, a + len]),
                Street::Cross(zc) => ([a, top, zc + c0], [a + len, CAMERA_HEIGHT, zc + c1]),
            };
            boxes.push(SceneBox::fixed(min, max, material));
        }
        a += len + rng.gen_range(0.0..4.0);
        if rng.gen_bool(0.12) {
            a += rng.gen_range(12.0..30.0);
        }
    }
}

/// A tree (trunk and crown, 60 %) or a pole standing at `(x, z)`.
fn tree_or_pole(rng: &mut ChaCha8Rng, boxes: &mut Vec<SceneBox>, x: f64, z: f64) {
    if rng.gen_bool(0.6) {
        let trunk = rng.gen_range(2.5..3.5);
        let crown = rng.gen_range(0.9..1.6);
        boxes.push(SceneBox::fixed(
            [x - 0.15, CAMERA_HEIGHT - trunk, z - 0.15],
            [x + 0.15, CAMERA_HEIGHT, z + 0.15],
            Material::Plain {
                color: [0.3, 0.22, 0.14],
            },
        ));
        boxes.push(SceneBox::fixed(
            [x - crown, CAMERA_HEIGHT - trunk - 2.0 * crown, z - crown],
            [x + crown, CAMERA_HEIGHT - trunk + 0.2, z + crown],
            Material::Foliage {
                base: [
                    rng.gen_range(0.12..0.25),
                    rng.gen_range(0.3..0.5),
                    rng.gen_range(0.08..0.18),
                ],
                seed: rng.gen(),
            },
        ));
    } else {
        let g = rng.gen_range(0.35..0.6);
        boxes.push(SceneBox::fixed(
            [x - 0.1, CAMERA_HEIGHT - 6.0, z - 0.1],
            [x + 0.1, CAMERA_HEIGHT, z + 0.1],
            Material::Plain { color: [g, g, g] },
        ));
    }
}

/// A pedestrian (0.5 x 1.6-1.85 x 0.4 m) at `(x, z)`, walking by `velocity` per frame.
fn pedestrian(rng: &mut ChaCha8Rng, (x, z): (f64, f64), velocity: [f64; 3]) -> SceneBox {
    let h = rng.gen_range(1.6..1.85);
    SceneBox {
        min: [x - 0.25, CAMERA_HEIGHT - h, z - 0.2],
        max: [x + 0.25, CAMERA_HEIGHT, z + 0.2],
        velocity,
        follows_camera: false,
        material: Material::Person {
            top: rand_color(rng, 0.1, 0.9),
            legs: rand_color(rng, 0.05, 0.5),
        },
    }
}

/// The nearest the box comes to the camera's centre over the sequence, metres.
fn nearest_approach(b: &SceneBox, poses: &[Se3]) -> f64 {
    let start = poses.first().map_or([0.0; 3], |p| p.t);
    poses
        .iter()
        .enumerate()
        .map(|(f, pose)| {
            let offset = [0, 1, 2].map(|i| pose.t[i] - start[i]);
            let (lo, hi) = b.at(f, offset);
            let d2: f64 = (0..3)
                .map(|i| (lo[i] - pose.t[i]).max(pose.t[i] - hi[i]).max(0.0).powi(2))
                .sum();
            d2.sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

/// Draws with `draw` until a box keeps [`CLEARANCE`] from the camera, at most
/// [`PLACEMENT_TRIES`] times; pushes it (or nothing).
fn place(
    rng: &mut ChaCha8Rng,
    boxes: &mut Vec<SceneBox>,
    poses: &[Se3],
    mut draw: impl FnMut(&mut ChaCha8Rng) -> SceneBox,
) {
    for _ in 0..PLACEMENT_TRIES {
        let b = draw(rng);
        if nearest_approach(&b, poses) >= CLEARANCE {
            boxes.push(b);
            return;
        }
    }
}

/// The sun of a sequence: a quarter of the skies overcast (soft light, faint shadows), the
/// rest sunny (14-60° above the horizon, any direction), with a warm or cool cast and an
/// exposure of ±10 %.
fn draw_light(rng: &mut ChaCha8Rng) -> Light {
    let overcast = rng.gen_bool(0.25);
    let elevation = rng.gen_range(0.25..1.05f64);
    let azimuth = rng.gen_range(0.0..TAU);
    let (sun, ambient) = if overcast {
        (rng.gen_range(0.05..0.15), rng.gen_range(0.75..0.9))
    } else {
        (rng.gen_range(0.55..0.8), rng.gen_range(0.35..0.5))
    };
    let warm = rng.gen_range(-0.06..0.06);
    let exposure = rng.gen_range(0.9..1.1);
    Light {
        to_sun: [
            elevation.cos() * azimuth.sin(),
            -elevation.sin(),
            elevation.cos() * azimuth.cos(),
        ],
        sun,
        ambient,
        tint: [exposure * (1.0 + warm), exposure, exposure * (1.0 - warm)],
    }
}

/// Generates a world-2 sequence from its seed.
pub(super) fn generate(p: SceneParams) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let path = driving_path(&mut rng, p.frames);
    let poses = path.poses;
    let turn = path.turn;
    let mut boxes = Vec::new();
    // Each side of a street has its own width.
    let set_left = rng.gen_range(5.5..11.0);
    let set_right = rng.gen_range(5.5..11.0);
    let (set_near, set_far) = (rng.gen_range(5.5..9.0), rng.gen_range(5.5..9.0));
    let cross_z = turn.map(|t| t.cross_z());
    // The main street runs to the cross street, or 90 m beyond the last frame.
    let main_end = cross_z.map_or(path.end[1], |zc| zc - set_near);
    building_row(
        &mut rng,
        &mut boxes,
        Street::Main,
        -1.0,
        (-15.0, main_end),
        set_left,
    );
    building_row(
        &mut rng,
        &mut boxes,
        Street::Main,
        1.0,
        (-15.0, main_end),
        set_right,
    );
    if let (Some(t), Some(zc)) = (turn, cross_z) {
        // The cross street: its far side across the whole junction, its near side on both
        // sides of the main street.
        // At least 60 m of the cross street, also when the sequence ends before the turn.
        let x_end = LANE_X + t.dir * (path.end[0] - LANE_X).abs().max(60.0);
        let (far, near_turn, near_other) = if t.dir > 0.0 {
            (
                (-40.0, x_end),
                (set_right, x_end),
                (-set_left - 40.0, -set_left),
            )
        } else {
            (
                (x_end, 40.0),
                (x_end, -set_left),
                (set_right, set_right + 40.0),
            )
        };
        let cross = Street::Cross(zc);
        building_row(&mut rng, &mut boxes, cross, 1.0, far, set_far);
        building_row(&mut rng, &mut boxes, cross, -1.0, near_turn, set_near);
        building_row(&mut rng, &mut boxes, cross, -1.0, near_other, set_near);
    }
    // Trees and poles at the kerbs, clear of the junction.
    for side in [-1.0f64, 1.0] {
        let mut z = rng.gen_range(0.0..10.0);
        while z < main_end - 3.0 {
            let x = side * rng.gen_range(5.6..5.9);
            tree_or_pole(&mut rng, &mut boxes, x, z);
            z += rng.gen_range(12.0..35.0);
        }
    }
    if let (Some(t), Some(zc)) = (turn, cross_z) {
        for side in [-1.0f64, 1.0] {
            let mut a = rng.gen_range(9.0..15.0);
            while a < (path.end[0] - LANE_X).abs().max(60.0) {
                let z = zc + side * rng.gen_range(5.6..5.9);
                tree_or_pole(&mut rng, &mut boxes, LANE_X + t.dir * a, z);
                a += rng.gen_range(12.0..35.0);
            }
        }
    }

    // Traffic. The vehicle ahead at the camera's own velocity (the case that defeats
    // monodepth2's auto-mask) only on straight routes: it cannot follow a turn.
    let ahead = rng.gen_range(9.0..16.0);
    let mut lead = vehicle(&mut rng, (LANE_X, ahead), false, [0.0; 3], true);
    lead.follows_camera = true;
    if rng.gen_bool(LEAD_VEHICLE_SHARE) && turn.is_none() {
        boxes.push(lead);
    }
    // Oncoming traffic in the main street's other lane.
    for _ in 0..rng.gen_range(1..=4) {
        place(&mut rng, &mut boxes, &poses, |rng| {
            let z = rng.gen_range(20.0..(main_end - 6.0).max(25.0));
            let v = rng.gen_range(0.5..1.2);
            vehicle(rng, (-LANE_X, z), false, [0.0, 0.0, -v], true)
        });
    }
    match (turn, cross_z) {
        // Traffic both ways on the cross street (right-hand traffic: +x in the lane at -z).
        (Some(t), Some(zc)) => {
            let reach = (path.end[0] - LANE_X).abs().max(60.0);
            for _ in 0..rng.gen_range(1..=3) {
                place(&mut rng, &mut boxes, &poses, |rng| {
                    let heading = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
                    let x = LANE_X + t.dir * rng.gen_range(-20.0..reach - 20.0);
                    let v = rng.gen_range(0.4..1.2) * heading;
                    vehicle(rng, (x, zc - heading * LANE_X), true, [v, 0.0, 0.0], true)
                });
            }
        }
        // A vehicle crossing ahead: its centre passes the camera's lane at frame `fc`, far
        // enough ahead to have left the lane before the camera arrives.
        _ => place(&mut rng, &mut boxes, &poses, |rng| {
            let fc = rng.gen_range(0..p.frames.max(1));
            let ratio = rng.gen_range(0.3..0.7);
            let vx = ratio * path.cruise * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let zc = poses[fc].t[2] + 4.5 / ratio * path.peak + rng.gen_range(3.0..10.0);
            let x_start = poses[fc].t[0] - vx * fc as f64;
            vehicle(rng, (x_start, zc), true, [vx, 0.0, 0.0], true)
        }),
    }
    // Parked vehicles at the kerbs of the main street, clear of the junction.
    for _ in 0..rng.gen_range(2..=6) {
        place(&mut rng, &mut boxes, &poses, |rng| {
            let z = rng.gen_range(5.0..(main_end - 8.0).max(10.0));
            let x = if rng.gen_bool(0.5) { 4.6 } else { -4.6 };
            vehicle(rng, (x, z), false, [0.0; 3], true)
        });
    }
    // Pedestrians walking along the pavements (where they are wider than 1.3 m).
    for _ in 0..rng.gen_range(0..=4) {
        let side = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let setback = if side > 0.0 { set_right } else { set_left };
        if setback < 6.8 {
            continue;
        }
        place(&mut rng, &mut boxes, &poses, |rng| {
            let x = side * rng.gen_range(6.2..(setback - 0.4).min(7.5));
            let z = rng.gen_range(0.0..(main_end - 5.0).max(5.0));
            let v = rng.gen_range(0.08..0.16) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            pedestrian(rng, (x, z), [0.0, 0.0, v])
        });
    }
    Scene {
        boxes,
        camera_to_world: poses,
        road_seed: rng.gen(),
        cross_street: cross_z,
        light: Some(draw_light(&mut rng)),
    }
}
