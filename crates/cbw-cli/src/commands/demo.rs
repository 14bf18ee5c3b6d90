use std::{path::PathBuf, sync::Mutex};

use anyhow::{Context, Result};
use cbwloss::{
    config::Config,
    data::synthetic_dataset::SynthConfig,
    demo::{run_demo, DemoObserver, DemoOptions},
    losses::{Preset, SmoothnessOn},
    models::{Backbone, PoseInit, PoseNetKind},
    train::{StepReport, TrainObserver, ValidationReport},
};
use indicatif::ProgressBar;

use super::{parse_size, train::STOP};
use crate::progress;

/// The main job on a fresh machine: generate the built-in synthetic driving world (cached),
/// train DepthNet + CameraNet with the full CbwLoss, score them on held-out test sequences
/// against non-learned baselines, and write report.md, report.json and pictures/ into the run
/// directory. The defaults finish in about 8 minutes on 2 CPU cores.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// The run directory (report, pictures, checkpoints, metrics log).
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// Loss preset.
    #[arg(long, default_value = "full")]
    preset: Preset,
    /// Test frames shown in pictures/depth.png.
    #[arg(long, default_value_t = 4)]
    pictures: usize,
    #[command(flatten)]
    common: WorldAndBudget,
}

/// The world and the training budget, shared by `demo` and `ablate`.
#[derive(clap::Args, Clone)]
pub struct WorldAndBudget {
    /// Where the world is generated (reused when it holds the same world).
    #[arg(long, default_value = "data/demo-world")]
    pub world: PathBuf,
    /// Training steps (about 0.4-0.5 s each at the default size on 2 idle cores: the default
    /// trains in about 9-10 minutes).
    #[arg(long, default_value_t = 1200)]
    pub steps: usize,
    /// Image size HxW of the world and the networks.
    #[arg(long, default_value = "64x160", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Training sequences (plus one validation and four test sequences).
    #[arg(long, default_value_t = 8)]
    pub sequences: usize,
    /// Frames per sequence.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    /// Seed of the world, the initialisation and the data order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed of the world alone (default: `--seed`): compare initialisations on one world with
    /// `--world-seed 0 --seed 1`, `--seed 2`, ...
    #[arg(long)]
    pub world_seed: Option<u64>,
    /// DepthNet encoder.
    #[arg(long, default_value = "resnet18")]
    pub backbone: Backbone,
    /// CameraNet: pn7 (SfMLearner's, the paper's default), resnet18 (the paper's "RN18" pose
    /// encoder, about 20 % more training time) or pn7-gn (PN7 with GroupNorm, "PN7*").
    #[arg(long, default_value = "pn7")]
    pub pose_net: PoseNetKind,
    /// PN7's initialisation: xavier (Xavier-uniform weights, zero biases, as SfMLearner and
    /// SC-SfMLearner; the paper does not say) or uniform (burn's and PyTorch's default, with
    /// which PN7 starts as a near-constant and the depth can collapse).
    #[arg(long, default_value = "xavier")]
    pub pose_init: PoseInit,
    /// Beyond the paper: monodepth2's auto-masking of pixels the unwarped reference explains.
    #[arg(long)]
    pub automask: bool,
    /// Beyond the paper, with --automask: the auto-masked pixels are left out of the depth
    /// structure consistency too (without it the DSC's ε pushes their depth up unopposed).
    #[arg(long, requires = "automask")]
    pub automask_dsc: bool,
    /// With --automask: the step from which the auto-mask applies; before it the loss runs
    /// without it, so CameraNet and the depth scale first learn from every pixel.
    #[arg(long, requires = "automask", default_value_t = 0, value_name = "STEP")]
    pub automask_from: usize,
    /// With --automask: the step at which the auto-mask stops applying; from it on the loss
    /// runs without it again, so far, barely moving scenery gets its photometric signal back
    /// (e.g. the step of --lr-decay-at; default: never).
    #[arg(long, requires = "automask", value_name = "STEP")]
    pub automask_until: Option<usize>,
    /// With --automask-until: at that step lift the auto-mask only from the pixels whose
    /// predicted depth is beyond this quantile of their image's depths (the far, barely moving
    /// scenery), and keep it on the rest, the objects moving with the camera among them
    /// (e.g. 0.5: the far half of each image; default 0: the whole mask is lifted).
    #[arg(
        long,
        requires = "automask_until",
        default_value_t = 0.0,
        value_name = "Q"
    )]
    pub automask_release_quantile: f64,
    /// With --automask: pixels whose rigid flow (from the predicted depth and pose) is below
    /// this many pixels are never auto-masked, so far, barely moving scenery keeps its
    /// photometric signal (0: off).
    #[arg(long, requires = "automask", default_value_t = 0.0, value_name = "PX")]
    pub automask_min_flow: f64,
    /// With --automask: a pixel is masked only where its warped error exceeds (1 + M) times
    /// the unwarped reference's, so pixels the warp explains about as well (far, barely
    /// moving scenery) keep their photometric signal (0: monodepth2's test).
    #[arg(long, requires = "automask", default_value_t = 0.0, value_name = "M")]
    pub automask_margin: f64,
    /// Beyond the paper: monodepth2's per-pixel minimum over the references.
    #[arg(long)]
    pub min_reprojection: bool,
    /// Depth smoothness on mean-normalised depth (the paper) or disparity (monodepth2).
    #[arg(long, default_value = "depth")]
    pub smoothness_on: SmoothnessOn,
    /// Beyond the paper: the depth structure difference's ε in units of each image's mean
    /// depth (scale-invariant DSC and adaptive weights).
    #[arg(long)]
    pub relative_dsc_epsilon: bool,
    /// Beyond the paper: the depth structure difference's ε in units of the two compared
    /// depths' mean (a Charbonnier of the relative difference: no push towards far depths;
    /// use with --scale-gauge)
    #[arg(long, conflicts_with = "relative_dsc_epsilon")]
    pub local_dsc_epsilon: bool,
    /// Beyond the paper: divide every depth of a snippet by the target's mean depth before the
    /// loss (fixes the depth's overall scale, which the loss otherwise lets drift).
    #[arg(long)]
    pub normalize_depth: bool,
    /// Beyond the paper: weight of a scale gauge, w·(mean ln depth)², that holds the batch's
    /// geometric mean depth near 1 (0: off). Gives the auto-mask a scale it cannot move.
    #[arg(long, default_value_t = 0.0)]
    pub scale_gauge: f64,
    /// Beyond the paper: leave this fraction of each image's pixels with the largest
    /// photometric error out of the photometric terms (moving objects; 0: none).
    #[arg(long, default_value_t = 0.0)]
    pub outlier_fraction: f64,
    /// Weight of the edge-aware depth smoothness (λd of both directions, where the preset
    /// uses the term; the paper: 0.01).
    #[arg(long)]
    pub depth_smoothness: Option<f64>,
    /// Step decay of the learning rate: x0.1 after this fraction of the steps (0: constant).
    #[arg(long, default_value_t = 0.0)]
    pub lr_decay_at: f64,
    /// AdamW learning rate (above the paper's 1e-4: the demo trains for minutes, not days).
    #[arg(long, default_value_t = 5e-4)]
    pub lr: f64,
    /// Beyond the paper: CameraNet's learning rate as a multiple of --lr (in [0, 1]; 1: one
    /// rate for both networks, as the paper).
    #[arg(long, default_value_t = 1.0, value_name = "F")]
    pub pose_lr_factor: f64,
    /// With --pose-lr-factor: the step from which CameraNet's own rate applies; before it both
    /// networks learn at --lr (0: from the start).
    #[arg(long, default_value_t = 0, value_name = "STEP")]
    pub pose_lr_from: usize,
    /// Snippets per batch.
    #[arg(long, default_value_t = 2)]
    pub batch_size: usize,
    /// Linear learning-rate warm-up over the first N steps.
    #[arg(long, default_value_t = 20)]
    pub warmup_steps: usize,
    /// Clip each parameter's gradient to this L2 norm (0 = no clipping).
    #[arg(long, default_value_t = 0.0)]
    pub grad_clip: f64,
    /// Beyond the paper: clip the L2 norm of all the gradients together to this value
    /// (PyTorch's clip_grad_norm_; 0 = off).
    #[arg(long, default_value_t = 0.0, value_name = "NORM")]
    pub grad_clip_global: f64,
    /// Beyond the paper: clip the global gradient norm to K (>= 1) times its running average
    /// over about the last 50 steps, so one unusual batch moves the weights no more than an
    /// ordinary one (0 = off).
    #[arg(long, default_value_t = 0.0, value_name = "K")]
    pub grad_clip_relative: f64,
    /// Re-estimate BatchNorm's running statistics with the weights an evaluation scores, over
    /// the last N training batches, before each evaluation and at the end (0: the exponential
    /// average training leaves).
    #[arg(long, default_value_t = 16)]
    pub bn_recalibration: usize,
    /// Evaluate (and keep at the end) an exponential moving average of the weights with this
    /// decay (0.99: about the last 100 steps; 0: the last step's weights, as the paper).
    #[arg(long, default_value_t = 0.99)]
    pub weight_average: f64,
    /// Frames per training snippet (3, or 5 as in the paper's main setting: twice the
    /// references, about twice the time per step).
    #[arg(long, default_value_t = 3)]
    pub snippet_length: usize,
    /// Score the model on the test sequences every N steps (the learning curve in the report
    /// and pictures/learning_curve.png; about 5 s each; 0: only at the end).
    #[arg(long, default_value_t = 200)]
    pub eval_every: usize,
    /// Train without augmentation (by default the demo, like `cbw train`, uses SPEC §7's
    /// random zoom + crop, flip and colour jitter).
    #[arg(long)]
    pub no_augment: bool,
    /// Largest random zoom of the augmentation (SPEC §7: 1.15); 1 turns the zoom and its crop
    /// off and keeps the flip and colour jitter (monodepth2's augmentation). The networks do
    /// not see the intrinsics, so the crop's shift of the principal point is, to CameraNet, the
    /// same image change as a sideways or vertical translation.
    #[arg(long, default_value_t = cbwloss::data::augment::AugmentConfig::default().max_scale)]
    pub max_zoom: f64,
    /// Set any training configuration key (repeatable), after the flags above:
    /// `--set train.weight_average=0.99`. Keys as in RUN/config.toml (`cbw train --help`).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl WorldAndBudget {
    /// The demo options for one preset.
    pub fn options(
        &self,
        preset: Preset,
        run_dir: PathBuf,
        pictures: usize,
    ) -> Result<DemoOptions> {
        let synth = SynthConfig {
            train_sequences: self.sequences,
            val_sequences: 1,
            test_sequences: 4,
            frames: self.frames,
            height: self.size.0,
            width: self.size.1,
            seed: self.world_seed.unwrap_or(self.seed),
        };
        let mut config = Config::default();
        config.loss.preset = preset;
        if let Some(v) = self.depth_smoothness {
            let mut w = preset.weights();
            for x in [&mut w.smooth_depth_tgt, &mut w.smooth_depth_ref] {
                if *x > 0.0 {
                    *x = v;
                }
            }
            config.loss.weights = Some(w);
        }
        config.model.backbone = self.backbone;
        config.model.pose_net = self.pose_net;
        config.model.pose_init = self.pose_init;
        config.loss.automask = self.automask;
        config.loss.automask_dsc = self.automask_dsc;
        config.loss.automask_from = self.automask_from;
        config.loss.automask_until = self.automask_until;
        config.loss.automask_release_quantile = self.automask_release_quantile;
        config.loss.automask_min_flow = self.automask_min_flow;
        config.loss.automask_margin = self.automask_margin;
        config.loss.min_reprojection = self.min_reprojection;
        config.loss.smoothness_on = self.smoothness_on;
        config.loss.relative_dsc_epsilon = self.relative_dsc_epsilon;
        config.loss.local_dsc_epsilon = self.local_dsc_epsilon;
        config.loss.normalize_depth = self.normalize_depth;
        config.loss.scale_gauge = self.scale_gauge;
        config.loss.photo_outlier_fraction = self.outlier_fraction;
        config.train.lr_decay_at = (self.lr_decay_at > 0.0).then_some(self.lr_decay_at);
        config.train.max_steps = Some(self.steps);
        config.train.epochs = 10_000;
        config.train.learning_rate = self.lr;
        config.train.pose_lr_factor = self.pose_lr_factor;
        config.train.pose_lr_from = self.pose_lr_from;
        config.train.batch_size = self.batch_size;
        config.train.warmup_steps = self.warmup_steps;
        config.train.grad_clip_norm = (self.grad_clip > 0.0).then_some(self.grad_clip);
        config.train.grad_clip_global =
            (self.grad_clip_global > 0.0).then_some(self.grad_clip_global);
        config.train.grad_clip_relative =
            (self.grad_clip_relative > 0.0).then_some(self.grad_clip_relative);
        config.train.bn_recalibration = self.bn_recalibration;
        config.train.weight_average = self.weight_average;
        config.data.snippet_length = self.snippet_length;
        config.train.seed = self.seed;
        config.data.augment.enabled = !self.no_augment;
        config.data.augment.max_scale = self.max_zoom;
        config.train.checkpoint_every = 50;
        config.train.val_max_snippets = Some(16);
        for assignment in &self.set {
            config = config.with_set(assignment)?;
        }
        Ok(DemoOptions {
            world_dir: self.world.clone(),
            run_dir,
            synth,
            config,
            pictures,
            eval_every: self.eval_every,
        })
    }
}

