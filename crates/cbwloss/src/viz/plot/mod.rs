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

mod axis;
mod series;

pub use axis::*;
pub use series::*;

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
