//! Evaluation: depth metrics with median scaling (SPEC §8). Training-time validation uses the
//! same code.

pub mod depth_metrics;

pub use depth_metrics::{DepthEvalOptions, DepthMetrics, DepthMetricsAccumulator};
