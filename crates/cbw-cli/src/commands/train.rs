use std::{
    path::{Path, PathBuf},
    sync::atomic::{AtomicBool, Ordering},
};

use anyhow::{bail, Context, Result};
use burn::tensor::{backend::AutodiffBackend, Device};
use cbwloss::{
    config::{Config, InversePose},
    data::datasets::DatasetKind,
    losses::{Preset, SmoothnessOn},
    models::{Backbone, PoseInit, PoseNetKind},
    train::{StepReport, TrainObserver, Trainer, ValidationReport},
};
use indicatif::ProgressBar;

use super::{parse_size, require_cuda_build, DeviceKind};
use crate::progress;

/// Train DepthNet and CameraNet with the CbwLoss.
///
/// Settings come from the defaults, then `--config FILE.toml`, then the flags below. The
/// resolved configuration is written to RUN_DIR/config.toml before the first step; checkpoints
/// go to RUN_DIR/checkpoints/ and per-step metrics to RUN_DIR/metrics.jsonl. Ctrl-C writes a
/// checkpoint and exits; `--resume` continues exactly where the run stopped.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Dataset root (see --dataset for the layouts; `cbw data check` validates one).
    #[arg(long)]
    data: Option<PathBuf>,
    /// The layout of --data: synthetic (train/ val/ of sequence folders, as `cbw synth`
    /// writes), kitti-raw (DATE/DATE_drive_NNNN_sync/image_02/data + calib), kitti-odom
    /// (sequences/NN/image_2 + calib.txt, poses/NN.txt; trains on 00-08), folder (frames or
    /// sub-folders of frames, or a video, with cam.txt or intrinsics.json), ddad (ddad.json +
    /// scene_*.json, calibration/, rgb/, point_cloud/ as released; trains on its train scenes,
    /// validates on its val scenes).
    #[arg(long)]
    dataset: Option<DatasetKind>,
    /// DDAD: the camera to train on (default CAMERA_01, the front camera; CAMERA_05 ...
    /// CAMERA_09 for the others). KITTI odometry: image_0 / image_1 (grey, read as three
    /// equal channels) or image_2 / image_3 (colour); by default image_2, or image_0 where a
    /// sequence has no image_2.
    #[arg(long)]
    camera: Option<String>,
    /// KITTI raw: a split file (e.g. the Eigen test list); its drives are never trained on.
    #[arg(long)]
    split_file: Option<PathBuf>,
    /// KITTI raw: train only on the frames this split file lists (`DATE/DRIVE FRAME [l|r]` per
    /// line, as monodepth2's train_files.txt); snippets never bridge a gap in the list.
    #[arg(long, value_name = "FILE")]
    train_split: Option<PathBuf>,
    /// KITTI raw: validation frames (same format), never trained on; their depth is scored
    /// against their velodyne scans every `train.val_lidar_every` steps (default 100; Eigen
    /// protocol: AbsRel, RMSE, δ1) into metrics.jsonl, TensorBoard and pictures/loss.png.
    #[arg(long, value_name = "FILE")]
    val_split: Option<PathBuf>,
    /// Set any configuration key (repeatable), after --config and the other flags:
    /// `--set train.val_lidar_every=50 --set loss.automask=true`. Keys as in RUN/config.toml.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Turn off training augmentation (random zoom + crop, flip, colour jitter).
    #[arg(long)]
    no_augment: bool,
    /// Largest random zoom of the augmentation (`data.augment.max_scale`, SPEC §7: 1.15); 1
    /// turns the zoom and its crop off and keeps the flip and colour jitter.
    #[arg(long)]
    max_zoom: Option<f64>,
    /// Folder from a video: decode at this many frames per second.
    #[arg(long)]
    fps: Option<f64>,
    /// Loss-weight preset (see `cbw presets`); default: full.
    #[arg(long)]
    preset: Option<Preset>,
    /// A recipe (`cbw recipes` lists them) or a TOML file of one: the layer of settings under
    /// --config and the flags. Default: `real-video` on kitti-raw, ddad and folder (the
    /// paper's loss + auto-mask + a frame stride from the motion, without which the depth runs
    /// to the cap on slow driving), `paper` on synthetic and kitti-odom.
    #[arg(long, value_name = "NAME|FILE")]
    recipe: Option<String>,
    /// A TOML file overriding the recipe (unknown keys are an error).
    #[arg(long)]
    config: Option<PathBuf>,
    /// The run directory (default: runs/PRESET).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir from its newest checkpoint, with its saved configuration.
    #[arg(long)]
    resume: bool,
    /// Where to train.
    #[arg(long, value_enum, default_value_t = DeviceKind::Cpu)]
    device: DeviceKind,
    /// DepthNet encoder: resnet18 or resnet50.
    #[arg(long)]
    backbone: Option<Backbone>,
    /// CameraNet: pn7, pn7-gn or resnet18.
    #[arg(long)]
    pose_net: Option<PoseNetKind>,
    /// Inverse pose: computed (closed form, "Cinv") or predicted (second pass, "Pinv").
    #[arg(long)]
    inverse_pose: Option<InversePose>,
    /// PN7's initialisation: xavier (the default: Xavier-uniform weights, zero biases, as
    /// SfMLearner and SC-SfMLearner; the paper does not say) or uniform (burn's and PyTorch's
    /// default, with which PN7 starts as a near-constant and the depth can collapse).
    #[arg(long)]
    pose_init: Option<PoseInit>,
    /// Beyond the paper: monodepth2's auto-masking (pixels the unwarped reference explains at
    /// least as well are left out of the photometric terms).
    #[arg(long)]
    automask: bool,
    /// Beyond the paper, with --automask: the auto-masked pixels are left out of the depth
    /// structure consistency too (without it the DSC's ε pushes their depth up unopposed).
    #[arg(long, requires = "automask")]
    automask_dsc: bool,
    /// With --automask: the step from which the auto-mask applies; before it the loss runs
    /// without it, so CameraNet and the depth scale first learn from every pixel (default 0).
    #[arg(long, requires = "automask", value_name = "STEP")]
    automask_from: Option<usize>,
    /// With --automask: the step at which the auto-mask stops applying; from it on the loss
    /// runs without it again, so far, barely moving scenery gets its photometric signal back
    /// (default: never).
    #[arg(long, requires = "automask", value_name = "STEP")]
    automask_until: Option<usize>,
    /// With --automask-until: at that step lift the auto-mask only from the pixels whose
    /// predicted depth is beyond this quantile of their image's depths (the far, barely moving
    /// scenery), and keep it on the rest, the objects moving with the camera among them
    /// (e.g. 0.5: the far half of each image; default 0: the whole mask is lifted).
    #[arg(long, value_name = "Q")]
    automask_release_quantile: Option<f64>,
    /// With --automask: pixels whose rigid flow (from the predicted depth and pose) is below
    /// this many pixels are never auto-masked, so far, barely moving scenery keeps its
    /// photometric signal (default 0: off).
    #[arg(long, requires = "automask", value_name = "PX")]
    automask_min_flow: Option<f64>,
    /// With --automask: a pixel is masked only where its warped error exceeds (1 + M) times
    /// the unwarped reference's, so pixels the warp explains about as well (far, barely
    /// moving scenery) keep their photometric signal (default 0: monodepth2's test).
    #[arg(long, requires = "automask", value_name = "M")]
    automask_margin: Option<f64>,
    /// Beyond the paper: monodepth2's per-pixel minimum over the references in the ref->tgt
    /// photometric term.
    #[arg(long)]
    min_reprojection: bool,
    /// Depth smoothness on mean-normalised depth (the paper) or disparity (monodepth2).
    #[arg(long)]
    smoothness_on: Option<SmoothnessOn>,
    /// Beyond the paper: the depth structure difference's ε in units of each image's mean
    /// depth (scale-invariant DSC and adaptive weights).
    #[arg(long)]
    relative_dsc_epsilon: bool,
    /// Beyond the paper: the depth structure difference's ε in units of the two compared
    /// depths' mean (a Charbonnier of the relative difference: no push towards far depths;
    /// use with --scale-gauge)
    #[arg(long, conflicts_with = "relative_dsc_epsilon")]
    local_dsc_epsilon: bool,
    /// Beyond the paper: divide every depth of a snippet by the target's mean depth before the
    /// loss (fixes the depth's overall scale, which the loss otherwise lets drift).
    #[arg(long)]
    normalize_depth: bool,
    /// Beyond the paper: weight of a scale gauge, w·(mean ln depth)², that holds the batch's
    /// geometric mean depth near 1 (0: off). Gives the auto-mask a scale it cannot move.
    #[arg(long)]
    scale_gauge: Option<f64>,
    /// Beyond the paper: leave this fraction of each image's pixels with the largest
    /// photometric error out of the photometric terms (moving objects; 0: none).
    #[arg(long)]
    outlier_fraction: Option<f64>,
    /// Frames per snippet, target in the middle: 3 or 5.
    #[arg(long)]
    snippet_length: Option<usize>,
    /// Input size HxW (multiples of 32); frames of another size are resized to it.
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Snippets per batch.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Epochs.
    #[arg(long)]
    epochs: Option<usize>,
    /// Stop after this many steps in total.
    #[arg(long)]
    max_steps: Option<usize>,
    /// AdamW learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Beyond the paper: CameraNet's learning rate as a multiple of --lr (in [0, 1]; default
    /// 1: one rate for both networks, as the paper).
    #[arg(long, value_name = "F")]
    pose_lr_factor: Option<f64>,
    /// With --pose-lr-factor: the step from which CameraNet's own rate applies; before it both
    /// networks learn at --lr (default 0: from the start).
    #[arg(long, value_name = "STEP")]
    pose_lr_from: Option<usize>,
    /// Seed of initialisation and data order.
    #[arg(long)]
    seed: Option<u64>,
    /// torchvision-named ImageNet weights for the DepthNet encoder (.safetensors or .pth).
    #[arg(long)]
    encoder_weights: Option<PathBuf>,
    /// Checkpoint every N steps.
    #[arg(long)]
    checkpoint_every: Option<usize>,
}

