//! A model's depth on the frames of a KITTI raw split, scored against their velodyne scans
//! (or exported ground-truth maps) with a KITTI protocol: the loop behind `cbw eval depth
//! --checkpoint RUN --data KITTI_RAW --split-file F` and the lidar learning curve that
//! `cbw train` logs when `data.val_split` names such frames.
//!
//! The frames are decoded and resized to the model's input size once, and the ground truth is
//! projected once ([`LidarSplit::load`]); each score then only runs DepthNet
//! ([`LidarSplit::score`]).

use std::path::{Path, PathBuf};

use burn::tensor::{backend::Backend, Device};

use super::protocol::{
    GroundTruthMap, PredictionMap, ProtocolOptions, ProtocolScorer, ProtocolScores,
};
use crate::{
    data::{
        image_io,
        kitti::{read_split, read_velodyne, SplitEntry, VeloProjection},
    },
    error::{CbwError, Result},
    models::DepthNet,
};

/// The image of a split line: `RAW/DATE/DRIVE/image_02|image_03/data/FRAME.png`.
pub fn split_image_path(raw: &Path, e: &SplitEntry) -> PathBuf {
    let camera = if e.side == 'r' {
        "image_03"
    } else {
        "image_02"
    };
    raw.join(&e.drive)
        .join(camera)
        .join("data")
        .join(format!("{:010}.png", e.frame))
}

/// The velodyne scan of a split line: `RAW/DATE/DRIVE/velodyne_points/data/FRAME.bin`.
pub fn split_velodyne_path(raw: &Path, e: &SplitEntry) -> PathBuf {
    raw.join(&e.drive)
        .join("velodyne_points")
        .join("data")
        .join(format!("{:010}.bin", e.frame))
}

/// Widest panel of [`LidarSplit::picture`], in pixels: half of a KITTI frame.
pub const PICTURE_WIDTH: usize = 640;

/// One ground-truth map: `(height, width, depths)`, metres, 0 = no measurement.
pub type GtMap = (usize, usize, Vec<f32>);

/// The frames of a split, ready to score: planar RGB at the model's size and their ground
/// truth at the image's full size.
#[derive(Debug, Clone)]
pub struct LidarSplit {
    /// The split file.
    pub split_file: PathBuf,
    /// Its lines, in order.
    pub entries: Vec<SplitEntry>,
    /// Model input height.
    pub height: usize,
    /// Model input width.
    pub width: usize,
    /// Per line, `3·height·width` planar RGB in [0, 1].
    images: Vec<Vec<f32>>,
    /// Per line, the ground-truth map.
    gts: Vec<GtMap>,
    /// Per line, the image file.
    paths: Vec<PathBuf>,
}

