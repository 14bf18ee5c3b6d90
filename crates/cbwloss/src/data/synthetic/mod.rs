//! The built-in synthetic driving world: a procedural scene ray-cast in Rust, with ground-truth
//! depth, poses and moving-object masks. No external assets.
//!
//! World frame = the first camera's axes (x right, y down, z forward). The road is the plane
//! `y = CAMERA_HEIGHT`; buildings and walls line it; vehicles are boxes that move between frames
//! (at the camera's own velocity, oncoming, crossing) or stand parked.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::geometry::{Intrinsics, Se3};

mod driving;
mod parts;
mod street;
mod texture;

pub use driving::{CLEARANCE, MAX_ACCELERATION, MAX_DECELERATION, TURN_SHARE};
pub use texture::Material;
use texture::{albedo, road, road_with_cross_street, shade, sky};

/// Anti-aliasing: rays per pixel along each axis (a box filter over the pixel's footprint).
pub const SUPERSAMPLING: usize = 3;

/// Share of the sequences with a vehicle ahead at the camera's own velocity.
pub const LEAD_VEHICLE_SHARE: f64 = 0.5;

/// Height of the camera above the road, metres (KITTI's is 1.65 m).
pub const CAMERA_HEIGHT: f64 = 1.65;
/// KITTI's normalised focal lengths (fx / W, fy / H), as monodepth2 uses them.
pub const KITTI_FX_NORM: f64 = 0.58;
/// See [`KITTI_FX_NORM`].
pub const KITTI_FY_NORM: f64 = 1.92;

/// KITTI-like intrinsics for an `(h, w)` image (principal point at the centre).
pub fn kitti_like_intrinsics(h: usize, w: usize) -> Intrinsics {
    Intrinsics::new(
        KITTI_FX_NORM * w as f64,
        KITTI_FY_NORM * h as f64,
        0.5 * (w as f64 - 1.0),
        0.5 * (h as f64 - 1.0),
    )
}

/// An axis-aligned box that may move with a constant velocity per frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneBox {
    /// Minimum corner at frame 0, world metres.
    pub min: [f64; 3],
    /// Maximum corner at frame 0.
    pub max: [f64; 3],
    /// Displacement per frame, metres (zero for static boxes).
    pub velocity: [f64; 3],
    /// Moves with the camera (keeps its position relative to the camera's path): the vehicle
    /// ahead driving at the camera's own velocity, which defeats photometric auto-masking.
    #[serde(default)]
    pub follows_camera: bool,
    /// Surface colouring.
    pub material: Material,
}

impl SceneBox {
    /// True when the box moves independently of the static world.
    pub fn is_moving(&self) -> bool {
        self.follows_camera || self.velocity.iter().any(|v| v.abs() > 1e-9)
    }

    /// The box's corners at `frame`; `camera_offset` is the camera's displacement since frame 0.
    fn at(&self, frame: usize, camera_offset: [f64; 3]) -> ([f64; 3], [f64; 3]) {
        let f = frame as f64;
        let off = if self.follows_camera {
            [camera_offset[0], 0.0, camera_offset[2]]
        } else {
            self.velocity.map(|v| v * f)
        };
        (
            [0, 1, 2].map(|i| self.min[i] + off[i]),
            [0, 1, 2].map(|i| self.max[i] + off[i]),
        )
    }
}

/// One sequence of the world: the static and moving boxes and the camera path.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Scene {
    /// Buildings, walls and vehicles.
    pub boxes: Vec<SceneBox>,
    /// Camera-to-world pose of every frame (`T_w_cam`, KITTI odometry convention).
    pub camera_to_world: Vec<Se3>,
    /// Texture seed of the road.
    pub road_seed: u32,
    /// World 2: the z of the centre line of a cross street along x that the main street ends
    /// at (a T-junction the camera turns into); `None`: one street along z.
    #[serde(default)]
    pub cross_street: Option<f64>,
    /// World 2: the sequence's sun; `None` (world 1): fixed shading per face direction.
    #[serde(default)]
    pub light: Option<Light>,
}

/// A sequence's lighting (world 2): Lambertian surfaces under a sun at infinity, which casts
/// shadows, and an ambient sky light. Static surfaces look the same from every view, as the
/// photometric loss assumes; shadows of moving vehicles move with them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Light {
    /// Unit vector towards the sun, world axes (y down: its y is negative).
    pub to_sun: [f64; 3],
    /// Strength of the sunlight on a surface facing the sun.
    pub sun: f64,
    /// Strength of the sky's light, everywhere, shadows included.
    pub ambient: f64,
    /// Per-channel gain: the light's colour cast times the exposure.
    pub tint: [f64; 3],
}

