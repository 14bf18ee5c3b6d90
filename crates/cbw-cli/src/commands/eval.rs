//! `cbw eval`: depth protocols, pose metrics and the KITTI and DDAD ground-truth exports.
//!
//! Longer than 600 lines as one idea: the three `cbw eval` commands' flags, checks and reports;
//! the evaluation loops are in `cbwloss::eval`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use cbwloss::{
    data::{
        datasets::DatasetKind,
        ddad::{self, DdadSplit},
        image_io,
        sequence::Sequence,
    },
    eval::{
        export_gt,
        kitti_lidar::LidarSplit,
        pose::{positions_relative_to_first, steps_of},
        protocol::{
            score_predictions, GroundTruthMap, PredictionMap, Protocol, ProtocolOptions,
            ProtocolScores,
        },
        split::{
            ate_scores, evaluate_depth, own_mean_odometry_ate, predict_frame_steps, window_ates,
            AteScores,
        },
        trajectory::{score_trajectory, Trajectory, TrajectoryFormat, TrajectoryScores},
        DepthEvalOptions, DepthMetrics,
    },
    geometry::Se3,
    io::{write_atomic, NpyArray},
    train::checkpoint::load_run,
    viz::trajectory_plot,
};
use serde::Serialize;

use crate::progress;

/// Score depth and pose predictions exactly as the field's reference scripts do.
#[derive(clap::Args)]
pub struct EvalArgs {
    #[command(subcommand)]
    command: EvalCommand,
}

#[derive(clap::Subcommand)]
enum EvalCommand {
    /// Depth metrics (AbsRel, SqRel, RMSE, RMSElog, δ1-3) under a named protocol, for our
    /// checkpoint or for anyone's predictions in a .npy file.
    Depth(DepthArgs),
    /// Pose metrics: 5-frame snippet ATE, KITTI t_err / r_err, Sim(3)-aligned ATE and RPE, and
    /// a top-view plot, for trajectory files or a checkpoint over a sequence.
    Pose(PoseArgs),
    /// Export ground-truth depth: velodyne for a KITTI raw split (monodepth2's export), or
    /// lidar projected into a DDAD camera (DGP's projection).
    ExportGt(ExportGtArgs),
}

/// Depth evaluation.
///
/// Either `--pred FILE.npy --gt GT` (N predictions, N x H x W or N x 1 x H x W, depth or, with
/// `--disparity`, disparity, in split order) or `--checkpoint RUN --data DIR` (our model on the
/// sequences of DIR/SPLIT that have depth/ ground truth, in the layout `cbw synth` writes; with
/// `--dataset ddad`, on the DDAD split's frames of one camera against the lidar projected at
/// full resolution, `ddad` protocol).
/// GT is a folder of per-frame `.npy` (metres) or 16-bit `.png` (metres x 256) files sorted by
/// name, as `cbw eval export-gt` writes, or one N x H x W `.npy`.
#[derive(clap::Args)]
pub struct DepthArgs {
    /// Predictions to score (.npy, float32 or float64).
    #[arg(long, conflicts_with_all = ["checkpoint", "data"], requires = "gt")]
    pred: Option<PathBuf>,
    /// The predictions are disparities (inverted after resizing), not depths.
    #[arg(long, requires = "pred")]
    disparity: bool,
    /// Ground truth for --pred.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// A run directory (its newest checkpoint and resolved config are used).
    #[arg(long, requires = "data")]
    checkpoint: Option<PathBuf>,
    /// Dataset root for --checkpoint.
    #[arg(long)]
    data: Option<PathBuf>,
    /// The layout of --data for --checkpoint: synthetic (the sequence-folder layout, the
    /// default) or ddad (KITTI raw is read through --split-file).
    #[arg(long, requires = "checkpoint")]
    dataset: Option<DatasetKind>,
    /// DDAD: the camera (default: the run's data.camera, CAMERA_01 unless trained otherwise).
    #[arg(long, requires = "checkpoint")]
    camera: Option<String>,
    /// Split of --data to score: a folder of the sequence layout (default test), or DDAD's
    /// train, val (the default: the split the paper evaluates on) or test.
    #[arg(long)]
    split: Option<String>,
    /// With --checkpoint and a KITTI protocol: the split file (`DATE/DRIVE FRAME [l|r]` per
    /// line); --data is then the KITTI raw root. Ground truth comes from --gt (in split order)
    /// or, for `eigen`, is projected from the velodyne scans on the fly.
    #[arg(long, requires = "checkpoint")]
    split_file: Option<PathBuf>,
    /// Protocol: eigen, eigen-improved, ddad or synthetic (default: synthetic with
    /// --checkpoint, required with --pred).
    #[arg(long)]
    protocol: Option<Protocol>,
    /// Depth cap in metres (default: 80, or 200 for ddad).
    #[arg(long)]
    cap: Option<f64>,
    /// Score metric-scale predictions as they are (no per-image median scaling).
    #[arg(long)]
    no_median_scaling: bool,
    /// Also write the scores as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// With --checkpoint and --split-file: one PNG per split line into this folder (created;
    /// `NNNN_DRIVE_FRAME.png`): the frame, its lidar points, the predicted depth on their
    /// colour scale and the AbsRel error at each point.
    #[arg(long, requires = "split_file")]
    pictures: Option<PathBuf>,
}

