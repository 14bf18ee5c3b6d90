//! Charts a person reads: axes with ticks, numbers and units, a legend and titles, drawn with
//! `plotters` into a [`Picture`] (for PNG) or as SVG, the text in the embedded font
//! (`assets/fonts/cbw-plot-sans.ttf`, a subset of DejaVu Sans; see its README).
//!
//! A chart is first described as data ([`Figure`], [`ChartSpec`], [`Axis`], [`Series`]: what
//! is drawn, the axis ranges and the ticks), then drawn; tests check the description.

use std::{ops::Range, path::Path};

use plotters::{
    backend::{DrawingBackend, SVGBackend},
    chart::{ChartBuilder, SeriesLabelPosition},
    coord::{
        ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter},
        Shift,
    },
    drawing::{DrawingArea, IntoDrawingArea},
    element::{Circle, DashedPathElement, EmptyElement, PathElement, Rectangle},
    series::{DashedLineSeries, LineSeries},
    style::{register_font, Color, FontStyle, IntoFont, RGBColor, ShapeStyle, BLACK, WHITE},
};

use super::Picture;
use crate::error::{CbwError, Result};

use super::text::{FONT, FONT_FAMILY};

/// Registers the embedded font with plotters (once per process).
pub(crate) fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if register_font(FONT_FAMILY, FontStyle::Normal, FONT).is_err() {
            tracing::error!("the embedded plot font does not parse; pictures will lack text");
        }
    });
}

/// Pixel sizes of the text and of the areas around a chart's plot.
const FIGURE_TITLE_PX: f64 = 18.0;
const FIGURE_TITLE_STRIP: u32 = 30;
const CHART_TITLE_PX: f64 = 15.0;
const TICK_PX: f64 = 13.0;
const AXIS_DESC_PX: f64 = 14.0;
const LEGEND_PX: f64 = 13.0;
const X_LABEL_AREA: u32 = 42;
const Y_LABEL_AREA: u32 = 64;
const MARGIN: [u32; 4] = [6, 18, 6, 6]; // top, right, bottom, left

/// One axis: its label (with the unit), its range and the ticks drawn on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The label, e.g. `"step"` or `"ATE (m)"`.
    pub label: String,
    /// The low end.
    pub lo: f64,
    /// The high end.
    pub hi: f64,
    /// The ticks (with numbers and grid lines): multiples of `tick_step` within `lo..=hi`.
    pub ticks: Vec<f64>,
    /// The distance between ticks (1, 2 or 5 × 10^k).
    pub tick_step: f64,
}

impl Axis {
    /// `lo..=hi` with at most `max_ticks` ticks 1, 2 or 5 × 10^k apart (at least 1 apart where
    /// `integer`). An empty or reversed range is widened around its value.
    pub fn new(label: &str, lo: f64, hi: f64, max_ticks: usize, integer: bool) -> Axis {
        let (mut lo, mut hi) = if lo.is_finite() && hi.is_finite() {
            (lo.min(hi), lo.max(hi))
        } else {
            (0.0, 1.0)
        };
        if hi - lo <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
            let d = if integer || lo == 0.0 {
                1.0
            } else {
                lo.abs() * 0.1
            };
            lo -= d;
            hi += d;
        }
        let mut tick_step = nice_step(hi - lo, max_ticks.max(2), integer);
        let mut ticks = ticks_of(lo, hi, tick_step);
        // At least two numbers on an axis: a finer step while there are fewer.
        while ticks.len() < 2 && !(integer && tick_step <= 1.0) {
            tick_step = finer(tick_step);
            ticks = ticks_of(lo, hi, tick_step);
        }
        Axis {
            label: label.to_string(),
            lo,
            hi,
            ticks,
            tick_step,
        }
    }

    /// An axis over `values` (non-finite ones ignored) with `pad` of the span added on each
    /// side; `floor`: the low end never below it (e.g. 0 for values that cannot be negative).
    pub fn fit(
        label: &str,
        values: impl IntoIterator<Item = f64>,
        pad: f64,
        floor: Option<f64>,
        max_ticks: usize,
        integer: bool,
    ) -> Axis {
        let (lo, hi) = values
            .into_iter()
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if !(lo.is_finite() && hi.is_finite()) {
            return Axis::new(
                label,
                floor.unwrap_or(0.0),
                floor.unwrap_or(0.0) + 1.0,
                max_ticks,
                integer,
            );
        }
        let span = hi - lo;
        let (mut a, b) = (lo - pad * span, hi + pad * span);
        if let Some(f) = floor {
            a = a.max(f.min(lo));
        }
        Axis::new(label, a, b, max_ticks, integer)
    }

    /// The numbers written at the ticks.
    pub fn tick_labels(&self) -> Vec<String> {
        self.ticks
            .iter()
            .map(|v| format_tick(*v, self.tick_step))
            .collect()
    }
}

