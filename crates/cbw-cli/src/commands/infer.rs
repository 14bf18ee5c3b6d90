//! `cbw infer`: depth for images and video, odometry for frame sequences, point clouds.

use std::{
    path::{Path, PathBuf},
    time::Instant,
};

use anyhow::{bail, Context, Result};
use cbwloss::{
    data::{image_io, sequence, video},
    eval::{
        pose::chain_steps,
        split::predict_frame_steps,
        trajectory::{Trajectory, TrajectoryFormat},
    },
    infer::{
        camera_height_scale, point_cloud, predict_depth, read_image, write_ply, DepthPredictor,
    },
    io::NpyArray,
    train::checkpoint::load_run,
    viz::{trajectory_figure, Picture},
};

use crate::progress;

/// Run trained networks on your own images and videos. The run directory's resolved config
/// gives the network size and backbone, so no training flag is repeated.
#[derive(clap::Args)]
pub struct InferArgs {
    #[command(subcommand)]
    command: InferCommand,
}

#[derive(clap::Subcommand)]
enum InferCommand {
    /// Depth maps for images, folders of images, or videos (H.264 in MP4 / MOV decoded
    /// in-process; other videos through ffmpeg when installed).
    Depth(DepthArgs),
    /// Visual odometry for a folder of frames: a trajectory in KITTI and TUM formats and a
    /// top-view plot.
    Pose(PoseArgs),
    /// A coloured PLY point cloud from one image, its predicted depth and the intrinsics.
    Cloud(CloudArgs),
}

/// Which depth files to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum DepthOutput {
    /// Colour-mapped PNG, brighter = closer (as in the paper).
    Png,
    /// 16-bit PNG, value = depth x 256 (KITTI convention).
    Depth16,
    /// float32 .npy, metres.
    Npy,
}

#[derive(clap::Args)]
struct DepthArgs {
    /// A run directory (its newest checkpoint and resolved config).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Images (PNG/JPEG, any size, grey/RGB/RGBA), folders of images, or videos. A video's
    /// depth maps are named by frame number (000001 ...), after the video when there are
    /// several inputs (clip_000001 ...).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Outputs to write, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "png,depth16")]
    outputs: Vec<DepthOutput>,
    /// Multiply depths by this factor (a known metric scale; monocular depth is up to scale).
    #[arg(long, default_value_t = 1.0, conflicts_with = "camera_height")]
    scale: f32,
    /// Make depth metric per image from the camera's height above the road, metres (KITTI:
    /// 1.65); needs --intrinsics.
    #[arg(long, requires = "intrinsics")]
    camera_height: Option<f64>,
    /// cam.txt (3x3 intrinsics in pixels at the inputs' size), for --camera-height.
    #[arg(long)]
    intrinsics: Option<PathBuf>,
    /// Frames per second to take from a video (all frames when unset).
    #[arg(long)]
    fps: Option<f64>,
}

#[derive(clap::Args)]
struct PoseArgs {
    /// A run directory.
    #[arg(long)]
    checkpoint: PathBuf,
    /// A folder of frames in order (sorted by name).
    #[arg(long)]
    frames: PathBuf,
    /// Output folder: trajectory_kitti.txt, trajectory_tum.txt, trajectory.png.
    #[arg(long)]
    out: PathBuf,
    /// Seconds between frames, for the TUM timestamps.
    #[arg(long, default_value_t = 0.1)]
    frame_period: f64,
}

#[derive(clap::Args)]
struct CloudArgs {
    /// A run directory.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The image.
    image: PathBuf,
    /// cam.txt: the 3x3 intrinsics in pixels at the image's size.
    #[arg(long)]
    intrinsics: PathBuf,
    /// Output .ply file.
    #[arg(long)]
    out: PathBuf,
    /// Keep every N-th pixel in each direction.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    stride: u64,
    /// Multiply depths by this factor.
    #[arg(long, default_value_t = 1.0)]
    scale: f32,
}

pub fn run(args: InferArgs) -> Result<()> {
    match args.command {
        InferCommand::Depth(a) => depth(a),
        InferCommand::Pose(a) => pose(a),
        InferCommand::Cloud(a) => cloud(a),
    }
}

