//! Typed errors of the library. The binary adds context with `anyhow` at its edge.

use std::path::PathBuf;

/// Every error the library reports. Messages name the file (and line or index) at fault.
#[derive(Debug, thiserror::Error)]
pub enum CbwError {
    /// An I/O failure on a named file (the OS error's text once: it is not chained again as a
    /// source).
    #[error("{path}: {error}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        error: std::io::Error,
    },
    /// An image that cannot be decoded or encoded (`message` says which: "cannot read image:
    /// ..." or "cannot write image: ...").
    #[error("{path}: {message}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A text file (calibration, poses, config) with a malformed line.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the problem is not tied to a line).
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A configuration problem (unknown key, bad value).
    #[error("configuration error{}: {message}", .path.as_ref().map(|p| format!(" in {}", p.display())).unwrap_or_default())]
    Config {
        /// The config file, when the problem comes from one.
        path: Option<PathBuf>,
        /// What is wrong.
        message: String,
    },
    /// A dataset problem (missing frames, mismatched sizes, empty split).
    #[error("dataset error: {0}")]
    Dataset(String),
    /// A checkpoint that cannot be written or read back.
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The checkpoint directory or file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A non-finite loss: training stops, the last good checkpoint stays intact.
    #[error("non-finite loss at step {step}: term `{term}` = {value}; {}", match .weights {
        Some(p) => format!("the weights were already non-finite (first: `{p}`), so the previous update produced them"),
        None => "the weights are finite, so this step's forward pass produced it".to_string(),
    })]
    NonFiniteLoss {
        /// The optimisation step (0-based) at which it happened.
        step: usize,
        /// The name of the first non-finite loss term.
        term: String,
        /// Its value.
        value: f32,
        /// The first non-finite parameter, when the weights themselves are non-finite.
        weights: Option<String>,
    },
    /// Invalid argument (shape, size, range) given to a library function.
    #[error("invalid input: {0}")]
    Invalid(String),
    /// A run directory another process is using.
    #[error("{path}: the run directory is in use by {holder} (cbw takes an exclusive lock on a run while it trains); wait for it to finish or stop it first")]
    Busy {
        /// The run directory.
        path: PathBuf,
        /// Who holds it ("process 1234").
        holder: String,
    },
}

impl CbwError {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl Into<PathBuf>, error: std::io::Error) -> Self {
        CbwError::Io {
            path: path.into(),
            error,
        }
    }
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, CbwError>;
