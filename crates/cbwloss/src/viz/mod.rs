//! Pictures a person looks at: colour-mapped depth (brighter = closer, as in the paper), error
//! maps, masks, and side-by-side panels, written as 8-bit RGB PNGs.

use std::path::Path;

use crate::{data::image_io, error::Result};

/// An 8-bit RGB picture, interleaved, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Picture {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// `h·w·3` bytes.
    pub rgb: Vec<u8>,
}

impl Picture {
    /// From planar RGB in [0, 1] (`3·h·w`).
    pub fn from_planar(height: usize, width: usize, planar: &[f32]) -> Self {
        let n = height * width;
        let mut rgb = Vec::with_capacity(n * 3);
        for i in 0..n {
            for c in 0..3 {
                rgb.push((planar[c * n + i].clamp(0.0, 1.0) * 255.0 + 0.5) as u8);
            }
        }
        Self { height, width, rgb }
    }

    /// Maps each value through a colour map after normalising `lo..hi` to 0..1.
    pub fn from_scalar(
        height: usize,
        width: usize,
        values: &[f32],
        lo: f32,
        hi: f32,
        map: fn(f32) -> [u8; 3],
    ) -> Self {
        let span = (hi - lo).max(1e-12);
        let rgb = values
            .iter()
            .flat_map(|v| {
                if v.is_finite() {
                    map(((v - lo) / span).clamp(0.0, 1.0))
                } else {
                    [0, 0, 0]
                }
            })
            .collect();
        Self { height, width, rgb }
    }

    /// Depth as the paper shows it: disparity (1/depth) through `magma`, brighter = closer,
    /// normalised by the 95th percentile; zero or invalid depth is black.
    pub fn from_depth(height: usize, width: usize, depth: &[f32]) -> Self {
        let disp: Vec<f32> = depth
            .iter()
            .map(|d| {
                if *d > 0.0 && d.is_finite() {
                    1.0 / d
                } else {
                    f32::NAN
                }
            })
            .collect();
        let mut sorted: Vec<f32> = disp.iter().copied().filter(|v| v.is_finite()).collect();
        sorted.sort_by(|a, b| a.total_cmp(b));
        let hi = sorted.get(sorted.len() * 95 / 100).copied().unwrap_or(1.0);
        Self::from_scalar(height, width, &disp, 0.0, hi, magma)
    }

    /// Places pictures side by side (all the same height) with a 2-pixel white gap.
    pub fn hstack(parts: &[Picture]) -> Picture {
        let h = parts.iter().map(|p| p.height).max().unwrap_or(0);
        let gap = 2;
        let w: usize =
            parts.iter().map(|p| p.width).sum::<usize>() + gap * parts.len().saturating_sub(1);
        let mut out = Picture {
            height: h,
            width: w,
            rgb: vec![255; h * w * 3],
        };
        let mut x0 = 0;
        for p in parts {
            for y in 0..p.height {
                let src = &p.rgb[y * p.width * 3..(y + 1) * p.width * 3];
                let dst = (y * w + x0) * 3;
                out.rgb[dst..dst + p.width * 3].copy_from_slice(src);
            }
            x0 += p.width + gap;
        }
        out
    }

    /// Stacks pictures vertically (left-aligned) with a 2-pixel white gap.
    pub fn vstack(parts: &[Picture]) -> Picture {
        let w = parts.iter().map(|p| p.width).max().unwrap_or(0);
        let gap = 2;
        let h: usize =
            parts.iter().map(|p| p.height).sum::<usize>() + gap * parts.len().saturating_sub(1);
        let mut out = Picture {
            height: h,
            width: w,
            rgb: vec![255; h * w * 3],
        };
        let mut y0 = 0;
        for p in parts {
            for y in 0..p.height {
                let dst = ((y0 + y) * w) * 3;
                out.rgb[dst..dst + p.width * 3]
                    .copy_from_slice(&p.rgb[y * p.width * 3..(y + 1) * p.width * 3]);
            }
            y0 += p.height + gap;
        }
        out
    }

    /// Writes the picture as PNG.
    pub fn save(&self, path: &Path) -> Result<()> {
        image_io::write_rgb8(path, self.height, self.width, &self.rgb)
    }
}

fn lerp_map(stops: &[[f32; 3]], t: f32) -> [u8; 3] {
    let n = stops.len() - 1;
    let x = t.clamp(0.0, 1.0) * n as f32;
    let i = (x.floor() as usize).min(n - 1);
    let f = x - i as f32;
    let c = [0, 1, 2].map(|k| stops[i][k] + (stops[i + 1][k] - stops[i][k]) * f);
    c.map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
}

/// A perceptual dark-to-bright map (samples of matplotlib's `magma`).
pub fn magma(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 6] = [
        [0.001, 0.000, 0.014],
        [0.232, 0.059, 0.437],
        [0.550, 0.161, 0.506],
        [0.868, 0.288, 0.409],
        [0.994, 0.624, 0.427],
        [0.987, 0.991, 0.750],
    ];
    lerp_map(&STOPS, t)
}

/// Black -> red -> yellow -> white, for error maps.
pub fn hot(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [0.9, 0.0, 0.0],
        [1.0, 0.9, 0.0],
        [1.0, 1.0, 1.0],
    ];
    lerp_map(&STOPS, t)
}

/// Grey levels.
pub fn gray(t: f32) -> [u8; 3] {
    let v = (t.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
    [v, v, v]
}
