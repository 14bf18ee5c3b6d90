//! Training-time augmentation (SPEC §7): random scaling (zoom in by `1..max_scale`) and
//! cropping back to the training size, horizontal flip, and colour jitter on the network input
//! only. One set of parameters per snippet (every frame of it gets the same), and the
//! intrinsics follow every step.
//!
//! Geometry of one snippet's transform, for an output pixel `(x, y)` of the `h x w` frame:
//! flip (`x_c = w − 1 − x` when flipped), then crop (`x_s = x_c + crop_x`), then zoom
//! (`x_o = x_s / scale`) gives the pixel of the input frame it samples (bilinearly; depth and
//! masks nearest). The intrinsics follow the same chain: `K.scaled(scale).cropped(crop).flipped(w)`,
//! exact for this sampling. A flip mirrors the world (`x → −x`), so ground-truth poses become
//! `M·T·M` with `M = diag(−1, 1, 1)`.
//!
//! Colour jitter follows monodepth2's ranges (brightness, contrast and saturation factors in
//! `1 ± 0.2`, hue shift `± 0.1` of a turn, applied with probability 0.5) and is applied to a copy
//! that only the networks see: the losses compare the clean frames.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::{
    error::{CbwError, Result},
    geometry::{Intrinsics, Se3},
};

/// Augmentation settings (`[data.augment]` in the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Augment the training snippets at all.
    pub enabled: bool,
    /// Largest zoom factor (SPEC §7: 1.15); 1 disables scaling and cropping.
    pub max_scale: f64,
    /// Flip horizontally with probability 0.5.
    pub flip: bool,
    /// Probability of colour jitter on the network input.
    pub jitter_probability: f64,
    /// Brightness factor range `1 ± brightness`.
    pub brightness: f64,
    /// Contrast factor range `1 ± contrast`.
    pub contrast: f64,
    /// Saturation factor range `1 ± saturation`.
    pub saturation: f64,
    /// Hue shift range `± hue` (fraction of a full turn, at most 0.5).
    pub hue: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_scale: 1.15,
            flip: true,
            jitter_probability: 0.5,
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.2,
            hue: 0.1,
        }
    }
}

impl AugmentConfig {
    /// No augmentation at all.
    pub fn off() -> Self {
        Self {
            enabled: false,
            ..Self::default()
        }
    }

    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str| Err(CbwError::Invalid(format!("data.augment: {what}")));
        if !(self.max_scale >= 1.0 && self.max_scale <= 2.0) {
            return bad(&format!("max_scale = {} must be in [1, 2]", self.max_scale));
        }
        if !(0.0..=1.0).contains(&self.jitter_probability) {
            return bad(&format!(
                "jitter_probability = {} must be in [0, 1]",
                self.jitter_probability
            ));
        }
        for (name, v) in [
            ("brightness", self.brightness),
            ("contrast", self.contrast),
            ("saturation", self.saturation),
        ] {
            if !(0.0..1.0).contains(&v) {
                return bad(&format!("{name} = {v} must be in [0, 1)"));
            }
        }
        if !(0.0..=0.5).contains(&self.hue) {
            return bad(&format!("hue = {} must be in [0, 0.5]", self.hue));
        }
        Ok(())
    }

    /// Draws one snippet's parameters for `h x w` frames.
    pub fn sample(&self, rng: &mut impl Rng, h: usize, w: usize) -> SnippetAugment {
        if !self.enabled {
            return SnippetAugment::identity();
        }
        let scale = if self.max_scale > 1.0 {
            rng.gen_range(1.0..self.max_scale)
        } else {
            1.0
        };
        let crop_x = rng.gen_range(0.0..=1.0) * (scale - 1.0) * w as f64;
        let crop_y = rng.gen_range(0.0..=1.0) * (scale - 1.0) * h as f64;
        let flip = self.flip && rng.gen_bool(0.5);
        let jitter =
            (self.jitter_probability > 0.0 && rng.gen_bool(self.jitter_probability)).then(|| {
                let f = |rng: &mut dyn rand::RngCore, r: f64| {
                    if r > 0.0 {
                        rng.gen_range(1.0 - r..1.0 + r)
                    } else {
                        1.0
                    }
                };
                ColorJitter {
                    brightness: f(rng, self.brightness) as f32,
                    contrast: f(rng, self.contrast) as f32,
                    saturation: f(rng, self.saturation) as f32,
                    hue: if self.hue > 0.0 {
                        rng.gen_range(-self.hue..self.hue) as f32
                    } else {
                        0.0
                    },
                }
            });
        SnippetAugment {
            scale,
            crop_x,
            crop_y,
            flip,
            jitter,
        }
    }
}

/// Colour jitter factors, applied in this order: brightness, contrast, saturation, hue.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColorJitter {
    /// Multiplies every channel.
    pub brightness: f32,
    /// Scales the distance from the frame's mean grey.
    pub contrast: f32,
    /// Scales the distance from each pixel's grey.
    pub saturation: f32,
    /// Rotates the chroma (YIQ) by this fraction of a turn.
    pub hue: f32,
}

/// One snippet's augmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnippetAugment {
    /// Zoom factor (>= 1).
    pub scale: f64,
    /// Crop offset in the zoomed frame, pixels.
    pub crop_x: f64,
    /// See `crop_x`.
    pub crop_y: f64,
    /// Mirrored horizontally.
    pub flip: bool,
    /// Colour jitter of the network input, if drawn.
    pub jitter: Option<ColorJitter>,
}

const GREY: [f32; 3] = [0.299, 0.587, 0.114];

