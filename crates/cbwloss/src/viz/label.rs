//! Labelled composites: a title strip above each panel, a colour bar with its range and unit
//! below the colour-mapped ones, panels in rows that line up.

use plotters::{
    drawing::IntoDrawingArea,
    element::Rectangle,
    style::{
        text_anchor::{HPos, Pos, VPos},
        Color, IntoFont, RGBColor, TextStyle, BLACK,
    },
};

use super::{
    text::{Canvas, FONT_FAMILY},
    Picture,
};

/// Text size of titles and colour bars, pixels.
pub const LABEL_PX: f64 = 12.0;
/// One line of label text, pixels.
pub const LINE_PX: usize = 15;
/// Padding above and below a strip's text.
const PAD: usize = 2;
/// Composite panels narrower than this are scaled up (nearest neighbour, by a whole factor up
/// to 4), so that their titles fit in few lines.
pub const MIN_PANEL_WIDTH: usize = 240;

/// The width of `text` in pixels at the label size.
pub fn text_width(text: &str) -> usize {
    super::text::text_size(text, LABEL_PX).0 as usize
}

/// `text` broken into lines at most `width` pixels wide (at spaces; a word wider than the line
/// is cut).
pub fn wrap(text: &str, width: usize) -> Vec<String> {
    let width = width.max(LABEL_PX as usize);
    let mut lines = Vec::new();
    let mut line = String::new();
    for word in text.split_whitespace() {
        let candidate = if line.is_empty() {
            word.to_string()
        } else {
            format!("{line} {word}")
        };
        if text_width(&candidate) <= width {
            line = candidate;
            continue;
        }
        if !line.is_empty() {
            lines.push(std::mem::take(&mut line));
        }
        // A word alone wider than the line: cut it.
        let mut rest = word.to_string();
        while text_width(&rest) > width && rest.chars().count() > 1 {
            let mut cut = rest.chars().count() - 1;
            while cut > 1 && text_width(&rest.chars().take(cut).collect::<String>()) > width {
                cut -= 1;
            }
            lines.push(rest.chars().take(cut).collect());
            rest = rest.chars().skip(cut).collect();
        }
        line = rest;
    }
    if !line.is_empty() || lines.is_empty() {
        lines.push(line);
    }
    lines
}

fn style() -> TextStyle<'static> {
    (FONT_FAMILY, LABEL_PX).into_font().color(&BLACK)
}

/// A white strip `width` wide holding `lines` centred, `n_lines` tall (at least the lines).
fn text_strip(width: usize, lines: &[String], n_lines: usize) -> Picture {
    let n = n_lines.max(lines.len());
    let height = n * LINE_PX + 2 * PAD;
    let mut rgb = vec![255u8; width * height * 3];
    if width > 0 {
        let root = Canvas::with_buffer(&mut rgb, (width as u32, height as u32)).into_drawing_area();
        let style = style().pos(Pos::new(HPos::Center, VPos::Top));
        for (i, l) in lines.iter().enumerate() {
            let y = (PAD + i * LINE_PX) as i32;
            // Drawing text into a buffer cannot fail but for a missing font (then: no text).
            let _ = root.draw_text(l, &style, ((width / 2) as i32, y));
        }
        let _ = root.present();
    }
    Picture { height, width, rgb }
}

/// A colour bar: the colour map from the low end to the high end, the values at its two ends
/// and a label (what and the unit).
#[derive(Debug, Clone)]
pub struct ColourBar {
    /// The colour map, 0..1.
    pub map: fn(f32) -> [u8; 3],
    /// Text at the low end.
    pub lo: String,
    /// Text at the high end.
    pub hi: String,
    /// What the colours mean, e.g. `"AbsRel error"`.
    pub label: String,
}

impl ColourBar {
    /// A bar with these end texts.
    pub fn new(map: fn(f32) -> [u8; 3], lo: &str, hi: &str, label: &str) -> Self {
        ColourBar {
            map,
            lo: lo.to_string(),
            hi: hi.to_string(),
            label: label.to_string(),
        }
    }

    /// A linear map from `lo` to `hi` (3 significant digits at the ends; values beyond the
    /// ends are drawn at the ends, so the high end reads `≥ hi` where `open_top`).
    pub fn linear(map: fn(f32) -> [u8; 3], lo: f64, hi: f64, open_top: bool, label: &str) -> Self {
        let hi_text = super::plot::format_value(hi);
        Self::new(
            map,
            &super::plot::format_value(lo),
            &if open_top {
                format!("≥{hi_text}")
            } else {
                hi_text
            },
            label,
        )
    }

