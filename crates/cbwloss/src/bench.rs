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
        let mut out = Vec::with_capacity(iterations);
        if burn_flex::profile::enabled() {
            burn_flex::profile::set_phase("inference");
        }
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

/// One row of an [`OpProfile`]: one backend operation on one input shape in one phase.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OpRow {
    /// `forward`, `backward`, `optimizer` (of a training step) or `inference` (DepthNet, 1 frame).
    pub phase: String,
    /// The backend op (burn's op trait method: `conv2d`, `conv2d_weight_backward`, `float_mul`).
    pub op: String,
    /// Shape of its first tensor argument (convolutions: input and `w` weight shape).
    pub shape: String,
    /// Calls per step (per inference).
    pub calls: f64,
    /// Milliseconds per step (per inference).
    pub ms: f64,
}

/// Where a training step's time goes, operation by operation (CPU backend only).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct OpProfile {
    /// The configuration profiled.
    pub config: Config,
    /// Steps (and inferences) the totals are averaged over.
    pub steps: usize,
    /// Wall time per step of each phase, milliseconds (`forward`, `backward`, `optimizer`,
    /// `inference`), measured around the phase with the recording on.
    pub phase_ms: Vec<(String, f64)>,
    /// Every (phase, op, shape), largest time first.
    pub rows: Vec<OpRow>,
}

/// The kind of layer work a backend op is, for the summary of an [`OpProfile`].
pub fn op_category(op: &str) -> &'static str {
    match op {
        o if o.starts_with("cbw_") => {
            "cbw's fused kernels (loss terms, sampling, padding, batch norm + ReLU, ELU)"
        }
        "conv2d" => "convolution forward",
        "conv2d_x_backward" => "convolution input gradient",
        "conv2d_weight_backward" => "convolution weight gradient",
        o if o.starts_with("max_pool") || o.starts_with("avg_pool") || o.contains("adaptive") => {
            "pooling"
        }
        o if o.starts_with("interpolate") => "upsampling",
        "float_cat" => "concatenation",
        "float_slice" | "float_slice_assign" | "float_select" | "float_select_add"
        | "float_gather" | "float_scatter_add" | "float_narrow" => "slicing and gathering",
        "float_matmul" => "matrix product",
        "float_sum"
        | "float_sum_dim"
        | "float_mean"
        | "float_mean_dim"
        | "float_max"
        | "float_max_dim"
        | "float_min"
        | "float_min_dim"
        | "float_max_dim_with_indices"
        | "float_min_dim_with_indices"
        | "float_prod"
        | "float_prod_dim"
        | "float_argmax"
        | "float_argmin" => "reductions",
        "float_from_data" | "float_into_data" | "float_zeros" | "float_ones" | "float_full"
        | "float_empty" | "float_random" => "creation and copies",
        "float_reshape" | "float_swap_dims" | "float_permute" | "float_expand"
        | "float_transpose" | "float_flip" | "float_repeat_dim" => {
            "layout (reshape, permute, expand)"
        }
        o if o.starts_with("float_mask") || o.starts_with("bool_") || o.starts_with("int_") => {
            "masks, comparisons, integers"
        }
        o if o.starts_with("float_greater")
            || o.starts_with("float_lower")
            || o.starts_with("float_equal")
            || o.starts_with("float_not_equal") =>
        {
            "masks, comparisons, integers"
        }
        o if o.starts_with("float_") => "element-wise arithmetic and functions",
        _ => "activations and other",
    }
}

