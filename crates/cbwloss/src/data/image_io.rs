//! Image files: RGB frames, 16-bit depth PNGs (KITTI convention, metres = value / 256) and
//! 8-bit masks. Every error names the file.

use std::path::Path;

use image::{ImageBuffer, Luma, Rgb};

use crate::error::{CbwError, Result};

/// An RGB image as planar f32 in [0, 1]: `[3, h, w]` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// Planar data, `3·h·w`.
    pub data: Vec<f32>,
}

fn image_err(path: &Path, e: impl std::fmt::Display) -> CbwError {
    CbwError::Image {
        path: path.to_path_buf(),
        message: format!("cannot read image: {e}"),
    }
}

fn write_err(path: &Path, e: impl std::fmt::Display) -> CbwError {
    CbwError::Image {
        path: path.to_path_buf(),
        message: format!("cannot write image: {e}"),
    }
}

/// Decodes an image file, strictly: a JPEG without its end-of-image marker (a truncated file,
/// which the decoder would otherwise complete with grey) is an error.
fn decode(path: &Path) -> Result<image::DynamicImage> {
    let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
    if bytes.starts_with(&[0xFF, 0xD8]) {
        // The EOI marker FF D9 ends a complete JPEG (some writers pad a few bytes after it).
        let tail = &bytes[bytes.len().saturating_sub(64)..];
        if !tail.windows(2).any(|w| w == [0xFF, 0xD9]) {
            return Err(image_err(
                path,
                "truncated JPEG (no end-of-image marker): the file is incomplete",
            ));
        }
    }
    image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| CbwError::io(path, e))?
        .decode()
        .map_err(|e| image_err(path, e))
}

fn decode_rgb8(path: &Path) -> Result<image::RgbImage> {
    Ok(decode(path)?.to_rgb8())
}

/// Encodes `img` as PNG (`path` names it in errors).
fn encode_png<P, C>(path: &Path, img: &ImageBuffer<P, C>) -> Result<Vec<u8>>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| write_err(path, e))?;
    Ok(bytes.into_inner())
}

/// Encodes `img` as PNG and writes it atomically (nothing under `path` unless complete).
fn save_png<P, C>(path: &Path, img: &ImageBuffer<P, C>) -> Result<()>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    crate::io::write_atomic(path, &encode_png(path, img)?)
}

/// Interleaved 8-bit RGB (`h·w·3`) as the bytes of a PNG file.
pub fn encode_png_rgb8(h: usize, w: usize, rgb: &[u8]) -> Result<Vec<u8>> {
    let path = Path::new("(in-memory PNG)");
    let img: ImageBuffer<Rgb<u8>, _> = ImageBuffer::from_raw(w as u32, h as u32, rgb.to_vec())
        .ok_or_else(|| write_err(path, "buffer size does not match the image size"))?;
    encode_png(path, &img)
}

fn planar(img: &image::RgbImage) -> RgbImage {
    planar_rgb8(img.height() as usize, img.width() as usize, img.as_raw())
}

/// Interleaved 8-bit RGB (`h·w·3`) as planar RGB in [0, 1], as images are read.
pub fn planar_rgb8(h: usize, w: usize, rgb: &[u8]) -> RgbImage {
    let mut data = vec![0.0f32; 3 * h * w];
    for (i, px) in rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            data[c * h * w + i] = px[c] as f32 / 255.0;
        }
    }
    RgbImage {
        height: h,
        width: w,
        data,
    }
}

/// Reads an image file (PNG or JPEG; grey, RGB or RGBA) as planar RGB.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(planar(&decode_rgb8(path)?))
}

/// Reads an image and resizes it (bilinear) to `h x w` when its size differs.
pub fn read_rgb_resized(path: &Path, h: usize, w: usize) -> Result<RgbImage> {
    let img = decode_rgb8(path)?;
    if (img.height() as usize, img.width() as usize) == (h, w) {
        return Ok(planar(&img));
    }
    let resized = image::imageops::resize(
        &img,
        w as u32,
        h as u32,
        image::imageops::FilterType::Triangle,
    );
    Ok(planar(&resized))
}

/// Reads the size `(h, w)` of an image without decoding it.
pub fn image_size(path: &Path) -> Result<(usize, usize)> {
    let (w, h) = image::ImageReader::open(path)
        .map_err(|e| CbwError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| CbwError::io(path, e))?
        .into_dimensions()
        .map_err(|e| image_err(path, e))?;
    Ok((h as usize, w as usize))
}

/// Writes interleaved 8-bit RGB (`h·w·3`) as PNG.
pub fn write_rgb8(path: &Path, h: usize, w: usize, rgb: &[u8]) -> Result<()> {
    let img: ImageBuffer<Rgb<u8>, _> = ImageBuffer::from_raw(w as u32, h as u32, rgb.to_vec())
        .ok_or_else(|| write_err(path, "buffer size does not match the image size"))?;
    save_png(path, &img)
}

/// Writes an 8-bit single-channel image (`h·w`) as PNG.
pub fn write_gray8(path: &Path, h: usize, w: usize, data: &[u8]) -> Result<()> {
    let img: ImageBuffer<Luma<u8>, _> = ImageBuffer::from_raw(w as u32, h as u32, data.to_vec())
        .ok_or_else(|| write_err(path, "buffer size does not match the image size"))?;
    save_png(path, &img)
}

/// Largest depth a 16-bit PNG can hold (65535 / 256 m).
pub const MAX_PNG_DEPTH: f32 = 65535.0 / 256.0;

/// Writes depth in metres (`h·w`) as a 16-bit PNG, value = round(depth·256), 0 = no depth.
/// Depths beyond [`MAX_PNG_DEPTH`] are stored as 0 (invalid).
pub fn write_depth16(path: &Path, h: usize, w: usize, depth: &[f32]) -> Result<()> {
    let data: Vec<u16> = depth
        .iter()
        .map(|&d| {
            if d.is_finite() && d > 0.0 && d <= MAX_PNG_DEPTH {
                (d * 256.0).round() as u16
            } else {
                0
            }
        })
        .collect();
    let img: ImageBuffer<Luma<u16>, _> = ImageBuffer::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| write_err(path, "buffer size does not match the image size"))?;
    save_png(path, &img)
}

/// Reads a 16-bit depth PNG: metres = value / 256 (0 = no depth). Returns `(h, w, depth)`.
pub fn read_depth16(path: &Path) -> Result<(usize, usize, Vec<f32>)> {
    let img = decode(path)?;
    let img = match img {
        image::DynamicImage::ImageLuma16(i) => i,
        other => {
            return Err(image_err(
                path,
                format!(
                    "expected a 16-bit single-channel depth PNG, found {:?}",
                    other.color()
                ),
            ))
        }
    };
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((
        h,
        w,
        img.as_raw().iter().map(|&v| v as f32 / 256.0).collect(),
    ))
}

/// Reads an 8-bit mask: true where the value is above 127. Returns `(h, w, mask)`.
pub fn read_mask(path: &Path) -> Result<(usize, usize, Vec<bool>)> {
    let img = decode(path)?.to_luma8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    Ok((h, w, img.as_raw().iter().map(|&v| v > 127).collect()))
}
