//! The pieces both worlds build their streets from: building materials, vehicles and fixed
//! boxes. The order of the random draws in each is part of world 1's definition.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Material, SceneBox, CAMERA_HEIGHT};

/// A random colour, each channel in `lo..hi`.
pub(super) fn rand_color(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> [f64; 3] {
    [0, 1, 2].map(|_| rng.gen_range(lo..hi))
}

/// A building's surface: a facade with windows (60 %), a plain light wall (20 %) or brick.
pub(super) fn building_material(rng: &mut ChaCha8Rng) -> Material {
    let kind = rng.gen_range(0.0..1.0);
    if kind < 0.6 {
        Material::Facade {
            base: rand_color(rng, 0.3, 0.8),
            window: rand_color(rng, 0.05, 0.3),
            seed: rng.gen(),
        }
    } else if kind < 0.8 {
        let g = rng.gen_range(0.75..0.95);
        Material::Plain {
            color: [g, g, g * 0.98],
        }
    } else {
        Material::Brick {
            base: [
                rng.gen_range(0.45..0.7),
                rng.gen_range(0.2..0.35),
                rng.gen_range(0.15..0.25),
            ],
            seed: rng.gen(),
        }
    }
}

/// A vehicle standing on the road, centred at `(x, z)` at frame 0, its length along x when
/// `along_x` (crossing traffic) and along z otherwise, moving by `velocity` per frame. World 1
/// colours half its vehicles flat; `always_textured` gives every one a body texture.
pub(super) fn vehicle(
    rng: &mut ChaCha8Rng,
    (x, z): (f64, f64),
    along_x: bool,
    velocity: [f64; 3],
    always_textured: bool,
) -> SceneBox {
    let (w, l, h) = (
        rng.gen_range(1.6..2.0),
        rng.gen_range(3.8..4.8),
        rng.gen_range(1.3..1.8),
    );
    let (sx, sz) = if along_x { (l, w) } else { (w, l) };
    let material = if !always_textured && rng.gen_bool(0.5) {
        Material::Plain {
            color: rand_color(rng, 0.1, 0.95),
        }
    } else {
        Material::Vehicle {
            body: rand_color(rng, 0.1, 0.9),
            seed: rng.gen(),
        }
    };
    SceneBox {
        min: [x - sx / 2.0, CAMERA_HEIGHT - h, z - sz / 2.0],
        max: [x + sx / 2.0, CAMERA_HEIGHT, z + sz / 2.0],
        velocity,
        follows_camera: false,
        material,
    }
}

impl SceneBox {
    /// A box that never moves.
    pub(super) fn fixed(min: [f64; 3], max: [f64; 3], material: Material) -> SceneBox {
        SceneBox {
            min,
            max,
            velocity: [0.0; 3],
            follows_camera: false,
            material,
        }
    }
}
