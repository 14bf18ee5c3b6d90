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
pub use trainer::Trainer;
