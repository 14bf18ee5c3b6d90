//! `cbw demo`: the main job on a fresh machine. Generates the built-in world (cached), trains
//! with the full CbwLoss at a CPU-friendly size, scores the model on the held-out test
//! sequences against non-learned baselines, and writes a report (Markdown + JSON) and pictures
//! into the run directory.

use std::{
    path::{Path, PathBuf},
    sync::atomic::AtomicBool,
    time::Instant,
};

use burn::{
    module::AutodiffModule,
    tensor::{backend::AutodiffBackend, Device},
};
use serde::{Deserialize, Serialize};

use crate::{
    config::{Config, RESOLVED_CONFIG_FILE},
    data::{
        sequence::Sequence,
        synthetic_dataset::{generate, SynthConfig},
        SnippetDataset,
    },
    error::{CbwError, Result},
    eval::{
        split::{
            evaluate_depth, evaluate_pose, mean_depth_prior, mean_odometry_ate, AteScores,
            DepthScores,
        },
        DepthEvalOptions, DepthMetrics,
    },
    losses::CbwLoss,
    train::{forward_loss, TrainObserver, Trainer},
    viz::{gray, hot, Picture},
};

/// What the demo does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DemoOptions {
    /// Where the world is generated (reused when it already holds the same world).
    pub world_dir: PathBuf,
    /// The run directory (report, pictures, checkpoints).
    pub run_dir: PathBuf,
    /// The world.
    pub synth: SynthConfig,
    /// Training settings (`data.path` is set to `world_dir`).
    pub config: Config,
    /// Test frames shown in the depth pictures.
    pub pictures: usize,
}

/// Progress of the demo's stages (the CLI draws bars with it).
pub trait DemoObserver: TrainObserver {
    /// A stage starts.
    fn stage(&self, _name: &str, _total: usize) {}
    /// Progress within the stage.
    fn progress(&self, _done: usize) {}
}

/// The demo's results.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DemoReport {
    /// The world.
    pub synth: SynthConfig,
    /// The resolved training configuration.
    pub config: Config,
    /// Steps trained.
    pub steps: usize,
    /// Wall-clock seconds per stage: world, training, evaluation.
    pub seconds: StageSeconds,
    /// Depth of the trained model on the test sequences.
    pub depth: DepthScores,
    /// Depth of the per-pixel mean of the training ground truth (median-scaled the same way).
    pub depth_prior: DepthScores,
    /// CameraNet's 5-frame snippet ATE on the test sequences.
    pub ate: AteScores,
    /// "Mean odometry": every step the mean training motion.
    pub ate_mean_odometry: AteScores,
    /// Pictures written, relative to the run directory.
    pub pictures: Vec<String>,
    /// The step at which DepthNet's output saturated to one depth everywhere, if it did (see
    /// [`crate::train::TrainSummary::depth_saturated_at`]).
    #[serde(default)]
    pub depth_saturated_at: Option<usize>,
}

/// Wall-clock time per stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageSeconds {
    /// Generating (or finding) the world.
    pub world: f64,
    /// Training.
    pub training: f64,
    /// Evaluation, pictures and report.
    pub evaluation: f64,
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    crate::io::write_atomic(path, text.as_bytes())
}

