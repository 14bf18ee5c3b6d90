//! Video files. H.264 in MP4 / MOV (what dashcams and phones record) is decoded in-process:
//! `re_mp4` reads the container, `rust_h264` decodes the pictures, both pure Rust. Other
//! containers and codecs (HEVC, AV1, MPEG-TS, AVI, ...) and any file the in-process path cannot
//! read go to `ffmpeg` when it is on PATH.
//!
//! Frames come out in display order and are converted to RGB as ffmpeg converts them by
//! default: the colour matrix the stream signals (BT.709, BT.2020, else BT.601), its range
//! (limited unless flagged full), each chroma sample repeated over its 2x2 (4:2:0) or 2x1
//! (4:2:2) pixels. Measured on x264 streams: the same Y'CbCr planes as ffmpeg, byte for byte,
//! and RGB within 3 levels of ffmpeg's (its fixed-point rounding; see the tests' fixtures).

use std::io::{Read, Seek, SeekFrom};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use crate::error::{CbwError, Result};

/// True when the path names a video file by its extension.
pub fn is_video(p: &Path) -> bool {
    matches!(
        p.extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase())
            .as_deref(),
        Some("mp4" | "avi" | "mov" | "mkv" | "webm" | "m4v")
    )
}

fn video_err(video: &Path, what: impl std::fmt::Display) -> CbwError {
    CbwError::Dataset(format!("{}: {what}", video.display()))
}

/// How a stream's Y'CbCr samples become RGB.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Colour {
    /// Luma weights of red and blue (BT.601: 0.299, 0.114; BT.709: 0.2126, 0.0722).
    pub kr: f32,
    /// See `kr`.
    pub kb: f32,
    /// Full range (0-255 at 8 bits) rather than limited (16-235 luma, 16-240 chroma).
    pub full_range: bool,
    /// Bits per sample (8 or 10).
    pub bit_depth: u8,
}

impl Colour {
    /// From the SPS's VUI: `matrix_coefficients` 1 is BT.709, 9 and 10 BT.2020, anything else
    /// (5, 6, or 2 = unspecified) BT.601, as ffmpeg treats an unspecified matrix.
    pub fn from_vui(matrix: u8, full_range: bool, bit_depth: u8) -> Colour {
        let (kr, kb) = match matrix {
            1 => (0.2126, 0.0722),
            9 | 10 => (0.2627, 0.0593),
            _ => (0.299, 0.114),
        };
        Colour {
            kr,
            kb,
            full_range,
            bit_depth,
        }
    }
}

/// One decoded picture, cropped to the display size, in display order.
#[derive(Debug, Clone)]
pub struct VideoFrame {
    /// The frame's number among those kept, from 1 (as ffmpeg numbers `%06d.png`).
    pub number: usize,
    /// Display time, seconds from the first frame.
    pub seconds: f64,
    /// Height in pixels.
    pub height: usize,
    /// Width in pixels.
    pub width: usize,
    /// Luma, `height x width` samples (two bytes each, little-endian, above 8 bits).
    pub y: Vec<u8>,
    /// Cb, `chroma_height x chroma_width` samples.
    pub u: Vec<u8>,
    /// Cr, as `u`.
    pub v: Vec<u8>,
    /// Chroma plane size `(height, width)`.
    pub chroma: (usize, usize),
    /// How the samples become RGB.
    pub colour: Colour,
}

impl VideoFrame {
    fn sample(&self, plane: &[u8], i: usize) -> f32 {
        if self.colour.bit_depth > 8 {
            let v = u16::from_le_bytes([plane[2 * i], plane[2 * i + 1]]);
            v as f32 / (1u32 << (self.colour.bit_depth - 8)) as f32
        } else {
            plane[i] as f32
        }
    }

