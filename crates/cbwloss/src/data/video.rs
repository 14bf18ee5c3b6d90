//! Video files, decoded into PNG frames by `ffmpeg` when it is installed.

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

/// Decodes `video` into `dir/000001.png ...` with ffmpeg, optionally resampled to `fps` frames
/// per second, and returns the frames in order.
///
/// Errors: ffmpeg not installed (the message says so and how to extract frames by hand), ffmpeg
/// failing on the file, no frame decoded.
pub fn decode_video(video: &Path, dir: &Path, fps: Option<f64>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| CbwError::io(dir, e))?;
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
                "{} is a video: decoding it needs `ffmpeg` on PATH, which was not found. Install \
                 it, or extract frames yourself (ffmpeg -i VIDEO frames/%06d.png) and pass the folder",
                video.display()
            )))
        }
        Err(e) => return Err(CbwError::io(video, e)),
    };
    if !status.success() {
        return Err(CbwError::Dataset(format!(
            "ffmpeg could not decode {} ({status})",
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
    Ok(frames)
}