/// One input of `cbw infer depth` as the reader stage walks it.
enum Input {
    /// An image file (or a frame ffmpeg decoded); `stem` names its outputs.
    Image { path: PathBuf, stem: String },
    /// A video decoded in-process, frame by frame; its outputs are `{prefix}{N:06}`.
    Video {
        path: PathBuf,
        video: Box<video::H264Video>,
        prefix: String,
        frames: usize,
    },
}

impl Input {
    /// The frames this input gives.
    fn frames(&self) -> usize {
        match self {
            Input::Image { .. } => 1,
            Input::Video { frames, .. } => *frames,
        }
    }
}

fn stem_of(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frame".into())
}

/// Expands the inputs: folders to their sorted images, H.264 videos to in-process decoders,
/// other videos to the frames ffmpeg decodes into `scratch`. A video's frames are named
/// `000001 ...`, after the video (`clip_000001 ...`) when there are several inputs.
fn expand_inputs(inputs: &[PathBuf], scratch: &Path, fps: Option<f64>) -> Result<Vec<Input>> {
    if let Some(f) = fps {
        if !(f.is_finite() && f > 0.0) {
            bail!("--fps must be a positive number, got {f}");
        }
    }
    let mut out = Vec::new();
    for (i, p) in inputs.iter().enumerate() {
        let prefix = if inputs.len() > 1 {
            format!("{}_", stem_of(p))
        } else {
            String::new()
        };
        if p.is_dir() {
            let imgs = sequence::list_images(p)?;
            if imgs.is_empty() {
                bail!("{}: no PNG or JPEG images in the folder", p.display());
            }
            out.extend(imgs.into_iter().map(|path| Input::Image {
                stem: stem_of(&path),
                path,
            }));
        } else if !p.exists() {
            bail!("{}: no such file or folder", p.display());
        } else if video::is_video(p) {
            match video::probe(p)? {
                video::Probe::H264(v) => out.push(Input::Video {
                    path: p.clone(),
                    frames: v.keep(fps).len(),
                    video: Box::new(v),
                    prefix,
                }),
                video::Probe::Other(_) => {
                    let frames = video::decode_video(p, &scratch.join(format!("video_{i}")), fps)?;
                    out.extend(frames.into_iter().map(|path| Input::Image {
                        stem: format!("{prefix}{}", stem_of(&path)),
                        path,
                    }));
                }
            }
        } else {
            out.push(Input::Image {
                stem: stem_of(p),
                path: p.clone(),
            });
        }
    }
    Ok(out)
}

/// One frame between the stages: the outputs' name, a label for messages, the image.
struct Frame {
    stem: String,
    label: String,
    img: image_io::RgbImage,
}

/// Refuses a 16-bit depth PNG that could hold none of an image's depths (it stores metres x
/// 256 up to 255.996 m; beyond that a pixel reads as "no depth"); warns when some do not fit.
fn depth16_fits(input: &str, depth: &[f32], scale: f32) -> Result<()> {
    let over = depth
        .iter()
        .filter(|d| !(d.is_finite() && **d <= image_io::MAX_PNG_DEPTH))
        .count();
    if over == depth.len() {
        let nearest = depth.iter().copied().fold(f32::INFINITY, f32::min);
        bail!(
            "{input}: none of its depths fits a 16-bit depth PNG (metres x 256, up to {:.3} m; the \
             nearest is {nearest:.3e} m with --scale {scale}): write `--outputs npy`, or lower \
             --scale",
            image_io::MAX_PNG_DEPTH
        );
    }
    if over > 0 {
        tracing::warn!(
            "{input}: {over} of {} depths are beyond the 16-bit PNG's {:.3} m and are written as 0 \
             (no depth); `--outputs npy` keeps them",
            depth.len(),
            image_io::MAX_PNG_DEPTH
        );
    }
    Ok(())
}

/// Writes one frame's depth `d` (`height x width`) as each of `outputs` into `out`, named
/// after `frame` (its label names it in messages).
fn write_depth_outputs(
    frame: &Frame,
    height: usize,
    width: usize,
    d: &[f32],
    outputs: &[DepthOutput],
    out: &Path,
    scale: f32,
) -> Result<()> {
    let stem = &frame.stem;
    for o in outputs {
        match o {
            DepthOutput::Png => {
                Picture::from_depth(height, width, d).save(&out.join(format!("{stem}.png")))?
            }
            DepthOutput::Depth16 => {
                depth16_fits(&frame.label, d, scale)?;
                image_io::write_depth16(&out.join(format!("{stem}_depth16.png")), height, width, d)?
            }
            DepthOutput::Npy => NpyArray {
                shape: vec![height, width],
                data: d.to_vec(),
            }
            .write(&out.join(format!("{stem}.npy")))?,
        }
    }
    Ok(())
}

