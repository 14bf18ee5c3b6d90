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

mod kernels;
mod ops;

pub use kernels::*;
pub use ops::*;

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

/// This process's resident memory and CPU time, from Linux's `/proc/self` (`None` elsewhere).
pub mod process {
    /// Resets the peak resident size (`VmHWM`) to the current one (Linux's `clear_refs` 5);
    /// `false` where that is not possible.
    pub fn reset_peak() -> bool {
        std::fs::write("/proc/self/clear_refs", "5").is_ok()
    }

    fn field(name: &str) -> Option<u64> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        let line = status.lines().find(|l| l.starts_with(name))?;
        let kib: u64 = line[name.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()?;
        Some(kib * 1024)
    }

    /// The resident set size now, bytes.
    pub fn current_bytes() -> Option<u64> {
        field("VmRSS:")
    }

    /// The largest resident set size since the last [`reset_peak`] (or the process start),
    /// bytes.
    pub fn peak_bytes() -> Option<u64> {
        field("VmHWM:")
    }

    /// CPU time this process has used so far (user + system, every thread), seconds, from
    /// `/proc/self/stat` (in clock ticks of 1/100 s, Linux's `USER_HZ`).
    pub fn cpu_seconds() -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        // The command name (field 2) is in parentheses and may hold spaces: count from its end.
        let rest = &stat[stat.rfind(')')? + 1..];
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let ticks = |i: usize| fields.get(i)?.parse::<u64>().ok();
        // utime and stime are fields 14 and 15, the 12th and 13th after the name.
        Some((ticks(11)? + ticks(12)?) as f64 / 100.0)
    }
}

/// Resident memory around the timed training steps, MiB: the process's, so with several
/// configurations benchmarked together it includes all their networks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepMemory {
    /// Resident before the step with the highest peak (networks, optimiser state, batch, the
    /// binary, and what the allocator kept from earlier steps).
    pub before_mib: f64,
    /// The highest resident size during a timed step.
    pub peak_mib: f64,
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
    /// Resident memory during the timed steps (Linux only).
    #[serde(default)]
    pub memory: Option<StepMemory>,
    /// CPU use during a timed step, percent of one core (200 = both of 2 cores busy the whole
    /// step): the process's CPU time over the step's wall time, median over the timed steps
    /// (Linux only).
    #[serde(default)]
    pub cpu_percent: Option<f64>,
}

/// The benchmarked configuration in words: networks, size, batch, snippet length, preset
/// (`resnet18 + pn7, 128x416, batch 2, 3-frame, preset full`).
pub fn describe(c: &Config) -> String {
    format!(
        "{} + {}, {}x{}, batch {}, {}-frame, preset {}",
        c.model.backbone.name(),
        c.model.pose_net.name(),
        c.data.height,
        c.data.width,
        c.train.batch_size,
        c.data.snippet_length,
        c.loss.preset
    )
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
            world: Default::default(),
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
    memory: Option<StepMemory>,
    cpu_percent: Vec<f64>,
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
            memory: None,
            cpu_percent: Vec::new(),
        })
    }

    fn step(&mut self, record: bool, device: &Device<B>) -> Result<()> {
        let model = self
            .model
            .take()
            .ok_or_else(|| crate::error::CbwError::Invalid("bench lost its model".into()))?;
        let profiling = burn_flex::profile::enabled();
        if profiling {
            burn_flex::profile::set_phase("forward");
        }
        let before = (record && process::reset_peak())
            .then(process::current_bytes)
            .flatten();
        let cpu0 = record.then(process::cpu_seconds).flatten();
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
        if profiling {
            burn_flex::profile::set_phase("backward");
        }
        let grads = pass.loss.breakdown.total.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        let t2 = Instant::now();
        if profiling {
            burn_flex::profile::set_phase("optimizer");
        }
        let model = self
            .optim
            .step(self.config.train.learning_rate, model, grads);
        B::sync(device).ok();
        let t3 = Instant::now();
        self.model = Some(model);
        if let (Some(c0), Some(c1)) = (cpu0, process::cpu_seconds()) {
            self.cpu_percent
                .push(100.0 * (c1 - c0) / (t3 - t0).as_secs_f64().max(1e-9));
        }
        if let (Some(before), Some(peak)) = (before, process::peak_bytes()) {
            let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
            if self.memory.is_none_or(|m| mib(peak) > m.peak_mib) {
                self.memory = Some(StepMemory {
                    before_mib: mib(before),
                    peak_mib: mib(peak),
                });
            }
        }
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
        let [_, _, h, w] = frame.dims();
        let frame = crate::host_values(frame)?;
        // The prediction path of `cbw infer` (compiled once for the CPU, outside the timing).
        let predictor = crate::infer::DepthPredictor::new(&model.depth)?;
        let mut out = Vec::with_capacity(iterations);
        if burn_flex::profile::enabled() {
            burn_flex::profile::set_phase("inference");
        }
        for i in 0..warmup + iterations {
            let t0 = Instant::now();
            let _depth = predictor.depth(frame.clone(), 1, (h, w), device)?;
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
            memory: self.memory,
            cpu_percent: (!self.cpu_percent.is_empty())
                .then(|| Timing::from_samples(&self.cpu_percent).median_ms),
        }
    }
}

/// Times `iterations` training steps of each configuration after `warmup` untimed ones, then
/// `inference_iterations` DepthNet inferences on one frame (after `warmup` untimed ones, at
/// least one). With several configurations the steps are interleaved (one of each per round),
/// so a drift of the machine (allocator growth, other load) does not favour whichever runs last.
pub fn bench_train_steps<B: AutodiffBackend>(
    configs: &[Config],
    warmup: usize,
    iterations: usize,
    inference_iterations: usize,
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
            let inference = b.depth_inference(warmup.max(1), inference_iterations, device)?;
            Ok(b.report(warmup, iterations, &inference))
        })
        .collect()
}

/// DepthNet inference on one frame timed alone, in a process that has run no training step.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InferenceBench {
    /// The configuration benchmarked (size and DepthNet encoder are what inference uses).
    pub config: Config,
    /// DepthNet inference on one frame (`[1, 3, H, W]` in, no autodiff, batch norm in inference
    /// mode).
    pub depth_inference: Timing,
    /// Untimed inferences run first.
    pub warmup: usize,
    /// Timed inferences.
    pub iterations: usize,
}

/// Times `iterations` DepthNet inferences on one frame after `warmup` untimed ones (at least
/// one), with no training step before them: the networks as initialised from the
/// configuration's seed. On a noisy machine a comparison of inference is steadier as several
/// short processes of each side, alternated, than as one measurement after the steps.
pub fn bench_depth_inference<B: AutodiffBackend>(
    config: &Config,
    warmup: usize,
    iterations: usize,
    device: &Device<B>,
) -> Result<InferenceBench> {
    if iterations == 0 {
        return Err(crate::error::CbwError::Invalid(
            "timing DepthNet inference needs at least one timed run".into(),
        ));
    }
    let b = Bencher::<B>::new(config, device)?;
    let warmup = warmup.max(1);
    let samples = b.depth_inference(warmup, iterations, device)?;
    Ok(InferenceBench {
        config: b.config.clone(),
        depth_inference: Timing::from_samples(&samples),
        warmup,
        iterations,
    })
}
