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
    train::{
        forward_loss,
        metrics_log::{LogRecord, MetricsLog, METRICS_FILE},
        Probe, TrainObserver, Trainer,
    },
    viz::{composite, gray, ColourBar, Panel, Picture},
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
    /// Score the model on the test sequences every this many steps during training (the
    /// learning curve; 0: only at the end).
    #[serde(default)]
    pub eval_every: usize,
}

/// One point of the learning curve: the scores at `step`, on the validation split (at the end
/// of an epoch) and on the test sequences (every [`DemoOptions::eval_every`] steps and at the
/// end).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Steps done.
    pub step: usize,
    /// Validation depth (median-scaled), when validated at this step.
    pub val: Option<DepthMetrics>,
    /// Test depth on all pixels, when tested at this step.
    pub test: Option<DepthMetrics>,
    /// Test depth on moving-object pixels at each image's scale.
    pub test_moving_image_scaled: Option<DepthMetrics>,
    /// CameraNet's 5-frame snippet ATE on the test sequences (mean, metres).
    pub ate: Option<f64>,
}

/// The learning curve of a run from its metrics log, with `last` (the final test scores, which
/// the demo computes after training) appended: one point per step that has a validation or a
/// test record, in step order.
pub fn learning_curve(
    records: &[LogRecord],
    last: Option<(usize, &DepthScores, &AteScores)>,
) -> Vec<CurvePoint> {
    let mut points = std::collections::BTreeMap::<usize, CurvePoint>::new();
    fn point(
        points: &mut std::collections::BTreeMap<usize, CurvePoint>,
        step: usize,
    ) -> &mut CurvePoint {
        points.entry(step).or_insert(CurvePoint {
            step,
            val: None,
            test: None,
            test_moving_image_scaled: None,
            ate: None,
        })
    }
    let tests = records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Test { step, depth, ate } => Some((*step, depth, ate)),
            _ => None,
        })
        .chain(last);
    for (step, depth, ate) in tests {
        let p = point(&mut points, step);
        p.test = depth.all;
        p.test_moving_image_scaled = depth.moving_image_scaled;
        p.ate = Some(ate.mean);
    }
    for r in records {
        if let LogRecord::Validation {
            step,
            depth: Some(d),
            ..
        } = r
        {
            point(&mut points, *step).val = Some(*d);
        }
    }
    points.into_values().collect()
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
    /// The learning curve (validation and test scores against the step).
    #[serde(default)]
    pub curve: Vec<CurvePoint>,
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
    let started = opts.run_dir.join(RESOLVED_CONFIG_FILE).exists();
    if started {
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
    // A run that never reached its first checkpoint starts over.
    let resume = started && crate::train::checkpoint::latest(&opts.run_dir)?.is_some();
    let mut trainer = Trainer::<B>::new(config.clone(), &opts.run_dir, device.clone(), resume)?;
    let train = Sequence::open_split(&opts.world_dir.join("train"))?;
    let test = Sequence::open_split(&opts.world_dir.join("test"))?;
    let opts_eval = DepthEvalOptions::default();
    let snippet_length = config.data.snippet_length;
    // The learning curve: the test scores on the way (the end is scored below, with the prior).
    let probe = (opts.eval_every > 0).then(|| Probe::<B> {
        every: opts.eval_every,
        call: Box::new(|step, model| {
            let (depth, _) =
                evaluate_depth(&model.depth, &test, None, &opts_eval, &device, &|_, _| {})?;
            let ate = evaluate_pose(&model.camera, &test, snippet_length, &device)?;
            Ok(LogRecord::Test { step, depth, ate })
        }),
    });
    observer.stage("training", trainer.total_steps());
    let summary = trainer.run_with_probe(stop, observer, probe)?;
    if summary.stopped {
        return Ok(None);
    }
    let training_s = t1.elapsed().as_secs_f64();

    let t2 = Instant::now();
    let model = trainer
        .evaluation_model()
        .ok_or_else(|| CbwError::Invalid("the trainer lost its model".into()))?
        .valid();
    let (h, w) = (config.data.height, config.data.width);
    let prior = mean_depth_prior(&train, h, w)?;
    let test_frames: usize = test.iter().map(|s| s.frames.len()).sum();
    observer.stage("evaluating depth", test_frames);
    let (depth, depth_prior) = evaluate_depth(
        &model.depth,
        &test,
        Some(&prior),
        &opts_eval,
        &device,
        &|d, _| observer.progress(d),
    )?;
    let depth_prior = depth_prior.ok_or_else(|| CbwError::Invalid("prior not scored".into()))?;
    observer.stage("evaluating pose", test.len());
    let ate = evaluate_pose(&model.camera, &test, snippet_length, &device)?;
    let ate_mean_odometry = mean_odometry_ate(&train, &test)?;
    if config.train.tensorboard {
        // The end of the learning curve (the probe scored the points on the way).
        let mut tb = crate::train::tensorboard::EventWriter::create(
            &opts.run_dir.join(crate::train::tensorboard::TB_DIR),
        )?;
        crate::train::trainer::write_test_events(&mut tb, summary.steps, &depth, &ate)?;
    }
    let records = MetricsLog::read(&opts.run_dir.join(METRICS_FILE))?;
    let curve = learning_curve(&records, Some((summary.steps, &depth, &ate)));
    observer.stage("pictures", opts.pictures + 1);
    let pictures = write_pictures(
        &model,
        &config,
        &test,
        &opts.run_dir,
        opts.pictures,
        &device,
        observer,
    )?;
    let run_name = opts
        .run_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| opts.run_dir.display().to_string());
    learning_curve_picture(
        &run_name,
        &curve,
        depth_prior.all.map(|m| m.abs_rel),
        ate_mean_odometry.mean,
    )
    .save(&opts.run_dir.join("pictures/learning_curve.png"))?;
    let mut pictures = pictures;
    pictures.push("pictures/learning_curve.png".to_string());
    pictures.push("pictures/learning_curve.svg".to_string());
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
        curve,
    };
    let json =
        serde_json::to_string_pretty(&report).map_err(|e| CbwError::Invalid(e.to_string()))?;
    write_atomic(&opts.run_dir.join("report.json"), &json)?;
    write_atomic(&opts.run_dir.join("report.md"), &report.markdown())?;
    Ok(Some(report))
}