    /// Interleaved 8-bit RGB, `height x width x 3`.
    pub fn rgb8(&self) -> Vec<u8> {
        let (h, w) = (self.height, self.width);
        let (ch, cw) = self.chroma;
        let Colour { kr, kb, .. } = self.colour;
        let kg = 1.0 - kr - kb;
        // Limited range: luma 16-235 and chroma 16-240 (about 128) span 0-255 and +-127.5.
        let (y0, ys, cs) = if self.colour.full_range {
            (0.0, 1.0, 1.0)
        } else {
            (16.0, 255.0 / 219.0, 255.0 / 224.0)
        };
        let (sx, sy) = (usize::from(cw < w), usize::from(ch < h));
        let mut out = vec![0u8; h * w * 3];
        for y in 0..h {
            let cy = (y >> sy).min(ch.saturating_sub(1));
            for x in 0..w {
                let cx = (x >> sx).min(cw.saturating_sub(1));
                let luma = (self.sample(&self.y, y * w + x) - y0) * ys;
                let cb = (self.sample(&self.u, cy * cw + cx) - 128.0) * cs;
                let cr = (self.sample(&self.v, cy * cw + cx) - 128.0) * cs;
                let r = luma + 2.0 * (1.0 - kr) * cr;
                let b = luma + 2.0 * (1.0 - kb) * cb;
                let g =
                    luma - (2.0 * (1.0 - kb) * kb / kg) * cb - (2.0 * (1.0 - kr) * kr / kg) * cr;
                let px = &mut out[(y * w + x) * 3..(y * w + x) * 3 + 3];
                for (o, v) in px.iter_mut().zip([r, g, b]) {
                    *o = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        }
        out
    }

    /// Planar RGB in [0, 1] (`3·h·w`), as images are read for the networks.
    pub fn rgb(&self) -> super::image_io::RgbImage {
        super::image_io::planar_rgb8(self.height, self.width, &self.rgb8())
    }
}

/// What [`probe`] found in a video file.
pub enum Probe {
    /// An H.264 track in an MP4 / MOV file: decoded in-process.
    H264(H264Video),
    /// Anything else, with the reason: for ffmpeg.
    Other(String),
}

/// The H.264 video track of an MP4 / MOV file, opened for in-process decoding. The container's
/// index is read at open; the samples are read one at a time as they are decoded.
pub struct H264Video {
    path: PathBuf,
    file: std::fs::File,
    /// The samples in decode order.
    samples: Vec<re_mp4::Sample>,
    /// The `avcC` record (SPS, PPS, NAL length size).
    config: Vec<u8>,
    length_size: usize,
    colour: Colour,
    timescale: u64,
    size: (usize, usize),
    /// Display times (composition timestamps, in `timescale` units), sorted.
    display: Vec<i64>,
}

/// Runs `f`, turning a panic of a decoding crate on a malformed file into `None` (the panic
/// message is printed by the panic hook).
fn no_panic<T>(f: impl FnOnce() -> T) -> Option<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).ok()
}

