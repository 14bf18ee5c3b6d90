//! The paper's figures for one snippet: what the loss sees. For the target frame of a snippet:
//! the forward (target -> reference) and backward (reference -> target) camera flows on a
//! colour wheel, both occlusion masks, the depth computed by projection (`ẑ`), the depth
//! structure difference and the adaptive weights, the first principal component of the
//! encoder's stem features, the predicted depth, and the AbsRel error map when ground truth
//! exists. Each is written as its own PNG, and all of them as one labelled composite.

use std::path::{Path, PathBuf};

use burn::tensor::{backend::Backend, Device};

use crate::{
    config::Config,
    data::{batch::SnippetDataset, sequence::Sequence},
    error::{CbwError, Result},
    losses::CbwLoss,
    train::{forward_loss, CbwModel},
    viz::{composite, gray, hot, magma, ColourBar, Panel, Picture},
};

/// Colour-wheel picture of a flow field `[2, h, w]` (planar u then v): hue = direction,
/// saturation = magnitude relative to the largest (the Middlebury convention's idea).
pub fn flow_picture(h: usize, w: usize, flow: &[f32]) -> Picture {
    let n = h * w;
    let max = (0..n)
        .map(|i| (flow[i].powi(2) + flow[n + i].powi(2)).sqrt())
        .filter(|m| m.is_finite())
        .fold(1e-6f32, f32::max);
    let mut rgb = Vec::with_capacity(n * 3);
    for i in 0..n {
        let (u, v) = (flow[i], flow[n + i]);
        let mag = ((u * u + v * v).sqrt() / max).clamp(0.0, 1.0);
        let hue = (v.atan2(u) / std::f32::consts::TAU).rem_euclid(1.0) * 6.0;
        let x = 1.0 - (hue % 2.0 - 1.0).abs();
        let (r, g, b) = match hue as usize {
            0 => (1.0, x, 0.0),
            1 => (x, 1.0, 0.0),
            2 => (0.0, 1.0, x),
            3 => (0.0, x, 1.0),
            4 => (x, 0.0, 1.0),
            _ => (1.0, 0.0, x),
        };
        // White at zero flow, full colour at the largest.
        for c in [r, g, b] {
            rgb.push(((1.0 - mag + mag * c) * 255.0).round() as u8);
        }
    }
    Picture {
        height: h,
        width: w,
        rgb,
    }
}

/// The projection of feature vectors `[c, h, w]` (planar) on their first principal component,
/// normalised to [0, 1] (power iteration on the channel covariance).
pub fn first_principal_component(c: usize, h: usize, w: usize, features: &[f32]) -> Vec<f32> {
    let n = h * w;
    let mean: Vec<f64> = (0..c)
        .map(|k| {
            features[k * n..(k + 1) * n]
                .iter()
                .map(|v| *v as f64)
                .sum::<f64>()
                / n as f64
        })
        .collect();
    let mut cov = vec![0.0f64; c * c];
    for i in 0..n {
        for a in 0..c {
            let da = features[a * n + i] as f64 - mean[a];
            for b in a..c {
                cov[a * c + b] += da * (features[b * n + i] as f64 - mean[b]);
            }
        }
    }
    for a in 0..c {
        for b in 0..a {
            cov[a * c + b] = cov[b * c + a];
        }
    }
    let mut v = vec![1.0f64 / (c as f64).sqrt(); c];
    for _ in 0..100 {
        let mut next: Vec<f64> = (0..c)
            .map(|a| (0..c).map(|b| cov[a * c + b] * v[b]).sum())
            .collect();
        let norm = next.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm < 1e-30 {
            break;
        }
        next.iter_mut().for_each(|x| *x /= norm);
        v = next;
    }
    let proj: Vec<f64> = (0..n)
        .map(|i| {
            (0..c)
                .map(|k| (features[k * n + i] as f64 - mean[k]) * v[k])
                .sum()
        })
        .collect();
    let (lo, hi) = proj
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
            (l.min(*x), h.max(*x))
        });
    let span = (hi - lo).max(1e-12);
    proj.iter().map(|x| ((x - lo) / span) as f32).collect()
}