    /// The bar of [`Picture::from_depth_scaled`]`(.., disparity_top)`: disparity from 0 (far,
    /// dark) to `disparity_top` (the depth `1/disparity_top` and closer, bright), in `unit`.
    pub fn depth(disparity_top: f32, unit: &str) -> Self {
        let near = if disparity_top > 0.0 && disparity_top.is_finite() {
            format!("≤{}", super::plot::format_value(1.0 / disparity_top as f64))
        } else {
            "–".into()
        };
        Self::new(
            super::magma,
            "∞",
            &near,
            &format!("depth ({unit}), brighter = closer"),
        )
    }

    fn label_lines(&self, width: usize) -> Vec<String> {
        wrap(&self.label, width.saturating_sub(4))
    }

    /// The bar as a strip `width` wide: the gradient between its end values, the label below
    /// (`label_lines` lines tall at least).
    fn strip(&self, width: usize, label_lines: usize) -> Picture {
        let lines = self.label_lines(width);
        let bar_h = LINE_PX + PAD;
        let mut rgb = vec![255u8; width * bar_h * 3];
        if width > 0 {
            let root =
                Canvas::with_buffer(&mut rgb, (width as u32, bar_h as u32)).into_drawing_area();
            let (lo_w, hi_w) = (text_width(&self.lo), text_width(&self.hi));
            let y = PAD as i32;
            let left = style().pos(Pos::new(HPos::Left, VPos::Top));
            let right = style().pos(Pos::new(HPos::Right, VPos::Top));
            let _ = root.draw_text(&self.lo, &left, (3, y));
            let _ = root.draw_text(&self.hi, &right, (width as i32 - 3, y));
            let (x0, x1) = (3 + lo_w as i32 + 5, width as i32 - 3 - hi_w as i32 - 5);
            let (y0, y1) = (PAD as i32 + 3, PAD as i32 + LINE_PX as i32 - 3);
            if x1 > x0 + 4 {
                for x in x0..x1 {
                    let c = (self.map)((x - x0) as f32 / (x1 - x0 - 1).max(1) as f32);
                    let _ = root.draw(&Rectangle::new(
                        [(x, y0), (x + 1, y1)],
                        RGBColor(c[0], c[1], c[2]).filled(),
                    ));
                }
                let _ = root.draw(&Rectangle::new(
                    [(x0 - 1, y0 - 1), (x1, y1)],
                    RGBColor(120, 120, 120),
                ));
            }
            let _ = root.present();
        }
        let bar = Picture {
            height: bar_h,
            width,
            rgb,
        };
        concat_vertical(&[bar, text_strip(width, &lines, label_lines)])
    }
}

/// The height of a colour bar's strip with `label_lines` lines of label.
fn bar_height(label_lines: usize) -> usize {
    LINE_PX + PAD + label_lines * LINE_PX + 2 * PAD
}

/// Pictures one above the other with no gap (left-aligned; white where narrower).
fn concat_vertical(parts: &[Picture]) -> Picture {
    let w = parts.iter().map(|p| p.width).max().unwrap_or(0);
    let h: usize = parts.iter().map(|p| p.height).sum();
    let mut rgb = vec![255u8; w * h * 3];
    let mut y0 = 0;
    for p in parts {
        for y in 0..p.height {
            let dst = (y0 + y) * w * 3;
            rgb[dst..dst + p.width * 3]
                .copy_from_slice(&p.rgb[y * p.width * 3..(y + 1) * p.width * 3]);
        }
        y0 += p.height;
    }
    Picture {
        height: h,
        width: w,
        rgb,
    }
}

impl Picture {
    /// The picture with `title` in a white strip above it (wrapped to the picture's width).
    pub fn titled(&self, title: &str) -> Picture {
        self.titled_lines(title, 1)
    }

    /// [`Picture::titled`] with a strip at least `lines` lines tall (to line up a row).
    pub fn titled_lines(&self, title: &str, lines: usize) -> Picture {
        let text = wrap(title, self.width.saturating_sub(4));
        concat_vertical(&[text_strip(self.width, &text, lines), self.clone()])
    }

    /// The picture with `bar` below it.
    pub fn with_colour_bar(&self, bar: &ColourBar) -> Picture {
        self.with_colour_bar_lines(bar, 1)
    }

    fn with_colour_bar_lines(&self, bar: &ColourBar, lines: usize) -> Picture {
        concat_vertical(&[self.clone(), bar.strip(self.width, lines)])
    }