impl OpProfile {
    /// Markdown: per phase the wall time against the time inside backend ops, then a summary by
    /// kind of work, then the `top` largest rows.
    pub fn to_markdown(&self, top: usize) -> String {
        use std::collections::BTreeMap;
        use std::fmt::Write;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Op profile: {}; mean of {} steps (inference: 1 frame, {} runs).\n",
            describe(&self.config),
            self.steps,
            self.steps
        );
        let _ = writeln!(
            s,
            "| phase | wall ms | inside backend ops and fused kernels ms | outside (autodiff, glue) ms |"
        );
        let _ = writeln!(s, "|---|---|---|---|");
        for (phase, wall) in &self.phase_ms {
            let inside: f64 = self
                .rows
                .iter()
                .filter(|r| &r.phase == phase)
                .map(|r| r.ms)
                .sum();
            let _ = writeln!(
                s,
                "| {phase} | {wall:.1} | {inside:.1} | {:.1} |",
                wall - inside
            );
        }
        let step_ms: f64 = self
            .phase_ms
            .iter()
            .filter(|(p, _)| p != "inference")
            .map(|(_, w)| w)
            .sum();
        // Share of the training step; inference rows are not part of it.
        let pct = |phase: &str, ms: f64| {
            if phase == "inference" {
                String::from("-")
            } else {
                format!("{:.1}", 100.0 * ms / step_ms)
            }
        };
        let mut by_cat: BTreeMap<(&str, &str), f64> = BTreeMap::new();
        for r in &self.rows {
            let phase = if r.phase == "inference" {
                "inference"
            } else {
                "training step"
            };
            *by_cat.entry((phase, op_category(&r.op))).or_default() += r.ms;
        }
        let mut cats: Vec<_> = by_cat.into_iter().collect();
        cats.sort_by(|a, b| a.0 .0.cmp(b.0 .0).then(b.1.total_cmp(&a.1)));
        let _ = writeln!(s, "\n| of | kind of work | ms | % of the training step |");
        let _ = writeln!(s, "|---|---|---|---|");
        for ((phase, cat), ms) in cats {
            let pct = pct(phase, ms);
            let _ = writeln!(s, "| {phase} | {cat} | {ms:.1} | {pct} |");
        }
        let _ = writeln!(
            s,
            "\n| phase | op | shape | calls | ms | % of the training step |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        for r in self.rows.iter().take(top) {
            let pct = pct(&r.phase, r.ms);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.0} | {:.2} | {pct} |",
                r.phase, r.op, r.shape, r.calls, r.ms
            );
        }
        s
    }
}

/// Profiles `iterations` training steps (after `warmup` unrecorded ones) and as many DepthNet
/// inferences, op by op, with burn-flex's op timing (`burn_flex::profile`). Only ops of the CPU
/// backend are seen: on another backend the rows are empty. The recording adds a little time to
/// each op, so time steps with [`bench_train_steps`], not with this.
pub fn profile_train_step<B: AutodiffBackend>(
    config: &Config,
    warmup: usize,
    iterations: usize,
    device: &Device<B>,
) -> Result<OpProfile> {
    let mut b = Bencher::<B>::new(config, device)?;
    for _ in 0..warmup {
        b.step(false, device)?;
    }
    let _ = b.depth_inference(warmup, 0, device)?;
    burn_flex::profile::take();
    burn_flex::profile::set_enabled(true);
    let run = (|| -> Result<Vec<f64>> {
        for _ in 0..iterations {
            b.step(true, device)?;
        }
        b.depth_inference(0, iterations, device)
    })();
    burn_flex::profile::set_enabled(false);
    burn_flex::profile::set_phase("");
    let inference = run?;
    let n = iterations.max(1) as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let rows = burn_flex::profile::take()
        .into_iter()
        .map(|r| OpRow {
            phase: r.phase.to_string(),
            op: r.op.to_string(),
            shape: r.shape,
            calls: r.calls as f64 / n,
            ms: r.nanos as f64 / 1e6 / n,
        })
        .collect();
    Ok(OpProfile {
        config: b.config.clone(),
        steps: iterations,
        phase_ms: vec![
            ("forward".into(), mean(&b.samples[0])),
            ("backward".into(), mean(&b.samples[1])),
            ("optimizer".into(), mean(&b.samples[2])),
            ("inference".into(), mean(&inference)),
        ],
        rows,
    })
}

/// One fused loss kernel timed alone (`cbw bench --kernels`): forward and backward over raw f32
/// buffers, per call.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct KernelBench {
    /// The kernel's name in the op profile (`cbw_photometric_error`, `cbw_bilinear_sample`, ...).
    pub kernel: String,
    /// The first input's shape `[B, C, H, W]` (the image sampled, or the images compared).
    pub shape: [usize; 4],
    /// What the loss uses this shape for.
    pub role: String,
    /// One forward call.
    pub forward: Timing,
    /// One backward call.
    pub backward: Timing,
}

/// Deterministic image-like values in `[0, 1)`: smooth ramps plus a little hash noise, so the
/// SSIM statistics and the sampling see textured, not constant, input.
fn kernel_input(len: usize, salt: u32) -> Vec<f32> {
    (0..len as u32)
        .map(|i| {
            let h = (i ^ salt).wrapping_mul(0x9E37_79B1).rotate_left(13) >> 8;
            let noise = h as f32 / (1u32 << 24) as f32;
            (0.7 * ((i % 97) as f32 / 97.0) + 0.3 * noise).fract()
        })
        .collect()
}

