//! Scores a trained model on a split of sequences with ground truth (the built-in world, or any
//! sequence folders with `depth/`, `moving/` and `poses.txt`): depth metrics on all pixels and
//! on moving-object pixels only, against a non-learned prior (the per-pixel mean of training
//! depths), and the 5-frame snippet ATE against "mean odometry".

use burn::tensor::{backend::Backend, Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::{
    depth_metrics::{median, DepthEvalOptions, DepthMetrics, DepthMetricsAccumulator},
    pose::{chain_steps, mean_std, positions_relative_to_first, snippet_ate},
};
use crate::{
    data::{image_io, sequence::Sequence},
    error::{CbwError, Result},
    geometry::{pose_vec_to_mat, Se3},
    models::{CameraNet, DepthNet},
};

/// Frames per ATE snippet (SfMLearner's protocol).
pub const ATE_SNIPPET: usize = 5;

/// Depth scores of one method.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthScores {
    /// All valid pixels.
    pub all: Option<DepthMetrics>,
    /// Moving-object pixels only, median-scaled on those pixels alone (the subset's own scale).
    pub moving: Option<DepthMetrics>,
    /// Moving-object pixels only, with each image's whole-image median scaling: shows a scale
    /// error of the moving objects relative to their scene (e.g. a vehicle that moves with the
    /// camera predicted far away), which the subset's own scaling hides.
    #[serde(default)]
    pub moving_image_scaled: Option<DepthMetrics>,
    /// Median and std of the per-image median-scaling ratios.
    pub scale_ratio: Option<(f64, f64)>,
    /// Images scored.
    pub images: usize,
}

fn scores(
    all: &DepthMetricsAccumulator,
    moving: &DepthMetricsAccumulator,
    moving_image_scaled: &DepthMetricsAccumulator,
) -> DepthScores {
    DepthScores {
        all: all.mean(),
        moving: moving.mean(),
        moving_image_scaled: moving_image_scaled.mean(),
        scale_ratio: all.scale_ratio_stats(),
        images: all.images(),
    }
}

/// `pred` multiplied by its image's median-scaling ratio over all valid pixels (unchanged when
/// `opts` does not median-scale or no pixel is valid).
pub fn image_scaled(gt: &[f32], pred: &[f32], opts: &DepthEvalOptions) -> Vec<f32> {
    let (mut g, mut p): (Vec<f64>, Vec<f64>) = gt
        .iter()
        .zip(pred)
        .filter(|(&g, _)| opts.scores(g))
        .map(|(&g, &p)| (g as f64, p as f64))
        .unzip();
    if !opts.median_scaling || g.is_empty() {
        return pred.to_vec();
    }
    let ratio = median(&mut g) / median(&mut p);
    pred.iter().map(|&v| (v as f64 * ratio) as f32).collect()
}

/// The per-pixel mean of the ground-truth depths of `sequences` (valid pixels only; pixels
/// never valid get the global mean). All depth maps must be `(h, w)`.
pub fn mean_depth_prior(sequences: &[Sequence], h: usize, w: usize) -> Result<Vec<f32>> {
    let mut sum = vec![0.0f64; h * w];
    let mut count = vec![0u32; h * w];
    for s in sequences {
        for p in s.depth.iter().flatten() {
            let (dh, dw, d) = image_io::read_depth16(p)?;
            if (dh, dw) != (h, w) {
                return Err(CbwError::Dataset(format!(
                    "{}: is {dh}x{dw}, expected {h}x{w}",
                    p.display()
                )));
            }
            for (i, v) in d.iter().enumerate() {
                if *v > 0.0 {
                    sum[i] += *v as f64;
                    count[i] += 1;
                }
            }
        }
    }
    let total: f64 = sum.iter().sum();
    let n: u64 = count.iter().map(|c| *c as u64).sum();
    if n == 0 {
        return Err(CbwError::Dataset(
            "no ground-truth depth in the training sequences".into(),
        ));
    }
    let global = (total / n as f64) as f32;
    Ok(sum
        .iter()
        .zip(&count)
        .map(|(s, c)| {
            if *c > 0 {
                (*s / *c as f64) as f32
            } else {
                global
            }
        })
        .collect())
}

