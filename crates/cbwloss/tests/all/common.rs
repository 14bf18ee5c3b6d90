//! Shared helpers and the one tolerance table of the test suite.

#![allow(dead_code)]

use burn::tensor::{DType, Tensor, TensorData};
use cbwloss::{
    config::Config,
    data::synthetic_dataset::{generate, SynthConfig},
    losses::Preset,
};

pub type B = cbwloss::CpuTrainBackend;
pub type Inner = cbwloss::CpuBackend;

pub fn dev() -> burn::tensor::Device<B> {
    Default::default()
}

/// Tolerances, in one place.
pub mod tol {
    /// f32 geometry (pixels, metres) on small images.
    pub const GEOMETRY_F32: f64 = 1e-3;
    /// f32 loss values compared with a hand-derived value.
    pub const LOSS_F32: f64 = 1e-6;
    /// Central finite differences in f64 vs autodiff.
    pub const GRADIENT_F64: f64 = 1e-6;
    /// Rotation/pose algebra in f32.
    pub const POSE_F32: f64 = 1e-5;
    /// The paper's parameter counts are printed with two decimals of millions.
    pub const PARAMS_MILLIONS: f64 = 0.005;
    /// Convolution outputs and gradients in f32 vs direct f64 loops (relative to the largest).
    pub const CONV_F32_REL: f64 = 1e-5;
    /// The same in f64.
    pub const CONV_F64_REL: f64 = 1e-12;
    /// Evaluation results vs the NumPy golden file (relative; inputs are f32, sums in f64).
    pub const EVAL_GOLDEN_REL: f64 = 1e-6;
    /// A BatchNorm statistic recalibrated over two batches against the mean of each batch's
    /// (f32 running averages), relative to 1 + |value|.
    pub const BN_RECALIBRATION: f64 = 1e-5;
    /// Fused CPU kernels vs their composed reference, both f32 (relative to the largest value):
    /// the sums run in a different order.
    pub const FUSED_F32_REL: f64 = 2e-5;
    /// A whole training step's parameter gradients with the fused kernels vs without, as a
    /// multiple of how far the same step's gradients move when every input pixel moves by one
    /// f32 ulp (rounding differences grow through the networks' backward, most in gradients
    /// that are sums of cancelling terms, so no fixed relative bound fits every parameter).
    pub const ROUNDING_FLOOR_FACTOR: f64 = 4.0;
    /// A PyTorch checkpoint's disparity in cbw vs in PyTorch (relative; f32 both sides).
    pub const PEER_DISPARITY_REL: f64 = 1e-4;
    /// In-process YCbCr -> RGB (f32, rounded) vs ffmpeg's default swscale conversion (fixed
    /// point), 8-bit levels: measured at most 3 on the video fixtures.
    pub const VIDEO_RGB_LEVELS: i32 = 3;
    /// Winograd F(4x4, 3x3) convolutions in f32 vs direct f64 loops (relative to the largest
    /// output): its transforms add roundings of values up to ~10x the inputs (measured
    /// 3.3e-6 at most on the test cases).
    pub const WINOGRAD_F32_REL: f64 = 2e-5;
    /// DepthNet compiled for CPU inference (folded BatchNorm, Winograd) vs the burn forward,
    /// the finest depth elementwise (relative; measured 3e-7 with ResNet-18 at 96x160).
    pub const FAST_DEPTH_REL: f64 = 1e-5;
}

pub fn tensor<const D: usize>(data: Vec<f32>, shape: [usize; D]) -> Tensor<B, D> {
    Tensor::from_data(TensorData::new(data, shape), &dev())
}

pub fn tensor_f64<const D: usize>(data: Vec<f64>, shape: [usize; D]) -> Tensor<B, D> {
    Tensor::from_data(TensorData::new(data, shape), (&dev(), DType::F64))
}

pub fn to_vec<const D: usize, BK: burn::tensor::backend::Backend>(t: Tensor<BK, D>) -> Vec<f64> {
    let data = t.into_data();
    match data.dtype {
        DType::F64 => data.to_vec::<f64>().expect("f64 data"),
        _ => data
            .convert::<f32>()
            .to_vec::<f32>()
            .expect("f32 data")
            .into_iter()
            .map(|v| v as f64)
            .collect(),
    }
}

pub fn scalar<BK: burn::tensor::backend::Backend>(t: Tensor<BK, 1>) -> f64 {
    to_vec(t)[0]
}

pub fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// A deterministic pseudo-random sequence in [0, 1).
pub fn pseudo_random(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// A tiny world (one sequence per split, 64x128) for training tests.
pub fn tiny_world(dir: &std::path::Path, frames: usize) -> SynthConfig {
    let cfg = SynthConfig {
        train_sequences: 1,
        val_sequences: 1,
        test_sequences: 1,
        frames,
        height: 64,
        width: 128,
        seed: 5,
        world_version: 1,
    };
    generate(dir, &cfg, &|_, _| {}).expect("world generates");
    cfg
}

/// A configuration that trains briefly on a tiny world.
pub fn tiny_config(data: &std::path::Path, steps: usize) -> Config {
    let mut c = Config::default();
    c.data.path = data.to_path_buf();
    c.data.height = 64;
    c.data.width = 128;
    c.loss.preset = Preset::Full;
    c.train.batch_size = 2;
    c.train.max_steps = Some(steps);
    c.train.epochs = 1000;
    c.train.checkpoint_every = 1000;
    c.train.val_max_snippets = Some(2);
    c
}

/// Every float tensor of a module (parameters and BatchNorm statistics), in visiting order.
pub fn float_values<BK: burn::tensor::backend::Backend, M: burn::module::Module<BK>>(
    m: &M,
) -> Vec<Vec<f64>> {
    struct Values(Vec<Vec<f64>>);
    impl<BK: burn::tensor::backend::Backend> burn::module::ModuleVisitor<BK> for Values {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<BK, D>>) {
            self.0.push(to_vec(param.val()));
        }
    }
    let mut v = Values(Vec::new());
    m.visit(&mut v);
    v.0
}
