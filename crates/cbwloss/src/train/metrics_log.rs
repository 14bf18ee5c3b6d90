//! The per-step metrics log of a run: JSON lines in `metrics.jsonl`, appended on resume.

use std::{
    fs::{File, OpenOptions},
    io::Write,
    path::{Path, PathBuf},
};

use serde::{Deserialize, Serialize};

use crate::{
    error::{CbwError, Result},
    eval::{
        protocol::{Protocol, ProtocolScores},
        split::{AteScores, DepthScores},
        DepthMetrics,
    },
};

/// File name of the metrics log inside a run directory.
pub const METRICS_FILE: &str = "metrics.jsonl";

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LogRecord {
    /// One optimisation step.
    Train {
        /// Step index (0-based).
        step: usize,
        /// Epoch index (0-based).
        epoch: usize,
        /// Total loss.
        total: f32,
        /// Named terms.
        terms: std::collections::BTreeMap<String, f32>,
        /// Time spent waiting for data, ms.
        data_ms: f64,
        /// Time of forward + backward + optimiser, ms.
        step_ms: f64,
        /// Mean of the target batch's finest predicted depth (the run's depth scale: the loss is
        /// scale-invariant except for its ε terms, so a drift shows here first).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        depth_mean: Option<f32>,
        /// Mean translation length of CameraNet's poses in the batch (same units as the depth).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        translation_mean: Option<f32>,
        /// L2 norm of all the gradients together, before any clipping.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        grad_norm: Option<f32>,
        /// The factor the global clipping multiplied the gradients by, where it clipped.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        grad_clip_factor: Option<f32>,
    },
    /// Validation at the end of an epoch.
    Validation {
        /// Steps done.
        step: usize,
        /// Epoch index (0-based).
        epoch: usize,
        /// Mean validation loss.
        loss: f32,
        /// Depth metrics on the validation targets, when they have ground truth.
        depth: Option<DepthMetrics>,
    },
    /// Scores on held-out test data at a point of the run (a learning-curve point; `cbw demo`
    /// writes them every `--eval-every` steps).
    Test {
        /// Steps done.
        step: usize,
        /// Depth on the test frames.
        depth: DepthScores,
        /// CameraNet's 5-frame snippet ATE on the test sequences.
        ate: AteScores,
    },
    /// Depth on the `data.val_split` frames against their lidar (KITTI raw), every
    /// `train.val_lidar_every` steps and at the end of the run.
    Lidar {
        /// Steps done.
        step: usize,
        /// The protocol (`eigen`: Garg crop, cap 80 m, per-image median scaling).
        protocol: Protocol,
        /// The scores.
        scores: ProtocolScores,
    },
}

/// Appends records to a run's metrics log.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: File,
}

impl MetricsLog {
    /// Opens (creating or appending) the log in `run_dir`.
    pub fn open(run_dir: &Path) -> Result<Self> {
        let path = run_dir.join(METRICS_FILE);
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| CbwError::io(&path, e))?;
        Ok(Self { path, file })
    }

    /// Opens the log of a run resuming at `step`: records of later steps (logged after the
    /// checkpoint by a run that then stopped or failed) and unreadable lines (a line cut by a
    /// crash) are dropped first, so the log holds each step once.
    pub fn open_at(run_dir: &Path, step: usize) -> Result<Self> {
        let path = run_dir.join(METRICS_FILE);
        if path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| CbwError::io(&path, e))?;
            let kept: String = text
                .lines()
                .filter(|l| match serde_json::from_str::<LogRecord>(l) {
                    Ok(LogRecord::Train { step: s, .. }) => s < step,
                    Ok(
                        LogRecord::Validation { step: s, .. }
                        | LogRecord::Test { step: s, .. }
                        | LogRecord::Lidar { step: s, .. },
                    ) => s <= step,
                    Err(_) => false,
                })
                .flat_map(|l| [l, "\n"])
                .collect();
            if kept.len() != text.len() {
                crate::io::write_atomic(&path, kept.as_bytes())?;
            }
        }
        Self::open(run_dir)
    }

    /// Appends one record (and flushes, so a crash loses nothing already logged).
    pub fn write(&mut self, record: &LogRecord) -> Result<()> {
        let line = serde_json::to_string(record).map_err(|e| CbwError::Invalid(e.to_string()))?;
        writeln!(self.file, "{line}")
            .and_then(|_| self.file.flush())
            .map_err(|e| CbwError::io(&self.path, e))
    }

    /// Reads every record of a log.
    pub fn read(path: &Path) -> Result<Vec<LogRecord>> {
        let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
        text.lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| {
                serde_json::from_str(l).map_err(|e| CbwError::Parse {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message: e.to_string(),
                })
            })
            .collect()
    }
}