/// Depth panels (input | predicted depth | ground truth | AbsRel error) for `n` test targets and
/// one panel of the loss's masks (target | synthesized | occlusion | adaptive weights | GT
/// moving), each panel titled, the colour-mapped ones with a colour bar. The prediction is
/// median-scaled to the ground truth and shown on the ground truth's colour scale.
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
    let mut loss = config.loss.build();
    loss.collect_maps = true;
    let mut written = Vec::new();
    let mut panels = Vec::new();
    let percent =
        |v: &[f32]| 100.0 * v.iter().filter(|x| **x > 0.5).count() as f64 / v.len().max(1) as f64;
    for (k, &i) in picks.iter().enumerate() {
        let host = ds.load(&[i])?;
        let batch = host.to_device::<BK>(device);
        let pass = forward_loss(model, &batch, &loss, config.model.inverse_pose);
        let pred = crate::host_values(pass.tgt_depth.clone())?;
        let tgt = &host.frames[host.target_slot()];
        let input = Picture::from_planar(h, w, tgt);
        let gt = host.gt_depth.clone().unwrap_or_else(|| vec![0.0; h * w]);
        // Median-scaled, as the metrics are.
        let scale = crate::viz::median_scale(&gt, &pred);
        let scaled: Vec<f32> = pred.iter().map(|d| d * scale.unwrap_or(1.0)).collect();
        let top = if scale.is_some() {
            crate::viz::disparity_top(&gt)
        } else {
            crate::viz::disparity_top(&scaled)
        };
        let unit = if scale.is_some() { "m" } else { "model units" };
        panels.push(Panel::new(
            format!("input: test snippet {i}"),
            input.clone(),
        ));
        panels.push(
            Panel::new(
                if scale.is_some() {
                    "predicted depth (median-scaled)"
                } else {
                    "predicted depth"
                },
                Picture::from_depth_scaled(h, w, &scaled, top),
            )
            .with_bar(ColourBar::depth(top, unit)),
        );
        match crate::viz::abs_rel_error_map(&gt, &pred) {
            Some(err) => {
                let valid: Vec<f32> = err
                    .iter()
                    .zip(&gt)
                    .filter(|(_, g)| **g > 0.0)
                    .map(|(e, _)| *e)
                    .collect();
                let mean = valid.iter().map(|v| *v as f64).sum::<f64>() / valid.len().max(1) as f64;
                panels.push(
                    Panel::new("ground truth", Picture::from_depth_scaled(h, w, &gt, top))
                        .with_bar(ColourBar::depth(top, "m")),
                );
                panels.push(Panel::abs_rel_error(
                    format!("AbsRel error (mean {mean:.3})"),
                    h,
                    w,
                    &err,
                ));
            }
            None => {
                let black = Picture::from_scalar(h, w, &vec![0.0; h * w], 0.0, 1.0, gray);
                panels.push(Panel::new("ground truth: none", black.clone()));
                panels.push(Panel::new("AbsRel error: no ground truth", black));
            }
        }
        if k == 0 {
            if let Some(m) = pass.loss.tgt_maps.first() {
                let maybe = |t: &Option<burn::tensor::Tensor<BK, 4>>| -> Result<Option<Vec<f32>>> {
                    t.clone().map(crate::host_values).transpose()
                };
                let mut masks = vec![Panel::new("target", input)];
                masks.push(match maybe(&m.synthesized)? {
                    Some(s) => Panel::new(
                        format!("synthesized from reference {}", m.reference + 1),
                        Picture::from_planar(h, w, &s),
                    ),
                    None => Panel::new(
                        "synthesized: not computed (no photometric term)",
                        Picture::from_planar(h, w, &vec![0.0; 3 * h * w]),
                    ),
                });
                masks.push(match maybe(&m.occlusion)? {
                    Some(occ) => Panel::new(
                        format!("occlusion: {:.1} % occluded (white)", percent(&occ)),
                        Picture::from_scalar(h, w, &occ, 0.0, 1.0, gray),
                    ),
                    None => Panel::new(
                        "occlusion: not computed (this run's loss has no λocc)",
                        Picture::from_scalar(h, w, &vec![0.5; h * w], 0.0, 1.0, gray),
                    ),
                });
                masks.push(match maybe(&m.adaptive_weights)? {
                    Some(aw) => {
                        let lo = aw.iter().copied().fold(f32::INFINITY, f32::min).min(0.9);
                        let mean =
                            aw.iter().map(|v| *v as f64).sum::<f64>() / aw.len().max(1) as f64;
                        Panel::new(
                            format!("adaptive weights (mean {mean:.3})"),
                            Picture::from_scalar(h, w, &aw, lo, 1.0, gray),
                        )
                        .with_bar(ColourBar::linear(
                            gray,
                            lo as f64,
                            1.0,
                            false,
                            "weight (darker = down-weighted)",
                        ))
                    }
                    None => Panel::new(
                        "adaptive weights: not computed (this run's loss has no λaw)",
                        Picture::from_scalar(h, w, &vec![0.5; h * w], 0.0, 1.0, gray),
                    ),
                });
                masks.push(match &host.gt_moving {
                    Some(mv) => {
                        let mv: Vec<f32> = mv.iter().map(|v| *v as u8 as f32).collect();
                        Panel::new(
                            format!(
                                "moving objects (ground truth): {:.1} % (white)",
                                percent(&mv)
                            ),
                            Picture::from_scalar(h, w, &mv, 0.0, 1.0, gray),
                        )
                    }
                    None => Panel::new(
                        "moving objects: no ground truth",
                        Picture::from_scalar(h, w, &vec![0.0; h * w], 0.0, 1.0, gray),
                    ),
                });
                let path = dir.join("masks.png");
                composite(&masks, masks.len()).save(&path)?;
                written.push("pictures/masks.png".to_string());
            }
        }
        observer.progress(k + 1);
    }
    let path = dir.join("depth.png");
    composite(&panels, 4).save(&path)?;
    written.push("pictures/depth.png".to_string());
    observer.progress(n + 1);
    Ok(written)
}