impl SnippetAugment {
    /// The transform that changes nothing.
    pub fn identity() -> Self {
        Self {
            scale: 1.0,
            crop_x: 0.0,
            crop_y: 0.0,
            flip: false,
            jitter: None,
        }
    }

    /// True when the geometry is untouched (no zoom, crop or flip).
    pub fn is_geometric_identity(&self) -> bool {
        self.scale == 1.0 && self.crop_x == 0.0 && self.crop_y == 0.0 && !self.flip
    }

    /// The intrinsics of the augmented frames, from those of the `h x w` input frames.
    pub fn intrinsics(&self, k: &Intrinsics, w: usize) -> Intrinsics {
        let k = k
            .scaled(self.scale, self.scale)
            .cropped(self.crop_x, self.crop_y);
        if self.flip {
            k.flipped(w)
        } else {
            k
        }
    }

    /// A relative pose expressed in the augmented (possibly mirrored) camera frames.
    pub fn pose(&self, t: &Se3) -> Se3 {
        if !self.flip {
            return *t;
        }
        let mut out = *t;
        for i in 0..3 {
            for j in 0..3 {
                let si = if i == 0 { -1.0 } else { 1.0 };
                let sj = if j == 0 { -1.0 } else { 1.0 };
                out.r[i][j] = si * sj * t.r[i][j];
            }
        }
        out.t[0] = -t.t[0];
        out
    }

    /// The input pixel coordinate `(x_o, y_o)` an output pixel samples.
    fn source(&self, x: usize, y: usize, w: usize) -> (f64, f64) {
        let xc = if self.flip {
            (w - 1 - x) as f64
        } else {
            x as f64
        };
        (
            (xc + self.crop_x) / self.scale,
            (y as f64 + self.crop_y) / self.scale,
        )
    }

    /// Applies the geometry to a planar `[c, h, w]` image (bilinear, edges clamped); the
    /// identity hands the image back without copying.
    pub fn warp_planar(&self, src: Vec<f32>, channels: usize, h: usize, w: usize) -> Vec<f32> {
        if self.is_geometric_identity() {
            return src;
        }
        let mut out = vec![0.0f32; channels * h * w];
        let n = h * w;
        for y in 0..h {
            for x in 0..w {
                let (xo, yo) = self.source(x, y, w);
                let xo = xo.clamp(0.0, (w - 1) as f64);
                let yo = yo.clamp(0.0, (h - 1) as f64);
                let (x0, y0) = (xo.floor() as usize, yo.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (fx, fy) = ((xo - x0 as f64) as f32, (yo - y0 as f64) as f32);
                for c in 0..channels {
                    let p = &src[c * n..(c + 1) * n];
                    let top = p[y0 * w + x0] * (1.0 - fx) + p[y0 * w + x1] * fx;
                    let bot = p[y1 * w + x0] * (1.0 - fx) + p[y1 * w + x1] * fx;
                    out[c * n + y * w + x] = top * (1.0 - fy) + bot * fy;
                }
            }
        }
        out
    }

    /// Applies the geometry to a per-pixel map (`h·w`, nearest neighbour: depth, masks).
    pub fn warp_nearest<T: Copy>(&self, src: &[T], h: usize, w: usize) -> Vec<T> {
        if self.is_geometric_identity() {
            return src.to_vec();
        }
        let mut out = Vec::with_capacity(h * w);
        for y in 0..h {
            for x in 0..w {
                let (xo, yo) = self.source(x, y, w);
                let xi = (xo.round().max(0.0) as usize).min(w - 1);
                let yi = (yo.round().max(0.0) as usize).min(h - 1);
                out.push(src[yi * w + xi]);
            }
        }
        out
    }

    /// The colour-jittered copy of a planar RGB frame (`3·h·w` in [0, 1]), if jitter was drawn.
    pub fn jittered(&self, rgb: &[f32], h: usize, w: usize) -> Option<Vec<f32>> {
        let j = self.jitter?;
        let n = h * w;
        let mut out = rgb.to_vec();
        for v in out.iter_mut() {
            *v = (*v * j.brightness).clamp(0.0, 1.0);
        }
        let grey_at =
            |o: &[f32], i: usize| GREY[0] * o[i] + GREY[1] * o[n + i] + GREY[2] * o[2 * n + i];
        let mean = (0..n).map(|i| grey_at(&out, i) as f64).sum::<f64>() / n as f64;
        for v in out.iter_mut() {
            *v = ((*v - mean as f32) * j.contrast + mean as f32).clamp(0.0, 1.0);
        }
        let (cos, sin) = {
            let a = j.hue as f64 * std::f64::consts::TAU;
            (a.cos() as f32, a.sin() as f32)
        };
        for i in 0..n {
            let g = grey_at(&out, i);
            let rgb_px = [0, 1, 2].map(|c| (out[c * n + i] - g) * j.saturation + g);
            // Hue: rotate the chroma plane of YIQ.
            let [r, gg, b] = rgb_px;
            let yv = 0.299 * r + 0.587 * gg + 0.114 * b;
            let iv = 0.596 * r - 0.274 * gg - 0.322 * b;
            let qv = 0.211 * r - 0.523 * gg + 0.312 * b;
            let (i2, q2) = (iv * cos - qv * sin, iv * sin + qv * cos);
            let back = [
                yv + 0.956 * i2 + 0.621 * q2,
                yv - 0.272 * i2 - 0.647 * q2,
                yv - 1.106 * i2 + 1.703 * q2,
            ];
            for c in 0..3 {
                out[c * n + i] = back[c].clamp(0.0, 1.0);
            }
        }
        Some(out)
    }
}