/// Which world a sequence comes from (`dataset.json`'s `config.world_version`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum WorldVersion {
    /// 1: the street of every number published up to issue 41: one straight street, a speed
    /// that swings ±15-40 % around its mean, buildings in a row on both sides.
    #[default]
    Street,
    /// 2: towards driving: stop-and-go speed (cruising, slow traffic, braking to a stop and
    /// waiting, accelerating again), a sideways swing in the lane, a turn into a cross street
    /// at a T-junction in 40 % of the sequences, a still camera when the car stands; streets of
    /// different widths with gaps, taller and more varied buildings, trees and poles at the
    /// kerb, pedestrians, textured vehicles, more oncoming and parked traffic, traffic on the
    /// cross street; a sun per sequence (or an overcast sky) that casts shadows.
    Driving,
}

impl WorldVersion {
    /// The version by its number in `dataset.json` and `--world-version`.
    pub fn from_number(n: u32) -> std::result::Result<Self, String> {
        match n {
            1 => Ok(Self::Street),
            2 => Ok(Self::Driving),
            _ => Err(format!(
                "world version {n}: expected 1 (the street of the published numbers) or 2 (the \
                 driving world)"
            )),
        }
    }

    /// Its number.
    pub fn number(self) -> u32 {
        match self {
            Self::Street => 1,
            Self::Driving => 2,
        }
    }
}

/// Parameters of one generated sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SceneParams {
    /// Number of frames.
    pub frames: usize,
    /// Random seed (the whole sequence is a pure function of it).
    pub seed: u64,
    /// Which world.
    #[serde(default)]
    pub world: WorldVersion,
}

impl Scene {
    /// Generates a sequence deterministically from its seed.
    pub fn generate(p: SceneParams) -> Scene {
        match p.world {
            WorldVersion::Street => street::generate(p),
            WorldVersion::Driving => driving::generate(p),
        }
    }