impl LidarSplit {
    /// Reads the split's frames from the KITTI raw root `raw` at `size` `(h, w)` and their
    /// ground truth: `gts` when given (exported maps, one per line, in order), else each
    /// frame's velodyne scan projected with its date's calibration (monodepth2's export).
    /// Errors name the split file and line of a frame or scan that cannot be read.
    pub fn load(
        raw: &Path,
        split_file: &Path,
        size: (usize, usize),
        gts: Option<Vec<GtMap>>,
    ) -> Result<Self> {
        let entries = read_split(split_file)?;
        if entries.is_empty() {
            return Err(CbwError::Dataset(format!(
                "{}: no frames listed",
                split_file.display()
            )));
        }
        if let Some(g) = &gts {
            if g.len() != entries.len() {
                return Err(CbwError::Dataset(format!(
                    "{} lists {} frames but {} ground-truth maps were given",
                    split_file.display(),
                    entries.len(),
                    g.len()
                )));
            }
        }
        let at_line = |e: &SplitEntry, err: CbwError| {
            CbwError::Dataset(format!("{} line {}: {err}", split_file.display(), e.line))
        };
        let (h, w) = size;
        let mut images = Vec::with_capacity(entries.len());
        let paths: Vec<PathBuf> = entries.iter().map(|e| split_image_path(raw, e)).collect();
        for (e, path) in entries.iter().zip(&paths) {
            let img = image_io::read_rgb_resized(path, h, w).map_err(|err| at_line(e, err))?;
            images.push(img.data);
        }
        let gts = match gts {
            Some(g) => g,
            None => {
                let mut projections: Vec<(String, VeloProjection)> = Vec::new();
                let mut out = Vec::with_capacity(entries.len());
                for e in &entries {
                    let proj = match projections.iter().find(|(d, _)| d == e.date()) {
                        Some((_, p)) => *p,
                        None => {
                            let p = VeloProjection::from_calib_dir(&raw.join(e.date()))
                                .map_err(|err| at_line(e, err))?;
                            projections.push((e.date().to_string(), p));
                            p
                        }
                    };
                    let points = read_velodyne(&split_velodyne_path(raw, e))
                        .map_err(|err| at_line(e, err))?;
                    out.push((proj.height, proj.width, proj.depth_map(&points)));
                }
                out
            }
        };
        Ok(Self {
            split_file: split_file.to_path_buf(),
            entries,
            height: h,
            width: w,
            images,
            gts,
            paths,
        })
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when the split has no frame (never, after [`LidarSplit::load`]).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The finest depth of `net` on every frame, `height·width` each, in split order.
    pub fn predict<B: Backend>(
        &self,
        net: &DepthNet<B>,
        device: &Device<B>,
        mut progress: impl FnMut(usize),
    ) -> Result<Vec<Vec<f32>>> {
        let (h, w) = (self.height, self.width);
        let net = crate::infer::DepthPredictor::new(net)?;
        let mut out = Vec::with_capacity(self.images.len());
        for (i, img) in self.images.iter().enumerate() {
            out.push(crate::infer::depth_at_input_size(
                &net,
                img.clone(),
                (h, w),
                device,
            )?);
            progress(i + 1);
        }
        Ok(out)
    }

    /// Scores predictions (from [`LidarSplit::predict`]) against the ground truth. Errors name
    /// the split line of a frame the protocol leaves no valid pixel in.
    pub fn score_predictions(
        &self,
        preds: &[Vec<f32>],
        opts: &ProtocolOptions,
    ) -> Result<ProtocolScores> {
        let mut scorer = ProtocolScorer::new(*opts);
        for ((p, (gh, gw, g)), e) in preds.iter().zip(&self.gts).zip(&self.entries) {
            let pred = PredictionMap {
                height: self.height,
                width: self.width,
                values: p,
                disparity: false,
            };
            let gt = GroundTruthMap {
                height: *gh,
                width: *gw,
                values: g,
            };
            scorer.add(&pred, &gt).map_err(|err| {
                CbwError::Dataset(format!(
                    "{} line {}: {err}",
                    self.split_file.display(),
                    e.line
                ))
            })?;
        }
        scorer.finish()
    }

    /// A picture of split line `index` (0-based) a person can check the depth on: the frame,
    /// its lidar points, the prediction `pred` (`height·width`, from [`LidarSplit::predict`])
    /// and the AbsRel error at each point, 2 x 2, each at most [`PICTURE_WIDTH`] pixels wide.
    ///
    /// The points are those the protocol scores (its crop and cap), the prediction is resized
    /// and median-scaled (when `opts` asks for it) as the protocol does, and the lidar and the
    /// prediction share one colour scale (disparity, brighter = closer). Where a panel pixel
    /// covers several points the nearest is drawn. The error panel's mean is the image's AbsRel
    /// over every scored point.
    pub fn picture(
        &self,
        index: usize,
        pred: &[f32],
        opts: &ProtocolOptions,
    ) -> Result<crate::viz::Picture> {
        use crate::viz::{composite, disparity_top, ColourBar, Panel, Picture};
        let (gh, gw, gt) = self.gts.get(index).ok_or_else(|| {
            CbwError::Invalid(format!(
                "{}: no line {index} (it has {})",
                self.split_file.display(),
                self.len()
            ))
        })?;
        let (gh, gw) = (*gh, *gw);
        let e = &self.entries[index];
        let at_line = |err: CbwError| {
            CbwError::Dataset(format!(
                "{} line {}: {err}",
                self.split_file.display(),
                e.line
            ))
        };
        let map = PredictionMap {
            height: self.height,
            width: self.width,
            values: pred,
            disparity: false,
        };
        let depth = super::protocol::prediction_at_gt_size(&map, gh, gw, index)?;
        let mask = opts.protocol.mask(gt, gh, gw, opts.cap);
        let scored: Vec<f32> = gt
            .iter()
            .zip(&mask)
            .map(|(g, m)| if *m { *g } else { 0.0 })
            .collect();
        let points = mask.iter().filter(|m| **m).count();
        if points == 0 {
            return Err(at_line(CbwError::Invalid(format!(
                "no lidar point under the `{}` protocol (cap {} m)",
                opts.protocol.name(),
                opts.cap
            ))));
        }
        let scale = if opts.median_scaling {
            crate::viz::median_scale(&scored, &depth).unwrap_or(1.0)
        } else {
            1.0
        };
        let (lo, hi) = (super::protocol::MIN_DEPTH as f32, opts.cap as f32);
        let scaled = |i: usize| (depth[i] * scale).clamp(lo, hi);
        let error = |i: usize| (scored[i] - scaled(i)).abs() / scored[i];
        let mean_error = (0..gt.len())
            .filter(|&i| mask[i])
            .map(|i| error(i) as f64)
            .sum::<f64>()
            / points as f64;
        // Panels at 1/k of the ground truth's size.
        let k = gw.div_ceil(PICTURE_WIDTH).max(1);
        let (dh, dw) = (gh / k, gw / k);
        let frame = image_io::read_rgb_resized(&self.paths[index], dh, dw).map_err(at_line)?;
        let mut lidar = vec![0.0f32; dh * dw];
        let mut lidar_error = vec![0.0f32; dh * dw];
        let mut shown = vec![0.0f32; dh * dw];
        for y in 0..dh {
            for x in 0..dw {
                let o = y * dw + x;
                shown[o] = scaled((y * k + k / 2) * gw + x * k + k / 2);
                let nearest = (0..k * k)
                    .map(|j| (y * k + j / k) * gw + x * k + j % k)
                    .filter(|&i| mask[i])
                    .min_by(|&a, &b| scored[a].total_cmp(&scored[b]));
                if let Some(i) = nearest {
                    lidar[o] = scored[i];
                    lidar_error[o] = error(i);
                }
            }
        }
        let top = disparity_top(&lidar);
        // The points over the frame darkened to a third, so both can be seen.
        let points_picture = {
            let dots = Picture::from_depth_scaled(dh, dw, &lidar, top);
            let mut base = Picture::from_planar(dh, dw, &frame.data);
            for (o, v) in lidar.iter().enumerate() {
                for c in 0..3 {
                    let b = &mut base.rgb[o * 3 + c];
                    *b = if *v > 0.0 {
                        dots.rgb[o * 3 + c]
                    } else {
                        *b / 3
                    };
                }
            }
            base
        };
        let name = format!("{} {:010} {}", e.drive, e.frame, e.side);
        let scaling = if opts.median_scaling {
            format!("median-scaled x{scale:.3}")
        } else {
            "as predicted, no scaling".to_string()
        };
        let panels = [
            Panel::new(
                format!("{name} (line {})", e.line),
                Picture::from_planar(dh, dw, &frame.data),
            ),
            Panel::new(
                format!(
                    "lidar: {points} points scored (`{}` crop, cap {} m)",
                    opts.protocol.name(),
                    opts.cap
                ),
                points_picture,
            )
            .with_bar(ColourBar::depth(top, "m")),
            Panel::new(
                format!("predicted depth ({scaling})"),
                Picture::from_depth_scaled(dh, dw, &shown, top),
            )
            .with_bar(ColourBar::depth(top, "m")),
            Panel::abs_rel_error(
                format!("AbsRel at the lidar points (this image: {mean_error:.3})"),
                dh,
                dw,
                &lidar_error,
            ),
        ];
        Ok(composite(&panels, 2))
    }

    /// [`LidarSplit::predict`] then [`LidarSplit::score_predictions`].
    pub fn score<B: Backend>(
        &self,
        net: &DepthNet<B>,
        device: &Device<B>,
        opts: &ProtocolOptions,
    ) -> Result<ProtocolScores> {
        let preds = self.predict(net, device, |_| {})?;
        self.score_predictions(&preds, opts)
    }
}
