//! The charts cbw writes, as [`Figure`]s: the training loss (`RUN/pictures/loss.png`), the
//! demo's learning curve and a trajectory's top view.

use super::plot::{
    ticks_for, y_ticks_for, Axis, ChartSpec, Figure, FigureRow, LegendAt, Marker, Series, Stroke,
};
use super::Picture;
use crate::error::Result;

/// Colours (matplotlib's "tab10").
pub mod colours {
    /// Blue.
    pub const BLUE: [u8; 3] = [31, 119, 180];
    /// Orange.
    pub const ORANGE: [u8; 3] = [255, 127, 14];
    /// Green.
    pub const GREEN: [u8; 3] = [44, 160, 44];
    /// Red.
    pub const RED: [u8; 3] = [214, 39, 40];
    /// Purple.
    pub const PURPLE: [u8; 3] = [148, 103, 189];
    /// Brown.
    pub const BROWN: [u8; 3] = [140, 86, 75];
    /// Pink.
    pub const PINK: [u8; 3] = [227, 119, 194];
    /// Grey.
    pub const GREY: [u8; 3] = [127, 127, 127];
    /// Olive.
    pub const OLIVE: [u8; 3] = [188, 189, 34];
    /// Cyan.
    pub const CYAN: [u8; 3] = [23, 190, 207];
    /// All ten, in order.
    pub const TAB10: [[u8; 3]; 10] = [
        BLUE, ORANGE, GREEN, RED, PURPLE, BROWN, PINK, GREY, OLIVE, CYAN,
    ];
}
use colours::*;

/// Steps in the training loss's moving average.
pub const SMOOTHING_STEPS: usize = 20;
/// Width of the loss and learning-curve figures.
pub const FIGURE_WIDTH: u32 = 800;
/// With at least this many values a chart's top is their 98th percentile (rare spikes are
/// drawn at the edge); with fewer, their largest.
pub const CLIP_MIN_VALUES: usize = 50;

/// What `RUN/pictures/loss.png` shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LossCurveData {
    /// The run's name (the figure's title).
    pub run: String,
    /// The training loss at each step.
    pub train: Vec<(usize, f32)>,
    /// The validation loss by step.
    pub val: Vec<(usize, f32)>,
    /// Validation depth by step, `(step, AbsRel, δ<1.25)` (runs with depth ground truth).
    pub val_depth: Vec<(usize, f64, f64)>,
    /// Loss terms by name, each per step; a panel of their own when not empty.
    pub terms: Vec<(String, Vec<(usize, f32)>)>,
    /// The learning rate by step (the schedule); a small panel when not empty.
    pub learning_rate: Vec<(usize, f64)>,
}

/// The mean of the last `n` values at each point.
pub fn moving_average(v: &[(usize, f32)], n: usize) -> Vec<(f64, f64)> {
    let n = n.max(1);
    let mut sum = 0.0f64;
    let mut out = Vec::with_capacity(v.len());
    for i in 0..v.len() {
        sum += v[i].1 as f64;
        if i >= n {
            sum -= v[i - n].1 as f64;
        }
        out.push((v[i].0 as f64, sum / (i + 1).min(n) as f64));
    }
    out
}

/// The vertical range of values that may have rare spikes: from the smallest to the 98th
/// percentile (with at least [`CLIP_MIN_VALUES`] values, else the largest), and how many
/// values lie above it.
pub fn clipped_range(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64, usize)> {
    let mut v: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let hi = if v.len() >= CLIP_MIN_VALUES {
        v[(v.len() - 1) * 98 / 100]
    } else {
        v[v.len() - 1]
    };
    let above = v.iter().filter(|x| **x > hi).count();
    Some((v[0], hi, above))
}

/// Points drawn per series at most (about): longer series keep each bucket's lowest and
/// highest point, so spikes stay visible and the PNG and SVG stay small.
pub const MAX_DRAWN_POINTS: usize = 2000;

/// `points` thinned to about [`MAX_DRAWN_POINTS`]: per bucket of consecutive points its lowest
/// and highest (in x order); shorter series unchanged.
pub fn thin(points: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if points.len() <= MAX_DRAWN_POINTS {
        return points;
    }
    let bucket = points.len().div_ceil(MAX_DRAWN_POINTS / 2);
    let mut out = Vec::with_capacity(MAX_DRAWN_POINTS + 2);
    for c in points.chunks(bucket) {
        let finite = || c.iter().enumerate().filter(|(_, p)| p.1.is_finite());
        let lo = finite().min_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        let hi = finite().max_by(|a, b| a.1 .1.total_cmp(&b.1 .1));
        match (lo, hi) {
            (Some(lo), Some(hi)) if lo.0 == hi.0 => out.push(*lo.1),
            (Some(lo), Some(hi)) if lo.0 < hi.0 => out.extend([*lo.1, *hi.1]),
            (Some(lo), Some(hi)) => out.extend([*hi.1, *lo.1]),
            _ => {}
        }
    }
    out
}

