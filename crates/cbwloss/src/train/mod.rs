//! Training (SPEC §7): the joint model, the loss forward pass, the optimisation loop with
//! validation, checkpoints (atomic, resumable), the metrics log and run directories.

pub mod average;
pub mod checkpoint;
pub mod clip;
pub mod gradients;
pub mod lock;
pub mod metrics_log;
pub mod model;
pub mod observer;
mod splits;
pub mod tensorboard;
pub mod trainer;
mod validation;

pub use average::WeightAverage;
pub use model::{
    forward_loss, forward_loss_given_poses, predict_poses, recalibrate_batch_norm, CbwModel,
    ForwardPass, PoseOutput,
};
pub use observer::{
    NoopObserver, Probe, StepReport, TrainObserver, TrainSummary, ValidationReport,
};
pub use trainer::{Trainer, SATURATION_PATIENCE};

/// What to change after DepthNet saturated (one depth for every pixel): a lower learning rate,
/// and the relative gradient clip when the run did not have it.
pub fn saturation_advice(config: &crate::config::Config) -> String {
    match config.train.grad_clip_relative {
        Some(k) => format!(
            "a lower `--learning-rate` (now {}; the relative gradient clip, {k}, was already on)",
            config.train.learning_rate
        ),
        None => format!(
            "a lower `--learning-rate` (now {}) or the relative gradient clip \
             (`--set train.grad_clip_relative=2`)",
            config.train.learning_rate
        ),
    }
}