/// Pixel coordinates of a warp near the identity (a shift of a few pixels that grows down the
/// image, as a forward motion gives, so a few samples fall outside the image), laid out as a
/// projection makes them: `[n, 2, h, w]`, the x plane then the y plane of each image.
fn kernel_pixel_planes(n: usize, h: usize, w: usize) -> Vec<f32> {
    let mut p = Vec::with_capacity(n * 2 * h * w);
    for i in 0..n {
        let shift = |y: usize| 1.0 + 3.0 * y as f32 / h as f32 + 0.25 * i as f32;
        for y in 0..h {
            p.extend((0..w).map(|x| x as f32 + shift(y) * (x as f32 / w as f32 - 0.5) + 0.37));
        }
        for y in 0..h {
            p.extend((0..w).map(|_| y as f32 + 0.6 * shift(y)));
        }
    }
    p
}

/// Median / min / max of `f` over `iterations` runs after `warmup` untimed ones, milliseconds.
fn time_calls<R>(warmup: usize, iterations: usize, mut f: impl FnMut() -> R) -> Timing {
    for _ in 0..warmup {
        std::hint::black_box(f());
    }
    let samples: Vec<f64> = (0..iterations.max(1))
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    Timing::from_samples(&samples)
}

/// Times the fused loss kernels alone at the shapes one training step at `height x width` and
/// `batch` snippets uses them (the photometric error on 3-channel frames; bilinear sampling of
/// the frame, the two-channel flow, the depth and the 64-channel stem features at half size),
/// each forward and backward on its own, so a change to a kernel is measured without the
/// networks around it. The inputs are laid out as in a step (the sampling coordinates are the
/// `[B, 2, H, W]` projection permuted to `[B, H, W, 2]`), and each call includes what the
/// autodiff node pays around the loop (reading the inputs, building the outputs).
pub fn bench_kernels(
    height: usize,
    width: usize,
    batch: usize,
    warmup: usize,
    iterations: usize,
) -> Vec<KernelBench> {
    use crate::kernels::{
        feature_error::FeatureError, flex_tensor as flex, photometric::Photometric, sample::Sample,
        smoothness::Smoothness, BinaryKernel,
    };
    use burn::tensor::ops::FloatTensorOps;
    let mut out = Vec::new();
    let d = [batch, 3, height, width];
    let len = d.iter().product();
    let (a, b, g) = (
        flex(kernel_input(len, 1), d),
        flex(kernel_input(len, 2), d),
        flex(
            kernel_input(batch * height * width, 3),
            [batch, 1, height, width],
        ),
    );
    out.push(KernelBench {
        kernel: "cbw_photometric_error".into(),
        shape: d,
        role: "SSIM + Charbonnier of a warped frame against the target".into(),
        forward: time_calls(warmup, iterations, || Photometric::forward(&a, &b)),
        // The target frame is data: only the warped frame takes a gradient.
        backward: time_calls(warmup, iterations, || {
            Photometric::backward(&a, &b, &g, [false, true])
        }),
    });
    // (channels, size, what is sampled, whether it takes a gradient: a frame is data).
    let shapes = [
        (3, height, width, "the frame", false),
        (2, height, width, "the optical flow", true),
        (1, height, width, "the depth", true),
        (
            64,
            height / 2,
            width / 2,
            "the stem features (feature-perception loss)",
            true,
        ),
    ];
    for (c, h, w, role, need_img) in shapes {
        let di = [batch, c, h, w];
        let img = flex(kernel_input(di.iter().product(), 4), di);
        // The projection's layout: x and y planes, permuted to (x, y) pairs.
        let planes = flex(kernel_pixel_planes(batch, h, w), [batch, 2, h, w]);
        let pix = burn_flex::Flex::float_permute(planes, &[0, 2, 3, 1]);
        let grad = flex(kernel_input(batch * c * h * w, 5), di);
        out.push(KernelBench {
            kernel: "cbw_bilinear_sample".into(),
            shape: di,
            role: format!("sampling {role}"),
            forward: time_calls(warmup, iterations, || Sample::forward(&img, &pix)),
            backward: time_calls(warmup, iterations, || {
                Sample::backward(&img, &pix, &grad, [need_img, true])
            }),
        });
    }
    // The feature perception error of the stem features against their warped copy.
    let df = [batch, 64, height / 2, width / 2];
    let (f, warped) = (
        flex(kernel_input(df.iter().product(), 9), df),
        flex(kernel_input(df.iter().product(), 10), df),
    );
    let grad = flex(
        kernel_input(batch * df[2] * df[3], 11),
        [batch, 1, df[2], df[3]],
    );
    out.push(KernelBench {
        kernel: "cbw_feature_error".into(),
        shape: df,
        role: "feature perception error of the stem features".into(),
        forward: time_calls(warmup, iterations, || FeatureError::forward(&f, &warped)),
        backward: time_calls(warmup, iterations, || {
            FeatureError::backward(&f, &warped, &grad, [true, true])
        }),
    });
    // The smoothness of the depth (full size) and of the stem features (half size), guided by
    // the frame (data: no gradient).
    for (c, h, w, role) in [
        (1, height, width, "the depth"),
        (64, height / 2, width / 2, "the stem features"),
    ] {
        let dx = [batch, c, h, w];
        let x = flex(kernel_input(dx.iter().product(), 6), dx);
        let img = flex(kernel_input(batch * 3 * h * w, 7), [batch, 3, h, w]);
        let grad = flex(kernel_input(batch * h * w, 8), [batch, 1, h, w]);
        out.push(KernelBench {
            kernel: "cbw_edge_aware_smoothness".into(),
            shape: dx,
            role: format!("edge-aware smoothness of {role}"),
            forward: time_calls(warmup, iterations, || Smoothness::forward(&x, &img)),
            backward: time_calls(warmup, iterations, || {
                Smoothness::backward(&x, &img, &grad, [true, false])
            }),
        });
    }
    // The camera-flow warp's three results at full size: depth 1-20, a small forward motion
    // with a little rotation, intrinsics of the image's size (the packed camera the node reads:
    // [R | t], K, K⁻¹).
    let dd = [batch, 1, height, width];
    let depth = flex(
        kernel_input(batch * height * width, 12)
            .into_iter()
            .map(|v| 1.0 + 19.0 * v)
            .collect(),
        dd,
    );
    let (fx, fy, cx, cy) = (
        0.58 * width as f32,
        1.92 * height as f32,
        0.5 * width as f32,
        0.5 * height as f32,
    );
    let (ca, sa) = (0.01f32.cos(), 0.01f32.sin());
    let one: [f32; 30] = [
        ca,
        0.0,
        sa,
        0.01,
        0.0,
        1.0,
        0.0,
        -0.005,
        -sa,
        0.0,
        ca,
        0.1, // [R | t]
        fx,
        0.0,
        cx,
        0.0,
        fy,
        cy,
        0.0,
        0.0,
        1.0, // K
        1.0 / fx,
        0.0,
        -cx / fx,
        0.0,
        1.0 / fy,
        -cy / fy,
        0.0,
        0.0,
        1.0, // K⁻¹
    ];
    let camera = flex(one.repeat(batch), [batch, 1, 1, 30]);
    {
        use crate::kernels::warp::{DepthOut, FlowOut, PixelsOut};
        let g2 = flex(
            kernel_input(batch * 2 * height * width, 13),
            [batch, height, width, 2],
        );
        let g2p = flex(
            kernel_input(batch * 2 * height * width, 14),
            [batch, 2, height, width],
        );
        let g1 = flex(kernel_input(batch * height * width, 15), dd);
        let timed = (warmup, iterations);
        out.push(bench_warp::<PixelsOut>(
            "the sampling coordinates",
            &depth,
            &camera,
            &g2,
            timed,
        ));
        out.push(bench_warp::<FlowOut>(
            "the camera flow",
            &depth,
            &camera,
            &g2p,
            timed,
        ));
        out.push(bench_warp::<DepthOut>(
            "the computed depth",
            &depth,
            &camera,
            &g1,
            timed,
        ));
    }
    out
}

/// One camera-flow warp result's node timed alone: forward, and backward with `grad` (the
/// result's shape) into both the depth `[B, 1, H, W]` and the packed camera `[B, 1, 1, 30]`.
fn bench_warp<O: crate::kernels::warp::WarpOutput>(
    what: &str,
    depth: &burn_flex::FlexTensor,
    camera: &burn_flex::FlexTensor,
    grad: &burn_flex::FlexTensor,
    (warmup, iterations): (usize, usize),
) -> KernelBench {
    use crate::kernels::{warp::WarpOp, BinaryKernel};
    KernelBench {
        kernel: O::NAME.into(),
        shape: crate::kernels::dims4(depth).unwrap_or_default(),
        role: format!("camera-flow warp: {what}"),
        forward: time_calls(warmup, iterations, || WarpOp::<O>::forward(depth, camera)),
        backward: time_calls(warmup, iterations, || {
            WarpOp::<O>::backward(depth, camera, grad, [true, true])
        }),
    }
}