fn depth(a: DepthArgs) -> Result<()> {
    if !(a.scale.is_finite() && a.scale > 0.0) {
        bail!("--scale must be a positive number, got {}", a.scale);
    }
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(&a.checkpoint, &device)
        .with_context(|| format!("loading {}", a.checkpoint.display()))?;
    let predictor = DepthPredictor::new(&model.depth)
        .with_context(|| format!("preparing {}'s DepthNet", a.checkpoint.display()))?;
    let intrinsics = match &a.intrinsics {
        Some(p) => Some(sequence::read_cam_txt(p)?),
        None => None,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let scratch = tempfile_dir(&a.out)?;
    let inputs = match expand_inputs(&a.inputs, &scratch, a.fps) {
        Ok(f) => f,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            return Err(e);
        }
    };
    let total: usize = inputs.iter().map(Input::frames).sum();
    let bar = progress::bar(total as u64, "depth");
    let start = Instant::now();
    // Three stages overlapped, two frames of slack between them: a thread reads the next
    // images (or decodes the next video frames), this thread runs DepthNet, a thread writes the
    // outputs. The first error stops all three (the channels close).
    let (size, outputs) = ((config.data.height, config.data.width), &a.outputs);
    let result = std::thread::scope(|scope| -> Result<()> {
        let (to_net, from_reader) = std::sync::mpsc::sync_channel::<Frame>(2);
        let (to_writer, from_net) =
            std::sync::mpsc::sync_channel::<(Frame, usize, usize, Vec<f32>)>(2);
        let (bar, out_dir, scale, fps) = (&bar, &a.out, a.scale, a.fps);
        let reader = scope.spawn(move || -> Result<()> {
            for input in inputs {
                match input {
                    Input::Image { path, stem } => {
                        let img = read_image(&path)?;
                        let label = path.display().to_string();
                        if to_net.send(Frame { stem, label, img }).is_err() {
                            break; // the network stage stopped (its error is reported)
                        }
                    }
                    Input::Video {
                        path,
                        mut video,
                        prefix,
                        ..
                    } => {
                        let mut stopped = false;
                        video.decode(fps, |f| {
                            let frame = Frame {
                                stem: format!("{prefix}{:06}", f.number),
                                label: format!("{} frame {}", path.display(), f.number),
                                img: f.rgb(),
                            };
                            stopped = to_net.send(frame).is_err();
                            Ok(if stopped {
                                std::ops::ControlFlow::Break(())
                            } else {
                                std::ops::ControlFlow::Continue(())
                            })
                        })?;
                        if stopped {
                            break;
                        }
                    }
                }
            }
            Ok(())
        });
        let writer = scope.spawn(move || -> Result<()> {
            for (f, height, width, d) in from_net {
                write_depth_outputs(&f, height, width, &d, outputs, out_dir, scale)?;
                bar.inc(1);
            }
            Ok(())
        });
        let net = (|| -> Result<()> {
            for f in from_reader {
                let img = &f.img;
                let mut d = predict_depth(&predictor, img, size, a.scale, &device)?;
                if let (Some(known), Some(k)) = (a.camera_height, &intrinsics) {
                    let s = camera_height_scale(&d, img.height, img.width, k, known).with_context(
                        || {
                            format!(
                                "{}: no road pixels below the horizon to measure the camera \
                                 height",
                                f.label
                            )
                        },
                    )?;
                    d.iter_mut().for_each(|v| *v *= s);
                }
                let (h, w) = (img.height, img.width);
                if to_writer.send((f, h, w, d)).is_err() {
                    break; // the writer stopped (its error is reported)
                }
            }
            Ok(())
        })();
        drop(to_writer);
        let joined = |h: std::thread::ScopedJoinHandle<'_, Result<()>>| {
            h.join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("an inference thread panicked (a bug)")))
        };
        // The reader's error came first in the frame order; then the network's, the writer's.
        let (read, write) = (joined(reader), joined(writer));
        read.and(net).and(write)
    });
    let written = bar.position();
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&scratch);
    result?;
    let secs = start.elapsed().as_secs_f64();
    tracing::info!(
        "{written} frames in {secs:.1} s ({:.2} frames/s, decoding, DepthNet and writing \
         overlapped) -> {}",
        written as f64 / secs.max(1e-9),
        a.out.display()
    );
    Ok(())
}

