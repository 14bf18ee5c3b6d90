//! The library's integration tests, in one binary (one link of burn instead of one per file).
//!
//! Tiers: analytic geometry and loss values, property tests, f64 finite-difference gradient
//! checks, golden tables, model shapes and sizes, the synthetic world against the geometry,
//! and end-to-end training (loss falls, resume reproduces the next loss).

mod backend_patch;
mod common;
mod config;
mod data;
mod datasets;
mod ddad;
mod eval;
mod fast_inference;
mod geometry;
mod interop;
mod kernels;
mod layout;
mod losses;
mod models;
mod onnx;
mod presets;
mod readers;
mod tensorboard;
mod torch_files;
mod train;
mod video;
mod viz;
