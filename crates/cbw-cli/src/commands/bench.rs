use std::path::PathBuf;

use anyhow::{Context, Result};
use burn::tensor::backend::AutodiffBackend;
use cbwloss::{
    bench::{bench_depth_inference, bench_train_steps, describe, InferenceBench, StepBench},
    config::{Config, InversePose},
    losses::Preset,
    models::{Backbone, PoseNetKind},
};

use super::{parse_size, require_cuda_build, DeviceKind};

/// Time one training step (forward, backward, optimiser) on frames rendered from the
/// built-in world; prints median / min / max over the timed runs and optionally JSON.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Input size HxW.
    #[arg(long, default_value = "128x416", value_parser = parse_size)]
    size: (usize, usize),
    /// DepthNet encoder.
    #[arg(long, default_value = "resnet18")]
    backbone: Backbone,
    /// CameraNet.
    #[arg(long, default_value = "pn7")]
    pose_net: PoseNetKind,
    /// Loss preset.
    #[arg(long, default_value = "full")]
    preset: Preset,
    /// Snippets per batch.
    #[arg(long, default_value_t = 2)]
    batch_size: usize,
    /// Frames per snippet.
    #[arg(long, default_value_t = 3)]
    snippet_length: usize,
    /// Inverse pose: computed or predicted; `both` times each (interleaved) and prints the ratio.
    #[arg(long, default_value = "both")]
    inverse_pose: String,
    /// Untimed warm-up steps.
    #[arg(long, default_value_t = 2)]
    warmup: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 5)]
    iterations: usize,
    /// Timed DepthNet inferences on one frame, after the steps (default: `--iterations`);
    /// inference is short and its spread wide, so comparing it needs more runs than a step.
    #[arg(long)]
    inference_iterations: Option<usize>,
    /// Where to run.
    #[arg(long, value_enum, default_value_t = DeviceKind::Cpu)]
    device: DeviceKind,
    /// Also write the results as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Time burn's composed ops instead of the fused CPU kernels (photometric error, bilinear
    /// sampling, smoothness, padding, batch norm, AdamW; see `cbwloss::kernels`), to measure
    /// what the kernels buy.
    #[arg(long)]
    no_fused: bool,
    /// After the timing, profile the first configuration op by op (CPU only): every backend
    /// operation's time per step by phase (forward, backward, optimizer, DepthNet inference),
    /// input shape and kind of work, written here as Markdown (the summary is printed), and
    /// every row as JSON next to it (the same name with `.json`). The recording slows each op
    /// a little: take step times from the timing, not from this.
    #[arg(long, value_name = "FILE.md")]
    profile_ops: Option<PathBuf>,
    /// Rows of the op profile's detailed table.
    #[arg(long, default_value_t = 60)]
    profile_rows: usize,
    /// Instead of the training step, time the fused CPU loss kernels alone (photometric error,
    /// bilinear sampling of the frame, flow, depth and stem features, the feature perception
    /// error, edge-aware smoothness of the depth and the stem features) at the shapes a step of
    /// `--size` and `--batch-size` gives them: forward and backward per call, over
    /// `--iterations` calls after `--warmup`. `--json` takes these rows.
    #[arg(long, conflicts_with_all = ["profile_ops", "no_fused"])]
    kernels: bool,
    /// Instead of the training steps, time DepthNet inference on one frame alone: the networks
    /// as initialised, `--inference-iterations` timed runs (default `--iterations`) after
    /// `--warmup` untimed ones (at least one), in a process that has run no step. Several such
    /// short runs, alternated with the reference's (`bench/side_by_side.sh` does), compare
    /// inference more steadily on a noisy machine than the one measurement after the steps.
    /// `--json` takes this result.
    #[arg(long, conflicts_with_all = ["profile_ops", "kernels"])]
    inference_only: bool,
}