/// Runs the demo. Returns `Ok(None)` when stopped on request during training (a checkpoint
/// is written; running the demo again resumes it).
pub fn run_demo<B: AutodiffBackend>(
    opts: &DemoOptions,
    device: Device<B>,
    stop: &AtomicBool,
    observer: &dyn DemoObserver,
) -> Result<Option<DemoReport>> {
    let t0 = Instant::now();
    let frames =
        (opts.synth.train_sequences + opts.synth.val_sequences + opts.synth.test_sequences)
            * opts.synth.frames;
    observer.stage("world", frames);
    // The world folder is the demo's cache: a world of ours with other settings (or from an
    // older renderer) is replaced; anything that is not a generated world is left alone (and
    // `generate` refuses it).
    if let Some(m) = crate::data::synthetic_dataset::read_manifest(&opts.world_dir)? {
        let current =
            m.config == opts.synth && m.version == crate::data::synthetic_dataset::WORLD_VERSION;
        if m.format == "cbw-synthetic" && !current {
            tracing::info!(
                "{} holds a world with other settings; regenerating it",
                opts.world_dir.display()
            );
            std::fs::remove_dir_all(&opts.world_dir)
                .map_err(|e| CbwError::io(&opts.world_dir, e))?;
        }
    }
    generate(&opts.world_dir, &opts.synth, &|done, _| {
        observer.progress(done)
    })?;
    let world_s = t0.elapsed().as_secs_f64();

    let t1 = Instant::now();
    let mut config = opts.config.clone();
    config.data.path = opts.world_dir.clone();
    config.data.height = opts.synth.height;
    config.data.width = opts.synth.width;
    let config = config.resolve()?;
    let resume = opts.run_dir.join(RESOLVED_CONFIG_FILE).exists();
    if resume {
        let saved = Config::from_run_dir(&opts.run_dir)?;
        if saved != config {
            return Err(CbwError::Config {
                path: Some(opts.run_dir.join(RESOLVED_CONFIG_FILE)),
                message:
                    "the run directory holds a demo run with other settings; choose another --out"
                        .into(),
            });
        }
    }
    let mut trainer = Trainer::<B>::new(config.clone(), &opts.run_dir, device.clone(), resume)?;
    observer.stage("training", trainer.total_steps());
    let summary = trainer.run(stop, observer)?;
    if summary.stopped {
        return Ok(None);
    }
    let training_s = t1.elapsed().as_secs_f64();

    let t2 = Instant::now();
    let model = trainer
        .model()
        .ok_or_else(|| CbwError::Invalid("the trainer lost its model".into()))?
        .valid();
    let inner = device.clone();
    let train = Sequence::open_split(&opts.world_dir.join("train"))?;
    let test = Sequence::open_split(&opts.world_dir.join("test"))?;
    let (h, w) = (config.data.height, config.data.width);
    let prior = mean_depth_prior(&train, h, w)?;
    let test_frames: usize = test.iter().map(|s| s.frames.len()).sum();
    observer.stage("evaluating depth", test_frames);
    let opts_eval = DepthEvalOptions::default();
    let (depth, depth_prior) = evaluate_depth(
        &model.depth,
        &test,
        Some(&prior),
        &opts_eval,
        &inner,
        &|d, _| observer.progress(d),
    )?;
    let depth_prior = depth_prior.ok_or_else(|| CbwError::Invalid("prior not scored".into()))?;
    observer.stage("evaluating pose", test.len());
    let ate = evaluate_pose(&model.camera, &test, config.data.snippet_length, &inner)?;
    let ate_mean_odometry = mean_odometry_ate(&train, &test)?;
    observer.stage("pictures", opts.pictures + 1);
    let pictures = write_pictures(
        &model,
        &config,
        &test,
        &opts.run_dir,
        opts.pictures,
        &inner,
        observer,
    )?;
    let report = DemoReport {
        synth: opts.synth,
        config,
        steps: summary.steps,
        seconds: StageSeconds {
            world: world_s,
            training: training_s,
            evaluation: t2.elapsed().as_secs_f64(),
        },
        depth,
        depth_prior,
        ate,
        ate_mean_odometry,
        pictures,
        depth_saturated_at: summary.depth_saturated_at,
    };
    let json =
        serde_json::to_string_pretty(&report).map_err(|e| CbwError::Invalid(e.to_string()))?;
    write_atomic(&opts.run_dir.join("report.json"), &json)?;
    write_atomic(&opts.run_dir.join("report.md"), &report.markdown())?;
    Ok(Some(report))
}

