//! `cbw import` and `cbw export`: DepthNet weights from and to the field's PyTorch projects.

use std::path::PathBuf;

use anyhow::{Context, Result};
use cbwloss::interop::{monodepth2, sc_sfmlearner};

use super::parse_size;

/// Turn a published PyTorch checkpoint into a cbw run directory that `cbw infer`,
/// `cbw eval depth --checkpoint` and `cbw explain` take. Only the depth network is imported:
/// the run's CameraNet stays untrained, and the pose commands refuse such a run.
#[derive(clap::Args)]
pub struct ImportArgs {
    #[command(subcommand)]
    source: ImportSource,
}

#[derive(clap::Subcommand)]
enum ImportSource {
    /// monodepth2's weights (encoder.pth + depth.pth, as its training and its released models
    /// save them); size and backbone come from the files. Its fourth disparity head (1/8
    /// scale) is dropped: cbw has three.
    Monodepth2(Monodepth2Args),
    /// SC-SfMLearner-Release's `dispnet_*.pth.tar` (DispResNet: monodepth2's depth network
    /// under one more prefix); the checkpoint stores no size, so give --size.
    ScSfmlearner(ScSfmlearnerArgs),
}

#[derive(clap::Args)]
struct Monodepth2Args {
    /// monodepth2's encoder.pth (or a `cbw export`'s encoder.safetensors).
    #[arg(long)]
    encoder: PathBuf,
    /// monodepth2's depth.pth (or a `cbw export`'s depth.safetensors).
    #[arg(long)]
    depth: PathBuf,
    /// monodepth2's pose_encoder.pth: refused with the reason (its pose network reads frame
    /// pairs and predicts axis-angle rotations; cbw's CameraNet reads the whole snippet and
    /// predicts Euler angles).
    #[arg(long, requires = "pose")]
    pose_encoder: Option<PathBuf>,
    /// monodepth2's pose.pth (with --pose-encoder).
    #[arg(long, requires = "pose_encoder")]
    pose: Option<PathBuf>,
    /// Input size HxW (multiples of 32); default: the encoder file's `height` and `width`.
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// The run directory to create.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct ScSfmlearnerArgs {
    /// The `dispnet_*.pth.tar` checkpoint.
    #[arg(long)]
    dispnet: PathBuf,
    /// The `exp_pose_*.pth.tar` checkpoint: refused with the reason (a frame-pair network).
    #[arg(long)]
    exp_pose: Option<PathBuf>,
    /// Input size HxW the network was trained at (its KITTI models: 256x832).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// The run directory to create.
    #[arg(long)]
    out: PathBuf,
}

/// Write a run's DepthNet for PyTorch or an ONNX runtime. `safetensors`: `encoder.safetensors`
/// and `depth.safetensors` with monodepth2's and torchvision's names (strict `load_state_dict`
/// into monodepth2's `ResnetEncoder` and `DepthDecoder(..., scales=range(3))`); size and
/// backbone in the metadata. `onnx`: `depth_net.onnx` (opset 17), image `[N, 3, H, W]` in
/// [0, 1] to depth `[N, 1, H, W]`, the batch dynamic, normalisation inside the graph, the
/// weight average where the run keeps one; `camera_net.onnx` (frames `[N, 3·frames, H, W]`
/// to poses `[N, refs, 4, 4]` and 6-vectors); `check/` holds inputs with cbw's outputs.
#[derive(clap::Args)]
pub struct ExportArgs {
    /// A run directory (its newest checkpoint and resolved config).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// File format.
    #[arg(long, value_enum, default_value = "safetensors")]
    format: ExportFormat,
    /// ONNX: also output the depth at 1/2 and 1/4 resolution (`depth_1`, `depth_2`).
    #[arg(long)]
    all_scales: bool,
}

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExportFormat {
    /// `.safetensors` with monodepth2's key names.
    Safetensors,
    /// `depth_net.onnx`, for onnxruntime, TensorRT and other ONNX runtimes.
    Onnx,
}

pub fn import(args: ImportArgs) -> Result<()> {
    let device = Default::default();
    let (summary, out) = match args.source {
        ImportSource::Monodepth2(a) => {
            let files = monodepth2::ImportFiles {
                encoder: &a.encoder,
                depth: &a.depth,
                pose: a.pose_encoder.as_deref().zip(a.pose.as_deref()),
                size: a.size,
            };
            let s = monodepth2::import::<cbwloss::CpuBackend>(&files, &a.out, &device)
                .context("cbw import monodepth2")?;
            (s, a.out)
        }
        ImportSource::ScSfmlearner(a) => {
            let s = sc_sfmlearner::import::<cbwloss::CpuBackend>(
                &a.dispnet,
                a.exp_pose.as_deref(),
                a.size,
                &a.out,
                &device,
            )
            .context("cbw import sc-sfmlearner")?;
            (s, a.out)
        }
    };
    let r = &summary.record;
    tracing::info!(
        "{} DepthNet ({}, {}x{} from {}) -> {} ({})",
        r.source,
        r.backbone.name(),
        r.height,
        r.width,
        r.size_from,
        out.display(),
        summary.checkpoint.display()
    );
    for d in &r.dropped {
        tracing::info!("not imported: {d}");
    }
    tracing::info!("depth: {}", r.depth_note);
    tracing::info!(
        "CameraNet not imported ({}): the run's pose network is untrained",
        r.camera_net
    );
    Ok(())
}

pub fn export(args: ExportArgs) -> Result<()> {
    let device = Default::default();
    if args.all_scales && args.format != ExportFormat::Onnx {
        anyhow::bail!("--all-scales applies to --format onnx (a .safetensors export holds every head's weights)");
    }
    match args.format {
        ExportFormat::Safetensors => {
            let s = monodepth2::export::<cbwloss::CpuBackend>(&args.checkpoint, &args.out, &device)
                .with_context(|| format!("exporting {}", args.checkpoint.display()))?;
            tracing::info!(
                "DepthNet ({}, {}x{}) -> {}",
                s.backbone.name(),
                s.height,
                s.width,
                s.files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        ExportFormat::Onnx => {
            let s = cbwloss::interop::onnx::export::<cbwloss::CpuBackend>(
                &args.checkpoint,
                &args.out,
                args.all_scales,
                &device,
            )
            .with_context(|| format!("exporting {}", args.checkpoint.display()))?;
            tracing::info!(
                "DepthNet ({}, {}x{}, {} weights; outputs {}) and {} -> {} (opset {}); check \
                 inputs with cbw's outputs in {}",
                s.backbone.name(),
                s.height,
                s.width,
                if s.average { "averaged" } else { "trained" },
                s.outputs.join(", "),
                if s.camera_skipped.is_some() {
                    "no CameraNet"
                } else {
                    "CameraNet"
                },
                s.files
                    .iter()
                    .map(|f| f.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                cbwloss::interop::onnx::OPSET,
                args.out.join(cbwloss::interop::onnx::CHECK_DIR).display()
            );
            if let Some(why) = s.camera_skipped {
                tracing::warn!("CameraNet not exported: {why}");
            }
        }
    }
    Ok(())
}
