//! `cbw-dev`: development aids for cbwloss, kept out of the `cbw` binary and the library. Each
//! sub-command is one aid; its module comment says what it measures and what it takes.
//!
//! ```text
//! cbw-dev convprof BATCH H W       one convolution's forward and gradients, timed
//! cbw-dev profile [H W]            rough timing of the pieces of a training step
//! cbw-dev diag-train               a bare training loop on a world (settings from the env)
//! cbw-dev oracle-loss RUN WORLD    the CbwLoss at the run's depth against oracle depths
//! cbw-dev inspect RUN              the largest |value| of every parameter of a checkpoint
//! cbw-dev params                   the networks' trainable parameter counts
//! ```
//! Run with `cargo run --release -p cbw-dev -- NAME ARGS...`.

mod convprof;
mod diag_train;
mod inspect;
mod oracle_loss;
mod params;
mod profile;

/// The program's arguments without the sub-command: `args().nth(1)` is the sub-command's first.
pub fn args() -> impl Iterator<Item = String> {
    let mut all: Vec<String> = std::env::args().collect();
    if all.len() > 1 {
        all.remove(1);
    }
    all.into_iter()
}

const AIDS: [(&str, fn()); 6] = [
    ("convprof", convprof::main),
    ("profile", profile::main),
    ("diag-train", diag_train::main),
    ("oracle-loss", oracle_loss::main),
    ("inspect", inspect::main),
    ("params", params::main),
];

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    match AIDS.iter().find(|(n, _)| *n == name) {
        Some((_, run)) => run(),
        None => {
            let names: Vec<&str> = AIDS.iter().map(|(n, _)| *n).collect();
            eprintln!(
                "usage: cbw-dev {} ARGS... (each aid's module comment in crates/cbw-dev/src says what it takes)",
                names.join("|")
            );
            std::process::exit(2);
        }
    }
}