fn pts(v: &[(usize, f32)]) -> Vec<(f64, f64)> {
    v.iter().map(|p| (p.0 as f64, p.1 as f64)).collect()
}

fn step_axis(max_step: f64, chart_width: f64) -> Axis {
    let (pw, _) = super::plot::plot_size(chart_width as u32, 100);
    Axis::new("step", 0.0, max_step.max(1.0), ticks_for(pw), true)
}

/// A vertical axis for a chart `height` pixels tall over `values` plus 5 % either side, never
/// below 0 when all are non-negative.
fn value_axis(label: &str, values: &[f64], height: u32) -> Axis {
    let (_, ph) = super::plot::plot_size(400, height);
    let lo = values
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    let floor = (lo >= 0.0).then_some(0.0);
    Axis::fit(
        label,
        values.iter().copied(),
        0.05,
        floor,
        y_ticks_for(ph).min(8),
        false,
    )
}

/// The loss figure: the training loss per step (faint) and its moving average with the
/// validation loss; the loss terms when given; validation AbsRel and δ<1.25 when given; the
/// learning rate when given. All against the step, one x range.
pub fn loss_figure(d: &LossCurveData) -> Figure {
    let w = FIGURE_WIDTH as f64;
    let max_step = d
        .train
        .iter()
        .map(|p| p.0)
        .chain(d.val.iter().map(|p| p.0))
        .chain(d.val_depth.iter().map(|p| p.0))
        .chain(d.learning_rate.iter().map(|p| p.0))
        .max()
        .unwrap_or(1) as f64;
    let mut rows = Vec::new();
    // The loss.
    let raw = pts(&d.train);
    let smooth = moving_average(&d.train, SMOOTHING_STEPS);
    let val = pts(&d.val);
    let height = 330;
    let (y, clipped) = match clipped_range(raw.iter().chain(&val).map(|p| p.1)) {
        Some((lo, hi, above)) => (value_axis("loss", &[lo, hi], height), above),
        None => (value_axis("loss", &[0.0, 1.0], height), 0),
    };
    let title = if clipped > 0 {
        format!("loss (y clipped at the 98th percentile; {clipped} values above)")
    } else {
        "loss".to_string()
    };
    rows.push(FigureRow {
        height,
        charts: vec![ChartSpec {
            title,
            x: step_axis(max_step, w),
            y,
            series: vec![
                Series::new(
                    "train, each step",
                    thin(raw),
                    BLUE,
                    Stroke::Line {
                        width: 1,
                        alpha: 0.3,
                    },
                ),
                Series::new(
                    &format!("train, mean of {SMOOTHING_STEPS} steps"),
                    thin(smooth),
                    BLUE,
                    Stroke::Line {
                        width: 2,
                        alpha: 1.0,
                    },
                ),
                Series::new("validation", val, RED, Stroke::LineMarkers(Marker::Circle)),
            ],
            legend: LegendAt::Auto,
            equal_aspect: false,
        }],
    });
    // Loss terms, on demand.
    if !d.terms.is_empty() {
        let height = 300;
        let series: Vec<Series> = d
            .terms
            .iter()
            .enumerate()
            .map(|(i, (name, v))| {
                Series::new(
                    name,
                    thin(moving_average(v, SMOOTHING_STEPS)),
                    TAB10[i % TAB10.len()],
                    Stroke::Line {
                        width: 2,
                        alpha: 1.0,
                    },
                )
            })
            .collect();
        let range = clipped_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
        let y = value_axis(
            "term value",
            &range.map(|r| vec![r.0, r.1]).unwrap_or_default(),
            height,
        );
        rows.push(FigureRow {
            height,
            charts: vec![ChartSpec {
                title: format!(
                    "loss terms (mean of {SMOOTHING_STEPS} steps, weighted as in the loss)"
                ),
                x: step_axis(max_step, w),
                y,
                series,
                legend: LegendAt::Auto,
                equal_aspect: false,
            }],
        });
    }
    // Validation depth.
    if !d.val_depth.is_empty() {
        let height = 240;
        let abs_rel: Vec<(f64, f64)> = d.val_depth.iter().map(|p| (p.0 as f64, p.1)).collect();
        let a1: Vec<(f64, f64)> = d.val_depth.iter().map(|p| (p.0 as f64, p.2)).collect();
        let ya = value_axis(
            "AbsRel",
            &abs_rel.iter().map(|p| p.1).collect::<Vec<_>>(),
            height,
        );
        let mut yd = value_axis(
            "δ<1.25 (fraction)",
            &a1.iter().map(|p| p.1).collect::<Vec<_>>(),
            height,
        );
        if yd.hi > 1.0 {
            yd = Axis::new(&yd.label, yd.lo.min(1.0), 1.0, yd.ticks.len().max(3), false);
        }
        rows.push(FigureRow {
            height,
            charts: vec![
                ChartSpec {
                    title: "validation AbsRel (lower is better)".into(),
                    x: step_axis(max_step, w / 2.0),
                    y: ya,
                    series: vec![Series::new(
                        "validation",
                        abs_rel,
                        ORANGE,
                        Stroke::LineMarkers(Marker::Circle),
                    )],
                    legend: LegendAt::Auto,
                    equal_aspect: false,
                },
                ChartSpec {
                    title: "validation δ<1.25 (higher is better)".into(),
                    x: step_axis(max_step, w / 2.0),
                    y: yd,
                    series: vec![Series::new(
                        "validation",
                        a1,
                        GREEN,
                        Stroke::LineMarkers(Marker::Circle),
                    )],
                    legend: LegendAt::Auto,
                    equal_aspect: false,
                },
            ],
        });
    }
    // The learning rate.
    if !d.learning_rate.is_empty() {
        let height = 170;
        let lr: Vec<(f64, f64)> = d.learning_rate.iter().map(|p| (p.0 as f64, p.1)).collect();
        let y = value_axis(
            "learning rate",
            &lr.iter().map(|p| p.1).collect::<Vec<_>>(),
            height,
        );
        rows.push(FigureRow {
            height,
            charts: vec![ChartSpec {
                title: "learning rate (the schedule)".into(),
                x: step_axis(max_step, w),
                y,
                series: vec![Series {
                    label: None,
                    points: lr,
                    colour: GREY,
                    stroke: Stroke::Line {
                        width: 2,
                        alpha: 1.0,
                    },
                }],
                legend: LegendAt::Auto,
                equal_aspect: false,
            }],
        });
    }
    Figure {
        title: format!("{}: training", d.run),
        width: FIGURE_WIDTH,
        rows,
    }
}

