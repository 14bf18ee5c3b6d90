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

/// A top view (x right, z forward: the ground plane of camera coordinates) of a ground-truth
/// trajectory (black) and a prediction (red), scaled to fit a `size x size` white picture.
pub fn trajectory_plot(gt: &[[f64; 3]], pred: &[[f64; 3]], size: usize) -> Picture {
    let size = size.max(16);
    let mut pic = Picture {
        height: size,
        width: size,
        rgb: vec![255; size * size * 3],
    };
    let all = gt.iter().chain(pred);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in all {
        for (k, v) in [p[0], p[2]].into_iter().enumerate() {
            if v.is_finite() {
                lo[k] = lo[k].min(v);
                hi[k] = hi[k].max(v);
            }
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite()) {
        return pic;
    }
    let span = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-9);
    let margin = size as f64 * 0.05;
    let scale = (size as f64 - 2.0 * margin) / span;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let to_px = |p: &[f64; 3]| -> (f64, f64) {
        (
            size as f64 / 2.0 + (p[0] - centre[0]) * scale,
            size as f64 / 2.0 - (p[2] - centre[1]) * scale,
        )
    };
    for (path, colour) in [(gt, [0u8, 0, 0]), (pred, [220u8, 30, 30])] {
        for seg in path.windows(2) {
            let (a, b) = (to_px(&seg[0]), to_px(&seg[1]));
            let steps = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
            for s in 0..=steps {
                let t = s as f64 / steps as f64;
                let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                for (dx, dy) in [(0i64, 0i64), (1, 0), (0, 1), (1, 1)] {
                    let (px, py) = (x as i64 + dx, y as i64 + dy);
                    if px >= 0 && py >= 0 && (px as usize) < size && (py as usize) < size {
                        let i = (py as usize * size + px as usize) * 3;
                        pic.rgb[i..i + 3].copy_from_slice(&colour);
                    }
                }
            }
        }
    }
    pic
}

/// One data series of a [`chart`]: points `(x, y)`, drawn as a 2-pixel line or as 5x5 squares.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The points, in x order.
    pub points: Vec<(f64, f64)>,
    /// Colour.
    pub colour: [u8; 3],
    /// Squares at the points instead of a line through them.
    pub markers: bool,
}

/// A line chart on a white `width x height` picture with a light 4x4 grid: `series` and
/// horizontal reference lines `hlines` (value, colour; dashed), x from 0 to the largest x, y over
/// `y_range` (or from the smallest value to the largest, references included). Values outside
/// the range are clamped to its edge.
pub fn chart(
    series: &[Series],
    hlines: &[(f64, [u8; 3])],
    y_range: Option<(f64, f64)>,
    width: usize,
    height: usize,
) -> Picture {
    let (w, h) = (width.max(32), height.max(32));
    let mut pic = Picture {
        height: h,
        width: w,
        rgb: vec![255; w * h * 3],
    };
    let put = |pic: &mut Picture, x: i64, y: i64, c: [u8; 3]| {
        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
            let i = (y as usize * w + x as usize) * 3;
            pic.rgb[i..i + 3].copy_from_slice(&c);
        }
    };
    for k in 1..4 {
        for x in 0..w {
            put(&mut pic, x as i64, (k * h / 4) as i64, [225, 225, 225]);
        }
        for y in 0..h {
            put(&mut pic, (k * w / 4) as i64, y as i64, [225, 225, 225]);
        }
    }
    let ys = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .chain(hlines.iter().map(|l| l.0))
        .filter(|v| v.is_finite());
    let (lo, hi) = y_range.unwrap_or_else(|| {
        ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        })
    });
    if !(lo.is_finite() && hi.is_finite()) {
        return pic;
    }
    let hi = hi.max(lo + 1e-9);
    let max_x = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let margin = 4.0;
    let to_px = |x: f64, v: f64| -> (f64, f64) {
        let t = (v.clamp(lo, hi) - lo) / (hi - lo);
        (
            margin + (w as f64 - 2.0 * margin) * x / max_x,
            margin + (h as f64 - 2.0 * margin) * (1.0 - t),
        )
    };
    for &(v, c) in hlines {
        let (_, y) = to_px(0.0, v);
        for x in (0..w).filter(|x| x % 8 < 5) {
            put(&mut pic, x as i64, y as i64, c);
        }
    }
    for s in series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.1.is_finite())
            .map(|p| to_px(p.0, p.1))
            .collect();
        if s.markers {
            for &(x, y) in &pts {
                for dx in -2..=2 {
                    for dy in -2..=2 {
                        put(&mut pic, x as i64 + dx, y as i64 + dy, s.colour);
                    }
                }
            }
            continue;
        }
        for seg in pts.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
                put(&mut pic, x as i64, y as i64, s.colour);
                put(&mut pic, x as i64, y as i64 + 1, s.colour);
            }
        }
    }
    pic
}

/// Loss curves ([`chart`], `width x height`): the training loss (moving average over 20
/// steps, blue) and validation losses (red squares), against the step. The vertical range runs
/// from the smallest value to the 98th percentile (early spikes clipped).
pub fn loss_curve(
    train: &[(usize, f32)],
    val: &[(usize, f32)],
    width: usize,
    height: usize,
) -> Picture {
    let smooth: Vec<(f64, f64)> = (0..train.len())
        .map(|i| {
            let win = &train[i.saturating_sub(19)..=i];
            let mean = win.iter().map(|v| v.1 as f64).sum::<f64>() / win.len() as f64;
            (train[i].0 as f64, mean)
        })
        .collect();
    let val: Vec<(f64, f64)> = val.iter().map(|v| (v.0 as f64, v.1 as f64)).collect();
    let mut all: Vec<f64> = smooth
        .iter()
        .chain(&val)
        .map(|v| v.1)
        .filter(|v| v.is_finite())
        .collect();
    all.sort_by(|a, b| a.total_cmp(b));
    let range = (!all.is_empty()).then(|| (all[0], all[(all.len() - 1) * 98 / 100]));
    let series = [
        Series {
            points: smooth,
            colour: [30, 80, 200],
            markers: false,
        },
        Series {
            points: val,
            colour: [210, 30, 30],
            markers: true,
        },
    ];
    chart(&series, &[], range, width, height)
}

/// The per-pixel AbsRel error `|gt - s·pred| / gt` after per-image median scaling (as the
/// metrics scale), 0 where there is no ground truth; `None` when no pixel has ground truth.
pub fn abs_rel_error_map(gt: &[f32], pred: &[f32]) -> Option<Vec<f32>> {
    let (mut g, mut p): (Vec<f64>, Vec<f64>) = gt
        .iter()
        .zip(pred)
        .filter(|(g, _)| **g > 0.0)
        .map(|(g, p)| (*g as f64, *p as f64))
        .unzip();
    if g.is_empty() {
        return None;
    }
    let median = crate::eval::depth_metrics::median;
    let ratio = (median(&mut g) / median(&mut p).max(1e-9)) as f32;
    Some(
        gt.iter()
            .zip(pred)
            .map(|(g, p)| {
                if *g > 0.0 {
                    (g - p * ratio).abs() / g
                } else {
                    0.0
                }
            })
            .collect(),
    )
}
