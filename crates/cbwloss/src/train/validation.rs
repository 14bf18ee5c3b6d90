//! What a run measures besides its loss: validation every epoch (loss, depth metrics, the
//! prediction and occlusion pictures), the lidar learning curve of `data.val_split`, and the
//! loss picture `RUN/pictures/loss.png` drawn from the metrics log.

use burn::{
    module::AutodiffModule,
    tensor::backend::{AutodiffBackend, Backend},
};

use super::{
    metrics_log::{LogRecord, MetricsLog},
    model::{forward_loss, CbwModel},
    observer::ValidationReport,
    trainer::Trainer,
};
use crate::{
    error::{CbwError, Result},
    eval::{
        kitti_lidar::LidarSplit,
        protocol::{Protocol, ProtocolOptions},
        DepthEvalOptions, DepthMetrics, DepthMetricsAccumulator,
    },
    viz::Picture,
};

/// Validation targets shown in each epoch's `pictures/val_epoch_NNN.png`.
const VAL_PANEL_ROWS: usize = 4;

/// The first snippet's occlusion masks (white = occluded; black = consistent flows) on the
/// target grid (ref->tgt) and the first reference's grid (tgt->ref), when the loss computes
/// them.
fn occlusion_pictures<B: Backend>(
    out: &crate::losses::LossOutput<B>,
    h: usize,
    w: usize,
) -> Result<Vec<(String, Picture)>> {
    let mut pictures = Vec::new();
    for (tag, maps) in [
        ("val/occlusion_ref_to_tgt", &out.tgt_maps),
        ("val/occlusion_tgt_to_ref", &out.ref_maps),
    ] {
        if let Some(occ) = maps.first().and_then(|m| m.occlusion.clone()) {
            let v = crate::host_values(occ)?;
            pictures.push((
                tag.to_string(),
                Picture::from_scalar(h, w, &v[..h * w], 0.0, 1.0, crate::viz::gray),
            ));
        }
    }
    Ok(pictures)
}

impl<B: AutodiffBackend> Trainer<B> {
    /// The depth of `model` on the lidar split, scored with the Eigen protocol (cap 80 m,
    /// per-image median scaling), as a metrics-log record.
    pub(super) fn score_lidar(
        &self,
        lidar: &LidarSplit,
        model: &CbwModel<B>,
        step: usize,
    ) -> Result<LogRecord> {
        let protocol = Protocol::Eigen;
        let opts = ProtocolOptions {
            protocol,
            cap: protocol.default_cap(),
            median_scaling: true,
        };
        let scores = lidar.score(&model.valid().depth, &self.device, &opts)?;
        let m = &scores.metrics;
        tracing::info!(
            "step {step}: lidar ({} frames of {}, {}): AbsRel {:.4}, RMSE {:.3}, δ1 {:.3}",
            scores.images,
            lidar.split_file.display(),
            protocol.name(),
            m.abs_rel,
            m.rmse,
            m.a1
        );
        Ok(LogRecord::Lidar {
            step,
            protocol,
            scores,
        })
    }