/// `pictures/learning_curve.png` (and `.svg`): top, AbsRel against the step (test: blue line;
/// validation: orange squares; the per-pixel-mean prior: grey dashes); bottom, the 5-frame ATE
/// (red line; mean odometry: grey dashes); axes, legends, the run's name as the title.
fn learning_curve_picture(
    run: &str,
    curve: &[CurvePoint],
    prior_abs_rel: Option<f64>,
    mean_odometry_ate: f64,
) -> crate::viz::Figure {
    let series = |f: &dyn Fn(&CurvePoint) -> Option<f64>| -> Vec<(usize, f64)> {
        curve
            .iter()
            .filter_map(|p| f(p).map(|v| (p.step, v)))
            .collect()
    };
    crate::viz::learning_curve_figure(&crate::viz::LearningCurveData {
        run: run.to_string(),
        test_abs_rel: series(&|p| p.test.map(|m| m.abs_rel)),
        val_abs_rel: series(&|p| p.val.map(|m| m.abs_rel)),
        prior_abs_rel,
        ate: series(&|p| p.ate),
        mean_odometry_ate: mean_odometry_ate.is_finite().then_some(mean_odometry_ate),
    })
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
                 depth there. Run the demo again with a lower `--learning-rate` or with `--set train.grad_clip_relative=2`.\n\n"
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
        md.push_str(&self.curve_markdown());
        md.push_str("\n## Pictures\n\n");
        md.push_str("Every panel has its title above it and, where colour-mapped, a colour bar with its range below it.\n\n");
        md.push_str("- `pictures/depth.png`: per row, input | predicted depth (median-scaled to the ground truth, on its colour scale) | ground truth (brighter = closer) | AbsRel error (black 0, white >= 0.5).\n");
        md.push_str("- `pictures/masks.png`: target | synthesized target (from the first reference) | occlusion mask (white = occluded; the title gives the occluded share, or says the run's loss does not compute it) | adaptive weights (darker = down-weighted) | ground-truth moving objects.\n");
        md.push_str("- `pictures/learning_curve.png` (and `.svg`): top, AbsRel against the step (blue line: test; orange squares: validation; grey dashes: the per-pixel-mean prior); bottom, the 5-frame ATE in metres (red line; grey dashes: mean odometry). The table above has the numbers.\n");
        md.push_str("- `pictures/loss.png` (and `.svg`): the training loss per step (faint) and its 20-step moving average, the validation loss, validation AbsRel and δ<1.25, and the learning rate, against the step.\n");
        md
    }

    /// The learning curve as a Markdown section (empty when there is no point).
    pub fn curve_markdown(&self) -> String {
        if self.curve.is_empty() {
            return String::new();
        }
        let f =
            |v: Option<f64>, d: usize| v.map(|x| format!("{x:.d$}")).unwrap_or_else(|| "–".into());
        let mut md = String::from(
            "\n## Learning curve\n\nValidation: the validation sequence at each epoch's end; test: the held-out test sequences (all pixels; moving objects at each image's scale).\n\n| step | val AbsRel | val δ<1.25 | test AbsRel | test RMSE | test δ<1.25 | moving AbsRel | ATE 5-frame |\n|---|---|---|---|---|---|---|---|\n",
        );
        for p in &self.curve {
            md.push_str(&format!(
                "| {} | {} | {} | {} | {} | {} | {} | {} |\n",
                p.step,
                f(p.val.map(|m| m.abs_rel), 4),
                f(p.val.map(|m| m.a1), 3),
                f(p.test.map(|m| m.abs_rel), 4),
                f(p.test.map(|m| m.rmse), 3),
                f(p.test.map(|m| m.a1), 3),
                f(p.test_moving_image_scaled.map(|m| m.abs_rel), 4),
                f(p.ate, 4),
            ));
        }
        md.push_str(&format!(
            "| prior / mean odometry | | | {} | {} | {} | {} | {:.4} |\n",
            f(self.depth_prior.all.map(|m| m.abs_rel), 4),
            f(self.depth_prior.all.map(|m| m.rmse), 3),
            f(self.depth_prior.all.map(|m| m.a1), 3),
            f(self.depth_prior.moving_image_scaled.map(|m| m.abs_rel), 4),
            self.ate_mean_odometry.mean
        ));
        md
    }
}
