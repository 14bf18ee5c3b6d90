//! Depth evaluation protocols by name, exactly as monodepth2's `evaluate_depth.py` applies them:
//! the prediction's disparity is resized to the ground truth's size (bilinear with half-pixel
//! centres, OpenCV's `INTER_LINEAR`), inverted to depth, the protocol's mask is applied, the
//! prediction is median-scaled per image (unless disabled) and clamped to `[1e-3, cap]`, and
//! the seven metrics are computed per image and averaged over images.
//!
//! | protocol | ground truth | mask |
//! |---|---|---|
//! | `eigen` | projected velodyne (697 frames) | `1e-3 < gt < cap` inside the Garg crop |
//! | `eigen-improved` | KITTI depth annotations, value/256 (652 frames) | `gt > 0` |
//! | `ddad` | projected lidar | `0 < gt < cap` (cap 200 m) |
//! | `synthetic` | the built-in world | `1e-3 < gt < cap` |
//!
//! `ddad` follows PackNet-SfM's `compute_depth_metrics` (the evaluation behind the DDAD numbers
//! of PackNet-SfM and of the paper, which compares with them) where it differs from
//! monodepth2: the predicted *depth* is resized to the ground truth's size bilinearly with
//! corners aligned (its `scale_depth(..., 'resize')`: `interpolate(mode='bilinear',
//! align_corners=True)`), not the disparity with half-pixel centres; no crop; valid pixels
//! `0 < gt < 200` (its `min_depth: 0.0, max_depth: 200.0`); per-image median scaling. Kept
//! from the common path: the clamp's lower bound 1e-3 (PackNet-SfM's is 0; a positive
//! prediction below 1 mm does not occur in practice), and an image without a valid pixel is an
//! error (PackNet-SfM skips it but still divides by the batch size).

use serde::{Deserialize, Serialize};

use crate::{
    error::{CbwError, Result},
    eval::depth_metrics::{DepthMetrics, DepthMetricsAccumulator},
};

/// The smallest depth a prediction is clamped to, metres (monodepth2's `MIN_DEPTH`).
pub const MIN_DEPTH: f64 = 1e-3;

/// A named evaluation protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Protocol {
    /// KITTI Eigen split, velodyne ground truth, Garg crop.
    Eigen,
    /// KITTI Eigen split restricted to the 652 frames with improved (annotated) ground truth.
    EigenImproved,
    /// DDAD: no crop, ground truth up to 200 m.
    Ddad,
    /// The built-in synthetic world.
    Synthetic,
}

impl std::str::FromStr for Protocol {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "eigen" => Ok(Self::Eigen),
            "eigen-improved" => Ok(Self::EigenImproved),
            "ddad" => Ok(Self::Ddad),
            "synthetic" => Ok(Self::Synthetic),
            other => Err(format!(
                "unknown protocol `{other}` (eigen, eigen-improved, ddad, synthetic)"
            )),
        }
    }
}

impl Protocol {
    /// The protocol's name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Eigen => "eigen",
            Self::EigenImproved => "eigen-improved",
            Self::Ddad => "ddad",
            Self::Synthetic => "synthetic",
        }
    }

    /// The default depth cap, metres.
    pub fn default_cap(self) -> f64 {
        match self {
            Self::Ddad => 200.0,
            _ => 80.0,
        }
    }

    /// The valid-pixel mask of one ground-truth map (`h·w`, metres, 0 = no measurement).
    pub fn mask(self, gt: &[f32], h: usize, w: usize, cap: f64) -> Vec<bool> {
        let in_range = |g: f32, lo: f64| (g as f64) > lo && (g as f64) < cap;
        match self {
            Self::Eigen => {
                let (r0, r1, c0, c1) = garg_crop(h, w);
                (0..h * w)
                    .map(|i| {
                        let (y, x) = (i / w, i % w);
                        y >= r0 && y < r1 && x >= c0 && x < c1 && in_range(gt[i], MIN_DEPTH)
                    })
                    .collect()
            }
            Self::EigenImproved => gt.iter().map(|&g| g > 0.0).collect(),
            Self::Ddad => gt.iter().map(|&g| in_range(g, 0.0)).collect(),
            Self::Synthetic => gt.iter().map(|&g| in_range(g, MIN_DEPTH)).collect(),
        }
    }
}

/// The Garg crop of a ground-truth map of size `h x w`: rows `r0..r1`, columns `c0..c1`, from
/// the fractions 0.40810811-0.99189189 of the height and 0.03594771-0.96405229 of the width,
/// truncated to integers as monodepth2's `.astype(np.int32)` does (375x1242 -> 153:371, 44:1197).
pub fn garg_crop(h: usize, w: usize) -> (usize, usize, usize, usize) {
    let (hf, wf) = (h as f64, w as f64);
    (
        (0.40810811 * hf) as usize,
        (0.99189189 * hf) as usize,
        (0.03594771 * wf) as usize,
        (0.96405229 * wf) as usize,
    )
}

