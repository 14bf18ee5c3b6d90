//! Writes the built-in world to disk in the sequence-folder layout ([`crate::data`]), with a
//! `dataset.json` describing what generated it. Deterministic by seed; the train, val and
//! test sequences come from disjoint seed streams. Written into a temporary sibling folder and
//! renamed at the end, so an interrupted run leaves nothing half-written under the target.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    image_io,
    sequence::{write_cam_txt, write_kitti_poses},
    synthetic::{kitti_like_intrinsics, Scene, SceneParams, WorldVersion},
};
use crate::error::{CbwError, Result};

/// What `cbw synth` generates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthConfig {
    /// Training sequences.
    pub train_sequences: usize,
    /// Validation sequences.
    pub val_sequences: usize,
    /// Test sequences (from other seeds).
    pub test_sequences: usize,
    /// Frames per sequence.
    pub frames: usize,
    /// Image height.
    pub height: usize,
    /// Image width.
    pub width: usize,
    /// Master seed.
    pub seed: u64,
    /// Which world ([`crate::data::synthetic::WorldVersion`]): 1, the street of the numbers
    /// published so far (absent from older `dataset.json` files, which read as 1), or 2, the
    /// driving world (stop-and-go speed, junction gaps, trees and poles).
    #[serde(default = "first_world")]
    pub world_version: u32,
}

fn first_world() -> u32 {
    1
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            train_sequences: 8,
            val_sequences: 1,
            test_sequences: 2,
            frames: 60,
            height: 96,
            width: 320,
            seed: 0,
            world_version: 1,
        }
    }
}

/// The `dataset.json` of a generated world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SynthManifest {
    /// Always `cbw-synthetic`.
    pub format: String,
    /// Layout version.
    pub version: u32,
    /// The generator settings.
    pub config: SynthConfig,
}

/// The three splits and their seed streams (distinct constants, so the splits never share a seed).
pub const SPLITS: [(&str, u64); 3] = [
    ("train", 0x7261_696e),
    ("val", 0x7661_6c00),
    ("test", 0x7465_7374),
];

/// The seed of sequence `i` of a split.
pub fn sequence_seed(master: u64, split_salt: u64, i: usize) -> u64 {
    let mut h = master ^ split_salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    h = h.wrapping_add((i as u64 + 1).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    h ^= h >> 31;
    h.wrapping_mul(0x94D0_49BB_1331_11EB)
}

impl SynthConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if self.height < 32
            || self.width < 32
            || !self.height.is_multiple_of(32)
            || !self.width.is_multiple_of(32)
        {
            return Err(CbwError::Invalid(format!(
                "size {}x{}: height and width must be multiples of 32 and at least 32",
                self.height, self.width
            )));
        }
        if self.frames < 3 {
            return Err(CbwError::Invalid(format!(
                "frames = {}: need at least 3",
                self.frames
            )));
        }
        if self.train_sequences == 0 {
            return Err(CbwError::Invalid(
                "need at least one training sequence".into(),
            ));
        }
        WorldVersion::from_number(self.world_version).map_err(CbwError::Invalid)?;
        Ok(())
    }

    fn count(&self, split: &str) -> usize {
        match split {
            "train" => self.train_sequences,
            "val" => self.val_sequences,
            _ => self.test_sequences,
        }
    }
}

/// Version of the renderer: a world cached by an older renderer (same settings) is regenerated.
/// 2: coarser road texture (visible at demo sizes); the camera-following lead vehicle in about
/// half of the sequences instead of all. 3: sharp-edged asphalt patches at three scales; the
/// crossing vehicle never meets the camera.
pub const WORLD_VERSION: u32 = 3;

/// Reads the manifest of a generated world, if `dir` holds one.
pub fn read_manifest(dir: &Path) -> Result<Option<SynthManifest>> {
    let path = dir.join("dataset.json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path).map_err(|e| CbwError::io(&path, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| CbwError::Parse {
            path,
            line: e.line(),
            message: e.to_string(),
        })
}

