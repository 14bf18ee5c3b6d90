use std::path::PathBuf;

use anyhow::{Context, Result};
use cbwloss::data::synthetic_dataset::{generate, SynthConfig};

use super::parse_size;
use crate::progress;

/// Generate the built-in synthetic driving world.
///
/// Layout: OUT/{train,val,test}/seq_NNN/{cam.txt, poses.txt, image/, depth/, moving/} and
/// OUT/dataset.json. Deterministic by seed; an existing world with the same settings is reused.
#[derive(clap::Args)]
pub struct SynthArgs {
    /// Output folder (must not exist, be empty, or hold a world with the same settings).
    #[arg(long)]
    out: PathBuf,
    /// Training sequences (validation and test get a quarter each, at least one).
    #[arg(long, default_value_t = 8)]
    sequences: usize,
    /// Frames per sequence.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Image size HxW (multiples of 32).
    #[arg(long, default_value = "96x320", value_parser = parse_size)]
    size: (usize, usize),
    /// Master seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which world: 1, the street of the published numbers; 2, the driving world
    /// (stop-and-go speed, turns at T-junctions, a sun per sequence with shadows, trees,
    /// poles, pedestrians, more traffic).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    world_version: u32,
}

pub fn run(args: SynthArgs) -> Result<()> {
    let extra = (args.sequences / 4).max(1);
    let cfg = SynthConfig {
        train_sequences: args.sequences,
        val_sequences: extra,
        test_sequences: extra,
        frames: args.frames,
        height: args.size.0,
        width: args.size.1,
        seed: args.seed,
        world_version: args.world_version,
    };
    let total = (cfg.train_sequences + cfg.val_sequences + cfg.test_sequences) * cfg.frames;
    let bar = progress::bar(total as u64, "rendering");
    let fresh = generate(&args.out, &cfg, &|done, _| bar.set_position(done as u64))
        .with_context(|| format!("generating the synthetic world in {}", args.out.display()))?;
    bar.finish_and_clear();
    if fresh {
        tracing::info!("wrote {} frames to {}", total, args.out.display());
    } else {
        tracing::info!("{} already holds this world; reused", args.out.display());
    }
    Ok(())
}
