//! Evaluation: depth metrics with median scaling (SPEC §8) and the snippet ATE. Training-time
//! validation and the demo's report use the same code.

pub mod ddad_lidar;
pub mod depth_metrics;
pub mod export_gt;
pub mod kitti_lidar;
pub mod pose;
pub mod protocol;
pub mod split;
pub mod trajectory;

pub use depth_metrics::{DepthEvalOptions, DepthMetrics, DepthMetricsAccumulator};