pub fn run(args: BenchArgs) -> Result<()> {
    if args.profile_ops.is_some() && args.device != DeviceKind::Cpu {
        anyhow::bail!(
            "--profile-ops profiles the CPU backend's ops; it cannot be used with --device cuda"
        );
    }
    if args.kernels {
        return run_kernels(&args);
    }
    if args.no_fused {
        cbwloss::kernels::set_enabled(false);
    }
    if args.inference_only {
        return run_inference(&args);
    }
    let configs = configs(&args)?;
    let results = match args.device {
        DeviceKind::Cpu => bench_on::<cbwloss::CpuTrainBackend>(&configs, &args)?,
        DeviceKind::Cuda => {
            require_cuda_build()?;
            #[cfg(feature = "cuda")]
            {
                bench_on::<cbwloss::CudaTrainBackend>(&configs, &args)?
            }
            #[cfg(not(feature = "cuda"))]
            unreachable!()
        }
    };
    for r in &results {
        let c = &r.config;
        println!(
            "{}, inverse pose {:?}: step {:.1} ms (forward {:.1}, backward {:.1}, optimizer {:.1}; min {:.1}, max {:.1}; {} runs after {} warm-up); DepthNet inference {:.1} ms per frame (min {:.1}, max {:.1})",
            describe(c),
            c.model.inverse_pose,
            r.total.median_ms,
            r.forward.median_ms,
            r.backward.median_ms,
            r.optimizer.median_ms,
            r.total.min_ms,
            r.total.max_ms,
            r.iterations,
            r.warmup,
            r.depth_inference.median_ms,
            r.depth_inference.min_ms,
            r.depth_inference.max_ms
        );
        if let Some(p) = r.cpu_percent {
            println!("  CPU use during a step: {p:.0} % of one core");
        }
        if let Some(m) = r.memory {
            println!(
                "  resident memory: {:.0} MiB at the peak of a step, {:.0} MiB before it{}",
                m.peak_mib,
                m.before_mib,
                if results.len() > 1 {
                    " (this process holds every configuration benchmarked)"
                } else {
                    ""
                }
            );
        }
    }
    if results.len() == 2 {
        println!(
            "Cinv / Pinv step time: {:.3}",
            results[0].total.median_ms / results[1].total.median_ms
        );
    }
    if let Some(path) = &args.json {
        cbwloss::io::write_atomic(path, serde_json::to_string_pretty(&results)?.as_bytes())?;
    }
    if let Some(path) = &args.profile_ops {
        let profile = cbwloss::bench::profile_train_step::<cbwloss::CpuTrainBackend>(
            &configs[0],
            args.warmup,
            args.iterations.max(1),
            &Default::default(),
        )?;
        let md = profile.to_markdown(args.profile_rows);
        let json_path = path.with_extension("json");
        if json_path == *path {
            anyhow::bail!(
                "--profile-ops {}: the file for the Markdown table cannot end in .json (its rows go to a .json file next to it)",
                path.display()
            );
        }
        cbwloss::io::write_atomic(path, md.as_bytes())
            .with_context(|| format!("cannot write the op profile {}", path.display()))?;
        cbwloss::io::write_atomic(
            &json_path,
            serde_json::to_string_pretty(&profile)?.as_bytes(),
        )
        .with_context(|| format!("cannot write the op profile {}", json_path.display()))?;
        // The phase and kind-of-work tables (everything before the detailed one).
        let summary: Vec<&str> = md.split("\n\n| phase | op |").collect();
        println!("{}", summary[0]);
        println!(
            "op profile written to {} and {}",
            path.display(),
            json_path.display()
        );
    }
    Ok(())
}

/// One configuration per `--inverse-pose` mode (two for `both`).
fn configs(args: &BenchArgs) -> Result<Vec<Config>> {
    let modes: Vec<InversePose> = match args.inverse_pose.as_str() {
        "both" => vec![InversePose::Computed, InversePose::Predicted],
        s => vec![s.parse().map_err(anyhow::Error::msg)?],
    };
    Ok(modes
        .iter()
        .map(|&mode| {
            let mut c = Config::default();
            c.data.height = args.size.0;
            c.data.width = args.size.1;
            c.data.snippet_length = args.snippet_length;
            c.model.backbone = args.backbone;
            c.model.pose_net = args.pose_net;
            c.model.inverse_pose = mode;
            c.loss.preset = args.preset;
            c.train.batch_size = args.batch_size;
            c
        })
        .collect())
}