/// Depth panels (input | predicted depth | ground truth | AbsRel error) for `n` test targets and
/// one panel of the loss's masks (target | synthesized | occlusion | adaptive weights | GT moving).
fn write_pictures<BK: burn::tensor::backend::Backend>(
    model: &crate::train::CbwModel<BK>,
    config: &Config,
    test: &[Sequence],
    run_dir: &Path,
    n: usize,
    device: &Device<BK>,
    observer: &dyn DemoObserver,
) -> Result<Vec<String>> {
    let dir = run_dir.join("pictures");
    std::fs::create_dir_all(&dir).map_err(|e| CbwError::io(&dir, e))?;
    let (h, w) = (config.data.height, config.data.width);
    let ds = SnippetDataset::new(test.to_vec(), config.data.snippet_length, h, w)?;
    let picks: Vec<usize> = (0..n.max(1)).map(|i| i * ds.len() / n.max(1)).collect();
    let mut loss = CbwLoss::new(config.loss.resolved_weights());
    loss.collect_maps = true;
    let mut written = Vec::new();
    let mut rows = Vec::new();
    for (k, &i) in picks.iter().enumerate() {
        let host = ds.load(&[i])?;
        let batch = host.to_device::<BK>(device);
        let pass = forward_loss(model, &batch, &loss, config.model.inverse_pose);
        let pred = crate::host_values(pass.tgt_depth.clone())?;
        let tgt = &host.frames[host.target_slot()];
        let input = Picture::from_planar(h, w, tgt);
        let gt = host.gt_depth.clone().unwrap_or_else(|| vec![0.0; h * w]);
        // Median-scaled, as the metrics are.
        let err = crate::viz::abs_rel_error_map(&gt, &pred).unwrap_or_else(|| vec![0.0; h * w]);
        let row = Picture::hstack(&[
            input.clone(),
            Picture::from_depth(h, w, &pred),
            Picture::from_depth(h, w, &gt),
            Picture::from_scalar(h, w, &err, 0.0, 0.5, hot),
        ]);
        rows.push(row);
        if k == 0 {
            if let Some(m) = pass.loss.tgt_maps.first() {
                let synth = m
                    .synthesized
                    .clone()
                    .map(crate::host_values)
                    .transpose()?
                    .unwrap_or_else(|| vec![0.0; 3 * h * w]);
                let occ = m
                    .occlusion
                    .clone()
                    .map(crate::host_values)
                    .transpose()?
                    .unwrap_or_else(|| vec![0.0; h * w]);
                let aw = m
                    .adaptive_weights
                    .clone()
                    .map(crate::host_values)
                    .transpose()?
                    .unwrap_or_else(|| vec![1.0; h * w]);
                let moving: Vec<f32> = host
                    .gt_moving
                    .clone()
                    .map(|m| m.iter().map(|v| *v as u8 as f32).collect())
                    .unwrap_or_else(|| vec![0.0; h * w]);
                let lo = aw.iter().copied().fold(f32::INFINITY, f32::min).min(0.9);
                let masks = Picture::hstack(&[
                    input,
                    Picture::from_planar(h, w, &synth),
                    Picture::from_scalar(h, w, &occ, 0.0, 1.0, gray),
                    Picture::from_scalar(h, w, &aw, lo, 1.0, gray),
                    Picture::from_scalar(h, w, &moving, 0.0, 1.0, gray),
                ]);
                let path = dir.join("masks.png");
                masks.save(&path)?;
                written.push("pictures/masks.png".to_string());
            }
        }
        observer.progress(k + 1);
    }
    let path = dir.join("depth.png");
    Picture::vstack(&rows).save(&path)?;
    written.push("pictures/depth.png".to_string());
    observer.progress(n + 1);
    Ok(written)
}

fn metric_row(name: &str, m: Option<DepthMetrics>) -> String {
    match m {
        Some(m) => format!(
            "| {name} | {:.4} | {:.4} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3
        ),
        None => format!("| {name} | – | – | – | – | – | – | – |\n"),
    }
}