    /// Renders frame `frame` at `(h, w)` with intrinsics `k`: anti-aliased RGB (box-filtered
    /// supersampling, [`SUPERSAMPLING`]² rays), depth along the optical axis (0 where the ray sees sky), moving mask.
    pub fn render(&self, frame: usize, k: &Intrinsics, h: usize, w: usize) -> RenderedFrame {
        let pose = self.camera_to_world[frame];
        let start = self.camera_to_world[0].t;
        let camera_offset = [0, 1, 2].map(|i| pose.t[i] - start[i]);
        let boxes: Vec<_> = self
            .boxes
            .iter()
            .map(|b| {
                let (lo, hi) = b.at(frame, camera_offset);
                (lo, hi, b)
            })
            .collect();
        let rows: Vec<(Vec<u8>, Vec<f32>, Vec<u8>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut rgb = Vec::with_capacity(w * 3);
                let mut depth = Vec::with_capacity(w);
                let mut moving = Vec::with_capacity(w);
                for x in 0..w {
                    let mut acc = [0.0; 3];
                    let w_sample = 1.0 / (SUPERSAMPLING * SUPERSAMPLING) as f64;
                    for sy in 0..SUPERSAMPLING {
                        for sx in 0..SUPERSAMPLING {
                            let dx = (sx as f64 + 0.5) / SUPERSAMPLING as f64 - 0.5;
                            let dy = (sy as f64 + 0.5) / SUPERSAMPLING as f64 - 0.5;
                            let hit = self.trace(&pose, &boxes, k, x as f64 + dx, y as f64 + dy);
                            for (a, c) in acc.iter_mut().zip(hit.color) {
                                *a += c * w_sample;
                            }
                        }
                    }
                    let centre = self.trace(&pose, &boxes, k, x as f64, y as f64);
                    for c in acc {
                        rgb.push((c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
                    }
                    depth.push(centre.depth as f32);
                    moving.push(if centre.moving { 255 } else { 0 });
                }
                (rgb, depth, moving)
            })
            .collect();
        let mut out = RenderedFrame {
            height: h,
            width: w,
            rgb: Vec::with_capacity(h * w * 3),
            depth: Vec::with_capacity(h * w),
            moving: Vec::with_capacity(h * w),
        };
        for (r, d, m) in rows {
            out.rgb.extend(r);
            out.depth.extend(d);
            out.moving.extend(m);
        }
        out
    }

    fn trace(
        &self,
        pose: &Se3,
        boxes: &[([f64; 3], [f64; 3], &SceneBox)],
        k: &Intrinsics,
        px: f64,
        py: f64,
    ) -> Hit {
        // Ray in the camera frame with z = 1, so the hit distance t *is* the depth.
        let d_cam = [(px - k.cx) / k.fx, (py - k.cy) / k.fy, 1.0];
        let d = [0, 1, 2].map(|i| (0..3).map(|j| pose.r[i][j] * d_cam[j]).sum::<f64>());
        let o = pose.t;
        let mut best = Hit {
            depth: 0.0,
            color: sky(d),
            moving: false,
        };
        // The point hit and its outward normal, for the lighting of world 2.
        let mut surface = None;
        let mut t_best = f64::INFINITY;
        if d[1] > 1e-9 {
            let t = (CAMERA_HEIGHT - o[1]) / d[1];
            if t > 0.0 {
                t_best = t;
                let p = [o[0] + t * d[0], o[2] + t * d[2]];
                let color = match self.cross_street {
                    None => road(p[0], p[1], self.road_seed),
                    Some(zc) => road_with_cross_street(p[0], p[1], self.road_seed, zc),
                };
                best = Hit {
                    depth: t,
                    color,
                    moving: false,
                };
                surface = Some(([p[0], CAMERA_HEIGHT, p[1]], [0.0, -1.0, 0.0]));
            }
        }
        for (lo, hi, b) in boxes {
            if let Some((t, axis)) = ray_box(o, d, lo, hi) {
                if t < t_best && t > 0.05 {
                    t_best = t;
                    let p = [0, 1, 2].map(|i| o[i] + t * d[i]);
                    // Texture coordinates relative to the box, so moving boxes carry their texture.
                    let rel = [0, 1, 2].map(|i| p[i] - lo[i]);
                    let (u, v) = match axis {
                        0 => (rel[2], rel[1]),
                        1 => (rel[0], rel[2]),
                        _ => (rel[0], rel[1]),
                    };
                    let height = hi[1] - lo[1];
                    let color = if self.light.is_some() {
                        albedo(&b.material, u, v, height)
                    } else {
                        shade(&b.material, u, v, height, axis)
                    };
                    best = Hit {
                        depth: t,
                        color,
                        moving: b.is_moving(),
                    };
                    let mut n = [0.0; 3];
                    n[axis] = -d[axis].signum();
                    surface = Some((p, n));
                }
            }
        }
        if let Some(light) = &self.light {
            best.color = match surface {
                Some((p, n)) => light.illuminate(best.color, p, n, boxes),
                None => [0, 1, 2].map(|i| best.color[i] * light.tint[i]),
            };
        }
        best
    }
}

impl Light {
    /// The colour of a surface of colour `albedo` at `p` with outward normal `n`: ambient
    /// light everywhere, sunlight where the surface faces the sun and no box is in the way.
    fn illuminate(
        &self,
        albedo: [f64; 3],
        p: [f64; 3],
        n: [f64; 3],
        boxes: &[([f64; 3], [f64; 3], &SceneBox)],
    ) -> [f64; 3] {
        let facing: f64 = (0..3).map(|i| n[i] * self.to_sun[i]).sum();
        let direct = if facing > 0.0 {
            let from = [0, 1, 2].map(|i| p[i] + 1e-4 * n[i]);
            let shadowed = boxes
                .iter()
                .any(|(lo, hi, _)| ray_box(from, self.to_sun, lo, hi).is_some());
            if shadowed {
                0.0
            } else {
                self.sun * facing
            }
        } else {
            0.0
        };
        [0, 1, 2].map(|i| albedo[i] * (self.ambient + direct) * self.tint[i])
    }
}

struct Hit {
    depth: f64,
    color: [f64; 3],
    moving: bool,
}

/// Slab intersection; returns the entry distance and the axis of the face hit.
fn ray_box(o: [f64; 3], d: [f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> Option<(f64, usize)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut axis = 0;
    for i in 0..3 {
        if d[i].abs() < 1e-12 {
            if o[i] < lo[i] || o[i] > hi[i] {
                return None;
            }
            continue;
        }
        let (mut t0, mut t1) = ((lo[i] - o[i]) / d[i], (hi[i] - o[i]) / d[i]);
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        if t0 > t_near {
            t_near = t0;
            axis = i;
        }
        t_far = t_far.min(t1);
        if t_near > t_far {
            return None;
        }
    }
    (t_near > 0.0).then_some((t_near, axis))
}

/// A rendered frame (row-major).
#[derive(Debug, Clone)]
pub struct RenderedFrame {
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// RGB, 8-bit, `h·w·3`.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis in metres, `h·w`; 0 where the ray sees sky.
    pub depth: Vec<f32>,
    /// 255 where an independently moving object is seen, else 0; `h·w`.
    pub moving: Vec<u8>,
}

impl RenderedFrame {
    /// The image as planar f32 in [0, 1], `3·h·w` (the layout the networks read).
    pub fn planar_rgb(&self) -> Vec<f32> {
        (0..3)
            .flat_map(|c| {
                self.rgb
                    .iter()
                    .skip(c)
                    .step_by(3)
                    .map(|&v| v as f32 / 255.0)
            })
            .collect()
    }
}
