//! The demo's pictures: depth on test frames next to the ground truth and the baselines, and
//! the learning curve.

use super::*;

/// Depth panels (input | predicted depth | ground truth | AbsRel error) for `n` test targets and
/// one panel of the loss's masks (target | synthesized | occlusion | adaptive weights | GT
/// moving), each panel titled, the colour-mapped ones with a colour bar. The prediction is
/// median-scaled to the ground truth and shown on the ground truth's colour scale.
pub(super) fn write_pictures<BK: burn::tensor::backend::Backend>(
    model: &crate::train::CbwModel<BK>,
    config: &Config,
    test: &[Sequence],
    run_dir: &Path,
    n: usize,
    device: &Device<BK>,
    observer: &dyn DemoObserver,
) -> Result<Vec<String>> {
    let dir = run_dir.join("pictures");
    std::fs::create_dir_all(&dir).map_err(|e| CbwError::io(&dir, e))?;
    let (h, w) = (config.data.height, config.data.width);
    let ds = SnippetDataset::new(test.to_vec(), config.data.snippet_length, h, w)?;
    let picks: Vec<usize> = (0..n.max(1)).map(|i| i * ds.len() / n.max(1)).collect();
    let mut loss = config.loss.build();
    loss.collect_maps = true;
    let mut written = Vec::new();
    let mut panels = Vec::new();
    let percent =
        |v: &[f32]| 100.0 * v.iter().filter(|x| **x > 0.5).count() as f64 / v.len().max(1) as f64;
    for (k, &i) in picks.iter().enumerate() {
        let host = ds.load(&[i])?;
        let batch = host.to_device::<BK>(device);
        let pass = forward_loss(model, &batch, &loss, config.model.inverse_pose);
        let pred = crate::host_values(pass.tgt_depth.clone())?;
        let tgt = &host.frames[host.target_slot()];
        let input = Picture::from_planar(h, w, tgt);
        let gt = host.gt_depth.clone().unwrap_or_else(|| vec![0.0; h * w]);
        // Median-scaled, as the metrics are.
        let scale = crate::viz::median_scale(&gt, &pred);
        let scaled: Vec<f32> = pred.iter().map(|d| d * scale.unwrap_or(1.0)).collect();
        let top = if scale.is_some() {
            crate::viz::disparity_top(&gt)
        } else {
            crate::viz::disparity_top(&scaled)
        };
        let unit = if scale.is_some() { "m" } else { "model units" };
        panels.push(Panel::new(
            format!("input: test snippet {i}"),
            input.clone(),
        ));
        panels.push(
            Panel::new(
                if scale.is_some() {
                    "predicted depth (median-scaled)"
                } else {
                    "predicted depth"
                },
                Picture::from_depth_scaled(h, w, &scaled, top),
            )
            .with_bar(ColourBar::depth(top, unit)),
        );
        match crate::viz::abs_rel_error_map(&gt, &pred) {
            Some(err) => {
                let valid: Vec<f32> = err
                    .iter()
                    .zip(&gt)
                    .filter(|(_, g)| **g > 0.0)
                    .map(|(e, _)| *e)
                    .collect();
                let mean = valid.iter().map(|v| *v as f64).sum::<f64>() / valid.len().max(1) as f64;
                panels.push(
                    Panel::new("ground truth", Picture::from_depth_scaled(h, w, &gt, top))
                        .with_bar(ColourBar::depth(top, "m")),
                );
                panels.push(Panel::abs_rel_error(
                    format!("AbsRel error (mean {mean:.3})"),
                    h,
                    w,
                    &err,
                ));
            }
            None => {
                let black = Picture::from_scalar(h, w, &vec![0.0; h * w], 0.0, 1.0, gray);
                panels.push(Panel::new("ground truth: none", black.clone()));
                panels.push(Panel::new("AbsRel error: no ground truth", black));
            }
        }
        if k == 0 {
            if let Some(m) = pass.loss.tgt_maps.first() {
                let maybe = |t: &Option<burn::tensor::Tensor<BK, 4>>| -> Result<Option<Vec<f32>>> {
                    t.clone().map(crate::host_values).transpose()
                };
                let mut masks = vec![Panel::new("target", input)];
                masks.push(match maybe(&m.synthesized)? {
                    Some(s) => Panel::new(
                        format!("synthesized from reference {}", m.reference + 1),
                        Picture::from_planar(h, w, &s),
                    ),
                    None => Panel::new(
                        "synthesized: not computed (no photometric term)",
                        Picture::from_planar(h, w, &vec![0.0; 3 * h * w]),
                    ),
                });
                masks.push(match maybe(&m.occlusion)? {
                    Some(occ) => Panel::new(
                        format!("occlusion: {:.1} % occluded (white)", percent(&occ)),
                        Picture::from_scalar(h, w, &occ, 0.0, 1.0, gray),
                    ),
                    None => Panel::new(
                        "occlusion: not computed (this run's loss has no λocc)",
                        Picture::from_scalar(h, w, &vec![0.5; h * w], 0.0, 1.0, gray),
                    ),
                });
                masks.push(match maybe(&m.adaptive_weights)? {
                    Some(aw) => {
                        let lo = aw.iter().copied().fold(f32::INFINITY, f32::min).min(0.9);
                        let mean =
                            aw.iter().map(|v| *v as f64).sum::<f64>() / aw.len().max(1) as f64;
                        Panel::new(
                            format!("adaptive weights (mean {mean:.3})"),
                            Picture::from_scalar(h, w, &aw, lo, 1.0, gray),
                        )
                        .with_bar(ColourBar::linear(
                            gray,
                            lo as f64,
                            1.0,
                            false,
                            "weight (darker = down-weighted)",
                        ))
                    }
                    None => Panel::new(
                        "adaptive weights: not computed (this run's loss has no λaw)",
                        Picture::from_scalar(h, w, &vec![0.5; h * w], 0.0, 1.0, gray),
                    ),
                });
                masks.push(match &host.gt_moving {
                    Some(mv) => {
                        let mv: Vec<f32> = mv.iter().map(|v| *v as u8 as f32).collect();
                        Panel::new(
                            format!(
                                "moving objects (ground truth): {:.1} % (white)",
                                percent(&mv)
                            ),
                            Picture::from_scalar(h, w, &mv, 0.0, 1.0, gray),
                        )
                    }
                    None => Panel::new(
                        "moving objects: no ground truth",
                        Picture::from_scalar(h, w, &vec![0.0; h * w], 0.0, 1.0, gray),
                    ),
                });
                let path = dir.join("masks.png");
                composite(&masks, masks.len()).save(&path)?;
                written.push("pictures/masks.png".to_string());
            }
        }
        observer.progress(k + 1);
    }
    let path = dir.join("depth.png");
    composite(&panels, 4).save(&path)?;
    written.push("pictures/depth.png".to_string());
    observer.progress(n + 1);
    Ok(written)
}

/// `pictures/learning_curve.png` (and `.svg`): top, AbsRel against the step (test: blue line;
/// validation: orange squares; the per-pixel-mean prior: grey dashes); bottom, the 5-frame ATE
/// (red line; mean odometry: grey dashes); axes, legends, the run's name as the title.
pub(super) fn learning_curve_picture(
    run: &str,
    curve: &[CurvePoint],
    prior_abs_rel: Option<f64>,
    mean_odometry_ate: f64,
) -> crate::viz::Figure {
    let series = |f: &dyn Fn(&CurvePoint) -> Option<f64>| -> Vec<(usize, f64)> {
        curve
            .iter()
            .filter_map(|p| f(p).map(|v| (p.step, v)))
            .collect()
    };
    crate::viz::learning_curve_figure(&crate::viz::LearningCurveData {
        run: run.to_string(),
        test_abs_rel: series(&|p| p.test.map(|m| m.abs_rel)),
        val_abs_rel: series(&|p| p.val.map(|m| m.abs_rel)),
        prior_abs_rel,
        ate: series(&|p| p.ate),
        mean_odometry_ate: mean_odometry_ate.is_finite().then_some(mean_odometry_ate),
    })
}
