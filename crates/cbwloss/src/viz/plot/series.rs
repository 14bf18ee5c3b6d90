//! What a chart holds: series (markers, strokes), the chart's spec, and where its legend goes
//! (the corner with the fewest samples under it).

use super::*;

/// A point marker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// A filled circle.
    Circle,
    /// A filled square.
    Square,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stroke {
    /// A solid line `width` pixels wide; `alpha` below 1 draws it faint.
    Line {
        /// Pixels.
        width: u32,
        /// Opacity, 0..=1.
        alpha: f64,
    },
    /// A dashed line (reference values).
    Dashed,
    /// Markers at the points, no line.
    Markers(Marker),
    /// A 2-pixel line with markers at the points.
    LineMarkers(Marker),
}

/// One data series of a chart.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The legend's text (`None`: not in the legend).
    pub label: Option<String>,
    /// The points `(x, y)`, in x order; non-finite ones are skipped, and y values outside the
    /// axis are drawn at its edge.
    pub points: Vec<(f64, f64)>,
    /// RGB.
    pub colour: [u8; 3],
    /// How.
    pub stroke: Stroke,
}

impl Series {
    /// A series with a legend entry.
    pub fn new(label: &str, points: Vec<(f64, f64)>, colour: [u8; 3], stroke: Stroke) -> Self {
        Series {
            label: Some(label.to_string()),
            points,
            colour,
            stroke,
        }
    }
}

/// Where a chart's legend sits (inside the plot).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegendAt {
    /// Top right.
    UpperRight,
    /// Top left.
    UpperLeft,
    /// Bottom right.
    LowerRight,
    /// Bottom left.
    LowerLeft,
    /// The corner whose legend covers the fewest data ([`place_legend`], decided when drawn).
    Auto,
}

/// The series as points in plot fractions (0..1 on both axes; lines sampled along their
/// segments).
pub(super) fn samples(spec: &ChartSpec) -> Vec<(f64, f64)> {
    let (x, y) = (&spec.x, &spec.y);
    let (sx, sy) = ((x.hi - x.lo).max(1e-300), (y.hi - y.lo).max(1e-300));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for s in &spec.series {
        let p: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|p| ((p.0 - x.lo) / sx, (p.1.clamp(y.lo, y.hi) - y.lo) / sy))
            .collect();
        out.extend(&p);
        if !matches!(s.stroke, Stroke::Markers(_)) {
            // Up to 31 samples inside each segment, about 20 000 in all.
            let per = (20_000 / p.len().max(1)).clamp(1, 32);
            for w in p.windows(2) {
                for k in 1..per {
                    let t = k as f64 / per as f64;
                    out.push((
                        w[0].0 + (w[1].0 - w[0].0) * t,
                        w[0].1 + (w[1].1 - w[0].1) * t,
                    ));
                }
            }
        }
    }
    out
}

/// How many samples of the series fall under a `bw x bh` box (plot fractions) in each corner,
/// upper corners first, the right before the left.
pub(super) fn corner_counts(spec: &ChartSpec, bw: f64, bh: f64) -> [(LegendAt, usize); 4] {
    let samples = samples(spec);
    let count = |right: bool, upper: bool| {
        samples
            .iter()
            .filter(|(tx, ty)| {
                (if right { *tx >= 1.0 - bw } else { *tx <= bw })
                    && (if upper { *ty >= 1.0 - bh } else { *ty <= bh })
            })
            .count()
    };
    [
        (LegendAt::UpperRight, count(true, true)),
        (LegendAt::UpperLeft, count(false, true)),
        (LegendAt::LowerRight, count(true, false)),
        (LegendAt::LowerLeft, count(false, false)),
    ]
}

/// The legend corner whose box (40 % of the plot's width, 35 % of its height) covers the fewest
/// points of the chart's series (lines sampled along their segments); upper corners first, the
/// right before the left, on ties.
pub fn quietest_corner(spec: &ChartSpec) -> LegendAt {
    corner_counts(spec, 0.4, 0.35)
        .into_iter()
        .min_by_key(|c| c.1)
        .map_or(LegendAt::UpperRight, |c| c.0)
}

/// The legend's box in a `plot_w x plot_h` plot, as fractions of it (`None`: no legend).
pub fn legend_box(spec: &ChartSpec, plot_w: f64, plot_h: f64) -> Option<(f64, f64)> {
    let labels: Vec<&str> = spec
        .series
        .iter()
        .filter_map(|s| s.label.as_deref())
        .collect();
    let widest = labels
        .iter()
        .map(|l| crate::viz::text::text_size(l, LEGEND_PX).0)
        .max()?;
    // Margin, the symbol, the text, padding; one row per entry.
    let w = 8.0 + 28.0 + widest as f64 + 16.0;
    let h = 8.0 + labels.len() as f64 * (LEGEND_PX + 6.0) + 12.0;
    Some((w / plot_w.max(1.0), h / plot_h.max(1.0)))
}