/// A scratch folder beside the outputs (for decoded video frames).
fn tempfile_dir(out: &Path) -> Result<PathBuf> {
    let dir = out.join(format!(".cbw-frames-{}", std::process::id()));
    Ok(dir)
}

fn pose(a: PoseArgs) -> Result<()> {
    if let Some(why) = cbwloss::interop::untrained_camera(&a.checkpoint)? {
        bail!("{why}");
    }
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(&a.checkpoint, &device)
        .with_context(|| format!("loading {}", a.checkpoint.display()))?;
    let frames = sequence::list_images(&a.frames)?;
    let n = config.data.snippet_length;
    if frames.len() < n {
        bail!(
            "{}: {} frames, fewer than one {n}-frame snippet",
            a.frames.display(),
            frames.len()
        );
    }
    let start = Instant::now();
    let steps = predict_frame_steps(
        &model.camera,
        &frames,
        n,
        (config.data.height, config.data.width),
        &device,
    )?;
    let trajectory = Trajectory {
        poses: chain_steps(&steps),
        timestamps: None,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    trajectory.write(
        &a.out.join("trajectory_kitti.txt"),
        TrajectoryFormat::Kitti,
        a.frame_period,
    )?;
    trajectory.write(
        &a.out.join("trajectory_tum.txt"),
        TrajectoryFormat::Tum,
        a.frame_period,
    )?;
    let positions: Vec<[f64; 3]> = trajectory.poses.iter().map(|p| p.t).collect();
    // Monocular: the scale (and so the unit) is the model's own.
    trajectory_figure(&[], &positions, 512, "model units")
        .render()?
        .save(&a.out.join("trajectory.png"))?;
    tracing::info!(
        "{} poses in {:.1} s -> {}",
        trajectory.poses.len(),
        start.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

fn cloud(a: CloudArgs) -> Result<()> {
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(&a.checkpoint, &device)
        .with_context(|| format!("loading {}", a.checkpoint.display()))?;
    let k = sequence::read_cam_txt(&a.intrinsics)?;
    let img = read_image(&a.image)?;
    let predictor = DepthPredictor::new(&model.depth)
        .with_context(|| format!("preparing {}'s DepthNet", a.checkpoint.display()))?;
    let d = predict_depth(
        &predictor,
        &img,
        (config.data.height, config.data.width),
        a.scale,
        &device,
    )?;
    let (points, colours) = point_cloud(&img, &d, &k, a.stride as usize);
    write_ply(&a.out, &points, &colours)?;
    tracing::info!("{} points -> {}", points.len(), a.out.display());
    Ok(())
}

/// The paper's figures for one snippet of a sequence: camera flows, occlusion masks, depth by
/// projection, depth structure difference and adaptive weights, PCA of the encoder features,
/// depth and (with ground truth) the error map; one PNG each plus composite.png.
#[derive(clap::Args)]
pub struct ExplainArgs {
    /// A run directory.
    #[arg(long)]
    checkpoint: PathBuf,
    /// A sequence folder (cam.txt, image/, optional depth/), e.g. DATA/test/seq_000.
    #[arg(long)]
    data: PathBuf,
    /// The target frame's index in the sequence.
    #[arg(long, default_value_t = 1)]
    frame: usize,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

pub fn explain(a: ExplainArgs) -> Result<()> {
    if let Some(why) = cbwloss::interop::untrained_camera(&a.checkpoint)? {
        tracing::warn!(
            "{why}: the depth, feature and structure panels are the imported network's, the \
             flows, occlusion masks and projected depth follow the untrained poses"
        );
    }
    let device = Default::default();
    let (config, model) = load_run::<cbwloss::CpuBackend>(&a.checkpoint, &device)
        .with_context(|| format!("loading {}", a.checkpoint.display()))?;
    let seq = sequence::Sequence::open(&a.data)?;
    let files = cbwloss::explain::explain(&model, &config, &seq, a.frame, &a.out, &device)?;
    tracing::info!("{} pictures in {}", files.len(), a.out.display());
    Ok(())
}