/// Bilinear resize of a single-channel map with half-pixel centres and edge replication
/// (OpenCV's `cv2.resize(..., interpolation=INTER_LINEAR)`, which monodepth2 applies to the
/// predicted disparity). `src`: `sh·sw`, row-major; returns `dh·dw`.
pub fn resize_bilinear_half_pixel(
    src: &[f32],
    sh: usize,
    sw: usize,
    dh: usize,
    dw: usize,
) -> Vec<f32> {
    resize_bilinear_with(src, sh, sw, dh, dw, |d, s, out| {
        (d as f64 + 0.5) * s as f64 / out as f64 - 0.5
    })
}

/// Bilinear resize of a `sh·sw` map to `dh·dw`: output pixel `d` of an axis of `out` pixels
/// samples source coordinate `coord(d, s, out)`, clamped to `[0, s - 1]` (edge replication).
fn resize_bilinear_with(
    src: &[f32],
    sh: usize,
    sw: usize,
    dh: usize,
    dw: usize,
    coord: impl Fn(usize, usize, usize) -> f64,
) -> Vec<f32> {
    if sh == dh && sw == dw {
        return src.to_vec();
    }
    let axis = |d: usize, s: usize, out: usize| -> (usize, usize, f32) {
        let f = coord(d, s, out).clamp(0.0, (s - 1) as f64);
        let i0 = (f.floor() as usize).min(s - 1);
        let i1 = (i0 + 1).min(s - 1);
        (i0, i1, (f - i0 as f64) as f32)
    };
    let cols: Vec<(usize, usize, f32)> = (0..dw).map(|x| axis(x, sw, dw)).collect();
    let mut out = Vec::with_capacity(dh * dw);
    for y in 0..dh {
        let (y0, y1, fy) = axis(y, sh, dh);
        for &(x0, x1, fx) in &cols {
            let top = src[y0 * sw + x0] * (1.0 - fx) + src[y0 * sw + x1] * fx;
            let bottom = src[y1 * sw + x0] * (1.0 - fx) + src[y1 * sw + x1] * fx;
            out.push(top * (1.0 - fy) + bottom * fy);
        }
    }
    out
}

/// One predicted map: its size, values and whether they are disparities or depths.
#[derive(Debug, Clone, Copy)]
pub struct PredictionMap<'a> {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// `height·width` values.
    pub values: &'a [f32],
    /// `true`: values are disparities (inverted after the resize); `false`: depths (inverted
    /// to disparity for the resize, as monodepth2 resizes disparity).
    pub disparity: bool,
}

/// One ground-truth map in metres (0 = no measurement).
#[derive(Debug, Clone, Copy)]
pub struct GroundTruthMap<'a> {
    /// Height.
    pub height: usize,
    /// Width.
    pub width: usize,
    /// `height·width` depths.
    pub values: &'a [f32],
}

/// How a set of predictions is scored.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProtocolOptions {
    /// The protocol.
    pub protocol: Protocol,
    /// Depth cap, metres.
    pub cap: f64,
    /// Per-image median scaling (off for metric-scale models).
    pub median_scaling: bool,
}

/// The result of scoring a split.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProtocolScores {
    /// Mean metrics over images.
    pub metrics: DepthMetrics,
    /// Images scored.
    pub images: usize,
    /// Median of the median-scaling ratios, when median scaling is on.
    pub ratio_median: Option<f64>,
    /// Standard deviation of ratio / median ratio (monodepth2's printed `std`).
    pub ratio_std: Option<f64>,
}

/// Bilinear resize with the corner pixels aligned (PyTorch's `interpolate(mode='bilinear',
/// align_corners=True)`, which PackNet-SfM applies to the predicted depth): output pixel `i`
/// samples the source at `i·(s-1)/(d-1)` (at 0 when `d = 1`). `src`: `sh·sw`, row-major;
/// returns `dh·dw`.
pub fn resize_bilinear_align_corners(
    src: &[f32],
    sh: usize,
    sw: usize,
    dh: usize,
    dw: usize,
) -> Vec<f32> {
    resize_bilinear_with(src, sh, sw, dh, dw, |d, s, out| {
        if out > 1 {
            d as f64 * (s - 1) as f64 / (out - 1) as f64
        } else {
            0.0
        }
    })
}

/// Checks that a prediction is a non-empty map of positive finite values (errors name the
/// image index and the pixel).
fn check_prediction(pred: &PredictionMap, gt_h: usize, gt_w: usize, index: usize) -> Result<()> {
    if pred.height == 0 || pred.width == 0 || gt_h == 0 || gt_w == 0 {
        return Err(CbwError::Invalid(format!(
            "prediction {index}: an empty map ({}x{} predicted, {gt_h}x{gt_w} ground truth)",
            pred.height, pred.width
        )));
    }
    if pred.values.len() != pred.height * pred.width {
        return Err(CbwError::Invalid(format!(
            "prediction {index}: {} values for a {}x{} map",
            pred.values.len(),
            pred.height,
            pred.width
        )));
    }
    if let Some((i, v)) = pred
        .values
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v > 0.0))
    {
        return Err(CbwError::Invalid(format!(
            "prediction {index}, pixel {i} (row {}, column {}): {v} is not a positive finite {}",
            i / pred.width,
            i % pred.width,
            if pred.disparity { "disparity" } else { "depth" }
        )));
    }
    Ok(())
}