/// The multiples of `step` within `lo..=hi`.
fn ticks_of(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    (first..=last).map(|k| k as f64 * step + 0.0).collect()
}

/// The next smaller 1, 2 or 5 × 10^k step.
fn finer(step: f64) -> f64 {
    let mag = 10f64.powf(step.log10().floor());
    let m = (step / mag).round();
    if m >= 5.0 {
        2.0 * mag
    } else if m >= 2.0 {
        mag
    } else {
        0.5 * mag
    }
}

/// The smallest 1, 2 or 5 × 10^k step that puts at most `max_ticks` ticks into `span`.
fn nice_step(span: f64, max_ticks: usize, integer: bool) -> f64 {
    let raw = span / (max_ticks - 1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag);
    if integer {
        step.max(1.0)
    } else {
        step
    }
}

/// A tick's number with as many decimals as the tick step needs (`0.05` -> 2); steps below
/// 0.001 in scientific notation (`2e-4`, `1.5e-4`).
pub fn format_tick(v: f64, step: f64) -> String {
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    let decimals = |step: f64| {
        (0..=9)
            .find(|&d| {
                let s = step * 10f64.powi(d);
                (s - s.round()).abs() < 1e-6 * s.max(1.0)
            })
            .unwrap_or(9) as usize
    };
    if step < 1e-3 && v != 0.0 {
        let exp = v.abs().log10().floor() as i32;
        let mantissa = v / 10f64.powi(exp);
        let d = decimals(step / 10f64.powi(exp));
        return format!("{mantissa:.d$}e{exp}");
    }
    format!("{:.*}", decimals(step), v)
}

/// A short number for a label: 3 significant digits (`0.0213`, `1.25`, `312`).
pub fn format_value(v: f64) -> String {
    if !v.is_finite() {
        return "–".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.2e}");
    }
    let d = (2 - mag).max(0) as usize;
    let s = format!("{v:.d$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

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
fn samples(spec: &ChartSpec) -> Vec<(f64, f64)> {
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
fn corner_counts(spec: &ChartSpec, bw: f64, bh: f64) -> [(LegendAt, usize); 4] {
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
        .map(|l| super::text::text_size(l, LEGEND_PX).0)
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

/// A row of a figure: charts side by side, `height` pixels tall.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureRow {
    /// Pixels.
    pub height: u32,
    /// Side by side, equal widths.
    pub charts: Vec<ChartSpec>,
}

/// A figure: a title over rows of charts, `width` pixels wide.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// On top (e.g. the run's name); empty: none.
    pub title: String,
    /// Pixels.
    pub width: u32,
    /// Top to bottom.
    pub rows: Vec<FigureRow>,
}

fn draw_err<E: std::fmt::Display>(e: E) -> CbwError {
    CbwError::Invalid(format!("drawing a chart: {e}"))
}

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// A [`Axis`] as a plotters coordinate whose key points are exactly its ticks.
#[derive(Debug, Clone)]
struct TickRange(Axis);

impl Ranged for TickRange {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let t = (value - self.0.lo) / (self.0.hi - self.0.lo);
        (limit.0 as f64 + t * (limit.1 - limit.0) as f64).round() as i32
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.0.ticks.clone()
    }

    fn range(&self) -> Range<f64> {
        self.0.lo..self.0.hi
    }
}

