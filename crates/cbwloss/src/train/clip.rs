//! Global gradient-norm clipping (beyond the paper, which does not clip).
//!
//! Two bars on the L2 norm of all the run's gradients taken together (PyTorch's
//! `clip_grad_norm_` measures the same norm; burn's `GradientClipping::Norm`, behind
//! `train.grad_clip_norm`, clips each parameter tensor on its own):
//! - `train.grad_clip_global`: a fixed bar;
//! - `train.grad_clip_relative`: K times the running average of the recent (clipped) norms, so
//!   the bar follows the run's own gradient scale and needs no tuning per dataset.
//!
//! Why the relative bar: with Adam, one batch whose gradient is many times the usual leaves its
//! direction in the first moment for ~10 steps at up to ~3x the learning rate per parameter,
//! in every parameter at once. On the demo world that is how a run that had learned for 2000
//! steps collapsed to the sigmoid's end in one step (`research/issue15/issue15.md`,
//! Finding 2o). Capping each step's gradient at a few times the usual keeps such a batch to the
//! weight of an ordinary one.

/// Decay of the running average of the clipped gradient norms (about the last 50 steps).
pub const RUNNING_NORM_DECAY: f64 = 0.98;

/// The bars of one run ([`crate::config::TrainConfig`]'s `grad_clip_global` and
/// `grad_clip_relative`); with both, the lower one holds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GlobalClip {
    /// The fixed bar on the global norm.
    pub max_norm: Option<f64>,
    /// The bar as a multiple (>= 1) of the running average of the clipped norms.
    pub relative: Option<f64>,
}

/// What [`GlobalClip::apply`] decided for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClipDecision {
    /// Multiply every gradient by this (1 where the norm is under the bars).
    pub factor: f64,
    /// The running average after this step (of the norm after clipping).
    pub running: f64,
}

impl GlobalClip {
    /// Whether any bar is set.
    pub fn enabled(&self) -> bool {
        self.max_norm.is_some() || self.relative.is_some()
    }

    /// The bar for a step whose previous running average is `running` (none on the first step:
    /// the relative bar has nothing to measure against yet).
    pub fn bar(&self, running: Option<f64>) -> Option<f64> {
        let relative = self.relative.zip(running).map(|(k, r)| k * r);
        match (self.max_norm, relative) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The factor for a step with global gradient norm `norm` (finite, >= 0) and the running
    /// average it leaves.
    pub fn apply(&self, norm: f64, running: Option<f64>) -> ClipDecision {
        let factor = match self.bar(running) {
            Some(bar) if norm > bar => bar / norm,
            _ => 1.0,
        };
        let clipped = norm * factor;
        let running = match running {
            Some(r) => RUNNING_NORM_DECAY * r + (1.0 - RUNNING_NORM_DECAY) * clipped,
            None => clipped,
        };
        ClipDecision { factor, running }
    }
}