/// Looks into `video`: an H.264 track in an MP4 / MOV container is opened for in-process
/// decoding, anything else is described for ffmpeg. Errors: the file cannot be opened or read.
pub fn probe(video: &Path) -> Result<Probe> {
    let mut file = std::fs::File::open(video).map_err(|e| CbwError::io(video, e))?;
    let len = file.metadata().map_err(|e| CbwError::io(video, e))?.len();
    let mut head = [0u8; 8];
    if len < 8 || file.read_exact(&mut head).is_err() || &head[4..8] != b"ftyp" {
        return Ok(Probe::Other(
            "not an MP4 / MOV file (it does not start with an `ftyp` box)".into(),
        ));
    }
    file.seek(SeekFrom::Start(0))
        .map_err(|e| CbwError::io(video, e))?;
    let mut reader = std::io::BufReader::new(file);
    let mp4 = match no_panic(|| re_mp4::Mp4::read(&mut reader, len)) {
        Some(Ok(m)) => m,
        Some(Err(e)) => {
            return Ok(Probe::Other(format!(
                "its MP4 boxes do not read: the file is cut short or damaged ({e})"
            )))
        }
        None => {
            return Ok(Probe::Other(
                "its MP4 boxes do not read: the file is cut short or damaged".into(),
            ))
        }
    };
    let Some(track) = mp4
        .tracks()
        .values()
        .find(|t| t.kind == Some(re_mp4::TrackKind::Video))
    else {
        return Ok(Probe::Other("no video track".into()));
    };
    let codec = track.codec_string(&mp4).unwrap_or_else(|| "unknown".into());
    if !(codec.starts_with("avc1") || codec.starts_with("avc3")) {
        return Ok(Probe::Other(format!(
            "its video is `{codec}`, not H.264 (avc1)"
        )));
    }
    let Some(config) = track.raw_codec_config(&mp4) else {
        return Ok(Probe::Other("its H.264 track has no avcC record".into()));
    };
    let parsed = match rust_h264::nal::parse_avcc_config(&config) {
        Ok(c) => c,
        Err(e) => return Ok(Probe::Other(format!("its avcC record does not read ({e})"))),
    };
    let length_size = parsed.length_size;
    let Some(sps) = parsed.sps_nals.first() else {
        return Ok(Probe::Other("its avcC record holds no SPS".into()));
    };
    let info = match rust_h264::nal::parse_sps_info(sps) {
        Ok(i) => i,
        Err(e) => return Ok(Probe::Other(format!("its SPS does not read ({e})"))),
    };
    // 4:4:4 (and lossless coding, which only the 4:4:4 profiles carry) and depths above 10
    // bits are not decoded in-process.
    if info.chroma_format == 3 || matches!(info.profile, 44 | 244) {
        return Ok(Probe::Other(format!(
            "its H.264 is 4:4:4 (profile {})",
            info.profile
        )));
    }
    if info.bit_depth_luma > 10 || info.bit_depth_chroma != info.bit_depth_luma {
        return Ok(Probe::Other(format!(
            "its H.264 has {}-bit luma and {}-bit chroma",
            info.bit_depth_luma, info.bit_depth_chroma
        )));
    }
    let samples = track.samples.clone();
    if samples.is_empty() {
        return Ok(Probe::Other("its video track has no frames".into()));
    }
    if let Some((i, s)) = samples
        .iter()
        .enumerate()
        .find(|(_, s)| s.offset.checked_add(s.size).is_none_or(|end| end > len))
    {
        return Ok(Probe::Other(format!(
            "the file is cut short: frame {} of {} lies past its end (bytes {}+{} of {len})",
            i + 1,
            samples.len(),
            s.offset,
            s.size
        )));
    }
    let mut display: Vec<i64> = samples.iter().map(|s| s.composition_timestamp).collect();
    display.sort_unstable();
    if display.windows(2).any(|w| w[0] == w[1]) {
        return Ok(Probe::Other(
            "two of its frames have the same display time".into(),
        ));
    }
    Ok(Probe::H264(H264Video {
        path: video.to_path_buf(),
        file: reader.into_inner(),
        samples,
        config,
        length_size,
        colour: Colour::from_vui(info.matrix, info.full_range, info.bit_depth_luma as u8),
        timescale: track.timescale.max(1),
        size: (info.height as usize, info.width as usize),
        display,
    }))
}

impl H264Video {
    /// Frames in the track.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Always false (a track without frames is not opened).
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Display size `(height, width)` in pixels, from the SPS (its cropping applied).
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Mean frames per second over the track (0 for a single frame).
    pub fn frame_rate(&self) -> f64 {
        let n = self.display.len();
        if n < 2 {
            return 0.0;
        }
        let span = (self.display[n - 1] - self.display[0]) as f64 / self.timescale as f64;
        (n - 1) as f64 / span
    }

    /// The display-order indices of the frames kept at `fps` frames per second: for each time
    /// `k / fps` from the first frame to the last, the frame nearest to it (the earlier on a tie), each
    /// frame at most once. A rate at or above the video's keeps every frame (ffmpeg's `fps`
    /// filter would repeat frames, which training must not see: they do not move). `None`:
    /// every frame.
    pub fn keep(&self, fps: Option<f64>) -> Vec<usize> {
        let n = self.display.len();
        let Some(fps) = fps else {
            return (0..n).collect();
        };
        let t = |i: usize| (self.display[i] - self.display[0]) as f64 / self.timescale as f64;
        let end = t(n - 1);
        let mut kept: Vec<usize> = Vec::new();
        let mut i = 0;
        for k in 0.. {
            let target = k as f64 / fps;
            if target > end + 1e-9 {
                break;
            }
            while i + 1 < n && (t(i + 1) - target).abs() < (t(i) - target).abs() {
                i += 1;
            }
            if kept.last() != Some(&i) {
                kept.push(i);
            }
        }
        kept
    }