/// Depth metrics of DepthNet (and of an optional prior) on every frame with ground truth.
/// `progress(done, total)` is called per frame.
pub fn evaluate_depth<B: Backend>(
    net: &DepthNet<B>,
    sequences: &[Sequence],
    prior: Option<&[f32]>,
    opts: &DepthEvalOptions,
    device: &Device<B>,
    progress: &dyn Fn(usize, usize),
) -> Result<(DepthScores, Option<DepthScores>)> {
    let frames: Vec<(usize, usize)> = sequences
        .iter()
        .enumerate()
        .filter(|(_, s)| s.depth.is_some())
        .flat_map(|(si, s)| (0..s.frames.len()).map(move |f| (si, f)))
        .collect();
    if frames.is_empty() {
        return Err(CbwError::Dataset(
            "no frame with ground-truth depth to evaluate".into(),
        ));
    }
    let mut all = DepthMetricsAccumulator::default();
    let (mut mov, mut p_all, mut p_mov) = (all.clone(), all.clone(), all.clone());
    let (mut mov_img, mut p_mov_img) = (all.clone(), all.clone());
    // The subset scored at the whole image's scale: scaled here, not again in `add`.
    let unscaled = DepthEvalOptions {
        median_scaling: false,
        ..*opts
    };
    let mut done = 0;
    let predictor = crate::infer::DepthPredictor::new(net)?;
    for chunk in frames.chunks(4) {
        let mut imgs = Vec::new();
        let mut dims = None;
        for &(si, f) in chunk {
            let img = image_io::read_rgb(&sequences[si].frames[f])?;
            if dims.is_some_and(|d| d != (img.height, img.width)) {
                return Err(CbwError::Dataset(format!(
                    "{}: frame size differs",
                    sequences[si].frames[f].display()
                )));
            }
            dims = Some((img.height, img.width));
            imgs.extend(img.data);
        }
        let (h, w) = dims.unwrap_or((0, 0));
        let pred = predictor.depth(imgs, chunk.len(), (h, w), device)?;
        for (b, &(si, f)) in chunk.iter().enumerate() {
            let s = &sequences[si];
            let gt_path = &s.depth.as_ref().map(|d| d[f].clone()).unwrap_or_default();
            let (gh, gw, gt) = image_io::read_depth16(gt_path)?;
            if (gh, gw) != (h, w) {
                return Err(CbwError::Dataset(format!(
                    "{}: is {gh}x{gw}, frames are {h}x{w}",
                    gt_path.display()
                )));
            }
            let moving = match &s.moving {
                Some(m) => Some(image_io::read_mask(&m[f])?.2),
                None => None,
            };
            let p = &pred[b * h * w..(b + 1) * h * w];
            let id = done + b;
            all.add(&gt, p, None, opts, id)?;
            if let Some(m) = &moving {
                mov.add(&gt, p, Some(m), opts, id)?;
                mov_img.add(&gt, &image_scaled(&gt, p, opts), Some(m), &unscaled, id)?;
            }
            if let Some(prior) = prior {
                p_all.add(&gt, prior, None, opts, id)?;
                if let Some(m) = &moving {
                    p_mov.add(&gt, prior, Some(m), opts, id)?;
                    let scaled = image_scaled(&gt, prior, opts);
                    p_mov_img.add(&gt, &scaled, Some(m), &unscaled, id)?;
                }
            }
        }
        done += chunk.len();
        progress(done, frames.len());
    }
    Ok((
        scores(&all, &mov, &mov_img),
        prior.map(|_| scores(&p_all, &p_mov, &p_mov_img)),
    ))
}

/// Snippet ATE results.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteScores {
    /// Mean ATE over snippets (metres, after scale alignment).
    pub mean: f64,
    /// Standard deviation.
    pub std: f64,
    /// Number of 5-frame snippets.
    pub snippets: usize,
}

/// Mean, standard deviation and count of snippet ATEs.
pub fn ate_scores(values: &[f64]) -> AteScores {
    let (mean, std) = mean_std(values);
    AteScores {
        mean,
        std,
        snippets: values.len(),
    }
}

fn gt_steps(s: &Sequence) -> Option<Vec<Se3>> {
    Some(super::pose::steps_of(s.poses.as_ref()?))
}

/// The 5-frame snippet ATE of every window of a sequence: ground-truth camera-to-world poses
/// (N) against predicted relative motions `T_{i -> i+1}` (N - 1).
pub fn window_ates(gt_poses: &[Se3], steps: &[Se3]) -> Vec<f64> {
    let n = gt_poses.len();
    (0..(n + 1).saturating_sub(ATE_SNIPPET))
        .filter_map(|s| {
            let gt = positions_relative_to_first(&gt_poses[s..s + ATE_SNIPPET]);
            let pred: Vec<[f64; 3]> = chain_steps(&steps[s..s + ATE_SNIPPET - 1])
                .iter()
                .map(|p| p.t)
                .collect();
            snippet_ate(&gt, &pred)
        })
        .collect()
}

/// The 5-frame ATE of "mean odometry": every step predicted as the mean ground-truth motion of
/// the training sequences (mean of the pose vectors).
pub fn mean_odometry_ate(train: &[Sequence], test: &[Sequence]) -> Result<AteScores> {
    let steps: Vec<Se3> = train.iter().filter_map(gt_steps).flatten().collect();
    let step = mean_step(&steps).ok_or_else(|| {
        CbwError::Dataset("no ground-truth poses in the training sequences".into())
    })?;
    let mut ates = Vec::new();
    for s in test {
        if let Some(p) = &s.poses {
            ates.extend(window_ates(p, &vec![step; p.len().saturating_sub(1)]));
        }
    }
    Ok(ate_scores(&ates))
}

