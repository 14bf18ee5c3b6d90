//! Benchmarks of the training step (forward, backward, optimiser) on frames rendered from the
//! built-in world, so no dataset is needed. Timings are medians over repeated runs after warm-up.

use std::time::Instant;

use burn::{
    optim::{AdamWConfig, GradientsParams, Optimizer},
    tensor::{backend::AutodiffBackend, Device},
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
            let r = scene.render(slot, &k, h, w);
            for c in 0..3 {
                buf.extend(r.rgb.iter().skip(c).step_by(3).map(|&v| v as f32 / 255.0));
            }
        }
    }
    HostBatch {
        batch: b,
        height: h,
        width: w,
        frames,
        intrinsics: vec![k; b],
        gt_depth: None,
        gt_moving: None,
        gt_tgt_to_ref: None,
    }
}

/// Times `iterations` training steps after `warmup` untimed ones.
pub fn bench_train_step<B: AutodiffBackend>(
    config: &Config,
    warmup: usize,
    iterations: usize,
    device: &Device<B>,
) -> Result<StepBench> {
    let config = config.clone().resolve()?;
    let mut model = CbwModel::<B>::init_seeded(&config, device, config.train.seed);
    let t = &config.train;
    let mut optim = AdamWConfig::new()
        .with_epsilon(t.adam_epsilon as f32)
        .with_weight_decay(t.weight_decay as f32)
        .init::<B, CbwModel<B>>();
    let loss = CbwLoss::new(config.loss.resolved_weights());
    let batch = synthetic_batch(&config, 1).to_device::<B>(device);
    let (mut fw, mut bw, mut op, mut tot) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..warmup + iterations {
        let t0 = Instant::now();
        let pass = forward_loss(&model, &batch, &loss, config.model.inverse_pose);
        // Reading the value forces the lazy forward to finish before the clock stops.
        let _ = pass.loss.breakdown.total.clone().into_data();
        let t1 = Instant::now();
        let grads = pass.loss.breakdown.total.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        let t2 = Instant::now();
        model = optim.step(t.learning_rate, model, grads);
        // Synchronise on a parameter-dependent value so the update is done.
        let _ = model.camera.num_refs();
        B::sync(device).ok();
        let t3 = Instant::now();
        if i >= warmup {
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            fw.push(ms(t0, t1));
            bw.push(ms(t1, t2));
            op.push(ms(t2, t3));
            tot.push(ms(t0, t3));
        }
    }
    Ok(StepBench {
        config,
        forward: Timing::from_samples(&fw),
        backward: Timing::from_samples(&bw),
        optimizer: Timing::from_samples(&op),
        total: Timing::from_samples(&tot),
        warmup,
        iterations,
    })
}
