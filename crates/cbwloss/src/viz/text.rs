//! Text in bitmaps: the embedded font laid out with its advances, kerning and side bearings at
//! sub-pixel positions (ab_glyph), through a drawing backend that wraps plotters' bitmap one
//! and draws all of plotters' text (ticks, legends, titles) this way. (Plotters' own ab_glyph
//! text drops the side bearings and rounds each glyph's position, which spaces letters
//! unevenly: "b etter".)

use std::sync::OnceLock;

use ab_glyph::{point, Font, FontRef, Glyph, PxScale, ScaleFont};
use plotters::backend::BitMapBackend;
use plotters_backend::{
    text_anchor::{HPos, VPos},
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
};

/// The family name the embedded font is registered under (also what the SVG files name, so a
/// viewer without it falls back to its own sans-serif).
pub(crate) const FONT_FAMILY: &str = "sans-serif";
pub(crate) const FONT: &[u8] = include_bytes!("../../assets/fonts/cbw-plot-sans.ttf");

fn font() -> Option<&'static FontRef<'static>> {
    static F: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    F.get_or_init(|| FontRef::try_from_slice(FONT).ok())
        .as_ref()
}

/// The glyphs of `text` at `px` pixels (ascent to descent), positioned on a baseline at the
/// ascent (so that y = 0 is the top of the line), and the advance width.
fn layout(text: &str, px: f32) -> (Vec<Glyph>, f32) {
    let Some(font) = font() else {
        return (Vec::new(), 0.0);
    };
    let f = font.as_scaled(PxScale::from(px));
    let mut x = 0.0f32;
    let mut prev = None;
    let mut glyphs = Vec::with_capacity(text.len());
    for c in text.chars() {
        let id = f.glyph_id(c);
        if let Some(p) = prev {
            x += f.kern(p, id);
        }
        glyphs.push(id.with_scale_and_position(px, point(x, f.ascent())));
        x += f.h_advance(id);
        prev = Some(id);
    }
    (glyphs, x)
}

/// The size of `text` at `px` pixels: its advance width and the line's height (ascent to
/// descent), rounded up.
pub fn text_size(text: &str, px: f64) -> (u32, u32) {
    let (_, w) = layout(text, px as f32);
    let h = font()
        .map(|f| {
            let f = f.as_scaled(PxScale::from(px as f32));
            f.ascent() - f.descent()
        })
        .unwrap_or(px as f32);
    (w.ceil() as u32, h.ceil() as u32)
}

/// Plotters' RGB bitmap backend with this module's text.
pub(crate) struct Canvas<'a>(pub BitMapBackend<'a>);

impl<'a> Canvas<'a> {
    /// Draws into `rgb` (`w·h·3` bytes).
    pub fn with_buffer(rgb: &'a mut [u8], size: (u32, u32)) -> Self {
        Canvas(BitMapBackend::with_buffer(rgb, size))
    }
}

type Err<'a> = DrawingErrorKind<<BitMapBackend<'a> as DrawingBackend>::ErrorType>;

impl<'a> DrawingBackend for Canvas<'a> {
    type ErrorType = <BitMapBackend<'a> as DrawingBackend>::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), Err<'a>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), Err<'a>> {
        self.0.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Result<(), Err<'a>> {
        self.0.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), Err<'a>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), Err<'a>> {
        self.0.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), Err<'a>> {
        self.0.draw_path(path, style)
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), Err<'a>> {
        self.0.draw_circle(center, radius, style, fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), Err<'a>> {
        self.0.fill_polygon(vert, style)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), Err<'a>> {
        self.0.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<TStyle: BackendTextStyle>(
        &self,
        text: &str,
        style: &TStyle,
    ) -> Result<(u32, u32), Err<'a>> {
        Ok(text_size(text, style.size()))
    }

    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> Result<(), Err<'a>> {
        let colour = style.color();
        let Some(font) = font() else {
            return Ok(());
        };
        if colour.alpha == 0.0 {
            return Ok(());
        }
        let px = style.size() as f32;
        let (glyphs, _) = layout(text, px);
        let (w, h) = text_size(text, px as f64);
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0,
            HPos::Right => -(w as i32),
            HPos::Center => -(w as i32) / 2,
        };
        let dy = match anchor.v_pos {
            VPos::Top => 0,
            VPos::Center => -(h as i32) / 2,
            VPos::Bottom => -(h as i32),
        };
        let trans = style.transform();
        for g in glyphs {
            let Some(outline) = font.outline_glyph(g) else {
                continue;
            };
            let b = outline.px_bounds();
            let mut pixels = Vec::new();
            outline.draw(|x, y, cov| pixels.push((x, y, cov)));
            for (x, y, cov) in pixels {
                if cov <= 0.0 {
                    continue;
                }
                let (tx, ty) = trans.transform(
                    b.min.x as i32 + x as i32 + dx,
                    b.min.y as i32 + y as i32 + dy,
                );
                let c = BackendColor {
                    alpha: colour.alpha * cov.min(1.0) as f64,
                    rgb: colour.rgb,
                };
                self.0.draw_pixel((pos.0 + tx, pos.1 + ty), c)?;
            }
        }
        Ok(())
    }
}
