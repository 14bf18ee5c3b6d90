//! Pictures a person looks at: colour-mapped depth (brighter = closer, as in the paper), error
//! maps, masks, side-by-side panels with titles and colour bars ([`composite`]), and charts with
//! axes, legends and titles ([`Figure`]: the loss, the learning curve, trajectories), written as
//! 8-bit RGB PNGs (charts also as SVG). Text is drawn in the embedded font
//! (`assets/fonts/cbw-plot-sans.ttf`).

use std::path::Path;

use crate::{data::image_io, error::Result};

mod figures;
mod label;
mod plot;
mod text;

pub use figures::{
    clipped_range, colours, learning_curve_figure, loss_figure, moving_average, thin,
    trajectory_figure, trajectory_plot, LearningCurveData, LossCurveData, CLIP_MIN_VALUES,
    FIGURE_WIDTH, MAX_DRAWN_POINTS, SMOOTHING_STEPS,
};
pub use label::{
    composite, panel_scale, text_width, wrap, ColourBar, Panel, LABEL_PX, LINE_PX, MIN_PANEL_WIDTH,
};
pub use plot::{
    format_tick, format_value, legend_box, place_legend, plot_size, quietest_corner, ticks_for,
    y_ticks_for, Axis, ChartSpec, Figure, FigureRow, LegendAt, Marker, Series, Stroke,
};
pub use text::text_size;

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
    /// normalised by the 95th percentile ([`disparity_top`]); zero or invalid depth is black.
    pub fn from_depth(height: usize, width: usize, depth: &[f32]) -> Self {
        Self::from_depth_scaled(height, width, depth, disparity_top(depth))
    }

    /// [`Picture::from_depth`] with disparities `0..=disparity_top` mapped to dark..bright
    /// (one colour scale for several pictures; [`ColourBar::depth`] is its bar).
    pub fn from_depth_scaled(
        height: usize,
        width: usize,
        depth: &[f32],
        disparity_top: f32,
    ) -> Self {
        let disp: Vec<f32> = depth.iter().map(|d| disparity(*d)).collect();
        Self::from_scalar(height, width, &disp, 0.0, disparity_top, magma)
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

fn disparity(d: f32) -> f32 {
    if d > 0.0 && d.is_finite() {
        1.0 / d
    } else {
        f32::NAN
    }
}

/// The 95th percentile of the disparities `1/depth` of the valid pixels (1 when none is): the
/// top of [`Picture::from_depth`]'s colour scale.
pub fn disparity_top(depth: &[f32]) -> f32 {
    let mut sorted: Vec<f32> = depth
        .iter()
        .map(|d| disparity(*d))
        .filter(|v| v.is_finite())
        .collect();
    sorted.sort_by(|a, b| a.total_cmp(b));
    sorted.get(sorted.len() * 95 / 100).copied().unwrap_or(1.0)
}

/// The per-image median scale `median(gt) / median(pred)` over the pixels with ground truth
/// (as the metrics scale); `None` when no pixel has ground truth.
pub fn median_scale(gt: &[f32], pred: &[f32]) -> Option<f32> {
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
    Some((median(&mut g) / median(&mut p).max(1e-9)) as f32)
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

/// The per-pixel AbsRel error `|gt - s·pred| / gt` after per-image median scaling (as the
/// metrics scale), 0 where there is no ground truth; `None` when no pixel has ground truth.
pub fn abs_rel_error_map(gt: &[f32], pred: &[f32]) -> Option<Vec<f32>> {
    let ratio = median_scale(gt, pred)?;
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