/// What the demo's `pictures/learning_curve.png` shows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LearningCurveData {
    /// The run's name (the figure's title).
    pub run: String,
    /// Test AbsRel by step.
    pub test_abs_rel: Vec<(usize, f64)>,
    /// Validation AbsRel by step.
    pub val_abs_rel: Vec<(usize, f64)>,
    /// The per-pixel-mean prior's test AbsRel (a reference line).
    pub prior_abs_rel: Option<f64>,
    /// CameraNet's 5-frame ATE on the test sequences by step (metres).
    pub ate: Vec<(usize, f64)>,
    /// Mean odometry's ATE (a reference line).
    pub mean_odometry_ate: Option<f64>,
}

/// The learning curve: AbsRel (test line, validation markers, the prior dashed) and the ATE
/// (test line, mean odometry dashed) against the step.
pub fn learning_curve_figure(d: &LearningCurveData) -> Figure {
    let w = FIGURE_WIDTH as f64;
    let height = 290;
    let max_step = d
        .test_abs_rel
        .iter()
        .chain(&d.val_abs_rel)
        .chain(&d.ate)
        .map(|p| p.0)
        .max()
        .unwrap_or(1) as f64;
    let x = step_axis(max_step, w);
    let f =
        |v: &[(usize, f64)]| -> Vec<(f64, f64)> { v.iter().map(|p| (p.0 as f64, p.1)).collect() };
    let reference = |v: f64| vec![(x.lo, v), (x.hi, v)];
    let mut depth = vec![
        Series::new(
            "test (held-out sequences)",
            f(&d.test_abs_rel),
            BLUE,
            Stroke::LineMarkers(Marker::Circle),
        ),
        Series::new(
            "validation",
            f(&d.val_abs_rel),
            ORANGE,
            Stroke::Markers(Marker::Square),
        ),
    ];
    if let Some(p) = d.prior_abs_rel {
        depth.insert(
            0,
            Series::new(
                "per-pixel-mean prior, test",
                reference(p),
                GREY,
                Stroke::Dashed,
            ),
        );
    }
    let mut pose = vec![Series::new(
        "CameraNet, test",
        f(&d.ate),
        RED,
        Stroke::LineMarkers(Marker::Circle),
    )];
    if let Some(m) = d.mean_odometry_ate {
        pose.insert(
            0,
            Series::new("mean odometry, test", reference(m), GREY, Stroke::Dashed),
        );
    }
    let values = |s: &[Series]| -> Vec<f64> {
        s.iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .collect()
    };
    let y_depth = value_axis("AbsRel", &values(&depth), height);
    let y_pose = value_axis("ATE (m)", &values(&pose), height);
    Figure {
        title: format!("{}: learning curve", d.run),
        width: FIGURE_WIDTH,
        rows: vec![
            FigureRow {
                height,
                charts: vec![ChartSpec {
                    title: "depth: AbsRel, median-scaled (lower is better)".into(),
                    x: x.clone(),
                    y: y_depth,
                    series: depth,
                    legend: LegendAt::Auto,
                    equal_aspect: false,
                }],
            },
            FigureRow {
                height,
                charts: vec![ChartSpec {
                    title: "pose: 5-frame snippet ATE, scale-aligned (lower is better)".into(),
                    x,
                    y: y_pose,
                    series: pose,
                    legend: LegendAt::Auto,
                    equal_aspect: false,
                }],
            },
        ],
    }
}

