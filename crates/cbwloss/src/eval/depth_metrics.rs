//! The seven depth metrics of the field (monodepth2's `compute_errors`): AbsRel, SqRel, RMSE,
//! RMSElog, δ<1.25, δ<1.25², δ<1.25³, computed per image and averaged over images, with optional
//! per-image median scaling.

use serde::{Deserialize, Serialize};

use crate::error::{CbwError, Result};

/// The seven metrics.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct DepthMetrics {
    /// mean(|gt - pred| / gt)
    pub abs_rel: f64,
    /// mean((gt - pred)² / gt)
    pub sq_rel: f64,
    /// sqrt(mean((gt - pred)²))
    pub rmse: f64,
    /// sqrt(mean((ln gt - ln pred)²))
    pub rmse_log: f64,
    /// mean(max(gt/pred, pred/gt) < 1.25)
    pub a1: f64,
    /// ... < 1.25²
    pub a2: f64,
    /// ... < 1.25³
    pub a3: f64,
}

impl DepthMetrics {
    /// Names in table order.
    pub const NAMES: [&'static str; 7] =
        ["abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"];

    /// Values in table order.
    pub fn values(&self) -> [f64; 7] {
        [
            self.abs_rel,
            self.sq_rel,
            self.rmse,
            self.rmse_log,
            self.a1,
            self.a2,
            self.a3,
        ]
    }

    /// The metrics of one image over matched `(gt, pred)` pairs (both > 0).
    pub fn compute(gt: &[f64], pred: &[f64]) -> DepthMetrics {
        let n = gt.len() as f64;
        let mut m = DepthMetrics::default();
        let (mut se, mut sle) = (0.0, 0.0);
        for (&g, &p) in gt.iter().zip(pred) {
            let thresh = (g / p).max(p / g);
            m.a1 += (thresh < 1.25) as u8 as f64;
            m.a2 += (thresh < 1.25f64.powi(2)) as u8 as f64;
            m.a3 += (thresh < 1.25f64.powi(3)) as u8 as f64;
            m.abs_rel += (g - p).abs() / g;
            m.sq_rel += (g - p).powi(2) / g;
            se += (g - p).powi(2);
            sle += (g.ln() - p.ln()).powi(2);
        }
        m.a1 /= n;
        m.a2 /= n;
        m.a3 /= n;
        m.abs_rel /= n;
        m.sq_rel /= n;
        m.rmse = (se / n).sqrt();
        m.rmse_log = (sle / n).sqrt();
        m
    }
}

/// How predictions are scored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthEvalOptions {
    /// Ground truth (and predictions) are capped here, metres (80 or 50 on KITTI).
    pub max_depth: f64,
    /// Ground truth must exceed this, metres.
    pub min_depth: f64,
    /// Scale each prediction by median(gt) / median(pred) (for scale-ambiguous models).
    pub median_scaling: bool,
}

impl DepthEvalOptions {
    /// Whether a ground-truth depth is scored (strictly between `min_depth` and `max_depth`).
    pub fn scores(&self, gt: f32) -> bool {
        let g = gt as f64;
        g > self.min_depth && g < self.max_depth
    }
}

impl Default for DepthEvalOptions {
    fn default() -> Self {
        Self {
            max_depth: 80.0,
            min_depth: 1e-3,
            median_scaling: true,
        }
    }
}

/// The median of `v` (sorted in place; mean of the two middle values for even lengths).
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Accumulates per-image metrics (and scale ratios) and averages them.
#[derive(Debug, Clone, Default)]
pub struct DepthMetricsAccumulator {
    sum: [f64; 7],
    images: usize,
    ratios: Vec<f64>,
}

impl DepthMetricsAccumulator {
    /// Scores one image. `gt`, `pred`: same length (`H·W`), metres; `mask`: extra pixels to
    /// keep (e.g. moving objects only), or `None` for all; ground truth is used where
    /// `min_depth < gt < max_depth`. Returns `Ok(false)` when the image has no valid pixel (it is
    /// then skipped), an error when a used prediction is NaN or <= 0.
    pub fn add(
        &mut self,
        gt: &[f32],
        pred: &[f32],
        mask: Option<&[bool]>,
        opts: &DepthEvalOptions,
        image: usize,
    ) -> Result<bool> {
        let valid: Vec<bool> = gt
            .iter()
            .enumerate()
            .map(|(i, &g)| opts.scores(g) && mask.is_none_or(|m| m[i]))
            .collect();
        self.add_masked(
            gt,
            pred,
            &valid,
            (opts.min_depth, opts.max_depth),
            opts.median_scaling,
            image,
        )
    }

    /// Scores one image over the pixels where `valid` is true (monodepth2's order: select,
    /// median-scale, clamp the prediction to `clamp`, compute). Returns `Ok(false)` when no pixel
    /// is valid, an error when a used prediction is NaN or <= 0 or the lengths differ.
    pub fn add_masked(
        &mut self,
        gt: &[f32],
        pred: &[f32],
        valid: &[bool],
        clamp: (f64, f64),
        median_scaling: bool,
        image: usize,
    ) -> Result<bool> {
        if gt.len() != pred.len() || gt.len() != valid.len() {
            return Err(CbwError::Invalid(format!(
                "image {image}: ground truth has {} pixels, prediction {}",
                gt.len(),
                pred.len()
            )));
        }
        let mut g = Vec::new();
        let mut p = Vec::new();
        for i in (0..gt.len()).filter(|&i| valid[i]) {
            let pv = pred[i] as f64;
            if !pv.is_finite() || pv <= 0.0 {
                return Err(CbwError::Invalid(format!(
                    "image {image}, pixel {i}: prediction {pv} is not a positive finite depth"
                )));
            }
            g.push(gt[i] as f64);
            p.push(pv);
        }
        if g.is_empty() {
            return Ok(false);
        }
        if median_scaling {
            let ratio = median(&mut g.clone()) / median(&mut p.clone());
            self.ratios.push(ratio);
            p.iter_mut().for_each(|v| *v *= ratio);
        }
        p.iter_mut().for_each(|v| *v = v.clamp(clamp.0, clamp.1));
        let m = DepthMetrics::compute(&g, &p);
        for (s, v) in self.sum.iter_mut().zip(m.values()) {
            *s += v;
        }
        self.images += 1;
        Ok(true)
    }

    /// Number of images scored.
    pub fn images(&self) -> usize {
        self.images
    }

    /// The mean metrics over images, or `None` when no image was scored.
    pub fn mean(&self) -> Option<DepthMetrics> {
        if self.images == 0 {
            return None;
        }
        let n = self.images as f64;
        let v = self.sum.map(|s| s / n);
        Some(DepthMetrics {
            abs_rel: v[0],
            sq_rel: v[1],
            rmse: v[2],
            rmse_log: v[3],
            a1: v[4],
            a2: v[5],
            a3: v[6],
        })
    }

    /// The median of the median-scaling ratios and the standard deviation of
    /// `ratio / median` (what monodepth2 prints as `Scaling ratios | med | std`).
    pub fn scale_ratio_stats(&self) -> Option<(f64, f64)> {
        if self.ratios.is_empty() {
            return None;
        }
        let med = median(&mut self.ratios.clone());
        let normalised: Vec<f64> = self.ratios.iter().map(|r| r / med).collect();
        let n = normalised.len() as f64;
        let mean = normalised.iter().sum::<f64>() / n;
        let std = (normalised.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
        Some((med, std))
    }
}
