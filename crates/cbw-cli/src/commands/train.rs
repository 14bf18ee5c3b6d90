use std::{
    path::{Path, PathBuf},
    sync::atomic::{AtomicBool, Ordering},
};

use anyhow::{bail, Context, Result};
use burn::tensor::{backend::AutodiffBackend, Device};
use cbwloss::{
    config::Config,
    data::datasets::DatasetKind,
    train::{StepReport, TrainObserver, Trainer, ValidationReport},
};
use indicatif::ProgressBar;

use super::{require_cuda_build, settings::SettingsArgs, DeviceKind};
use crate::progress;

/// Train DepthNet and CameraNet with the CbwLoss.
///
/// Settings come from the defaults, then a recipe (`--recipe`; by default `real-video` on
/// kitti-raw, kitti-odom, ddad and folder, `paper` on synthetic), then `--config FILE.toml`,
/// then the flags below, then `--set KEY=VALUE`; every setting has a key (RUN/config.toml lists
/// them all). The resolved configuration is written to RUN_DIR/config.toml before the first
/// step; checkpoints go to RUN_DIR/checkpoints/ and per-step metrics to RUN_DIR/metrics.jsonl.
/// Ctrl-C writes a checkpoint and exits; `--resume` continues exactly where the run stopped.
#[derive(clap::Args, Clone)]
pub struct TrainArgs {
    /// `data.path`: the dataset root (see --dataset for the layouts; `cbw data check`
    /// validates one).
    #[arg(long)]
    data: Option<PathBuf>,
    /// `data.dataset`, the layout of --data: synthetic (train/ val/ of sequence folders, as
    /// `cbw synth` writes), kitti-raw (DATE/DATE_drive_NNNN_sync/image_02/data + calib),
    /// kitti-odom (sequences/NN/image_2 + calib.txt, poses/NN.txt; trains on 00-08), folder
    /// (frames or sub-folders of frames, or a video, with cam.txt or intrinsics.json), ddad
    /// (ddad.json + scene_*.json, calibration/, rgb/, point_cloud/ as released; trains on its
    /// train scenes, validates on its val scenes).
    #[arg(long)]
    dataset: Option<DatasetKind>,
    /// `data.camera`. DDAD: the camera to train on (default CAMERA_01, the front camera;
    /// CAMERA_05 ... CAMERA_09 for the others). KITTI odometry: image_0 / image_1 (grey, read
    /// as three equal channels) or image_2 / image_3 (colour); by default image_2, or image_0
    /// where a sequence has no image_2.
    #[arg(long)]
    camera: Option<String>,
    /// `data.split_file`, KITTI raw: a split file (e.g. the Eigen test list) whose drives are
    /// never trained on.
    #[arg(long, value_name = "FILE")]
    split_file: Option<PathBuf>,
    /// `data.train_split`, KITTI raw: train only on the frames this split file lists
    /// (`DATE/DRIVE FRAME [l|r]` per line, as monodepth2's train_files.txt); snippets never
    /// bridge a gap in the list.
    #[arg(long, value_name = "FILE")]
    train_split: Option<PathBuf>,
    /// `data.val_split`, KITTI raw: validation frames (same format), never trained on; their
    /// depth is scored against their velodyne scans every `train.val_lidar_every` steps
    /// (default 100; Eigen protocol: AbsRel, RMSE, δ1) into metrics.jsonl, TensorBoard and
    /// pictures/loss.png.
    #[arg(long, value_name = "FILE")]
    val_split: Option<PathBuf>,
    /// `model.encoder_weights`: torchvision-named ImageNet weights for DepthNet's encoder
    /// (.safetensors or .pth).
    #[arg(long, value_name = "FILE")]
    encoder_weights: Option<PathBuf>,
    /// `model.init_from`: start DepthNet and CameraNet from another run's newest checkpoint
    /// (its weight average when it keeps one), e.g. a run on the built-in world or on KITTI
    /// fine-tuned on your own video. Same networks required; steps, optimizer and schedule
    /// start afresh.
    #[arg(long, value_name = "RUN")]
    init_from: Option<PathBuf>,
    #[command(flatten)]
    settings: SettingsArgs,
    /// The run directory (default: runs/PRESET).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir from its newest checkpoint, with its saved configuration
    /// (with --max-steps N: a finished or stopped run trains on to N steps in all).
    #[arg(long)]
    resume: bool,
    /// Where to train.
    #[arg(long, value_enum, default_value_t = DeviceKind::Cpu)]
    device: DeviceKind,
}

