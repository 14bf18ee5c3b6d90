//! The test kit the CLI test files share: the real `cbw` binary run on arguments, and its
//! output as text. (Each test file is its own crate and uses part of it.)
#![allow(dead_code)]

use std::process::{Command, Output};

/// The `cbw` binary with `args`, logging warnings only.
pub fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cbw"));
    c.args(args).env("RUST_LOG", "warn");
    c
}

/// Runs `cbw` with `args` and waits for it.
pub fn cbw(args: &[&str]) -> Output {
    command(args).output().expect("runs cbw")
}

/// What the run wrote to stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// What the run wrote to stdout, then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The values of a little-endian f32 `.npy` file (version 1 header), in file order.
pub fn read_f32_npy(path: &std::path::Path) -> Vec<f32> {
    let bytes = std::fs::read(path).expect("npy");
    let header = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[10 + header..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}