/// Runs the demo pipeline for one set of options with progress bars; `None` when stopped.
pub fn run_one(opts: &DemoOptions) -> Result<Option<cbwloss::demo::DemoReport>> {
    let observer = StageBars {
        bar: Mutex::new(None),
    };
    let report = run_demo::<cbwloss::CpuTrainBackend>(opts, Default::default(), &STOP, &observer)
        .with_context(|| format!("running into {}", opts.run_dir.display()))?;
    observer.finish();
    Ok(report)
}

pub fn run(args: DemoArgs) -> Result<()> {
    let opts = args
        .common
        .options(args.preset, args.out.clone(), args.pictures)?;
    super::train::install_ctrlc()?;
    let Some(report) = run_one(&opts)? else {
        return Err(super::Interrupted {
            resume_with: "cbw demo with the same flags".into(),
        }
        .into());
    };
    println!("{}", report.markdown());
    tracing::info!("report: {}", args.out.join("report.md").display());
    Ok(())
}

struct StageBars {
    bar: Mutex<Option<ProgressBar>>,
}

impl StageBars {
    fn with(&self, f: impl FnOnce(&ProgressBar)) {
        if let Ok(g) = self.bar.lock() {
            if let Some(b) = g.as_ref() {
                f(b);
            }
        }
    }