    /// Decodes the track and calls `f` with each frame kept at `fps` (see [`H264Video::keep`]),
    /// in display order; `f` may stop the decoding early. Returns the number of frames given to
    /// `f`. Errors: a sample that cannot be read or decoded (naming the file and the frame),
    /// `f`'s error.
    pub fn decode(
        &mut self,
        fps: Option<f64>,
        mut f: impl FnMut(VideoFrame) -> Result<ControlFlow<()>>,
    ) -> Result<usize> {
        let number: std::collections::HashMap<i64, usize> = self
            .keep(fps)
            .iter()
            .enumerate()
            .map(|(j, &i)| (self.display[i], j + 1))
            .collect();
        let path = &self.path;
        let total = self.samples.len();
        let decode_err = |i: usize, e: &dyn std::fmt::Display| {
            video_err(
                path,
                format!(
                    "frame {} of {total} (in decode order) does not decode: {e}",
                    i + 1
                ),
            )
        };
        let avcc = rust_h264::nal::parse_avcc_config(&self.config)
            .map_err(|e| video_err(path, format!("its avcC record does not read ({e})")))?;
        let mut decoder = rust_h264::decoder::OrderedDecoder::<i64>::new();
        for nal in avcc.sps_nals.iter().chain(avcc.pps_nals.iter()) {
            decoder
                .decode_nal_with_meta(nal, i64::MIN)
                .map_err(|e| video_err(path, format!("its SPS / PPS do not decode ({e})")))?;
        }
        let (t0, timescale, colour) = (self.display[0], self.timescale, self.colour);
        let mut given = 0usize;
        let mut buf = Vec::new();
        // One pass per sample in decode order, then one for the pictures the decoder holds
        // back for reordering.
        for i in 0..=total {
            let mut pictures = Vec::new();
            if let Some(s) = self.samples.get(i) {
                buf.resize(s.size as usize, 0);
                self.file
                    .seek(SeekFrom::Start(s.offset))
                    .and_then(|_| self.file.read_exact(&mut buf))
                    .map_err(|e| CbwError::io(path, e))?;
                for nal in rust_h264::nal::parse_avcc(&buf, self.length_size) {
                    match no_panic(|| decoder.decode_nal_with_meta(&nal, s.composition_timestamp)) {
                        Some(Ok(p)) => pictures.extend(p),
                        Some(Err(e)) => return Err(decode_err(i, &e)),
                        None => return Err(decode_err(i, &"the decoder panicked")),
                    }
                }
            } else {
                pictures = no_panic(|| decoder.flush_with_meta())
                    .ok_or_else(|| decode_err(total - 1, &"the decoder panicked"))?;
            }
            for (p, pts) in pictures {
                let Some(&n) = number.get(&pts) else {
                    continue;
                };
                given += 1;
                let frame = VideoFrame {
                    number: n,
                    seconds: (pts - t0) as f64 / timescale as f64,
                    height: p.height as usize,
                    width: p.width as usize,
                    chroma: (p.chroma_height() as usize, p.chroma_width() as usize),
                    y: p.y,
                    u: p.u,
                    v: p.v,
                    colour,
                };
                if f(frame)?.is_break() {
                    return Ok(given);
                }
            }
        }
        if given < number.len() {
            tracing::warn!(
                "{}: {} of the {} frames to keep came out of the decoder",
                path.display(),
                given,
                number.len()
            );
        }
        Ok(given)
    }
}