/// Where the legend goes in a `plot_w x plot_h` plot: the given corner, or with
/// [`LegendAt::Auto`] the corner whose legend box covers the fewest data; when every corner's
/// would cover some, the upper one that covers fewer, with the y axis raised by the box's
/// height so that the legend sits in a band above the data.
pub fn place_legend(spec: &ChartSpec, plot_w: f64, plot_h: f64) -> (ChartSpec, LegendAt) {
    let Some((bw, bh)) = legend_box(spec, plot_w, plot_h) else {
        return (spec.clone(), LegendAt::UpperRight);
    };
    if spec.legend != LegendAt::Auto {
        return (spec.clone(), spec.legend);
    }
    let counts = corner_counts(spec, bw.min(1.0), bh.min(1.0));
    let best = counts
        .iter()
        .min_by_key(|c| c.1)
        .copied()
        .unwrap_or(counts[0]);
    if best.1 == 0 {
        return (spec.clone(), best.0);
    }
    let upper = if counts[1].1 < counts[0].1 {
        counts[1].0
    } else {
        counts[0].0
    };
    let band = bh.min(0.6);
    let y = &spec.y;
    let hi = y.hi + (y.hi - y.lo) * band / (1.0 - band);
    let raised = ChartSpec {
        y: Axis::new(&y.label, y.lo, hi, y_ticks_for(plot_h), false),
        ..spec.clone()
    };
    (raised, upper)
}

/// One chart: a title, two axes, the series and where the legend goes.
#[derive(Debug, Clone, PartialEq)]
pub struct ChartSpec {
    /// Above the plot.
    pub title: String,
    /// Horizontal axis.
    pub x: Axis,
    /// Vertical axis.
    pub y: Axis,
    /// Drawn in order (later on top).
    pub series: Vec<Series>,
    /// The legend's corner.
    pub legend: LegendAt,
    /// One unit is as long on both axes (the axes are widened to fit the plot's shape).
    pub equal_aspect: bool,
}

impl ChartSpec {
    /// The axes widened about their centres so that one unit has the same length on both in a
    /// `plot_w x plot_h` pixel plot (equal aspect); ticks recomputed, the same step on both.
    pub fn equalised(&self, plot_w: f64, plot_h: f64) -> ChartSpec {
        let (pw, ph) = (plot_w.max(1.0), plot_h.max(1.0));
        let per_px = ((self.x.hi - self.x.lo) / pw).max((self.y.hi - self.y.lo) / ph);
        let cx = (self.x.lo + self.x.hi) / 2.0;
        let cy = (self.y.lo + self.y.hi) / 2.0;
        let mut x = Axis::new(
            &self.x.label,
            cx - per_px * pw / 2.0,
            cx + per_px * pw / 2.0,
            ticks_for(pw),
            false,
        );
        let mut y = Axis::new(
            &self.y.label,
            cy - per_px * ph / 2.0,
            cy + per_px * ph / 2.0,
            y_ticks_for(ph),
            false,
        );
        // One step for both (the larger), so that the grid is made of squares.
        let step = x.tick_step.max(y.tick_step);
        for a in [&mut x, &mut y] {
            a.ticks = ticks_of(a.lo, a.hi, step);
            a.tick_step = step;
        }
        ChartSpec {
            x,
            y,
            ..self.clone()
        }
    }
}

/// At most one tick per ~70 pixels of a horizontal axis (3 at least).
pub fn ticks_for(pixels: f64) -> usize {
    ((pixels / 70.0) as usize).clamp(3, 12)
}

/// At most one tick per ~40 pixels of a vertical axis (3 at least).
pub fn y_ticks_for(pixels: f64) -> usize {
    ((pixels / 40.0) as usize).clamp(3, 12)
}

/// The plot's pixel size inside a `w x h` chart area (title, tick numbers and axis labels off).
pub fn plot_size(chart_w: u32, chart_h: u32) -> (f64, f64) {
    let title = CHART_TITLE_PX as u32 + 2 * 5;
    (
        chart_w.saturating_sub(Y_LABEL_AREA + MARGIN[1] + MARGIN[3]) as f64,
        chart_h.saturating_sub(title + X_LABEL_AREA + MARGIN[0] + MARGIN[2]) as f64,
    )
}
