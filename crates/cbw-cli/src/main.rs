//! `cbw`: train, evaluate and run CbwLoss depth and pose networks from one binary.

mod commands;
mod progress;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// CbwLoss: self-supervised monocular depth and camera pose from unlabeled video.
///
/// Start with `cbw synth` to generate the built-in synthetic driving world, then
/// `cbw train --data DIR`. `cbw presets` lists the paper's loss-weight presets.
///
/// Exit status: 0 done; 1 an error (the message names the file and the problem); 2 a usage
/// error; 130 stopped by Ctrl-C after writing a checkpoint (run the same command, or
/// `cbw train --resume`, to continue).
#[derive(Parser)]
#[command(name = "cbw", version, about, long_about = None)]
struct Cli {
    /// Log level (error, warn, info, debug, trace); RUST_LOG overrides it.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: generate the synthetic world, train with the full CbwLoss, and write a
    /// scored report with pictures (under 15 minutes on 2 CPU cores).
    Demo(commands::demo::DemoArgs),
    /// Train several loss presets on the same world and budget; print the ablation table.
    Ablate(commands::ablate::AblateArgs),
    /// Train DepthNet and CameraNet with the CbwLoss on a folder of sequences.
    Train(Box<commands::train::TrainArgs>),
    /// Check a dataset for problems before training on it; time the data loader.
    Data(commands::data::DataArgs),
    /// Print the paper's ten loss-weight presets (SPEC §6).
    Presets(commands::presets::PresetsArgs),
    /// List the shipped training recipes (`cbw train --recipe NAME`), or print one.
    Recipes(commands::recipes::RecipesArgs),
    /// Generate the built-in synthetic driving world (frames, depth, poses, moving masks).
    Synth(commands::synth::SynthArgs),
    /// Score depth and pose predictions exactly as the field's reference scripts do; export
    /// KITTI velodyne ground truth.
    Eval(commands::eval::EvalArgs),
    /// Run trained networks: depth for images and videos, odometry for frame folders, point
    /// clouds.
    Infer(commands::infer::InferArgs),
    /// The paper's figures for one snippet: flows, occlusion masks, depth structure, adaptive
    /// weights, feature PCA, depth and error.
    Explain(commands::infer::ExplainArgs),
    /// Time one training step (forward, backward, optimiser) on rendered frames.
    Bench(commands::bench::BenchArgs),
    /// Turn monodepth2's or SC-SfMLearner's published depth network into a cbw run directory.
    Import(commands::interop::ImportArgs),
    /// Write a run's DepthNet with monodepth2's key names (.safetensors) for PyTorch.
    Export(commands::interop::ExportArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(&cli.log));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    if cbwloss::memory::keep_freed_memory() {
        tracing::debug!("malloc keeps freed memory (mmap threshold 1 GiB, no trimming)");
    }
    let result = match cli.command {
        Command::Demo(a) => commands::demo::run(a),
        Command::Ablate(a) => commands::ablate::run(a),
        Command::Train(a) => commands::train::run(*a),
        Command::Presets(a) => commands::presets::run(a),
        Command::Recipes(a) => commands::recipes::run(a),
        Command::Data(a) => commands::data::run(a),
        Command::Synth(a) => commands::synth::run(a),
        Command::Bench(a) => commands::bench::run(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::Infer(a) => commands::infer::run(a),
        Command::Explain(a) => commands::infer::explain(a),
        Command::Import(a) => commands::interop::import(a),
        Command::Export(a) => commands::interop::export(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<commands::Interrupted>().is_some() => {
            eprintln!("{e}");
            ExitCode::from(commands::Interrupted::EXIT_CODE)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