/// Decodes `video` into `dir/000001.png ...`, optionally resampled to `fps` frames per second,
/// and returns the frames in order. H.264 in MP4 / MOV is decoded in-process; anything else,
/// or a file the in-process decoder fails on, by ffmpeg when it is installed.
///
/// Errors: `fps` not positive; the in-process decoder cannot read the file and ffmpeg is not
/// installed (the message says why and how to extract frames by hand); ffmpeg failing on the
/// file; no frame decoded; a frame that cannot be written.
pub fn decode_video(video: &Path, dir: &Path, fps: Option<f64>) -> Result<Vec<PathBuf>> {
    if let Some(f) = fps {
        if !(f.is_finite() && f > 0.0) {
            return Err(video_err(
                video,
                format!("frames per second must be a positive number, got {f}"),
            ));
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| CbwError::io(dir, e))?;
    let why = match probe(video)? {
        Probe::H264(mut v) => {
            let start = std::time::Instant::now();
            match write_frames(&mut v, dir, fps) {
                Ok(frames) => {
                    tracing::info!(
                        "{}: {} frames decoded in {:.1} s ({}x{}, H.264, in-process)",
                        video.display(),
                        frames.len(),
                        start.elapsed().as_secs_f64(),
                        v.size.1,
                        v.size.0
                    );
                    return Ok(frames);
                }
                Err(e @ CbwError::Io { .. }) | Err(e @ CbwError::Image { .. }) => return Err(e),
                Err(e) => {
                    // A stream the in-process decoder fails on: ffmpeg conceals errors, so it
                    // gets the file, from an empty folder.
                    let _ = std::fs::remove_dir_all(dir);
                    std::fs::create_dir_all(dir).map_err(|e| CbwError::io(dir, e))?;
                    match e {
                        CbwError::Dataset(m) => m,
                        e => e.to_string(),
                    }
                }
            }
        }
        Probe::Other(why) => format!("{}: {why}", video.display()),
    };
    decode_with_ffmpeg(video, dir, fps, &why)
}

/// Writes the kept frames of `v` as `dir/%06d.png`.
fn write_frames(v: &mut H264Video, dir: &Path, fps: Option<f64>) -> Result<Vec<PathBuf>> {
    let mut frames = Vec::with_capacity(v.keep(fps).len());
    v.decode(fps, |frame| {
        let path = dir.join(format!("{:06}.png", frame.number));
        super::image_io::write_rgb8(&path, frame.height, frame.width, &frame.rgb8())?;
        frames.push(path);
        Ok(ControlFlow::Continue(()))
    })?;
    if frames.is_empty() {
        return Err(video_err(&v.path, "no frame decoded"));
    }
    Ok(frames)
}

/// ffmpeg's decoding of `video` into `dir/%06d.png`; `why` says why the in-process decoder
/// did not take it (for the message when ffmpeg is not installed).
fn decode_with_ffmpeg(
    video: &Path,
    dir: &Path,
    fps: Option<f64>,
    why: &str,
) -> Result<Vec<PathBuf>> {
    let mut cmd = std::process::Command::new("ffmpeg");
    cmd.args(["-loglevel", "error", "-nostdin", "-y", "-i"])
        .arg(video);
    if let Some(f) = fps {
        cmd.args(["-vf", &format!("fps={f}")]);
    }
    cmd.arg(dir.join("%06d.png"));
    let status = match cmd.status() {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CbwError::Dataset(format!(
                "{why}. cbw decodes H.264 in MP4 / MOV itself; other videos need `ffmpeg` on \
                 PATH, which was not found. Install it, or extract frames yourself (ffmpeg -i \
                 VIDEO frames/%06d.png) and pass the folder"
            )))
        }
        Err(e) => return Err(CbwError::io(video, e)),
    };
    if !status.success() {
        return Err(CbwError::Dataset(format!(
            "ffmpeg could not decode {} ({status}); before it, {why}",
            video.display()
        )));
    }
    let frames = super::sequence::list_images(dir)?;
    if frames.is_empty() {
        return Err(CbwError::Dataset(format!(
            "ffmpeg decoded no frame from {}",
            video.display()
        )));
    }
    tracing::info!(
        "{}: {} frames decoded by ffmpeg ({why})",
        video.display(),
        frames.len()
    );
    Ok(frames)
}