    /// The picture inside a 1-pixel grey frame (2 pixels wider and taller), so that white
    /// content stays apart from a white background.
    pub fn framed(&self) -> Picture {
        let (h, w) = (self.height + 2, self.width + 2);
        let mut rgb = vec![150u8; h * w * 3];
        for y in 0..self.height {
            let dst = ((y + 1) * w + 1) * 3;
            rgb[dst..dst + self.width * 3]
                .copy_from_slice(&self.rgb[y * self.width * 3..(y + 1) * self.width * 3]);
        }
        Picture {
            height: h,
            width: w,
            rgb,
        }
    }

    /// Each pixel repeated `k x k` times.
    pub fn upscale(&self, k: usize) -> Picture {
        let k = k.max(1);
        if k == 1 {
            return self.clone();
        }
        let (h, w) = (self.height * k, self.width * k);
        let mut rgb = Vec::with_capacity(h * w * 3);
        for y in 0..h {
            for x in 0..w {
                let i = ((y / k) * self.width + x / k) * 3;
                rgb.extend_from_slice(&self.rgb[i..i + 3]);
            }
        }
        Picture {
            height: h,
            width: w,
            rgb,
        }
    }
}

/// One panel of a composite: a picture, its title, and its colour bar when colour-mapped.
#[derive(Debug, Clone)]
pub struct Panel {
    /// Above the picture.
    pub title: String,
    /// The data.
    pub picture: Picture,
    /// Below the picture.
    pub bar: Option<ColourBar>,
}

impl Panel {
    /// A panel without a colour bar.
    pub fn new(title: impl Into<String>, picture: Picture) -> Self {
        Panel {
            title: title.into(),
            picture,
            bar: None,
        }
    }

    /// With a colour bar.
    pub fn with_bar(mut self, bar: ColourBar) -> Self {
        self.bar = Some(bar);
        self
    }

    /// The per-pixel AbsRel error map (`h·w`, black 0, white >= 0.5) with its colour bar,
    /// titled `title`.
    pub fn abs_rel_error(title: impl Into<String>, h: usize, w: usize, err: &[f32]) -> Self {
        Panel::new(title, Picture::from_scalar(h, w, err, 0.0, 0.5, super::hot)).with_bar(
            ColourBar::linear(super::hot, 0.0, 0.5, true, "AbsRel |gt − d| / gt"),
        )
    }
}

/// The whole factor that brings `width` to [`MIN_PANEL_WIDTH`] (1 to 4).
pub fn panel_scale(width: usize) -> usize {
    MIN_PANEL_WIDTH.div_ceil(width.max(1)).clamp(1, 4)
}

/// Panels in rows of `columns` (the last row filled with white), each framed in grey, titled
/// above and with its colour bar below; within a row the title strips and the bar strips have
/// one height, so the pictures line up. Pictures narrower than [`MIN_PANEL_WIDTH`] are scaled
/// up by one whole factor for all.
pub fn composite(panels: &[Panel], columns: usize) -> Picture {
    let columns = columns.max(1);
    let k = panels
        .iter()
        .map(|p| panel_scale(p.picture.width))
        .min()
        .unwrap_or(1);
    let rows: Vec<Picture> = panels
        .chunks(columns)
        .map(|row| {
            let pics: Vec<Picture> = row.iter().map(|p| p.picture.upscale(k).framed()).collect();
            let title_lines = row
                .iter()
                .zip(&pics)
                .map(|(p, pic)| wrap(&p.title, pic.width.saturating_sub(4)).len())
                .max()
                .unwrap_or(1);
            let bar_lines = row
                .iter()
                .zip(&pics)
                .filter_map(|(p, pic)| p.bar.as_ref().map(|b| b.label_lines(pic.width).len()))
                .max();
            let mut parts: Vec<Picture> = row
                .iter()
                .zip(&pics)
                .map(|(p, pic)| {
                    let mut out = pic.titled_lines(&p.title, title_lines);
                    if let Some(n) = bar_lines {
                        out = match &p.bar {
                            Some(b) => out.with_colour_bar_lines(b, n),
                            // A blank strip as tall as the others' bars.
                            None => {
                                let h = bar_height(n);
                                let blank = Picture {
                                    height: h,
                                    width: pic.width,
                                    rgb: vec![255; h * pic.width * 3],
                                };
                                concat_vertical(&[out, blank])
                            }
                        };
                    }
                    out
                })
                .collect();
            while parts.len() < columns {
                let like = &parts[0];
                parts.push(Picture {
                    height: like.height,
                    width: like.width,
                    rgb: vec![255; like.height * like.width * 3],
                });
            }
            Picture::hstack(&parts)
        })
        .collect();
    Picture::vstack(&rows)
}