impl TrainArgs {
    fn has_overrides(&self) -> bool {
        self.data.is_some()
            || self.dataset.is_some()
            || self.camera.is_some()
            || self.split_file.is_some()
            || self.train_split.is_some()
            || self.val_split.is_some()
            || self.encoder_weights.is_some()
            || self.init_from.is_some()
            || self.settings.any()
    }

    /// Defaults, then the recipe, then the TOML file, then the flags, then `--set`. Without
    /// `--recipe` the recipe is the dataset's default ([`cbwloss::recipes::default_for`]),
    /// known once the file and flags have said which dataset it is.
    fn build_config(&self) -> Result<Config> {
        let c = self.settings.build(
            &[],
            |c| Some(cbwloss::recipes::default_for(c.data.dataset).name),
            |c| Ok(self.own(c)),
        )?;
        if c.data.path.as_os_str().is_empty() {
            bail!("no dataset: pass --data DIR (or set data.path in --config)");
        }
        Ok(c)
    }

    /// The data flags of this command on top of `c`.
    fn own(&self, mut c: Config) -> Config {
        if let Some(v) = &self.data {
            c.data.path = v.clone();
        }
        if let Some(v) = self.dataset {
            c.data.dataset = v;
        }
        if let Some(v) = &self.camera {
            c.data.camera = v.clone();
        }
        if let Some(v) = &self.split_file {
            c.data.split_file = Some(v.clone());
        }
        if let Some(v) = &self.train_split {
            c.data.train_split = Some(v.clone());
        }
        if let Some(v) = &self.val_split {
            c.data.val_split = Some(v.clone());
        }
        if let Some(v) = &self.encoder_weights {
            c.model.encoder_weights = Some(v.clone());
        }
        if let Some(v) = &self.init_from {
            c.model.init_from = Some(v.clone());
        }
        c
    }
}

/// Stop requests from Ctrl-C.
pub static STOP: AtomicBool = AtomicBool::new(false);

/// The first Ctrl-C asks the loop to checkpoint and stop; a second one aborts.
pub fn install_ctrlc() -> Result<()> {
    ctrlc::set_handler(|| {
        if STOP.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping after this step and writing a checkpoint (Ctrl-C again to abort)");
    })
    .context("installing the Ctrl-C handler")
}

pub fn run(args: TrainArgs) -> Result<()> {
    let (config, run_dir) = if args.resume {
        let run_dir = args
            .run_dir
            .clone()
            .context("--resume needs --run-dir (the run to continue)")?;
        let mut others = args.clone();
        others.settings.max_steps = None;
        if others.has_overrides() {
            bail!(
                "--resume continues a run with its saved configuration ({}); drop the other \
                 settings (only --max-steps may change: it extends the run)",
                run_dir.join("config.toml").display()
            );
        }
        let mut config = Config::from_run_dir(&run_dir)?;
        if let Some(n) = args.settings.max_steps {
            config.train.max_steps = Some(n);
        }
        (config, run_dir)
    } else {
        let config = args.build_config()?;
        let run_dir = args
            .run_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(config.loss.preset.name()));
        (config, run_dir)
    };
    install_ctrlc()?;
    match args.device {
        DeviceKind::Cpu => {
            train_on::<cbwloss::CpuTrainBackend>(config, &run_dir, args.resume, Default::default())
        }
        DeviceKind::Cuda => {
            require_cuda_build()?;
            #[cfg(feature = "cuda")]
            {
                return train_on::<cbwloss::CudaTrainBackend>(
                    config,
                    &run_dir,
                    args.resume,
                    Default::default(),
                );
            }
            #[allow(unreachable_code)]
            Ok(())
        }
    }
}