/// Pose evaluation.
#[derive(clap::Args)]
pub struct PoseArgs {
    /// Ground-truth trajectory (KITTI 12-number lines or TUM lines).
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Predicted trajectory, same number of frames.
    #[arg(long, conflicts_with_all = ["checkpoint", "data", "frames"], requires = "gt")]
    pred: Option<PathBuf>,
    /// Format of both files (default: guessed per file from its first line).
    #[arg(long)]
    format: Option<TrajectoryFormat>,
    /// A run directory whose CameraNet predicts the sequence in --data.
    #[arg(long, requires = "data")]
    checkpoint: Option<PathBuf>,
    /// One sequence folder with poses.txt (the layout `cbw synth` writes).
    #[arg(long, conflicts_with = "frames")]
    data: Option<PathBuf>,
    /// With --checkpoint and --gt: a folder of frames in order, e.g. a KITTI odometry
    /// `sequences/09/image_2` with `--gt poses/09.txt`.
    #[arg(long, requires_all = ["checkpoint", "gt"])]
    frames: Option<PathBuf>,
    /// Write a top view of ground truth (black) and the aligned prediction (red) here.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Also write the scores as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Ground-truth export.
///
/// KITTI raw: `--raw ROOT --split FILE`, one map per split line. DDAD: `--dataset ddad --data
/// ROOT [--split val] [--camera CAMERA_01]`, one map per sample of the split (scenes in the
/// index's order, samples in time order) at the image's full size, plus `files.txt` naming
/// each map's image.
#[derive(clap::Args)]
pub struct ExportGtArgs {
    /// The dataset: kitti-raw (default) or ddad.
    #[arg(long, default_value = "kitti-raw")]
    dataset: DatasetKind,
    /// KITTI raw root (holding DATE/calib_*.txt and DATE/DATE_drive_NNNN_sync/), or the DDAD
    /// root (holding ddad.json).
    #[arg(long, visible_alias = "data")]
    raw: PathBuf,
    /// KITTI: the split file, `DATE/DRIVE FRAME [l|r]` per line (e.g. the Eigen test files).
    /// DDAD: train, val (default) or test.
    #[arg(long)]
    split: Option<String>,
    /// DDAD: the camera.
    #[arg(long, default_value = ddad::DEFAULT_CAMERA)]
    camera: String,
    /// Output folder: one float32 .npy depth map (metres, 0 = none) per split line / sample.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: EvalArgs) -> Result<()> {
    match args.command {
        EvalCommand::Depth(a) => depth(a),
        EvalCommand::Pose(a) => pose(a),
        EvalCommand::ExportGt(a) => export_gt(a),
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    Ok(write_atomic(path, text.as_bytes())?)
}

fn metrics_table(rows: &[(&str, DepthMetrics)]) -> String {
    let mut out = String::from(
        "| method | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | δ<1.25² | δ<1.25³ |\n|---|---|---|---|---|---|---|---|\n",
    );
    for (name, m) in rows {
        out.push_str(&format!(
            "| {name} | {:.4} | {:.4} | {:.3} | {:.4} | {:.4} | {:.4} | {:.4} |\n",
            m.abs_rel, m.sq_rel, m.rmse, m.rmse_log, m.a1, m.a2, m.a3
        ));
    }
    out
}

/// Borrowed views of `(height, width, values)` ground-truth maps.
fn as_gt_maps(gts: &[(usize, usize, Vec<f32>)]) -> Vec<GroundTruthMap<'_>> {
    gts.iter()
        .map(|(h, w, v)| GroundTruthMap {
            height: *h,
            width: *w,
            values: v,
        })
        .collect()
}

/// Ground-truth maps from a folder of .npy / 16-bit .png files or one N x H x W .npy.
fn read_ground_truth(path: &Path) -> Result<Vec<(usize, usize, Vec<f32>)>> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(path)
            .with_context(|| format!("reading {}", path.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                matches!(
                    p.extension().and_then(|e| e.to_str()),
                    Some("npy") | Some("png")
                )
            })
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("{}: no .npy or .png ground-truth files", path.display());
        }
        files
            .iter()
            .map(|f| {
                if f.extension().and_then(|e| e.to_str()) == Some("npy") {
                    let a = NpyArray::read(f)?;
                    match a.shape.as_slice() {
                        [h, w] | [1, h, w] => Ok((*h, *w, a.data)),
                        s => bail!("{}: shape {s:?}, expected H x W", f.display()),
                    }
                } else {
                    Ok(image_io::read_depth16(f)?)
                }
            })
            .collect()
    } else {
        let a = NpyArray::read(path)?;
        let (n, h, w) = match a.shape.as_slice() {
            [n, h, w] | [n, 1, h, w] => (*n, *h, *w),
            s => bail!("{}: shape {s:?}, expected N x H x W", path.display()),
        };
        Ok((0..n)
            .map(|i| (h, w, a.data[i * h * w..(i + 1) * h * w].to_vec()))
            .collect())
    }
}