    fn finish(&self) {
        if let Ok(mut g) = self.bar.lock() {
            if let Some(b) = g.take() {
                b.finish_and_clear();
            }
        }
    }
}

impl DemoObserver for StageBars {
    fn stage(&self, name: &str, total: usize) {
        self.finish();
        if let Ok(mut g) = self.bar.lock() {
            *g = Some(progress::bar(total as u64, name));
        }
    }

    fn progress(&self, done: usize) {
        self.with(|b| b.set_position(done as u64));
    }
}

impl TrainObserver for StageBars {
    fn on_start(&self, start_step: usize, total_steps: usize) {
        self.with(|b| {
            b.set_length(total_steps as u64);
            b.set_position(start_step as u64);
            b.reset_eta();
        });
    }

    fn on_step(&self, r: &StepReport) {
        self.with(|b| {
            b.set_position(r.step as u64);
            b.set_message(format!("loss {:.4}", r.values.total));
        });
    }

    fn on_validation(&self, r: &ValidationReport) {
        let depth = r
            .depth
            .map(|m| format!(", AbsRel {:.4} δ1 {:.3}", m.abs_rel, m.a1))
            .unwrap_or_default();
        self.with(|b| {
            b.println(format!(
                "step {}: validation loss {:.4}{depth}",
                r.step, r.loss
            ))
        });
    }
}