fn train_on<B: AutodiffBackend>(
    config: Config,
    run_dir: &Path,
    resume: bool,
    device: Device<B>,
) -> Result<()> {
    let mut trainer = Trainer::<B>::new(config, run_dir, device, resume)
        .with_context(|| format!("preparing the run in {}", run_dir.display()))?;
    let c = trainer.config();
    tracing::info!(
        "training {} + {} with preset `{}` on {} at {}x{}, {}-frame snippets, batch {}; run dir {}",
        c.model.backbone.name(),
        c.model.pose_net.name(),
        c.loss.preset,
        c.data.path.display(),
        c.data.height,
        c.data.width,
        c.data.snippet_length,
        c.train.batch_size,
        run_dir.display()
    );
    let observer = BarObserver {
        bar: progress::bar(trainer.total_steps() as u64, "training"),
    };
    let summary = trainer.run(&STOP, &observer).context("training")?;
    observer.bar.finish_and_clear();
    if summary.stopped {
        tracing::info!("stopped at step {}", summary.steps);
    } else {
        tracing::info!(
            "finished {} steps; run dir {}",
            summary.steps,
            run_dir.display()
        );
    }
    let n = summary.losses.len().max(1) as f64;
    tracing::info!(
        "per step: {:.0} ms compute, {:.1} ms waiting for data ({:.1} % of the step time)",
        summary.compute_ms / n,
        summary.data_wait_ms / n,
        100.0 * summary.data_wait_share()
    );
    if let Some(dir) = summary.checkpoint {
        tracing::info!("checkpoint: {}", dir.display());
    }
    if let Some(step) = summary.stopped_on_saturation {
        bail!(
            "training stopped at step {step}: DepthNet's output saturated at step {} (one depth \
             for every pixel) and stayed so, and such a run does not recover. Its last \
             checkpoint (step {step}) is in {}. Start a new run with {}",
            summary.depth_saturated_at.unwrap_or(step),
            run_dir.join("checkpoints").display(),
            cbwloss::train::saturation_advice(trainer.config())
        );
    }
    if summary.stopped {
        return Err(super::Interrupted {
            resume_with: format!("cbw train --resume --run-dir {}", run_dir.display()),
        }
        .into());
    }
    Ok(())
}

struct BarObserver {
    bar: ProgressBar,
}

impl TrainObserver for BarObserver {
    fn on_start(&self, start_step: usize, total_steps: usize) {
        self.bar.set_length(total_steps as u64);
        self.bar.set_position(start_step as u64);
        self.bar.reset_eta();
    }

    fn on_step(&self, r: &StepReport) {
        let terms: Vec<String> = r
            .values
            .terms
            .iter()
            .map(|(n, v)| format!("{}={v:.4}", n.name()))
            .collect();
        self.bar.set_position(r.step as u64);
        self.bar.set_message(format!(
            "epoch {} loss {:.4} [{}] data {:.0} ms",
            r.epoch,
            r.values.total,
            terms.join(" "),
            r.data_ms
        ));
    }

    fn on_validation(&self, r: &ValidationReport) {
        let depth = r
            .depth
            .map(|m| {
                format!(
                    ", AbsRel {:.4} RMSE {:.3} δ1 {:.4}",
                    m.abs_rel, m.rmse, m.a1
                )
            })
            .unwrap_or_default();
        self.bar.println(format!(
            "epoch {} (step {}): validation loss {:.4}{depth}",
            r.epoch, r.step, r.loss
        ));
    }
}