/// Generates the world into `out`. `progress` is called with (frames done, frames total).
///
/// If `out` already holds a world generated with the same settings it is reused (returns
/// `false`); if it holds anything else, that is an error (nothing is overwritten).
pub fn generate(
    out: &Path,
    cfg: &SynthConfig,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<bool> {
    cfg.validate()?;
    if out.exists() {
        if let Some(m) = read_manifest(out)? {
            if m.config == *cfg && m.version == WORLD_VERSION {
                return Ok(false);
            }
            if m.config == *cfg && m.format == "cbw-synthetic" && m.version < WORLD_VERSION {
                tracing::info!(
                    "{} holds this world from an older renderer (version {}); regenerating",
                    out.display(),
                    m.version
                );
                std::fs::remove_dir_all(out).map_err(|e| CbwError::io(out, e))?;
                return generate(out, cfg, progress);
            }
            return Err(CbwError::Dataset(format!(
                "{} holds a world generated with other settings ({:?}); choose another --out",
                out.display(),
                m.config
            )));
        }
        let empty = std::fs::read_dir(out)
            .map_err(|e| CbwError::io(out, e))?
            .next()
            .is_none();
        if !empty {
            return Err(CbwError::Dataset(format!(
                "{} exists and is not a generated world; refusing to write into it",
                out.display()
            )));
        }
    }
    let write = |tmp: &Path| -> Result<()> {
        let k = kitti_like_intrinsics(cfg.height, cfg.width);
        let total: usize = SPLITS.iter().map(|(s, _)| cfg.count(s) * cfg.frames).sum();
        let done = std::sync::atomic::AtomicUsize::new(0);
        for (split, salt) in SPLITS {
            for i in 0..cfg.count(split) {
                let dir = tmp.join(split).join(format!("seq_{i:03}"));
                for sub in ["image", "depth", "moving"] {
                    let d = dir.join(sub);
                    std::fs::create_dir_all(&d).map_err(|e| CbwError::io(&d, e))?;
                }
                let scene = Scene::generate(SceneParams {
                    frames: cfg.frames,
                    seed: sequence_seed(cfg.seed, salt, i),
                    world: WorldVersion::from_number(cfg.world_version)
                        .map_err(CbwError::Invalid)?,
                });
                write_cam_txt(&dir.join("cam.txt"), &k)?;
                write_kitti_poses(&dir.join("poses.txt"), &scene.camera_to_world)?;
                (0..cfg.frames)
                    .into_par_iter()
                    .try_for_each(|f| -> Result<()> {
                        let r = scene.render(f, &k, cfg.height, cfg.width);
                        let name = format!("{f:06}.png");
                        image_io::write_rgb8(
                            &dir.join("image").join(&name),
                            r.height,
                            r.width,
                            &r.rgb,
                        )?;
                        image_io::write_depth16(
                            &dir.join("depth").join(&name),
                            r.height,
                            r.width,
                            &r.depth,
                        )?;
                        image_io::write_gray8(
                            &dir.join("moving").join(&name),
                            r.height,
                            r.width,
                            &r.moving,
                        )?;
                        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                        progress(n, total);
                        Ok(())
                    })?;
            }
        }
        let manifest = SynthManifest {
            format: "cbw-synthetic".into(),
            version: WORLD_VERSION,
            config: *cfg,
        };
        let mpath = tmp.join("dataset.json");
        let text = serde_json::to_string_pretty(&manifest)
            .map_err(|e| CbwError::Invalid(e.to_string()))?;
        crate::io::write_atomic(&mpath, text.as_bytes())?;
        Ok(())
    };
    let publish = |tmp: &Path| -> Result<()> {
        if out.exists() {
            std::fs::remove_dir(out).map_err(|e| CbwError::io(out, e))?; // empty, checked above
        }
        if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|e| CbwError::io(parent, e))?;
        }
        std::fs::rename(tmp, out).map_err(|e| CbwError::io(out, e))
    };
    // A failed write (a full disk) removes the scratch folder: nothing half-written is left.
    crate::io::write_dir_via(&partial_dir(out), write, publish)?;
    Ok(true)
}

fn partial_dir(out: &Path) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "world".into());
    out.with_file_name(format!(".{name}.partial"))
}