#[derive(Serialize)]
struct DepthReport {
    protocol: Protocol,
    cap: f64,
    median_scaling: bool,
    scores: ProtocolScores,
    /// Moving-object pixels, median-scaled on their own.
    moving_objects: Option<DepthMetrics>,
    /// Moving-object pixels at each image's whole-image scale.
    #[serde(skip_serializing_if = "Option::is_none")]
    moving_objects_image_scaled: Option<DepthMetrics>,
}

fn depth(a: DepthArgs) -> Result<()> {
    let median_scaling = !a.no_median_scaling;
    let report = if let Some(pred_path) = &a.pred {
        let protocol = a.protocol.context(
            "--protocol is required with --pred (eigen, eigen-improved, ddad, synthetic)",
        )?;
        let cap = a.cap.unwrap_or(protocol.default_cap());
        let gt_path = a.gt.as_ref().context("--gt is required with --pred")?;
        let pred = NpyArray::read(pred_path)?;
        let (n, h, w) = match pred.shape.as_slice() {
            [n, h, w] | [n, 1, h, w] => (*n, *h, *w),
            s => bail!("{}: shape {s:?}, expected N x H x W", pred_path.display()),
        };
        let gts = read_ground_truth(gt_path)?;
        if gts.len() != n {
            bail!(
                "{} holds {n} predictions but {} has {} ground-truth maps; they must match, in split order",
                pred_path.display(),
                gt_path.display(),
                gts.len()
            );
        }
        let preds: Vec<PredictionMap> = (0..n)
            .map(|i| PredictionMap {
                height: h,
                width: w,
                values: &pred.data[i * h * w..(i + 1) * h * w],
                disparity: a.disparity,
            })
            .collect();
        let gt_maps = as_gt_maps(&gts);
        let opts = ProtocolOptions {
            protocol,
            cap,
            median_scaling,
        };
        let scores = score_predictions(&preds, &gt_maps, &opts).with_context(|| {
            format!(
                "scoring {} against {}",
                pred_path.display(),
                gt_path.display()
            )
        })?;
        DepthReport {
            protocol,
            cap,
            median_scaling,
            scores,
            moving_objects: None,
            moving_objects_image_scaled: None,
        }
    } else {
        let (Some(run), Some(data)) = (&a.checkpoint, &a.data) else {
            bail!("give either --pred FILE --gt GT, or --checkpoint RUN --data DIR");
        };
        if a.dataset == Some(DatasetKind::Ddad) {
            if a.pictures.is_some() {
                bail!("--pictures is for a KITTI raw split (--split-file); not for --dataset ddad");
            }
            let report = ddad_checkpoint_depth(&a, run, data, median_scaling)?;
            return print_depth_report(&report, a.json.as_deref());
        }
        if let Some(kind) = a.dataset.filter(|k| *k != DatasetKind::Synthetic) {
            bail!(
                "--checkpoint reads --dataset synthetic (the sequence-folder layout) or ddad; for \
                 {kind} give --split-file with --data = the KITTI raw root"
            );
        }
        if a.camera.is_some() {
            bail!("--camera is for --dataset ddad");
        }
        let protocol = a.protocol.unwrap_or(Protocol::Synthetic);
        if let Some(split_file) = &a.split_file {
            let report = kitti_checkpoint_depth(
                run,
                data,
                split_file,
                a.gt.as_deref(),
                protocol,
                a.cap,
                median_scaling,
                a.pictures.as_deref(),
            )?;
            return print_depth_report(&report, a.json.as_deref());
        }
        if protocol != Protocol::Synthetic {
            bail!(
                "--checkpoint without --split-file scores datasets in the sequence-folder layout with the \
                 synthetic protocol; for `{}` give --split-file (and --data = the KITTI raw root)",
                protocol.name()
            );
        }
        let cap = a.cap.unwrap_or(protocol.default_cap());
        let device = Default::default();
        let (_config, model) = load_run::<cbwloss::CpuBackend>(run, &device)
            .with_context(|| format!("loading {}", run.display()))?;
        let split_dir = data.join(a.split.as_deref().unwrap_or("test"));
        let sequences = Sequence::open_split(&split_dir)
            .with_context(|| format!("reading {}", split_dir.display()))?;
        let opts = DepthEvalOptions {
            max_depth: cap,
            min_depth: cbwloss::eval::protocol::MIN_DEPTH,
            median_scaling,
        };
        let total: usize = sequences.iter().map(|s| s.frames.len()).sum();
        let bar = progress::bar(total as u64, "depth");
        let (scores, _) =
            evaluate_depth(&model.depth, &sequences, None, &opts, &device, &|d, _| {
                bar.set_position(d as u64)
            })?;
        bar.finish_and_clear();
        DepthReport {
            protocol,
            cap,
            median_scaling,
            scores: ProtocolScores {
                metrics: scores
                    .all
                    .context("no frame of the split has valid ground truth")?,
                images: scores.images,
                ratio_median: scores.scale_ratio.map(|r| r.0),
                ratio_std: scores.scale_ratio.map(|r| r.1),
            },
            moving_objects: scores.moving,
            moving_objects_image_scaled: scores.moving_image_scaled,
        }
    };
    print_depth_report(&report, a.json.as_deref())
}

