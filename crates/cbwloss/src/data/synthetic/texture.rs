//! How the world's surfaces look: materials, value noise, the sky, the road and the shading.

use serde::{Deserialize, Serialize};

/// How a surface is coloured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Material {
    /// A building facade: base colour, a grid of windows, fine noise.
    Facade {
        /// Wall colour (linear RGB in [0, 1]).
        base: [f64; 3],
        /// Window colour.
        window: [f64; 3],
        /// Texture seed.
        seed: u32,
    },
    /// A uniformly coloured (textureless) surface: white walls, plain vehicles.
    Plain {
        /// The colour.
        color: [f64; 3],
    },
    /// A noisy, brick-like wall.
    Brick {
        /// Base colour.
        base: [f64; 3],
        /// Texture seed.
        seed: u32,
    },
    /// A vehicle body with a darker window band.
    Vehicle {
        /// Body colour.
        body: [f64; 3],
        /// Texture seed.
        seed: u32,
    },
    /// Leaves: a base colour under coarse, high-contrast noise (world 2's tree crowns).
    Foliage {
        /// Base colour.
        base: [f64; 3],
        /// Texture seed.
        seed: u32,
    },
    /// A pedestrian (world 2): a face at the top, clothes over the upper half, legs below.
    Person {
        /// The upper garment's colour.
        top: [f64; 3],
        /// The trousers' colour.
        legs: [f64; 3],
    },
}