/// Converts one prediction to depth at the ground truth's size (monodepth2: the disparity
/// resized with half-pixel centres); an error (naming the image index) when a value is NaN,
/// infinite or not positive.
pub fn prediction_at_gt_size(
    pred: &PredictionMap,
    gt_h: usize,
    gt_w: usize,
    index: usize,
) -> Result<Vec<f32>> {
    check_prediction(pred, gt_h, gt_w, index)?;
    let disp: Vec<f32> = if pred.disparity {
        pred.values.to_vec()
    } else {
        pred.values.iter().map(|d| 1.0 / d).collect()
    };
    let disp = resize_bilinear_half_pixel(&disp, pred.height, pred.width, gt_h, gt_w);
    Ok(disp.iter().map(|d| 1.0 / d).collect())
}

/// Converts one prediction to depth at the ground truth's size as PackNet-SfM does (the
/// depth resized with corners aligned); errors as [`prediction_at_gt_size`].
pub fn prediction_at_gt_size_packnet(
    pred: &PredictionMap,
    gt_h: usize,
    gt_w: usize,
    index: usize,
) -> Result<Vec<f32>> {
    check_prediction(pred, gt_h, gt_w, index)?;
    let depth: Vec<f32> = if pred.disparity {
        pred.values.iter().map(|d| 1.0 / d).collect()
    } else {
        pred.values.to_vec()
    };
    Ok(resize_bilinear_align_corners(
        &depth,
        pred.height,
        pred.width,
        gt_h,
        gt_w,
    ))
}

/// Scores predictions one image at a time, with the rules of [`score_predictions`], so that a
/// large split (DDAD's 3 950 full-size maps) need not be held in memory at once.
#[derive(Debug, Clone)]
pub struct ProtocolScorer {
    opts: ProtocolOptions,
    acc: DepthMetricsAccumulator,
    next: usize,
}

impl ProtocolScorer {
    /// A scorer with nothing added.
    pub fn new(opts: ProtocolOptions) -> Self {
        Self {
            opts,
            acc: DepthMetricsAccumulator::default(),
            next: 0,
        }
    }

    /// Scores the next image. Errors name its index (0-based, in the order added): a
    /// mismatched map, an invalid prediction, no valid pixel under the protocol.
    pub fn add(&mut self, pred: &PredictionMap, gt: &GroundTruthMap) -> Result<()> {
        let (i, opts) = (self.next, self.opts);
        self.next += 1;
        if gt.values.len() != gt.height * gt.width {
            return Err(CbwError::Invalid(format!(
                "ground truth {i}: {} values for a {}x{} map",
                gt.values.len(),
                gt.height,
                gt.width
            )));
        }
        let depth = match opts.protocol {
            Protocol::Ddad => prediction_at_gt_size_packnet(pred, gt.height, gt.width, i)?,
            _ => prediction_at_gt_size(pred, gt.height, gt.width, i)?,
        };
        let mask = opts.protocol.mask(gt.values, gt.height, gt.width, opts.cap);
        let scored = self.acc.add_masked(
            gt.values,
            &depth,
            &mask,
            (MIN_DEPTH, opts.cap),
            opts.median_scaling,
            i,
        )?;
        if !scored {
            return Err(CbwError::Invalid(format!(
                "ground truth {i}: no valid pixel under the `{}` protocol (cap {} m)",
                opts.protocol.name(),
                opts.cap
            )));
        }
        Ok(())
    }

    /// The scores of the images added so far (an error when there are none).
    pub fn finish(&self) -> Result<ProtocolScores> {
        let metrics = self
            .acc
            .mean()
            .ok_or_else(|| CbwError::Invalid("no images to score".into()))?;
        let ratios = self.acc.scale_ratio_stats();
        Ok(ProtocolScores {
            metrics,
            images: self.acc.images(),
            ratio_median: ratios.map(|r| r.0),
            ratio_std: ratios.map(|r| r.1),
        })
    }
}

/// Scores predictions against ground truth (same count, in split order) with a protocol.
/// Errors name the index of a mismatched or invalid pair, and of an image whose mask is empty.
pub fn score_predictions(
    preds: &[PredictionMap],
    gts: &[GroundTruthMap],
    opts: &ProtocolOptions,
) -> Result<ProtocolScores> {
    if preds.len() != gts.len() {
        return Err(CbwError::Invalid(format!(
            "{} predictions for {} ground-truth maps (they must match, in split order)",
            preds.len(),
            gts.len()
        )));
    }
    let mut scorer = ProtocolScorer::new(*opts);
    for (p, g) in preds.iter().zip(gts) {
        scorer.add(p, g)?;
    }
    scorer.finish()
}