fn print_depth_report(report: &DepthReport, json: Option<&Path>) -> Result<()> {
    let mut rows = vec![("all pixels", report.scores.metrics)];
    if let Some(m) = report.moving_objects {
        rows.push(("moving objects (own scale)", m));
    }
    if let Some(m) = report.moving_objects_image_scaled {
        rows.push(("moving objects (image scale)", m));
    }
    println!(
        "Protocol `{}`, cap {} m, {} images, median scaling {}\n",
        report.protocol.name(),
        report.cap,
        report.scores.images,
        if report.median_scaling { "on" } else { "off" }
    );
    println!("{}", metrics_table(&rows));
    if let (Some(med), Some(std)) = (report.scores.ratio_median, report.scores.ratio_std) {
        println!("Scaling ratios | med: {med:.3} | std: {std:.3}");
    }
    if let Some(path) = json {
        write_json(path, report)?;
    }
    Ok(())
}

/// Our model on the frames of a KITTI raw split, scored with a KITTI protocol
/// ([`LidarSplit`]: the same loop as `cbw train`'s lidar curve); with `pictures`, one picture
/// per line into that folder ([`LidarSplit::picture`]).
#[allow(clippy::too_many_arguments)]
fn kitti_checkpoint_depth(
    run: &Path,
    raw: &Path,
    split_file: &Path,
    gt_dir: Option<&Path>,
    protocol: Protocol,
    cap: Option<f64>,
    median_scaling: bool,
    pictures: Option<&Path>,
) -> Result<DepthReport> {
    let gts = match gt_dir {
        Some(g) => Some(read_ground_truth(g)?),
        None if protocol == Protocol::Eigen => None,
        None => bail!("--gt is required for the `{}` protocol", protocol.name()),
    };
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(run, &device)
        .with_context(|| format!("loading {}", run.display()))?;
    let split = LidarSplit::load(
        raw,
        split_file,
        (config.data.height, config.data.width),
        gts,
    )?;
    let bar = progress::bar(split.len() as u64, "depth");
    let preds = split.predict(&model.depth, &device, |_| bar.inc(1))?;
    bar.finish_and_clear();
    let cap = cap.unwrap_or(protocol.default_cap());
    let opts = ProtocolOptions {
        protocol,
        cap,
        median_scaling,
    };
    let scores = split.score_predictions(&preds, &opts)?;
    if let Some(dir) = pictures {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("creating the pictures folder {}", dir.display()))?;
        let bar = progress::bar(split.len() as u64, "pictures");
        for (i, (e, pred)) in split.entries.iter().zip(&preds).enumerate() {
            let drive = Path::new(&e.drive)
                .file_name()
                .map(|d| d.to_string_lossy().into_owned())
                .unwrap_or_default();
            let path = dir.join(format!("{i:04}_{drive}_{:010}_{}.png", e.frame, e.side));
            split.picture(i, pred, &opts)?.save(&path)?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        tracing::info!("{} pictures in {}", split.len(), dir.display());
    }
    Ok(DepthReport {
        protocol,
        cap,
        median_scaling,
        scores,
        moving_objects: None,
        moving_objects_image_scaled: None,
    })
}

