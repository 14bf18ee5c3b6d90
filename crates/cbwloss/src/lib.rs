//! CbwLoss: self-supervised learning of monocular depth and camera pose from unlabeled video
//! (Wang, Cheng, Liu, "CbwLoss: Constrained Bidirectional Weighted Loss for Self-supervised
//! Learning of Depth and Pose", IEEE T-ITS 2023).
//!
//! The module tree reads as the data flow:
//! [`data`] -> [`models`] -> [`geometry`] -> [`losses`] -> [`train`] -> [`eval`].
//!
//! All tensor code is generic over a burn [`Backend`](burn::tensor::backend::Backend). CPU
//! training uses [`CpuTrainBackend`] (`Autodiff<Flex>`); the `cuda` feature adds
//! [`CudaTrainBackend`].

pub mod bench;
pub mod config;
pub mod data;
pub mod demo;
pub mod error;
pub mod eval;
pub mod explain;
pub mod geometry;
pub mod infer;
pub mod interop;
pub mod io;
pub mod kernels;
pub mod losses;
pub mod memory;
pub mod models;
pub mod recipes;
pub mod train;
pub mod viz;

pub use error::{CbwError, Result};

/// The CPU backend used for inference and evaluation.
pub type CpuBackend = burn::backend::Flex;
/// The CPU backend used for training (tests and the default run).
pub type CpuTrainBackend = burn::backend::Autodiff<CpuBackend>;

/// The CUDA backend (behind the `cuda` feature).
#[cfg(feature = "cuda")]
pub type CudaBackend = burn::backend::Cuda;
/// The CUDA backend with autodiff, for training on a GPU.
#[cfg(feature = "cuda")]
pub type CudaTrainBackend = burn::backend::Autodiff<CudaBackend>;

/// Copies a tensor's values to the host as f32 (any float dtype), row-major.
pub fn host_values<B: burn::tensor::backend::Backend, const D: usize>(
    t: burn::tensor::Tensor<B, D>,
) -> Result<Vec<f32>> {
    t.into_data()
        .convert::<f32>()
        .to_vec::<f32>()
        .map_err(|e| CbwError::Invalid(format!("cannot read tensor values: {e:?}")))
}