impl DemoReport {
    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let s = &self.synth;
        let mut md = String::new();
        md.push_str("# cbw demo report\n\n");
        md.push_str(&format!(
            "World: {} train / {} val / {} test sequences of {} frames at {}x{} (seed {}). \
             Model: {} + {}, preset `{}`, {}-frame snippets, batch {}, {} steps, lr {}.\n\n",
            s.train_sequences,
            s.val_sequences,
            s.test_sequences,
            s.frames,
            s.height,
            s.width,
            s.seed,
            c.model.backbone.name(),
            c.model.pose_net.name(),
            c.loss.preset,
            c.data.snippet_length,
            c.train.batch_size,
            self.steps,
            c.train.learning_rate
        ));
        md.push_str(&format!(
            "Time: world {:.0} s, training {:.0} s, evaluation {:.0} s.\n\n",
            self.seconds.world, self.seconds.training, self.seconds.evaluation
        ));
        if let Some(step) = self.depth_saturated_at {
            md.push_str(&format!(
                "**Warning:** at step {step} DepthNet's output saturated (one depth for every \
                 pixel; no gradient passes a saturated sigmoid), so this run stopped learning \
                 depth there. Run the demo again with a lower `--lr` or with `--grad-clip`.\n\n"
            ));
        }
        md.push_str("## Depth on the held-out test sequences (median scaling, cap 80 m)\n\n");
        let header = "| method | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | δ<1.25² | δ<1.25³ |\n|---|---|---|---|---|---|---|---|\n";
        md.push_str("All pixels with ground truth:\n\n");
        md.push_str(header);
        md.push_str(&metric_row("CbwLoss (this run)", self.depth.all));
        md.push_str(&metric_row(
            "per-pixel mean of training depths",
            self.depth_prior.all,
        ));
        md.push_str("\nMoving-object pixels only, median-scaled on those pixels alone:\n\n");
        md.push_str(header);
        md.push_str(&metric_row("CbwLoss (this run)", self.depth.moving));
        md.push_str(&metric_row(
            "per-pixel mean of training depths",
            self.depth_prior.moving,
        ));
        md.push_str(
            "\nMoving-object pixels only, at each image's whole-image median scaling (shows \
             moving objects placed at the wrong distance relative to their scene, which the \
             table above scales away):\n\n",
        );
        md.push_str(header);
        md.push_str(&metric_row(
            "CbwLoss (this run)",
            self.depth.moving_image_scaled,
        ));
        md.push_str(&metric_row(
            "per-pixel mean of training depths",
            self.depth_prior.moving_image_scaled,
        ));
        if let Some((med, std)) = self.depth.scale_ratio {
            md.push_str(&format!(
                "\nMedian-scaling ratio: median {med:.3}, std of ratio/median {std:.3} ({} images).\n",
                self.depth.images
            ));
        }
        md.push_str("\n## Pose: 5-frame snippet ATE (scale-aligned, metres)\n\n| method | ATE mean | ATE std | snippets |\n|---|---|---|---|\n");
        md.push_str(&format!(
            "| CameraNet (this run) | {:.4} | {:.4} | {} |\n",
            self.ate.mean, self.ate.std, self.ate.snippets
        ));
        md.push_str(&format!(
            "| mean odometry | {:.4} | {:.4} | {} |\n",
            self.ate_mean_odometry.mean,
            self.ate_mean_odometry.std,
            self.ate_mean_odometry.snippets
        ));
        md.push_str("\n## Pictures\n\n");
        md.push_str("- `pictures/depth.png`: per row, input | predicted depth | ground truth (brighter = closer) | AbsRel error (black 0, white >= 0.5).\n");
        md.push_str("- `pictures/masks.png`: target | synthesized target (from the first reference) | occlusion mask (white = occluded) | adaptive weights (darker = down-weighted) | ground-truth moving objects.\n");
        md
    }
}