/// Our model on one camera of a DDAD split, scored with the `ddad` protocol against the lidar
/// projected at each image's full size (one image at a time: the maps are large).
fn ddad_checkpoint_depth(
    a: &DepthArgs,
    run: &Path,
    data: &Path,
    median_scaling: bool,
) -> Result<DepthReport> {
    let protocol = a.protocol.unwrap_or(Protocol::Ddad);
    if protocol != Protocol::Ddad {
        bail!(
            "--dataset ddad is scored with the ddad protocol, not `{}`",
            protocol.name()
        );
    }
    if a.split_file.is_some() || a.gt.is_some() {
        bail!("--dataset ddad projects its own ground truth; drop --split-file / --gt");
    }
    let split: DdadSplit = a
        .split
        .as_deref()
        .unwrap_or("val")
        .parse()
        .map_err(anyhow::Error::msg)?;
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(run, &device)
        .with_context(|| format!("loading {}", run.display()))?;
    let camera = a.camera.clone().unwrap_or(config.data.camera.clone());
    let index = ddad::DatasetIndex::open(data)?;
    let samples = ddad::ground_truth_samples(&index, split, &camera)?;
    if samples.is_empty() {
        bail!(
            "{}: the {split} split lists no scenes with samples",
            index.path.display()
        );
    }
    let cap = a.cap.unwrap_or(protocol.default_cap());
    let bar = progress::bar(samples.len() as u64, "depth");
    let opts = ProtocolOptions {
        protocol,
        cap,
        median_scaling,
    };
    let scores = cbwloss::eval::ddad_lidar::score_samples(
        &model.depth,
        &device,
        &samples,
        (config.data.height, config.data.width),
        opts,
        |_| bar.inc(1),
    )?;
    bar.finish_and_clear();
    Ok(DepthReport {
        protocol,
        cap,
        median_scaling,
        scores,
        moving_objects: None,
        moving_objects_image_scaled: None,
    })
}