/// A top view (x right, z forward: the ground plane of camera coordinates) of a ground-truth
/// trajectory (black; none when empty) and a prediction (red), `size x size`, axes in `unit`,
/// one unit as long on both; circles mark the starts, squares the ends.
pub fn trajectory_figure(gt: &[[f64; 3]], pred: &[[f64; 3]], size: u32, unit: &str) -> Figure {
    let top = |p: &[[f64; 3]]| -> Vec<(f64, f64)> {
        p.iter()
            .filter(|p| p[0].is_finite() && p[2].is_finite())
            .map(|p| (p[0], p[2]))
            .collect()
    };
    let (g, p) = (top(gt), top(pred));
    let all: Vec<(f64, f64)> = g.iter().chain(&p).copied().collect();
    let (pw, ph) = super::plot::plot_size(size, size);
    let x = Axis::fit(
        &format!("x ({unit}), right"),
        all.iter().map(|v| v.0),
        0.06,
        None,
        ticks_for(pw),
        false,
    );
    let y = Axis::fit(
        &format!("z ({unit}), forward"),
        all.iter().map(|v| v.1),
        0.06,
        None,
        y_ticks_for(ph),
        false,
    );
    let mut series = Vec::new();
    let ends = |v: &[(f64, f64)], first: bool| {
        v.first()
            .filter(|_| first)
            .or(v.last().filter(|_| !first))
            .copied()
    };
    if !g.is_empty() {
        series.push(Series::new(
            "ground truth",
            g.clone(),
            [0, 0, 0],
            Stroke::Line {
                width: 2,
                alpha: 1.0,
            },
        ));
    }
    if !p.is_empty() {
        series.push(Series::new(
            "prediction",
            p.clone(),
            RED,
            Stroke::Line {
                width: 2,
                alpha: 1.0,
            },
        ));
    }
    let starts: Vec<(f64, f64)> = [ends(&g, true), ends(&p, true)]
        .into_iter()
        .flatten()
        .collect();
    let stops: Vec<(f64, f64)> = [ends(&g, false), ends(&p, false)]
        .into_iter()
        .flatten()
        .collect();
    if !starts.is_empty() {
        series.push(Series::new(
            "start",
            starts,
            [70, 70, 70],
            Stroke::Markers(Marker::Circle),
        ));
        series.push(Series::new(
            "end",
            stops,
            [70, 70, 70],
            Stroke::Markers(Marker::Square),
        ));
    }
    Figure {
        title: String::new(),
        width: size,
        rows: vec![FigureRow {
            height: size,
            charts: vec![ChartSpec {
                title: "trajectory, top view".into(),
                x,
                y,
                series,
                legend: LegendAt::Auto,
                equal_aspect: true,
            }],
        }],
    }
}

/// [`trajectory_figure`] in metres, drawn (`size` at least 160).
pub fn trajectory_plot(gt: &[[f64; 3]], pred: &[[f64; 3]], size: usize) -> Result<Picture> {
    trajectory_figure(gt, pred, size.max(160) as u32, "m").render()
}
