use std::{path::PathBuf, sync::Mutex};

use anyhow::{Context, Result};
use cbwloss::{
    data::synthetic_dataset::SynthConfig,
    demo::{run_demo, DemoObserver, DemoOptions},
    losses::Preset,
    train::{StepReport, TrainObserver, ValidationReport},
};
use indicatif::ProgressBar;

use super::{settings::SettingsArgs, train::STOP};
use crate::progress;

/// The main job on a fresh machine: generate the built-in synthetic driving world (cached),
/// train DepthNet + CameraNet with the full CbwLoss, score them on held-out test sequences
/// against non-learned baselines, and write report.md, report.json and pictures/ into the run
/// directory. The defaults (the `demo` recipe: `cbw recipes --show demo`) finish in about 8-10
/// minutes on 2 CPU cores; `--recipe long-run` is issue 15's 4000-step recipe.
#[derive(clap::Args)]
pub struct DemoArgs {
    /// The run directory (report, pictures, checkpoints, metrics log).
    #[arg(long, default_value = "runs/demo")]
    out: PathBuf,
    /// Test frames shown in pictures/depth.png.
    #[arg(long, default_value_t = 4)]
    pictures: usize,
    #[command(flatten)]
    common: WorldAndBudget,
}

/// The world and the training settings, shared by `demo` and `ablate`.
#[derive(clap::Args, Clone)]
pub struct WorldAndBudget {
    /// Where the world is generated (reused when it holds the same world).
    #[arg(long, default_value = "data/demo-world")]
    pub world: PathBuf,
    /// Training sequences of the world (plus one validation and four test sequences).
    #[arg(long, default_value_t = 8)]
    pub sequences: usize,
    /// Frames per sequence.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    /// Seed of the world alone (default: `train.seed`, i.e. --seed): compare initialisations
    /// on one world with `--world-seed 0 --seed 1`, `--seed 2`, ...
    #[arg(long)]
    pub world_seed: Option<u64>,
    /// Which world: 1, the street of the published numbers; 2, the driving world
    /// (stop-and-go speed, turns at T-junctions, a sun per sequence with shadows, trees,
    /// poles, pedestrians, more traffic; not yet the measured default). `dataset.json`
    /// records it; a world folder holds one.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=2))]
    pub world_version: u32,
    /// Score the model on the test sequences every N steps (the learning curve in the report
    /// and pictures/learning_curve.png; about 5 s each; 0: only at the end).
    #[arg(long, default_value_t = 200)]
    pub eval_every: usize,
    /// The settings: the `demo` recipe (the demo's budget: 1200 steps at 64x160, lr 5e-4)
    /// lies under all of them; --size is the world's size too.
    #[command(flatten)]
    pub settings: SettingsArgs,
}

impl WorldAndBudget {
    /// The demo options, with `preset` (ablate's) over the settings' own.
    pub fn options(
        &self,
        preset: Option<Preset>,
        run_dir: PathBuf,
        pictures: usize,
    ) -> Result<DemoOptions> {
        let config = self.settings.build(
            &["demo"],
            |_| None,
            |mut c| {
                if let Some(p) = preset {
                    c.loss.preset = p;
                    c.loss.weights = None;
                }
                Ok(c)
            },
        )?;
        let synth = SynthConfig {
            train_sequences: self.sequences,
            val_sequences: 1,
            test_sequences: 4,
            frames: self.frames,
            height: config.data.height,
            width: config.data.width,
            seed: self.world_seed.unwrap_or(config.train.seed),
            world_version: self.world_version,
        };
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
    let opts = args.common.options(None, args.out.clone(), args.pictures)?;
    super::train::install_ctrlc()?;
    let Some(report) = run_one(&opts)? else {
        return Err(super::Interrupted {
            resume_with: "cbw demo with the same flags".into(),
        }
        .into());
    };
    println!("{}", report.markdown());
    tracing::info!("report: {}", args.out.join("report.md").display());
    // The verdict again, last, where the terminal shows it.
    println!("\n{}", report.verdict().replace("**", ""));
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