#[derive(Serialize)]
struct PoseReport {
    snippet_ate: AteScores,
    /// The same ATE for every step predicted as the mean ground-truth step of this sequence.
    mean_odometry_snippet_ate: Option<AteScores>,
    trajectory: TrajectoryScores,
}

fn pose(a: PoseArgs) -> Result<()> {
    let (gt, pred) = if let (Some(gt), Some(pred)) = (&a.gt, &a.pred) {
        let g = Trajectory::read(gt, a.format)?;
        let p = Trajectory::read(pred, a.format)?;
        if g.poses.len() != p.poses.len() {
            bail!(
                "{} has {} poses but {} has {}; they must cover the same frames",
                gt.display(),
                g.poses.len(),
                pred.display(),
                p.poses.len()
            );
        }
        (g.poses, p.poses)
    } else {
        let Some(run) = &a.checkpoint else {
            bail!(
                "give --gt FILE --pred FILE, --checkpoint RUN --data SEQUENCE_DIR, or \
                 --checkpoint RUN --frames DIR --gt FILE"
            );
        };
        if let Some(why) = cbwloss::interop::untrained_camera(run)? {
            bail!("{why}");
        }
        let device = Default::default();
        let (config, model) = load_run::<cbwloss::CpuBackend>(run, &device)
            .with_context(|| format!("loading {}", run.display()))?;
        let (frames, gt, source) = match (&a.data, &a.frames, &a.gt) {
            (Some(data), _, _) => {
                let seq =
                    Sequence::open(data).with_context(|| format!("reading {}", data.display()))?;
                let gt = seq
                    .poses
                    .clone()
                    .with_context(|| format!("{}: no poses.txt to compare with", data.display()))?;
                (seq.frames, gt, data.clone())
            }
            (None, Some(dir), Some(gt)) => {
                let frames = cbwloss::data::sequence::list_images(dir)?;
                let gt_poses = Trajectory::read(gt, a.format)?.poses;
                if gt_poses.len() != frames.len() {
                    bail!(
                        "{} has {} frames but {} has {} poses",
                        dir.display(),
                        frames.len(),
                        gt.display(),
                        gt_poses.len()
                    );
                }
                (frames, gt_poses, dir.clone())
            }
            _ => bail!("--checkpoint needs --data SEQUENCE_DIR, or --frames DIR with --gt FILE"),
        };
        let steps = predict_frame_steps(
            &model.camera,
            &frames,
            config.data.snippet_length,
            (config.data.height, config.data.width),
            &device,
        )?;
        if steps.is_empty() {
            bail!(
                "{}: {} frames is fewer than one {}-frame snippet",
                source.display(),
                frames.len(),
                config.data.snippet_length
            );
        }
        let first = gt[0];
        let pred: Vec<Se3> = cbwloss::eval::pose::chain_steps(&steps)
            .iter()
            .map(|p| first.compose(p))
            .collect();
        (gt, pred)
    };
    let snippet = ate_scores(&window_ates(&gt, &steps_of(&pred)));
    let mean_odometry = own_mean_odometry_ate(&gt);
    let trajectory = score_trajectory(&gt, &pred)?;
    println!("Pose over {} frames\n", trajectory.frames);
    println!("| metric | value |\n|---|---|");
    println!(
        "| 5-frame snippet ATE (m) | {:.4} ± {:.4} ({} snippets) |",
        snippet.mean, snippet.std, snippet.snippets
    );
    if let Some(m) = mean_odometry {
        println!(
            "| the same for mean odometry (every step the mean ground-truth step) | {:.4} ± {:.4} |",
            m.mean, m.std
        );
    }
    println!(
        "| ATE after Sim(3) alignment, RMSE (m) | {:.4} (scale {:.4}) |",
        trajectory.ate.rmse, trajectory.sim3_scale
    );
    println!(
        "| RPE translation, RMSE (m) | {:.4} |",
        trajectory.rpe_trans.rmse
    );
    println!(
        "| RPE rotation, RMSE (°) | {:.4} |",
        trajectory.rpe_rot_deg.rmse
    );
    match trajectory.kitti {
        Some(k) => {
            println!(
                "| KITTI t_err (%) | {:.3} ({} segments) |",
                k.t_err_percent, k.segments
            );
            println!("| KITTI r_err (°/100 m) | {:.3} |", k.r_err_deg_per_100m);
        }
        None => println!("| KITTI t_err / r_err | path shorter than 100 m |"),
    }
    if let Some(path) = &a.plot {
        let g = positions_relative_to_first(&gt);
        let sim = cbwloss::eval::trajectory::umeyama_sim3(
            &pred.iter().map(|p| p.t).collect::<Vec<_>>(),
            &gt.iter().map(|p| p.t).collect::<Vec<_>>(),
        );
        let aligned: Vec<Se3> = match sim {
            Some(s) => pred.iter().map(|p| s.apply_pose(p)).collect(),
            None => pred.clone(),
        };
        let first_inv = gt[0].inverse();
        let p: Vec<[f64; 3]> = aligned.iter().map(|q| first_inv.compose(q).t).collect();
        trajectory_plot(&g, &p, 512)?.save(path)?;
    }
    if let Some(path) = &a.json {
        write_json(
            path,
            &PoseReport {
                snippet_ate: snippet,
                mean_odometry_snippet_ate: mean_odometry,
                trajectory,
            },
        )?;
    }
    Ok(())
}

