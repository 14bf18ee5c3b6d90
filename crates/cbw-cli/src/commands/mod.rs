//! One module per subcommand; each parses its flags and makes one library call.

pub mod ablate;
pub mod bench;
pub mod data;
pub mod demo;
pub mod eval;
pub mod infer;
pub mod interop;
pub mod presets;
pub mod recipes;
pub mod settings;
pub mod synth;
pub mod train;

use anyhow::{bail, Result};

/// Where tensors live.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DeviceKind {
    /// The CPU (burn's `flex` backend).
    Cpu,
    /// A CUDA GPU (needs a build with `--features cuda`).
    Cuda,
}

/// Parses `HxW` (e.g. `128x416`).
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: expected HxW, e.g. 128x416"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{s}`: expected HxW, e.g. 128x416"))
    };
    Ok((p(h)?, p(w)?))
}

/// Fails clearly when the CUDA backend was not compiled in.
pub fn require_cuda_build() -> Result<()> {
    if cfg!(feature = "cuda") {
        Ok(())
    } else {
        bail!("this `cbw` was built without GPU support; rebuild with `cargo build --release --features cuda`")
    }
}

/// A command stopped on request (Ctrl-C) after writing a checkpoint: not an error, but not a
/// finished run either; `main` exits with [`Interrupted::EXIT_CODE`].
#[derive(Debug)]
pub struct Interrupted {
    /// What to run to continue.
    pub resume_with: String,
}

impl Interrupted {
    /// The exit status of a stopped run (128 + SIGINT, as shells report it).
    pub const EXIT_CODE: u8 = 130;
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "stopped after writing a checkpoint; continue with `{}`",
            self.resume_with
        )
    }
}

impl std::error::Error for Interrupted {}
