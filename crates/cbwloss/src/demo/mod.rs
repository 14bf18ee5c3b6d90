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

mod pictures;
mod report;

use pictures::*;
pub use report::*;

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
        stopped_on_saturation: summary.stopped_on_saturation,
        curve,
    };
    let json =
        serde_json::to_string_pretty(&report).map_err(|e| CbwError::Invalid(e.to_string()))?;
    write_atomic(&opts.run_dir.join("report.json"), &json)?;
    write_atomic(&opts.run_dir.join("report.md"), &report.markdown())?;
    Ok(Some(report))
}