/// Writes `count` maps (`map(i)` gives the i-th, saved as `{i:06}.npy`) and the `extra` text
/// files into `out` through a temporary sibling folder, renamed into place when everything is
/// written (nothing half-written under `out`; an existing `out` is replaced).
fn export_gt(a: ExportGtArgs) -> Result<()> {
    match a.dataset {
        DatasetKind::KittiRaw => export_gt_kitti(a),
        DatasetKind::Ddad => export_gt_ddad(a),
        other => bail!("export-gt reads kitti-raw or ddad, not {other}"),
    }
}

/// DDAD: the lidar projected into `--camera` for every sample of the split.
fn export_gt_ddad(a: ExportGtArgs) -> Result<()> {
    let split: DdadSplit = a
        .split
        .as_deref()
        .unwrap_or("val")
        .parse()
        .map_err(anyhow::Error::msg)?;
    let index = ddad::DatasetIndex::open(&a.raw)?;
    let samples = export_gt::ddad_samples(&index, split, &a.camera)?;
    let bar = progress::bar(samples.len() as u64, "export");
    let n = export_gt::export_ddad(&index, &samples, &a.out, |_| bar.inc(1))?;
    bar.finish_and_clear();
    tracing::info!("{n} ground-truth maps in {}", a.out.display());
    Ok(())
}

/// KITTI raw: the velodyne ground truth of every line of the split file.
fn export_gt_kitti(a: ExportGtArgs) -> Result<()> {
    let split = PathBuf::from(
        a.split
            .as_deref()
            .context("--split FILE is required for kitti-raw (e.g. the Eigen test files)")?,
    );
    let scans = export_gt::kitti_scans(&a.raw, &split)?;
    let bar = progress::bar(scans.len() as u64, "export");
    let n = export_gt::export_kitti(&scans, &a.out, |_| bar.inc(1))?;
    bar.finish_and_clear();
    tracing::info!("{n} ground-truth maps in {}", a.out.display());
    Ok(())
}