/// `cbw bench --inference-only`: DepthNet inference on one frame, with no step before it.
fn run_inference(args: &BenchArgs) -> Result<()> {
    let iterations = args.inference_iterations.unwrap_or(args.iterations);
    if iterations == 0 {
        anyhow::bail!("--inference-only needs at least one timed inference (--inference-iterations or --iterations of 1 or more)");
    }
    // Inference does not depend on the inverse-pose mode: the first configuration.
    let config = configs(args)?.remove(0);
    let r: InferenceBench = match args.device {
        DeviceKind::Cpu => bench_depth_inference::<cbwloss::CpuTrainBackend>(
            &config,
            args.warmup,
            iterations,
            &Default::default(),
        )?,
        DeviceKind::Cuda => {
            require_cuda_build()?;
            #[cfg(feature = "cuda")]
            {
                bench_depth_inference::<cbwloss::CudaTrainBackend>(
                    &config,
                    args.warmup,
                    iterations,
                    &Default::default(),
                )?
            }
            #[cfg(not(feature = "cuda"))]
            unreachable!()
        }
    };
    println!(
        "{}x{}, DepthNet {}: inference {:.1} ms per frame (min {:.1}, max {:.1}; {} runs after {} warm-up, no training step before)",
        r.config.data.height,
        r.config.data.width,
        r.config.model.backbone.name(),
        r.depth_inference.median_ms,
        r.depth_inference.min_ms,
        r.depth_inference.max_ms,
        r.iterations,
        r.warmup
    );
    if let Some(path) = &args.json {
        cbwloss::io::write_atomic(path, serde_json::to_string_pretty(&r)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}

fn bench_on<B: AutodiffBackend>(configs: &[Config], args: &BenchArgs) -> Result<Vec<StepBench>> {
    Ok(bench_train_steps::<B>(
        configs,
        args.warmup,
        args.iterations,
        args.inference_iterations.unwrap_or(args.iterations),
        &Default::default(),
    )?)
}

/// `cbw bench --kernels`: the fused loss kernels alone, one line per kernel and shape.
fn run_kernels(args: &BenchArgs) -> Result<()> {
    if args.device != DeviceKind::Cpu {
        anyhow::bail!(
            "--kernels times the fused CPU kernels; it cannot be used with --device cuda"
        );
    }
    let (h, w) = args.size;
    if h < 4 || w < 4 || args.batch_size == 0 {
        anyhow::bail!(
            "--kernels needs --size of at least 4x4 (the stem features are sampled at half size, and the SSIM window needs 2 pixels) and --batch-size of at least 1; got {h}x{w}, batch {}",
            args.batch_size
        );
    }
    let rows = cbwloss::bench::bench_kernels(h, w, args.batch_size, args.warmup, args.iterations);
    println!(
        "fused loss kernels at {h}x{w}, batch {}, ms per call (median, min-max over {} calls after {} warm-up):",
        args.batch_size,
        args.iterations.max(1),
        args.warmup
    );
    for r in &rows {
        println!(
            "  {:<22} {:<18} forward {:>7.2} ({:.2}-{:.2})  backward {:>7.2} ({:.2}-{:.2})  {}",
            r.kernel,
            format!("{:?}", r.shape),
            r.forward.median_ms,
            r.forward.min_ms,
            r.forward.max_ms,
            r.backward.median_ms,
            r.backward.min_ms,
            r.backward.max_ms,
            r.role
        );
    }
    if let Some(path) = &args.json {
        cbwloss::io::write_atomic(path, serde_json::to_string_pretty(&rows)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