/// The backward flow synthesized on the target grid: `f̂(p) = f_bwd(p + f_fwd(p))`, bilinear,
/// zero where `p + f_fwd(p)` leaves the image (the flow the occlusion check compares with the
/// forward flow). Flows are `[2, h, w]` planar.
pub fn synthesized_backward_flow(h: usize, w: usize, fwd: &[f32], bwd: &[f32]) -> Vec<f32> {
    let n = h * w;
    let mut out = vec![0.0f32; 2 * n];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let (qx, qy) = (x as f32 + fwd[i], y as f32 + fwd[n + i]);
            if !(qx >= 0.0 && qy >= 0.0 && qx <= (w - 1) as f32 && qy <= (h - 1) as f32) {
                continue;
            }
            let (x0, y0) = (qx.floor() as usize, qy.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (qx - x0 as f32, qy - y0 as f32);
            for c in 0..2 {
                let at = |yy: usize, xx: usize| bwd[c * n + yy * w + xx];
                let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bottom = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                out[c * n + i] = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
    out
}

/// Nearest-neighbour upsampling of a map `h x w` by an integer factor.
fn upsample(map: &[f32], h: usize, w: usize, f: usize) -> Vec<f32> {
    (0..h * f * w * f)
        .map(|i| {
            let (y, x) = (i / (w * f), i % (w * f));
            map[(y / f) * w + x / f]
        })
        .collect()
}

/// Writes the pictures of the snippet whose target is frame `frame` of `seq` into `out`;
/// returns the files written (the composite last).
pub fn explain<B: Backend>(
    model: &CbwModel<B>,
    config: &Config,
    seq: &Sequence,
    frame: usize,
    out: &Path,
    device: &Device<B>,
) -> Result<Vec<PathBuf>> {
    let l = config.data.snippet_length;
    let half = l / 2;
    let n = seq.frames.len();
    if frame < half || frame + half >= n {
        return Err(CbwError::Invalid(format!(
            "{}: frame {frame} has no {l}-frame snippet around it (frames {half}..={} of {n} do)",
            seq.dir.display(),
            n.saturating_sub(half + 1)
        )));
    }
    let (h, w) = (config.data.height, config.data.width);
    let ds = SnippetDataset::new(vec![seq.clone()], l, h, w)?;
    let host = ds.load(&[frame - half])?;
    let batch = host.to_device::<B>(device);
    // Every map of the figures, whatever preset the run trained with: the full CbwLoss's
    // weights (the networks are the trained ones).
    let weights = crate::losses::Preset::Full.weights();
    let mut loss = CbwLoss::new(weights);
    loss.collect_maps = true;
    let pass = forward_loss(model, &batch, &loss, config.model.inverse_pose);
    let to = |t: burn::tensor::Tensor<B, 4>| crate::host_values(t);
    let fwd = pass
        .loss
        .tgt_maps
        .first()
        .ok_or_else(|| CbwError::Invalid("the loss returned no target maps".into()))?;
    let bwd = pass.loss.ref_maps.first();
    let tgt = &host.frames[host.target_slot()];
    let depth = to(pass.tgt_depth.clone())?;
    let feats = model.depth.forward(batch.tgt.clone()).features;
    let [_, c, fh, fw] = feats.dims();
    let pca = first_principal_component(c, fh, fw, &to(feats)?);
    let pca = upsample(&pca, fh, fw, h / fh.max(1));
    let opt = |t: &Option<burn::tensor::Tensor<B, 4>>, fill: f32| -> Result<Vec<f32>> {
        match t {
            Some(t) => to(t.clone()),
            None => Ok(vec![fill; h * w]),
        }
    };
    let percent =
        |v: &[f32]| 100.0 * v.iter().filter(|x| **x > 0.5).count() as f64 / v.len().max(1) as f64;
    let occlusion = |t: &Option<burn::tensor::Tensor<B, 4>>, grid: &str| -> Result<Panel> {
        Ok(match t {
            Some(t) => {
                let occ = to(t.clone())?;
                Panel::new(
                    format!(
                        "occlusion, {grid} grid: {:.1} % occluded (white)",
                        percent(&occ)
                    ),
                    Picture::from_scalar(h, w, &occ, 0.0, 1.0, gray),
                )
            }
            None => Panel::new(
                format!("occlusion, {grid} grid: not computed"),
                Picture::from_scalar(h, w, &vec![0.0; h * w], 0.0, 1.0, gray),
            ),
        })
    };
    // The prediction's units: unknown (monocular) unless the snippet has ground truth.
    let depth_top = crate::viz::disparity_top(&depth);
    let mut panels: Vec<(&str, Panel)> = vec![
        (
            "target",
            Panel::new("target", Picture::from_planar(h, w, tgt)),
        ),
        (
            "depth",
            Panel::new("predicted depth", Picture::from_depth(h, w, &depth))
                .with_bar(ColourBar::depth(depth_top, "model units")),
        ),
        (
            "flow_forward",
            Panel::new(
                "camera flow tgt→ref (hue = direction)",
                flow_picture(h, w, &to(fwd.flow.clone())?),
            ),
        ),
    ];
    if let Some(b) = bwd {
        let bflow = to(b.flow.clone())?;
        let synth = synthesized_backward_flow(h, w, &to(fwd.flow.clone())?, &bflow);
        panels.push((
            "flow_backward",
            Panel::new("camera flow ref→tgt", flow_picture(h, w, &bflow)),
        ));
        panels.push((
            "flow_backward_synthesized",
            Panel::new(
                "ref→tgt flow synthesized from tgt→ref",
                flow_picture(h, w, &synth),
            ),
        ));
        panels.push(("occlusion_backward", occlusion(&b.occlusion, "reference")?));
    }
    panels.push(("occlusion_forward", occlusion(&fwd.occlusion, "target")?));
    let projected = to(fwd.computed_depth.clone())?;
    let projected_top = crate::viz::disparity_top(&projected);
    panels.push((
        "depth_by_projection",
        Panel::new(
            "projected depth (target points, reference camera)",
            Picture::from_depth(h, w, &projected),
        )
        .with_bar(ColourBar::depth(projected_top, "model units")),
    ));
    let diff = opt(&fwd.depth_diff, 0.0)?;
    panels.push((
        "depth_structure_difference",
        Panel::new(
            "depth structure difference",
            Picture::from_scalar(h, w, &diff, 0.0, 0.5, hot),
        )
        .with_bar(ColourBar::linear(
            hot,
            0.0,
            0.5,
            true,
            "|z1 − z2| / (z1 + z2), unitless",
        )),
    ));
    let aw = opt(&fwd.adaptive_weights, 1.0)?;
    let lo = aw.iter().copied().fold(f32::INFINITY, f32::min).min(0.9);
    panels.push((
        "adaptive_weights",
        Panel::new(
            if fwd.adaptive_weights.is_some() {
                "adaptive weights"
            } else {
                "adaptive weights: not computed"
            },
            Picture::from_scalar(h, w, &aw, lo, 1.0, gray),
        )
        .with_bar(ColourBar::linear(
            gray,
            lo as f64,
            1.0,
            false,
            "weight (darker = down-weighted)",
        )),
    ));
    panels.push((
        "features_pca",
        Panel::new(
            "DepthNet features: 1st principal component",
            Picture::from_scalar(h, w, &pca, 0.0, 1.0, magma),
        )
        .with_bar(ColourBar::linear(
            magma,
            0.0,
            1.0,
            false,
            "projection, normalised",
        )),
    ));
    if let Some(gt) = &host.gt_depth {
        if let Some(err) = crate::viz::abs_rel_error_map(gt, &depth) {
            let valid: Vec<f64> = err
                .iter()
                .zip(gt)
                .filter(|(_, g)| **g > 0.0)
                .map(|(e, _)| *e as f64)
                .collect();
            let mean = valid.iter().sum::<f64>() / valid.len().max(1) as f64;
            panels.push((
                "ground_truth",
                Panel::new("ground truth", Picture::from_depth(h, w, gt))
                    .with_bar(ColourBar::depth(crate::viz::disparity_top(gt), "m")),
            ));
            panels.push((
                "abs_rel_error",
                Panel::abs_rel_error(
                    format!("AbsRel error, median-scaled (mean {mean:.3})"),
                    h,
                    w,
                    &err,
                ),
            ));
        }
    }
    std::fs::create_dir_all(out).map_err(|e| CbwError::io(out, e))?;
    let mut written = Vec::new();
    // The panels as data: unlabelled.
    for (name, p) in &panels {
        let path = out.join(format!("{name}.png"));
        p.picture.save(&path)?;
        written.push(path);
    }
    // Composite: rows of three panels, each titled, colour bars under the colour-mapped ones.
    let labelled: Vec<Panel> = panels.iter().map(|(_, p)| p.clone()).collect();
    let path = out.join("composite.png");
    composite(&labelled, 3).save(&path)?;
    let legend: String = panels
        .chunks(3)
        .enumerate()
        .map(|(i, row)| {
            format!(
                "row {}: {}\n",
                i + 1,
                row.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(" | ")
            )
        })
        .collect();
    crate::io::write_atomic(&out.join("composite.txt"), legend.as_bytes())?;
    written.push(path);
    Ok(written)
}