impl TrainArgs {
    fn has_overrides(&self) -> bool {
        self.data.is_some()
            || self.dataset.is_some()
            || self.camera.is_some()
            || self.split_file.is_some()
            || self.train_split.is_some()
            || self.val_split.is_some()
            || !self.set.is_empty()
            || self.no_augment
            || self.max_zoom.is_some()
            || self.fps.is_some()
            || self.preset.is_some()
            || self.config.is_some()
            || self.recipe.is_some()
            || self.backbone.is_some()
            || self.pose_net.is_some()
            || self.inverse_pose.is_some()
            || self.pose_init.is_some()
            || self.automask
            || self.automask_dsc
            || self.automask_from.is_some()
            || self.automask_until.is_some()
            || self.automask_release_quantile.is_some()
            || self.automask_min_flow.is_some()
            || self.automask_margin.is_some()
            || self.min_reprojection
            || self.smoothness_on.is_some()
            || self.relative_dsc_epsilon
            || self.local_dsc_epsilon
            || self.normalize_depth
            || self.scale_gauge.is_some()
            || self.outlier_fraction.is_some()
            || self.snippet_length.is_some()
            || self.size.is_some()
            || self.batch_size.is_some()
            || self.epochs.is_some()
            || self.max_steps.is_some()
            || self.lr.is_some()
            || self.pose_lr_factor.is_some()
            || self.pose_lr_from.is_some()
            || self.seed.is_some()
            || self.encoder_weights.is_some()
            || self.checkpoint_every.is_some()
    }

