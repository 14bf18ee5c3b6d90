//! Benchmarks of the training step (forward, backward, optimiser) and of DepthNet inference on
//! frames rendered from the built-in world, so no dataset is needed. Timings are medians over
//! repeated runs after warm-up.

use std::time::Instant;

use burn::{
    module::AutodiffModule,
    optim::{GradientsParams, Optimizer},
    tensor::{
        backend::{AutodiffBackend, Backend},
        Device,
    },
};
use serde::{Deserialize, Serialize};

use crate::{
    config::Config,
    data::{
        synthetic::{kitti_like_intrinsics, Scene, SceneParams},
        HostBatch,
    },
    error::Result,
    losses::CbwLoss,
    train::{forward_loss, CbwModel},
};

/// Summary statistics of repeated timings, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// Median.
    pub median_ms: f64,
    /// Fastest run.
    pub min_ms: f64,
    /// Slowest run.
    pub max_ms: f64,
}

impl Timing {
    /// From raw samples (at least one).
    pub fn from_samples(samples: &[f64]) -> Timing {
        let mut s = samples.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        let n = s.len();
        let median = if n == 0 {
            f64::NAN
        } else if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Timing {
            median_ms: median,
            min_ms: s.first().copied().unwrap_or(f64::NAN),
            max_ms: s.last().copied().unwrap_or(f64::NAN),
        }
    }
}

/// Timings of one training step, split into its phases.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StepBench {
    /// The configuration benchmarked (size, networks, preset).
    pub config: Config,
    /// Forward pass (networks + loss).
    pub forward: Timing,
    /// Backward pass.
    pub backward: Timing,
    /// Optimiser step.
    pub optimizer: Timing,
    /// The whole step.
    pub total: Timing,
    /// DepthNet inference on one frame (no autodiff, batch-norm in inference mode).
    pub depth_inference: Timing,
    /// Warm-up steps run first (not timed).
    pub warmup: usize,
    /// Timed steps.
    pub iterations: usize,
}

/// A batch rendered from the built-in world at the configuration's size and snippet length.
pub fn synthetic_batch(config: &Config, seed: u64) -> HostBatch {
    let (h, w, l, b) = (
        config.data.height,
        config.data.width,
        config.data.snippet_length,
        config.train.batch_size,
    );
    let k = kitti_like_intrinsics(h, w);
    let mut frames = vec![Vec::with_capacity(b * 3 * h * w); l];
    for i in 0..b {
        let scene = Scene::generate(SceneParams {
            frames: l,
            seed: seed + i as u64,
        });
        for (slot, buf) in frames.iter_mut().enumerate() {
            buf.extend(scene.render(slot, &k, h, w).planar_rgb());
        }
    }
    HostBatch {
        batch: b,
        height: h,
        width: w,
        frames,
        net_frames: None,
        intrinsics: vec![k; b],
        gt_depth: None,
        gt_moving: None,
        gt_tgt_to_ref: None,
    }
}

struct Bencher<B: AutodiffBackend> {
    config: Config,
    model: Option<CbwModel<B>>,
    optim: crate::train::trainer::Optim<B>,
    loss: CbwLoss,
    batch: crate::data::batch::DeviceBatch<B>,
    samples: [Vec<f64>; 4],
}

impl<B: AutodiffBackend> Bencher<B> {
    fn new(config: &Config, device: &Device<B>) -> Result<Self> {
        let config = config.clone().resolve()?;
        let model = CbwModel::<B>::init_seeded(&config, device, config.train.seed);
        let optim = crate::train::trainer::optimizer::<B>(&config);
        let loss = config.loss.build();
        let batch = synthetic_batch(&config, 1).to_device::<B>(device);
        Ok(Self {
            config,
            model: Some(model),
            optim,
            loss,
            batch,
            samples: Default::default(),
        })
    }

    fn step(&mut self, record: bool, device: &Device<B>) -> Result<()> {
        let model = self
            .model
            .take()
            .ok_or_else(|| crate::error::CbwError::Invalid("bench lost its model".into()))?;
        let t0 = Instant::now();
        let pass = forward_loss(
            &model,
            &self.batch,
            &self.loss,
            self.config.model.inverse_pose,
        );
        // Reading the value forces the forward to finish before the clock stops.
        let _ = pass.loss.breakdown.total.clone().into_data();
        let t1 = Instant::now();
        let grads = pass.loss.breakdown.total.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        let t2 = Instant::now();
        let model = self
            .optim
            .step(self.config.train.learning_rate, model, grads);
        B::sync(device).ok();
        let t3 = Instant::now();
        self.model = Some(model);
        if record {
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            for (v, x) in
                self.samples
                    .iter_mut()
                    .zip([ms(t0, t1), ms(t1, t2), ms(t2, t3), ms(t0, t3)])
            {
                v.push(x);
            }
        }
        Ok(())
    }

    /// Times DepthNet inference on one frame (`[1, 3, H, W]`), `warmup` untimed runs first.
    fn depth_inference(
        &self,
        warmup: usize,
        iterations: usize,
        device: &Device<B>,
    ) -> Result<Vec<f64>> {
        let model = self
            .model
            .as_ref()
            .ok_or_else(|| crate::error::CbwError::Invalid("bench lost its model".into()))?
            .valid();
        let frame = self.batch.tgt.clone().inner().narrow(0, 0, 1);
        let mut out = Vec::with_capacity(iterations);
        for i in 0..warmup + iterations {
            let t0 = Instant::now();
            let depth = model.depth.forward(frame.clone()).depth();
            let _ = depth.into_data();
            B::InnerBackend::sync(device).ok();
            if i >= warmup {
                out.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        Ok(out)
    }

    fn report(&self, warmup: usize, iterations: usize, inference: &[f64]) -> StepBench {
        StepBench {
            config: self.config.clone(),
            forward: Timing::from_samples(&self.samples[0]),
            backward: Timing::from_samples(&self.samples[1]),
            optimizer: Timing::from_samples(&self.samples[2]),
            total: Timing::from_samples(&self.samples[3]),
            depth_inference: Timing::from_samples(inference),
            warmup,
            iterations,
        }
    }
}

/// Times `iterations` training steps of each configuration after `warmup` untimed ones.
/// With several configurations the steps are interleaved (one of each per round), so a drift of
/// the machine (allocator growth, other load) does not favour whichever runs last.
pub fn bench_train_steps<B: AutodiffBackend>(
    configs: &[Config],
    warmup: usize,
    iterations: usize,
    device: &Device<B>,
) -> Result<Vec<StepBench>> {
    let mut benchers = configs
        .iter()
        .map(|c| Bencher::<B>::new(c, device))
        .collect::<Result<Vec<_>>>()?;
    for i in 0..warmup + iterations {
        for b in benchers.iter_mut() {
            b.step(i >= warmup, device)?;
        }
    }
    benchers
        .iter()
        .map(|b| {
            let inference = b.depth_inference(warmup, iterations, device)?;
            Ok(b.report(warmup, iterations, &inference))
        })
        .collect()
}
