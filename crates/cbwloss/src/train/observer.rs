//! What a training run reports as it goes (each step, each validation, each checkpoint) and
//! when it ends, and the learning-curve probe the demo hooks into the loop.

use std::path::{Path, PathBuf};

use burn::tensor::backend::AutodiffBackend;

use super::{metrics_log::LogRecord, model::CbwModel};
use crate::{error::Result, eval::DepthMetrics, losses::cbw::LossValues, viz::Picture};

/// What the loop reports after each step.
#[derive(Debug, Clone)]
pub struct StepReport {
    /// Steps done (this one included).
    pub step: usize,
    /// Steps the run will do in total.
    pub total_steps: usize,
    /// Epoch of this step (0-based).
    pub epoch: usize,
    /// The loss values.
    pub values: LossValues,
    /// Time spent waiting for the batch, ms.
    pub data_ms: f64,
    /// Forward + backward + optimiser, ms.
    pub step_ms: f64,
}

/// Validation at the end of an epoch.
#[derive(Debug, Clone)]
pub struct ValidationReport {
    /// Epoch that ended (0-based).
    pub epoch: usize,
    /// Steps done.
    pub step: usize,
    /// Mean validation loss.
    pub loss: f32,
    /// Depth metrics (median-scaled) when the validation data has ground truth.
    pub depth: Option<DepthMetrics>,
    /// Pictures of the validation, by TensorBoard tag: the first targets with their predicted
    /// (and ground-truth) depth, and the first snippet's occlusion masks.
    pub pictures: Vec<(String, Picture)>,
}

/// Receives progress from the loop (the CLI draws a progress bar with it).
pub trait TrainObserver: Sync {
    /// The loop starts at `start_step` of `total_steps`.
    fn on_start(&self, _start_step: usize, _total_steps: usize) {}
    /// A step finished.
    fn on_step(&self, _report: &StepReport) {}
    /// Validation finished.
    fn on_validation(&self, _report: &ValidationReport) {}
    /// A checkpoint was written.
    fn on_checkpoint(&self, _dir: &Path) {}
}

/// An observer that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoopObserver;
impl TrainObserver for NoopObserver {}

/// A learning-curve probe: called with the steps done and the current model (without autodiff)
/// every `every` steps and at the end of the run; the record it returns is appended to the
/// metrics log.
pub struct Probe<'a, B: AutodiffBackend> {
    /// Steps between calls.
    pub every: usize,
    /// The probe.
    #[allow(clippy::type_complexity)]
    pub call: Box<dyn FnMut(usize, &CbwModel<B::InnerBackend>) -> Result<LogRecord> + 'a>,
}

/// What a finished (or stopped) run did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Steps done in total (including those before a resume).
    pub steps: usize,
    /// True when the run stopped on request before its end.
    pub stopped: bool,
    /// The last training loss values.
    pub last: Option<LossValues>,
    /// Every step's total loss in this invocation, in order.
    pub losses: Vec<f32>,
    /// The last checkpoint written.
    pub checkpoint: Option<PathBuf>,
    /// Validation results of this invocation.
    pub validation: Vec<ValidationReport>,
    /// Milliseconds the steps of this invocation waited for their batch, in total.
    pub data_wait_ms: f64,
    /// Milliseconds of forward + backward + optimiser of this invocation, in total.
    pub compute_ms: f64,
    /// The first step of this invocation at which DepthNet predicted one depth for every pixel
    /// of the batch (its sigmoid saturated: the gradient through it is zero, so such a run
    /// does not recover), if it happened.
    pub depth_saturated_at: Option<usize>,
    /// The step at which the run stopped because DepthNet's output had stayed saturated for
    /// [`crate::train::SATURATION_PATIENCE`] steps (`train.stop_on_saturation`), if it
    /// did; the run's last checkpoint is at that step.
    pub stopped_on_saturation: Option<usize>,
}

impl TrainSummary {
    /// The share of the step time (wait + compute) spent waiting for data, in [0, 1].
    pub fn data_wait_share(&self) -> f64 {
        let total = self.data_wait_ms + self.compute_ms;
        if total > 0.0 {
            self.data_wait_ms / total
        } else {
            0.0
        }
    }
}