    /// Writes `RUN/pictures/loss.png` (and `loss.svg`) from the metrics log, plus a validation
    /// point not yet logged: the training loss, the validation loss, the validation depth
    /// metrics when the run has ground truth, and the learning rate's schedule so far.
    pub(super) fn write_loss_curve(
        &self,
        pending: Option<(usize, f32, Option<DepthMetrics>)>,
    ) -> Result<()> {
        let path = self.run_dir.join(super::metrics_log::METRICS_FILE);
        if !path.exists() {
            return Ok(());
        }
        let mut data = crate::viz::LossCurveData {
            run: self
                .run_dir
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| self.run_dir.display().to_string()),
            ..Default::default()
        };
        let add_val = |data: &mut crate::viz::LossCurveData,
                       step: usize,
                       loss: f32,
                       depth: Option<DepthMetrics>| {
            data.val.push((step, loss));
            if let Some(d) = depth {
                data.val_depth.push((step, d.abs_rel, d.a1));
            }
        };
        for r in MetricsLog::read(&path)? {
            match r {
                LogRecord::Train { step, total, .. } => data.train.push((step, total)),
                LogRecord::Validation {
                    step, loss, depth, ..
                } => add_val(&mut data, step, loss, depth),
                // The lidar curve is the validation depth of a KITTI raw run (whose
                // validation snippets have no depth maps of their own).
                LogRecord::Lidar { step, scores, .. } => {
                    data.val_depth
                        .push((step, scores.metrics.abs_rel, scores.metrics.a1))
                }
                LogRecord::Test { .. } => {}
            }
        }
        if let Some((step, loss, depth)) = pending {
            add_val(&mut data, step, loss, depth);
        }
        // The schedule up to the last step logged (about 400 points).
        if let Some(last) = data.train.last().map(|p| p.0) {
            let total = self.total_steps();
            let every = (last / 400).max(1);
            data.learning_rate = (0..=last)
                .filter(|s| s % every == 0 || *s == last)
                .map(|s| (s, self.config.train.learning_rate_at(s, total)))
                .collect();
        }
        let dir = self.run_dir.join("pictures");
        std::fs::create_dir_all(&dir).map_err(|e| CbwError::io(&dir, e))?;
        crate::viz::loss_figure(&data).save(&dir.join("loss.png"))
    }

    /// Validation loss (and depth metrics when ground truth exists) over the validation split.
    pub(super) fn validate(
        &self,
        model: &CbwModel<B>,
        epoch: usize,
        step: usize,
    ) -> Result<Option<ValidationReport>> {
        let Some(val) = &self.val else {
            return Ok(None);
        };
        let inner = model.valid();
        let n = self
            .config
            .train
            .val_max_snippets
            .unwrap_or(val.len())
            .min(val.len())
            .max(1);
        // Evenly spaced snippets, so a capped validation still spans every sequence.
        let picks: Vec<usize> = (0..n).map(|i| i * val.len() / n).collect();
        let bs = self.config.train.batch_size;
        let mut loss_sum = 0.0f64;
        let mut batches = 0usize;
        let mut metrics = DepthMetricsAccumulator::default();
        let opts = DepthEvalOptions::default();
        // A panel of the first few validation targets: input | predicted depth (| ground truth).
        let mut panel_rows = Vec::new();
        let mut pictures = Vec::new();
        // The loss in force at this step (validation of a warm-up step skips the auto-mask too).
        let in_force = self.loss_at(step);
        let mut with_maps = in_force.clone();
        with_maps.collect_maps = true;
        for (k, chunk) in picks.chunks(bs).enumerate() {
            let host = val.load(chunk)?;
            let batch = host.to_device::<B::InnerBackend>(&self.device);
            // The first batch keeps the loss's maps, for the occlusion pictures.
            let loss = if k == 0 { &with_maps } else { &in_force };
            let pass = forward_loss(&inner, &batch, loss, self.config.model.inverse_pose);
            if k == 0 {
                pictures.extend(occlusion_pictures(&pass.loss, host.height, host.width)?);
            }
            let values = pass.loss.breakdown.values();
            if let Some((term, value)) = values.first_non_finite() {
                return Err(CbwError::NonFiniteLoss {
                    step,
                    term: format!("validation {term}"),
                    value,
                    weights: super::gradients::first_non_finite_param(&inner),
                });
            }
            loss_sum += values.total as f64;
            batches += 1;
            if panel_rows.len() < VAL_PANEL_ROWS {
                let pred = crate::host_values(pass.tgt_depth.clone())?;
                let (h, w) = (host.height, host.width);
                let tgt = &host.frames[host.target_slot()];
                for b in 0..host.batch.min(VAL_PANEL_ROWS - panel_rows.len()) {
                    use crate::viz::{disparity_top, ColourBar, Panel};
                    let d = &pred[b * h * w..(b + 1) * h * w];
                    let mut row = vec![
                        Panel::new(
                            format!("input: validation snippet {}", chunk[b]),
                            Picture::from_planar(h, w, &tgt[b * 3 * h * w..(b + 1) * 3 * h * w]),
                        ),
                        Panel::new("predicted depth", Picture::from_depth(h, w, d))
                            .with_bar(ColourBar::depth(disparity_top(d), "model units")),
                    ];
                    if let Some(gt) = &host.gt_depth {
                        let g = &gt[b * h * w..(b + 1) * h * w];
                        row.push(
                            Panel::new("ground truth", Picture::from_depth(h, w, g))
                                .with_bar(ColourBar::depth(disparity_top(g), "m")),
                        );
                    }
                    panel_rows.push(row);
                }
            }
            if let Some(gt) = &host.gt_depth {
                let pred = crate::host_values(pass.tgt_depth)?;
                let px = host.height * host.width;
                for b in 0..host.batch {
                    metrics.add(
                        &gt[b * px..(b + 1) * px],
                        &pred[b * px..(b + 1) * px],
                        None,
                        &opts,
                        chunk[b],
                    )?;
                }
            }
        }
        let dir = self.run_dir.join("pictures");
        std::fs::create_dir_all(&dir).map_err(|e| CbwError::io(&dir, e))?;
        // Input | predicted depth (| ground truth) per row, titled, with colour bars.
        let columns = panel_rows.first().map_or(1, Vec::len);
        let panel = crate::viz::composite(&panel_rows.concat(), columns);
        panel.save(&dir.join(format!("val_epoch_{epoch:03}.png")))?;
        pictures.insert(0, ("val/depth".to_string(), panel));
        let depth = metrics.mean();
        self.write_loss_curve(Some((
            step,
            (loss_sum / batches.max(1) as f64) as f32,
            depth,
        )))?;
        Ok(Some(ValidationReport {
            epoch,
            step,
            loss: (loss_sum / batches.max(1) as f64) as f32,
            depth,
            pictures,
        }))
    }
}
