//! The training step's op-by-op profile: every CPU backend op by phase, input shape and kind
//! of work (`cbw bench --profile-ops`).

use super::*;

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
        // The compiled inference network's layers (cbwloss::kernels::infer_conv).
        o if o.starts_with("cbw_conv") => "convolution forward",
        "cbw_max_pool" => "pooling",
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