impl ValueFormatter<f64> for TickRange {
    fn format_ext(&self, value: &f64) -> String {
        format_tick(*value, self.0.tick_step)
    }
}

impl Figure {
    /// Total height: the title strip and the rows.
    pub fn height(&self) -> u32 {
        let title = if self.title.is_empty() {
            0
        } else {
            FIGURE_TITLE_STRIP
        };
        title + self.rows.iter().map(|r| r.height).sum::<u32>()
    }

    /// Drawn into an RGB picture.
    pub fn render(&self) -> Result<Picture> {
        ensure_font();
        let (w, h) = (self.width.max(32), self.height().max(32));
        let mut rgb = vec![255u8; w as usize * h as usize * 3];
        {
            let root = super::text::Canvas::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(draw_err)?;
        }
        Ok(Picture {
            height: h as usize,
            width: w as usize,
            rgb,
        })
    }

    /// As an SVG document.
    pub fn to_svg(&self) -> Result<String> {
        ensure_font();
        let mut svg = String::new();
        {
            let root =
                SVGBackend::with_string(&mut svg, (self.width.max(32), self.height().max(32)))
                    .into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(draw_err)?;
        }
        Ok(svg)
    }

    /// Writes `path` (PNG) and the same figure as SVG next to it (`path` with `.svg`).
    pub fn save(&self, path: &Path) -> Result<()> {
        self.render()?.save(path)?;
        crate::io::write_atomic(&path.with_extension("svg"), self.to_svg()?.as_bytes())
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        root.fill(&WHITE).map_err(draw_err)?;
        let mut rest = if self.title.is_empty() {
            root.clone()
        } else {
            let (top, rest) = root.split_vertically(FIGURE_TITLE_STRIP);
            let style = (FONT_FAMILY, FIGURE_TITLE_PX).into_font().color(&BLACK);
            top.titled(&self.title, style).map_err(draw_err)?;
            rest
        };
        // The rows share what is left in proportion to their heights.
        let mut left = rest.dim_in_pixel().1;
        let mut weights: u32 = self.rows.iter().map(|r| r.height).sum();
        for (i, row) in self.rows.iter().enumerate() {
            let px = if i + 1 == self.rows.len() || weights == 0 {
                left
            } else {
                (left as u64 * row.height as u64 / weights as u64) as u32
            };
            let (area, below) = rest.split_vertically(px);
            if !row.charts.is_empty() {
                for (cell, spec) in area
                    .split_evenly((1, row.charts.len()))
                    .iter()
                    .zip(&row.charts)
                {
                    draw_chart(cell, spec)?;
                }
            }
            left -= px;
            weights -= row.height;
            rest = below;
        }
        Ok(())
    }
}