    /// Defaults, then the recipe, then the TOML file, then the flags, then `--set`. Without
    /// `--recipe` the recipe is the dataset's default ([`cbwloss::recipes::default_for`]),
    /// known once the file and flags have said which dataset it is.
    fn build_config(&self) -> Result<Config> {
        let (name, text) = match &self.recipe {
            Some(r) => cbwloss::recipes::load(r)?,
            None => {
                let dataset = self.layered(Config::default())?.data.dataset;
                let r = cbwloss::recipes::default_for(dataset);
                (r.name.to_string(), r.toml.to_string())
            }
        };
        tracing::info!("recipe `{name}` (`cbw recipes --show NAME` prints one)");
        self.layered(Config::default().with_toml_layer(&text, &name)?)
    }

    /// `base`, then the TOML file, then the flags, then `--set`.
    fn layered(&self, base: Config) -> Result<Config> {
        let mut c = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("reading {}", p.display()))?;
                base.with_toml_layer(&text, &p.display().to_string())?
            }
            None => base,
        };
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
        if self.no_augment {
            c.data.augment.enabled = false;
        }
        if let Some(v) = self.max_zoom {
            c.data.augment.max_scale = v;
        }
        if let Some(v) = self.fps {
            c.data.fps = Some(v);
        }
        if let Some(v) = self.preset {
            c.loss.preset = v;
            c.loss.weights = None;
        }
        if let Some(v) = self.backbone {
            c.model.backbone = v;
        }
        if let Some(v) = self.pose_net {
            c.model.pose_net = v;
        }
        if let Some(v) = self.inverse_pose {
            c.model.inverse_pose = v;
        }
        if let Some(v) = self.pose_init {
            c.model.pose_init = v;
        }
        if self.automask {
            c.loss.automask = true;
        }
        if self.automask_dsc {
            c.loss.automask_dsc = true;
        }
        if let Some(v) = self.automask_from {
            c.loss.automask_from = v;
        }
        if let Some(v) = self.automask_until {
            c.loss.automask_until = Some(v);
        }
        if let Some(v) = self.automask_release_quantile {
            c.loss.automask_release_quantile = v;
        }
        if let Some(v) = self.automask_min_flow {
            c.loss.automask_min_flow = v;
        }
        if let Some(v) = self.automask_margin {
            c.loss.automask_margin = v;
        }
        if self.min_reprojection {
            c.loss.min_reprojection = true;
        }
        if let Some(v) = self.smoothness_on {
            c.loss.smoothness_on = v;
        }
        if self.relative_dsc_epsilon {
            c.loss.relative_dsc_epsilon = true;
        }
        if self.local_dsc_epsilon {
            c.loss.local_dsc_epsilon = true;
        }
        if self.normalize_depth {
            c.loss.normalize_depth = true;
        }
        if let Some(v) = self.scale_gauge {
            c.loss.scale_gauge = v;
        }
        if let Some(v) = self.outlier_fraction {
            c.loss.photo_outlier_fraction = v;
        }
        if let Some(v) = self.snippet_length {
            c.data.snippet_length = v;
        }
        if let Some((h, w)) = self.size {
            c.data.height = h;
            c.data.width = w;
        }
        if let Some(v) = self.batch_size {
            c.train.batch_size = v;
        }
        if let Some(v) = self.epochs {
            c.train.epochs = v;
        }
        if let Some(v) = self.max_steps {
            c.train.max_steps = Some(v);
        }
        if let Some(v) = self.lr {
            c.train.learning_rate = v;
        }
        if let Some(v) = self.pose_lr_factor {
            c.train.pose_lr_factor = v;
        }
        if let Some(v) = self.pose_lr_from {
            c.train.pose_lr_from = v;
        }
        if let Some(v) = self.seed {
            c.train.seed = v;
        }
        if let Some(v) = &self.encoder_weights {
            c.model.encoder_weights = Some(v.clone());
        }
        if let Some(v) = self.checkpoint_every {
            c.train.checkpoint_every = v;
        }
        for assignment in &self.set {
            c = c.with_set(assignment)?;
        }
        if c.data.path.as_os_str().is_empty() {
            bail!("no dataset: pass --data DIR (or set data.path in --config)");
        }
        Ok(c)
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
        if args.has_overrides() {
            bail!("--resume continues a run with its saved configuration ({}); drop the other settings", run_dir.join("config.toml").display());
        }
        (Config::from_run_dir(&run_dir)?, run_dir)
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
