//! `cbw data`: validate a dataset before training on it, and time the loader.

use std::{path::PathBuf, time::Instant};

use anyhow::{bail, Context, Result};
use cbwloss::{
    config::Config,
    data::{
        check::{check, count_frames, CheckOptions},
        datasets::DatasetKind,
        ddad,
    },
    train::trainer::open_splits,
};

use super::parse_size;
use crate::progress;

/// Datasets: check one for problems before training, or time the data loader on it.
#[derive(clap::Args)]
pub struct DataArgs {
    #[command(subcommand)]
    command: DataCommand,
}

#[derive(clap::Subcommand)]
enum DataCommand {
    /// Validate a dataset up front: missing frames, unreadable images, malformed calibration
    /// and pose files, frames of the wrong size, split entries whose snippet crosses a drive
    /// boundary; for DDAD also scenes the index lists that are not on disk, missing datums,
    /// calibration without the camera, point clouds of the wrong shape. Every problem is listed with its file (and line), then a summary; the exit
    /// status is non-zero when anything is wrong.
    Check(CheckArgs),
    /// Time the training data loader (decode, resize, augment) on a dataset: frames per
    /// second with the training thread pool.
    Bench(BenchArgs),
}

#[derive(clap::Args)]
struct CheckArgs {
    /// The dataset root.
    #[arg(long)]
    data: PathBuf,
    /// Its layout: synthetic, kitti-raw, kitti-odom, ddad or folder (see `cbw train --help`).
    #[arg(long)]
    dataset: DatasetKind,
    /// DDAD: the camera to check (CAMERA_01, the front camera, or CAMERA_05 ... CAMERA_09).
    /// KITTI odometry: image_0 / image_1 (grey) or image_2 / image_3 (colour); by default
    /// image_2, or image_0 where a sequence has no image_2.
    #[arg(long, default_value = ddad::DEFAULT_CAMERA)]
    camera: String,
    /// KITTI raw: a split file to check against the drives (e.g. the Eigen test list).
    #[arg(long)]
    split_file: Option<PathBuf>,
    /// Frames per snippet (3 or 5), for the drive-boundary check.
    #[arg(long, default_value_t = 3)]
    snippet_length: usize,
    /// Read only the image headers instead of decoding every image (faster, finds less; for
    /// DDAD the point clouds' headers instead of all their points).
    #[arg(long)]
    headers_only: bool,
    /// Print the report as JSON instead of text.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct BenchArgs {
    /// The dataset root.
    #[arg(long)]
    data: PathBuf,
    /// Its layout: synthetic, kitti-raw, kitti-odom, ddad or folder.
    #[arg(long, default_value = "synthetic")]
    dataset: DatasetKind,
    /// DDAD: the camera to read.
    #[arg(long, default_value = ddad::DEFAULT_CAMERA)]
    camera: String,
    /// Training size HxW the frames are resized to.
    #[arg(long, default_value = "256x832", value_parser = parse_size)]
    size: (usize, usize),
    /// Snippets per batch.
    #[arg(long, default_value_t = 2)]
    batch_size: usize,
    /// Frames per snippet.
    #[arg(long, default_value_t = 3)]
    snippet_length: usize,
    /// Batches to load.
    #[arg(long, default_value_t = 20)]
    batches: usize,
    /// Turn augmentation off.
    #[arg(long)]
    no_augment: bool,
}

pub fn run(args: DataArgs) -> Result<()> {
    match args.command {
        DataCommand::Check(a) => run_check(a),
        DataCommand::Bench(a) => run_bench(a),
    }
}

fn run_check(a: CheckArgs) -> Result<()> {
    if a.snippet_length < 1 || a.snippet_length.is_multiple_of(2) {
        bail!(
            "--snippet-length must be odd (3 or 5), got {}",
            a.snippet_length
        );
    }
    let total = count_frames(a.dataset, &a.data, &a.camera);
    let bar = progress::bar(total as u64, "checking");
    let opts = CheckOptions {
        snippet_length: a.snippet_length,
        split_file: a.split_file.clone(),
        decode: !a.headers_only,
        camera: a.camera.clone(),
    };
    let report = check(a.dataset, &a.data, &opts, &|n| bar.inc(n as u64));
    bar.finish_and_clear();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for p in &report.problems {
            println!("{p}");
        }
        let count = |n: usize, what: &str| match n {
            1 => format!("1 {what}"),
            n => format!("{n} {what}s"),
        };
        println!(
            "{}: {} ({}), {}, {}, {} of {} frames; {}",
            a.data.display(),
            a.dataset,
            if a.headers_only {
                "headers read"
            } else {
                "every image decoded"
            },
            count(report.sequences, "sequence"),
            count(report.frames, "frame"),
            count(report.snippets, "snippet"),
            a.snippet_length,
            match report.problems.len() {
                0 => "no problems".to_string(),
                n => count(n, "problem"),
            }
        );
    }
    if !report.is_ok() {
        bail!(
            "{}: {} problem(s) found",
            a.data.display(),
            report.problems.len()
        );
    }
    Ok(())
}

fn run_bench(a: BenchArgs) -> Result<()> {
    let mut config = Config::default();
    config.data.path = a.data.clone();
    config.data.dataset = a.dataset;
    config.data.camera = a.camera.clone();
    config.data.height = a.size.0;
    config.data.width = a.size.1;
    config.data.snippet_length = a.snippet_length;
    config.data.augment.enabled = !a.no_augment;
    config.train.batch_size = a.batch_size;
    let config = config.resolve()?;
    let (train, _) = open_splits(&config)
        .with_context(|| format!("opening {} as {}", a.data.display(), a.dataset))?;
    if a.batches == 0 {
        bail!("--batches must be at least 1");
    }
    let bs = a.batch_size.min(train.len());
    let bar = progress::bar(a.batches as u64, "loading");
    let mut times = Vec::with_capacity(a.batches);
    for i in 0..a.batches {
        let idx: Vec<usize> = (0..bs).map(|b| (i * bs + b) % train.len()).collect();
        let t = Instant::now();
        let batch = train.load_augmented(&idx, &config.data.augment, i as u64)?;
        times.push(t.elapsed().as_secs_f64());
        std::hint::black_box(&batch);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let frames_per_batch = bs * a.snippet_length;
    let total: f64 = times.iter().sum();
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "{} batches of {bs} snippets x {} frames at {}x{} (augmentation {}): median {:.1} ms per batch, {:.1} frames/s ({} threads)",
        a.batches,
        a.snippet_length,
        a.size.0,
        a.size.1,
        if config.data.augment.enabled { "on" } else { "off" },
        median * 1e3,
        (frames_per_batch * a.batches) as f64 / total,
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    );
    Ok(())
}
