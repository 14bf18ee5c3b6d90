//! The demo's report: the learning curve from the metrics log, the scores against the
//! baselines, stage times, and its Markdown.

use super::*;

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
    pub(super) fn point(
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
    /// The step at which training stopped because the saturation lasted (see
    /// [`crate::train::TrainSummary::stopped_on_saturation`]), if it did.
    #[serde(default)]
    pub stopped_on_saturation: Option<usize>,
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

pub(super) fn metric_row(name: &str, m: Option<DepthMetrics>) -> String {
    match m {
        Some(m) => format!(
            "| {name} | {:.4} | {:.4} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3
        ),
        None => format!("| {name} | – | – | – | – | – | – | – |\n"),
    }
}

/// How `ours` compares with a baseline's `theirs` on an error (lower is better): "beats"
/// or "loses to", with both values and the relative difference, e.g. `AbsRel 0.2090 against
/// 0.2211, 5.5 % lower`.
fn against(name: &str, ours: f64, theirs: f64, digits: usize) -> (bool, String) {
    let rel = if theirs != 0.0 {
        (ours - theirs) / theirs * 100.0
    } else {
        0.0
    };
    let how = if rel <= 0.0 { "lower" } else { "higher" };
    let by = if theirs > 0.0 && ours >= 2.0 * theirs {
        format!("{:.1} times as high", ours / theirs)
    } else {
        format!("{:.1} % {how}", rel.abs())
    };
    (
        ours < theirs,
        format!("{name} {ours:.digits$} against {theirs:.digits$}, {by}"),
    )
}

/// The demo's verdict in one line: whether the model beats each trivial baseline and by how
/// much (depth: AbsRel and RMSE against the per-pixel prior; pose: the 5-frame ATE against
/// mean odometry), and what to run for a longer training (`longer`).
pub fn verdict(
    depth: Option<DepthMetrics>,
    prior: Option<DepthMetrics>,
    ate: &AteScores,
    mean_odometry: &AteScores,
    longer: &str,
) -> String {
    let depth_part = match (depth, prior) {
        (Some(d), Some(p)) => {
            let (abs_rel_wins, abs_rel) = against("AbsRel", d.abs_rel, p.abs_rel, 4);
            let (rmse_wins, rmse) = against("RMSE", d.rmse, p.rmse, 3);
            let word = match (abs_rel_wins, rmse_wins) {
                (true, true) => "beats",
                (false, false) => "loses to",
                _ => "splits with",
            };
            format!("depth {word} the per-pixel prior ({abs_rel}; {rmse})")
        }
        _ => "depth was not scored (no test ground truth)".to_string(),
    };
    let pose_part = if ate.snippets > 0 && mean_odometry.snippets > 0 {
        let (wins, ate_text) = against("ATE", ate.mean, mean_odometry.mean, 4);
        format!(
            "pose {} mean odometry ({ate_text})",
            if wins { "beats" } else { "loses to" }
        )
    } else {
        "pose was not scored (no test snippets)".to_string()
    };
    format!("**Verdict:** {depth_part}; {pose_part}. For a longer training: {longer}.")
}

impl DemoReport {
    /// What to run for a longer training than this one: the long-run recipe after a shorter
    /// run, else twice the steps, with the time at this run's speed.
    pub fn longer_training(&self) -> String {
        let per_step = self.seconds.training / self.steps.max(1) as f64;
        let long_run = Config::default()
            .with_recipe("long-run")
            .ok()
            .and_then(|c| c.train.max_steps)
            .filter(|&n| n > self.steps);
        if let Some(n) = long_run {
            format!(
                "`cbw demo --recipe long-run --out runs/demo-long` ({n} steps, about {:.0} min \
                 at this run's speed)",
                per_step * n as f64 / 60.0
            )
        } else {
            let steps = 2 * self.steps;
            format!(
                "the same command with `--max-steps {steps}` and another `--out` (about {:.0} min \
                 at this run's speed)",
                per_step * steps as f64 / 60.0
            )
        }
    }

    /// The report's first line: [`verdict`] of this run.
    pub fn verdict(&self) -> String {
        verdict(
            self.depth.all,
            self.depth_prior.all,
            &self.ate,
            &self.ate_mean_odometry,
            &self.longer_training(),
        )
    }

    /// The report as Markdown.
    pub fn markdown(&self) -> String {
        let c = &self.config;
        let s = &self.synth;
        let mut md = String::new();
        md.push_str("# cbw demo report\n\n");
        md.push_str(&self.verdict());
        md.push_str("\n\n");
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
            let stopped = match self.stopped_on_saturation {
                Some(end) => format!(", and training stopped at step {end}"),
                None => String::new(),
            };
            md.push_str(&format!(
                "**Warning:** at step {step} DepthNet's output saturated (one depth for every \
                 pixel; no gradient passes a saturated sigmoid), so this run stopped learning \
                 depth there{stopped}. Run the demo again with {}.\n\n",
                crate::train::saturation_advice(c)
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