fn draw_chart<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, spec: &ChartSpec) -> Result<()> {
    let (w, h) = area.dim_in_pixel();
    let (pw, ph) = plot_size(w, h);
    let spec = if spec.equal_aspect {
        spec.equalised(pw, ph)
    } else {
        spec.clone()
    };
    let (spec, corner) = place_legend(&spec, pw, ph);
    let spec = if spec.equal_aspect {
        spec.equalised(pw, ph)
    } else {
        spec
    };
    let title_style = (FONT_FAMILY, CHART_TITLE_PX).into_font().color(&BLACK);
    let area = area.titled(&spec.title, title_style).map_err(draw_err)?;
    let mut chart = ChartBuilder::on(&area)
        .margin_top(MARGIN[0])
        .margin_right(MARGIN[1])
        .margin_bottom(MARGIN[2])
        .margin_left(MARGIN[3])
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(TickRange(spec.x.clone()), TickRange(spec.y.clone()))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc(spec.x.label.as_str())
        .y_desc(spec.y.label.as_str())
        .label_style((FONT_FAMILY, TICK_PX).into_font().color(&BLACK))
        .axis_desc_style((FONT_FAMILY, AXIS_DESC_PX).into_font().color(&BLACK))
        .bold_line_style(RGBColor(222, 222, 222))
        .light_line_style(WHITE.mix(0.0))
        .max_light_lines(0)
        .axis_style(RGBColor(80, 80, 80))
        .draw()
        .map_err(draw_err)?;
    let (x0, x1, y0, y1) = (spec.x.lo, spec.x.hi, spec.y.lo, spec.y.hi);
    let mut labelled = false;
    for s in &spec.series {
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| (x.clamp(x0, x1), y.clamp(y0, y1)))
            .collect();
        let colour = rgb(s.colour);
        let line = |width: u32, alpha: f64| ShapeStyle {
            color: colour.mix(alpha),
            filled: false,
            stroke_width: width,
        };
        let fill = colour.filled();
        let label = s.label.clone();
        labelled |= label.is_some();
        match s.stroke {
            Stroke::Line { width, alpha } => {
                let style = line(width, alpha.clamp(0.0, 1.0));
                let a = chart
                    .draw_series(LineSeries::new(pts, style))
                    .map_err(draw_err)?;
                if let Some(l) = label {
                    // The legend shows faint lines at full strength (it has no data behind it).
                    let shown = line(width.max(2), alpha.clamp(0.5, 1.0));
                    a.label(l)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], shown));
                }
            }
            Stroke::Dashed => {
                let style = line(2, 1.0);
                let a = chart
                    .draw_series(DashedLineSeries::new(pts, 8, 5, style))
                    .map_err(draw_err)?;
                if let Some(l) = label {
                    a.label(l).legend(move |(x, y)| {
                        DashedPathElement::new(vec![(x, y), (x + 22, y)], 6, 4, style)
                    });
                }
            }
            Stroke::Markers(m) | Stroke::LineMarkers(m) => {
                let with_line = matches!(s.stroke, Stroke::LineMarkers(_));
                if with_line {
                    chart
                        .draw_series(LineSeries::new(pts.clone(), line(2, 1.0)))
                        .map_err(draw_err)?;
                }
                let style = line(2, 1.0);
                let a = match m {
                    Marker::Circle => chart
                        .draw_series(
                            pts.iter()
                                .map(|p| EmptyElement::at(*p) + Circle::new((0, 0), 4, fill)),
                        )
                        .map_err(draw_err)?,
                    Marker::Square => chart
                        .draw_series(pts.iter().map(|p| {
                            EmptyElement::at(*p) + Rectangle::new([(-4, -4), (4, 4)], fill)
                        }))
                        .map_err(draw_err)?,
                };
                if let Some(l) = label {
                    let seg = if with_line {
                        vec![(-11, 0), (11, 0)]
                    } else {
                        vec![]
                    };
                    let a = a.label(l);
                    match m {
                        Marker::Circle => a.legend(move |(x, y)| {
                            EmptyElement::at((x + 11, y))
                                + PathElement::new(seg.clone(), style)
                                + Circle::new((0, 0), 4, fill)
                        }),
                        Marker::Square => a.legend(move |(x, y)| {
                            EmptyElement::at((x + 11, y))
                                + PathElement::new(seg.clone(), style)
                                + Rectangle::new([(-4, -4), (4, 4)], fill)
                        }),
                    };
                }
            }
        }
    }
    if labelled {
        let position = match corner {
            LegendAt::Auto | LegendAt::UpperRight => SeriesLabelPosition::UpperRight,
            LegendAt::UpperLeft => SeriesLabelPosition::UpperLeft,
            LegendAt::LowerRight => SeriesLabelPosition::LowerRight,
            LegendAt::LowerLeft => SeriesLabelPosition::LowerLeft,
        };
        chart
            .configure_series_labels()
            .position(position)
            .margin(8)
            .legend_area_size(28)
            .background_style(WHITE.mix(0.88))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT_FAMILY, LEGEND_PX).into_font().color(&BLACK))
            .draw()
            .map_err(draw_err)?;
    }
    Ok(())
}