/// The mean of relative motions, as the mean of their pose vectors (translation, axis-angle
/// rotation); `None` for none.
pub fn mean_step(steps: &[Se3]) -> Option<Se3> {
    if steps.is_empty() {
        return None;
    }
    let vectors: Vec<[f64; 6]> = steps.iter().map(|s| s.to_vec()).collect();
    let n = vectors.len() as f64;
    Some(Se3::from_vec(
        [0, 1, 2, 3, 4, 5].map(|k| vectors.iter().map(|v| v[k]).sum::<f64>() / n),
    ))
}

/// The 5-frame ATE of one trajectory's own "mean odometry": every step predicted as the mean of
/// its ground-truth steps (camera-to-world poses, N). The reference a pose network has to beat
/// on that sequence: a constant speed and turn rate fitted to the answer. `None` with fewer
/// than two poses.
pub fn own_mean_odometry_ate(gt_poses: &[Se3]) -> Option<AteScores> {
    let step = mean_step(&super::pose::steps_of(gt_poses))?;
    Some(ate_scores(&window_ates(
        gt_poses,
        &vec![step; gt_poses.len() - 1],
    )))
}

/// The relative motions `T_{i -> i+1}` of a sequence predicted by CameraNet with snippets of
/// `snippet_len` frames: `T_{c -> i+1} · T_{c -> i}^-1` from the snippet centred at
/// `c = clamp(i, half, n-1-half)` (so `c = i` wherever that snippet exists).
pub fn predict_steps<B: Backend>(
    camera: &CameraNet<B>,
    seq: &Sequence,
    snippet_len: usize,
    device: &Device<B>,
) -> Result<Vec<Se3>> {
    let size = match seq.frames.first() {
        Some(f) => image_io::image_size(f)?,
        None => return Ok(Vec::new()),
    };
    predict_frame_steps(camera, &seq.frames, snippet_len, size, device)
}

/// [`predict_steps`] for any list of frame files, each resized (bilinear) to `size` `(h, w)`
/// (the network's input size) when it differs.
pub fn predict_frame_steps<B: Backend>(
    camera: &CameraNet<B>,
    frames: &[std::path::PathBuf],
    snippet_len: usize,
    size: (usize, usize),
    device: &Device<B>,
) -> Result<Vec<Se3>> {
    let n = frames.len();
    let half = snippet_len / 2;
    if n < snippet_len {
        return Ok(Vec::new());
    }
    let (h, w) = size;
    let images: Vec<Vec<f32>> = frames
        .iter()
        .map(|f| image_io::read_rgb_resized(f, h, w).map(|i| i.data))
        .collect::<Result<_>>()?;
    let centres: Vec<usize> = (half..n - half).collect();
    // poses[c][j]: T_{c -> ref j}, refs in temporal order without the target.
    let mut poses: Vec<Vec<Se3>> = Vec::with_capacity(centres.len());
    for chunk in centres.chunks(8) {
        let mut data = Vec::new();
        for &c in chunk {
            data.extend_from_slice(&images[c]);
            for r in (c - half..=c + half).filter(|r| *r != c) {
                data.extend_from_slice(&images[r]);
            }
        }
        let x = Tensor::<B, 4>::from_data(
            TensorData::new(data, [chunk.len(), 3 * snippet_len, h, w]),
            device,
        );
        let v = crate::host_values(pose_vec_to_mat(
            camera
                .forward(x)
                .reshape([chunk.len() * (snippet_len - 1), 6]),
        ))?;
        for b in 0..chunk.len() {
            poses.push(
                (0..snippet_len - 1)
                    .map(|j| {
                        let o = (b * (snippet_len - 1) + j) * 12;
                        let arr: [f64; 12] = std::array::from_fn(|k| v[o + k] as f64);
                        Se3::from_row_major_3x4(&arr)
                    })
                    .collect(),
            );
        }
    }
    // T_{c -> f} for a frame f of the snippet centred at c.
    let from_centre = |c: usize, f: usize| -> Se3 {
        match f.cmp(&c) {
            std::cmp::Ordering::Equal => Se3::identity(),
            std::cmp::Ordering::Less => poses[c - half][f + half - c],
            std::cmp::Ordering::Greater => poses[c - half][f + half - c - 1],
        }
    };
    Ok((0..n - 1)
        .map(|i| {
            // The snippet closest to being centred at i that holds both i and i+1.
            let c = i.clamp(half, n - 1 - half);
            from_centre(c, i + 1).compose(&from_centre(c, i).inverse())
        })
        .collect())
}

/// CameraNet's 5-frame snippet ATE over every sequence with poses.
pub fn evaluate_pose<B: Backend>(
    camera: &CameraNet<B>,
    sequences: &[Sequence],
    snippet_len: usize,
    device: &Device<B>,
) -> Result<AteScores> {
    let mut ates = Vec::new();
    for s in sequences {
        let Some(gt) = &s.poses else { continue };
        let steps = predict_steps(camera, s, snippet_len, device)?;
        if steps.len() + 1 == gt.len() {
            ates.extend(window_ates(gt, &steps));
        }
    }
    if ates.is_empty() {
        return Err(CbwError::Dataset(
            "no sequence with poses long enough for 5-frame snippets".into(),
        ));
    }
    Ok(ate_scores(&ates))
}