pub(super) fn hash(x: i64, y: i64, seed: u32) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (seed as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise in [0, 1) with cells of `scale` metres.
pub(super) fn noise(u: f64, v: f64, scale: f64, seed: u32) -> f64 {
    let (x, y) = (u / scale, v / scale);
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let (ix, iy) = (x0 as i64, y0 as i64);
    let a = hash(ix, iy, seed);
    let b = hash(ix + 1, iy, seed);
    let c = hash(ix, iy + 1, seed);
    let d = hash(ix + 1, iy + 1, seed);
    a + (b - a) * sx + (c - a) * sy + (a - b - c + d) * sx * sy
}

pub(super) fn fbm(u: f64, v: f64, scale: f64, seed: u32) -> f64 {
    0.6 * noise(u, v, scale, seed) + 0.4 * noise(u, v, scale * 0.37, seed ^ 0x5bd1)
}

pub(super) fn sky(d: [f64; 3]) -> [f64; 3] {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let up = (-d[1] / n).clamp(0.0, 1.0);
    [0.62 - 0.25 * up, 0.74 - 0.2 * up, 0.92 - 0.05 * up]
}

/// Asphalt's grey at `(x, z)`: sharp-edged patches at three scales (0.45, 1.3 and 3.7 m
/// cells, each a random grey) over a fine grain. Smooth noise alone gave the photometric loss
/// almost no gradient on the road at demo sizes; sharp edges are visible at every distance
/// somewhere in the image, and they anti-alias through the supersampling.
fn asphalt(x: f64, z: f64, seed: u32) -> f64 {
    let cell = |size: f64, salt: u32| {
        hash(
            (x / size).floor() as i64,
            (z / size).floor() as i64,
            seed ^ salt,
        )
    };
    0.12 + 0.16 * cell(0.45, 0x11d3)
        + 0.12 * cell(1.3, 0x2c1b)
        + 0.08 * cell(3.7, 0x91e7)
        + 0.05 * fbm(x, z, 0.3, seed)
}

/// Half the width of a street between its kerbs, metres.
const KERB: f64 = 5.5;

fn pavement(x: f64, z: f64, seed: u32) -> [f64; 3] {
    // Light tiles.
    let tile = ((x / 0.6).floor() as i64 + (z / 0.6).floor() as i64).rem_euclid(2) as f64;
    let g = 0.55 + 0.05 * tile + 0.12 * fbm(x, z, 0.25, seed ^ 7);
    [g, g * 0.98, g * 0.95]
}

/// The ground at `(x, z)` of a street along z centred on x = 0: pavement beyond the kerbs,
/// asphalt with a dashed centre line and edge lines between them.
pub(super) fn road(x: f64, z: f64, seed: u32) -> [f64; 3] {
    let ax = x.abs();
    if ax > KERB {
        return pavement(x, z, seed);
    }
    let g = asphalt(x, z, seed);
    let centre_dash = ax < 0.08 && z.rem_euclid(6.0) < 3.0;
    let edge = (ax - 3.6).abs() < 0.08;
    if centre_dash || edge {
        return [0.85, 0.85, 0.8];
    }
    [g, g, g * 1.03]
}

/// The ground of world 2's T-junction: the main street (along z) ends at a cross street
/// along x centred on `z = cross_z`; the junction's square is asphalt without lines, and
/// everything beyond the cross street's far kerb is pavement.
pub(super) fn road_with_cross_street(x: f64, z: f64, seed: u32, cross_z: f64) -> [f64; 3] {
    let across = z - cross_z;
    if across.abs() <= KERB {
        if x.abs() <= KERB && across < 0.0 {
            // The mouth of the main street: asphalt, no lines.
            let g = asphalt(x, z, seed);
            return [g, g, g * 1.03];
        }
        return road(across, x, seed);
    }
    if across > KERB {
        return pavement(x, z, seed);
    }
    road(x, z, seed)
}

const BRICK_W: f64 = 0.8;
const BRICK_H: f64 = 0.4;
const BRICK_JOINT: f64 = 0.08;

/// World 1's shading: the surface's colour times a fixed factor per face direction.
pub(super) fn shade(m: &Material, u: f64, v: f64, height: f64, axis: usize) -> [f64; 3] {
    let shade = match axis {
        0 => 0.92,
        1 => 1.0,
        _ => 0.8,
    };
    albedo(m, u, v, height).map(|x| x * shade)
}

/// The colour of material `m` at texture coordinates `(u, v)` (metres from the box's corner;
/// `v` down from its top) on a box `height` tall.
pub(super) fn albedo(m: &Material, u: f64, v: f64, height: f64) -> [f64; 3] {
    match *m {
        Material::Plain { color } => color,
        Material::Facade { base, window, seed } => {
            let n = 0.85 + 0.3 * fbm(u, v, 0.4, seed);
            let in_window = u.rem_euclid(2.5) > 0.7
                && u.rem_euclid(2.5) < 1.9
                && v.rem_euclid(3.0) > 0.8
                && v.rem_euclid(3.0) < 2.2
                && v < height - 0.5;
            if in_window {
                window.map(|c| {
                    c * (0.8 + 0.4 * hash(u.div_euclid(2.5) as i64, v.div_euclid(3.0) as i64, seed))
                })
            } else {
                base.map(|c| c * n)
            }
        }
        Material::Brick { base, seed } => {
            // Bricks large enough (0.8 x 0.4 m, 8 cm joints) not to alias at the demo's
            // resolutions: sub-pixel patterns cannot be reproduced by any warp.
            let row = v.div_euclid(BRICK_H) as i64;
            let shift = if row % 2 == 0 { 0.0 } else { BRICK_W / 2.0 };
            let mortar = v.rem_euclid(BRICK_H) < BRICK_JOINT
                || (u + shift).rem_euclid(BRICK_W) < BRICK_JOINT;
            if mortar {
                [0.7, 0.68, 0.65]
            } else {
                let n = 0.8 + 0.4 * hash(((u + shift) / BRICK_W).floor() as i64, row, seed);
                base.map(|c| c * n)
            }
        }
        Material::Vehicle { body, seed } => {
            let band = v > height * 0.1 && v < height * 0.4;
            if band {
                [0.08, 0.09, 0.1]
            } else {
                body.map(|c| c * (0.85 + 0.3 * fbm(u, v, 0.5, seed)))
            }
        }
        Material::Foliage { base, seed } => {
            let n = 0.5 + 1.0 * fbm(u, v, 0.3, seed);
            base.map(|c| (c * n).min(1.0))
        }
        Material::Person { top, legs } => {
            if v < 0.13 * height {
                [0.78, 0.6, 0.5]
            } else if v < 0.5 * height {
                top
            } else {
                legs
            }
        }
    }
}
