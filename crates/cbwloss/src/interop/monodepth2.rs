//! monodepth2's checkpoints (Godard et al., "Digging into self-supervised monocular depth
//! estimation", ICCV 2019; github.com/nianticlabs/monodepth2): `cbw import monodepth2` and
//! `cbw export`.
//!
//! The layout (from monodepth2's `networks/resnet_encoder.py` and `depth_decoder.py`, read for
//! the names only):
//! - `encoder.pth`: torchvision's ResNet-18 or -50 under `encoder.` (`encoder.conv1.weight`,
//!   `encoder.layer1.0.bn1.running_mean`, `encoder.layer2.0.downsample.0.weight`, ..., the
//!   unused ImageNet classifier `encoder.fc.*`), plus the non-tensor entries `height`, `width`
//!   (the training size) and `use_stereo`.
//! - `depth.pth`: `decoder.{k}.conv.conv.{weight,bias}` for k = 0..9, upconv(i, j) with
//!   k = 2 (4 - i) + j (a reflection-padded 3x3 conv + ELU); `decoder.{10 + s}.conv.*`, the
//!   sigmoid disparity head of scale s = 0..3.
//!
//! cbw's DepthNet is that network: the same encoder (with torchvision's names, the input
//! normalised inside by `(x - 0.45) / 0.225`) and decoder, so [`torch_name`] is a renaming. cbw
//! has three disparity heads (scales 0-2, full to 1/4 resolution); monodepth2's fourth (scale
//! 3, 1/8 resolution, `decoder.13`) is dropped on import: no other output depends on it, so the
//! disparities of scales 0-2 are monodepth2's exactly.
//!
//! Depth: both networks output the same sigmoid disparity σ. monodepth2 turns it into depth as
//! `1 / (0.01 + 9.99 σ)` (`disp_to_depth` with min_depth 0.1, max_depth 100), cbw as
//! `1 / (10 σ + 0.01)`: cbw's depth of an imported model is monodepth2's times
//! `(0.01 + 9.99 σ) / (0.01 + 10 σ)`, between 0.999 and 1 (equal far away, 0.1 % nearer at
//! σ = 1). Compare disparities, or depths within 0.1 %.
//!
//! The pose network does not map, so `--pose-encoder` / `--pose` are refused
//! ([`pose_refusal`]): monodepth2's released pose network reads a frame *pair* (6 channels:
//! run once per reference, its output inverted for past frames) and predicts an axis-angle
//! rotation; cbw's RN18 CameraNet reads the whole snippet at once (target then references, 9
//! or 15 channels) and predicts Euler angles. Even monodepth2's `--pose_model_input all`
//! variant (one pass over the snippet) parametrises rotations as axis-angle, which no choice of
//! weights turns into Euler angles.
//!
//! Export writes cbw's DepthNet the other way: `encoder.safetensors` and `depth.safetensors`
//! with monodepth2's names, loadable with strict `load_state_dict` into monodepth2's
//! `ResnetEncoder(num_layers, False)` and `DepthDecoder(encoder.num_ch_enc, scales=range(3))`.
//! Size and backbone are in the files' metadata.

use std::{
    collections::HashMap,
    path::{Path, PathBuf},
};

use burn::tensor::backend::Backend;
use burn_store::ModuleSnapshot;

use super::{
    check_leftovers, detect_backbone, fail, import_size, imported_config, load_depth_net,
    source_files, write_run, ImportRecord, TensorFile,
};
use crate::{
    error::{CbwError, Result},
    models::{Backbone, DepthNet},
    train::checkpoint,
};

/// monodepth2's (and torchvision's) name of a DepthNet tensor, from its module path in cbw
/// (`encoder.layer1.0.downsample.bn.gamma` -> `encoder.layer1.0.downsample.1.weight`,
/// `decoder.up1.2.conv.bias` -> `decoder.5.conv.conv.bias`, `decoder.heads.0.conv.weight` ->
/// `decoder.10.conv.weight`); `None` for a path DepthNet does not have.
pub fn torch_name(cbw_path: &str) -> Option<String> {
    let seg: Vec<&str> = cbw_path.split('.').collect();
    match seg.as_slice() {
        ["encoder", rest @ ..] if !rest.is_empty() => {
            let n = rest.len();
            let mut out = vec!["encoder"];
            for (i, s) in rest.iter().enumerate() {
                let after_downsample = i > 0 && rest[i - 1] == "downsample";
                out.push(match *s {
                    "conv" if after_downsample => "0",
                    "bn" if after_downsample => "1",
                    "gamma" if i + 1 == n => "weight",
                    "beta" if i + 1 == n => "bias",
                    s => s,
                });
            }
            Some(out.join("."))
        }
        ["decoder", kind, j, "conv", p @ ("weight" | "bias")] => {
            let j: usize = j.parse().ok()?;
            match *kind {
                "up0" if j < 5 => Some(format!("decoder.{}.conv.conv.{p}", 2 * j)),
                "up1" if j < 5 => Some(format!("decoder.{}.conv.conv.{p}", 2 * j + 1)),
                "heads" if j < 4 => Some(format!("decoder.{}.conv.{p}", 10 + j)),
                _ => None,
            }
        }
        _ => None,
    }
}

/// The files of a `cbw import monodepth2`.
#[derive(Debug, Clone)]
pub struct ImportFiles<'a> {
    /// `encoder.pth` (or a `cbw export`'s `encoder.safetensors`).
    pub encoder: &'a Path,
    /// `depth.pth` (or `depth.safetensors`).
    pub depth: &'a Path,
    /// `pose_encoder.pth` and `pose.pth`, if given: refused (see [`pose_refusal`]).
    pub pose: Option<(&'a Path, &'a Path)>,
    /// The input size, when the encoder file has none (or to override it).
    pub size: Option<(usize, usize)>,
}

/// What an import wrote.
#[derive(Debug, Clone)]
pub struct ImportSummary {
    /// The checkpoint folder.
    pub checkpoint: PathBuf,
    /// The record written as `import.json`.
    pub record: ImportRecord,
}

/// The encoder and depth files checked to be monodepth2's, with the backbone.
fn read_files(encoder: &Path, depth: &Path) -> Result<(TensorFile, TensorFile, Backbone)> {
    let enc = TensorFile::read(encoder, None)?;
    if !enc.has("encoder.conv1.weight") {
        let hint = if enc.has("decoder.0.conv.conv.weight") {
            "; this is monodepth2's depth decoder: pass it as --depth"
        } else if enc.has("net.0.weight") {
            "; this is monodepth2's pose decoder (pose.pth)"
        } else if enc.has("encoder.encoder.conv1.weight") {
            "; this looks like SC-SfMLearner's DispResNet: use `cbw import sc-sfmlearner`"
        } else {
            ""
        };
        return Err(fail(
            encoder,
            format!(
                "not a monodepth2 encoder: no tensor `encoder.conv1.weight` (the file holds {}); \
                 monodepth2's encoder.pth holds a torchvision ResNet under `encoder.` \
                 (`encoder.conv1.weight`, `encoder.layer1.0.conv1.weight`, ...) and the \
                 entries `height` and `width`{hint}",
                enc.sample_names()
            ),
        ));
    }
    let backbone = detect_backbone(&enc, "encoder.")?;
    let dec = TensorFile::read(depth, None)?;
    if !dec.has("decoder.0.conv.conv.weight") {
        let hint = if dec.has("encoder.conv1.weight") {
            "; this is an encoder: pass it as --encoder"
        } else {
            ""
        };
        return Err(fail(
            depth,
            format!(
                "not a monodepth2 depth decoder: no tensor `decoder.0.conv.conv.weight` (the \
                 file holds {}); monodepth2's depth.pth holds `decoder.0.conv.conv.weight` .. \
                 `decoder.9.conv.conv.bias` and the disparity heads `decoder.10.conv.weight` \
                 ..{hint}",
                dec.sample_names()
            ),
        ));
    }
    Ok((enc, dec, backbone))
}

/// DepthNet with the weights of monodepth2's `encoder.pth` / `depth.pth` (or of a
/// `cbw export`), its backbone found from the tensor shapes; every tensor is checked (missing,
/// shape, left over) with errors naming the file.
pub fn read_depth_net<B: Backend>(
    encoder: &Path,
    depth: &Path,
    device: &B::Device,
) -> Result<(DepthNet<B>, Backbone, TensorFile, Vec<String>)> {
    let (enc, dec, backbone) = read_files(encoder, depth)?;
    let source = |path: &str| {
        let name = torch_name(path)?;
        let file = if name.starts_with("encoder.") {
            &enc
        } else {
            &dec
        };
        Some((file, name))
    };
    let (net, used) = load_depth_net::<B>(backbone, &source, device)?;
    check_leftovers(
        &enc,
        &used,
        |n| n.starts_with("encoder.fc."),
        "cbw's DepthNet encoder",
    )?;
    check_leftovers(
        &dec,
        &used,
        |n| n.starts_with("decoder.13."),
        "cbw's DepthNet decoder",
    )?;
    let mut dropped = Vec::new();
    if enc.has("encoder.fc.weight") {
        dropped.push(
            "encoder.fc.* (torchvision's ImageNet classifier, which the depth network never runs)"
                .to_string(),
        );
    }
    if dec.has("decoder.13.conv.weight") {
        dropped.push(
            "decoder.13.conv.* (the disparity head of scale 3, 1/8 resolution: cbw's decoder \
             has heads at scales 0-2, and no other output depends on it)"
                .to_string(),
        );
    }
    Ok((net, backbone, enc, dropped))
}

/// Why monodepth2's pose network is not imported, from what its files hold (both are read, so
/// a missing or foreign file is reported as such first). Always an error.
pub fn pose_refusal(pose_encoder: &Path, pose: &Path) -> CbwError {
    let enc = match TensorFile::read(pose_encoder, None) {
        Ok(f) => f,
        Err(e) => return e,
    };
    let dec = match TensorFile::read(pose, None) {
        Ok(f) => f,
        Err(e) => return e,
    };
    let Some(conv1) = enc.shape("encoder.conv1.weight") else {
        return fail(
            pose_encoder,
            format!(
                "not a monodepth2 pose encoder: no tensor `encoder.conv1.weight` (the file \
                 holds {})",
                enc.sample_names()
            ),
        );
    };
    let Some(pred) = dec.shape("net.3.weight") else {
        return fail(
            pose,
            format!(
                "not a monodepth2 pose decoder: no tensor `net.3.weight` (the file holds {})",
                dec.sample_names()
            ),
        );
    };
    let channels = conv1.get(1).copied().unwrap_or(0);
    let outputs = pred.first().copied().unwrap_or(0);
    let input = if channels == 6 {
        "a frame pair (6 input channels), run once per reference frame with its output \
         inverted for earlier frames"
            .to_string()
    } else {
        format!(
            "{} stacked frames ({channels} input channels)",
            channels / 3
        )
    };
    CbwError::Invalid(format!(
        "{} + {}: monodepth2's pose network is not imported: it does not map onto cbw's \
         CameraNet. It reads {input} and predicts {} transforms as axis-angle rotation + \
         translation; cbw's RN18 CameraNet reads the whole snippet in one pass (target, then \
         the references: 9 channels for 3 frames, 15 for 5) and predicts Euler angles + \
         translation (SfMLearner's parametrisation), and no choice of weights turns the one \
         into the other. Leave out --pose-encoder and --pose to import the depth network alone \
         (the run's CameraNet then stays untrained)",
        pose_encoder.display(),
        pose.display(),
        outputs / 6
    ))
}

/// `cbw import monodepth2`: writes a cbw run directory `out` from monodepth2's depth network.
pub fn import<B: Backend>(
    files: &ImportFiles<'_>,
    out: &Path,
    device: &B::Device,
) -> Result<ImportSummary> {
    if let Some((pe, p)) = files.pose {
        return Err(pose_refusal(pe, p));
    }
    let (net, backbone, enc, dropped) = read_depth_net::<B>(files.encoder, files.depth, device)?;
    let ((height, width), size_from) = import_size(
        &enc,
        files.size,
        "no `height` and `width` entries (monodepth2's encoder.pth stores the size it was \
         trained at); give the size with --size HxW",
    )?;
    let config = imported_config(height, width, backbone)?;
    let record = ImportRecord {
        source: "monodepth2".into(),
        files: source_files(&[files.encoder, files.depth])?,
        backbone,
        height,
        width,
        size_from,
        dropped,
        depth_note: "the same sigmoid disparity s as monodepth2; cbw's depth 1/(10 s + 0.01) is \
                     monodepth2's 1/(0.01 + 9.99 s) times 0.999 to 1"
            .into(),
        camera_net: "monodepth2's pose network (frame pairs, axis-angle) does not map onto cbw's \
                     CameraNet (whole snippet, Euler angles)"
            .into(),
    };
    let checkpoint = write_run::<B>(out, &config, net, &record, device)?;
    Ok(ImportSummary { checkpoint, record })
}

/// What an export wrote.
#[derive(Debug, Clone)]
pub struct ExportSummary {
    /// `encoder.safetensors` and `depth.safetensors`.
    pub files: Vec<PathBuf>,
    /// The exported network's backbone.
    pub backbone: Backbone,
    /// Its input size.
    pub height: usize,
    /// See `height`.
    pub width: usize,
}

/// torchvision's classifier, which cbw's encoder does not have: `fc` takes the last stage's
/// channels to 1000 ImageNet classes.
const FC_CLASSES: usize = 1000;

struct Entry {
    name: String,
    dtype: safetensors::Dtype,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

fn write_safetensors(path: &Path, entries: &[Entry], meta: HashMap<String, String>) -> Result<()> {
    let views = entries
        .iter()
        .map(|e| {
            safetensors::tensor::TensorView::new(e.dtype, e.shape.clone(), &e.bytes)
                .map(|v| (e.name.clone(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| fail(path, format!("cannot encode a tensor: {e}")))?;
    let bytes = safetensors::serialize(views, Some(meta))
        .map_err(|e| fail(path, format!("cannot encode: {e}")))?;
    crate::io::write_atomic(path, &bytes)
}

/// `cbw export --format safetensors`: the DepthNet of `run_dir`'s newest checkpoint as
/// `out/encoder.safetensors` + `out/depth.safetensors` with monodepth2's names.
///
/// For strict `load_state_dict` into monodepth2's classes the encoder file also holds what
/// torchvision's ResNet has and cbw's encoder does not: `encoder.fc.*` as zeros (the ImageNet
/// classifier; the depth network never runs it) and every BatchNorm's `num_batches_tracked`
/// (0). The decoder holds the three heads cbw has (build monodepth2's `DepthDecoder` with
/// `scales=range(3)`). Metadata: `height`, `width`, `backbone`, `num_layers`, `scales`, and
/// where the weights came from. CameraNet is not exported.
pub fn export<B: Backend>(run_dir: &Path, out: &Path, device: &B::Device) -> Result<ExportSummary> {
    let (config, model) = checkpoint::load_run::<B>(run_dir, device)?;
    let step = checkpoint::latest(run_dir)?
        .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
        .unwrap_or_default();
    let backbone = config.model.backbone;
    let (height, width) = (config.data.height, config.data.width);
    let mut encoder = Vec::new();
    let mut decoder = Vec::new();
    for s in model.depth.collect(None, None, false) {
        let path = s.full_path();
        let name = torch_name(&path)
            .ok_or_else(|| CbwError::Invalid(format!("no monodepth2 name for `{path}` (a bug)")))?;
        let values = super::snapshot_values(&s, &path)?;
        let entry = Entry {
            name: name.clone(),
            dtype: safetensors::Dtype::F32,
            shape: s.shape.to_vec(),
            bytes: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        if name.starts_with("encoder.") {
            if let Some(bn) = name.strip_suffix(".running_mean") {
                encoder.push(Entry {
                    name: format!("{bn}.num_batches_tracked"),
                    dtype: safetensors::Dtype::I64,
                    shape: Vec::new(),
                    bytes: 0i64.to_le_bytes().to_vec(),
                });
            }
            encoder.push(entry);
        } else {
            decoder.push(entry);
        }
    }
    let last = backbone.channels()[4];
    for (name, shape) in [
        ("encoder.fc.weight", vec![FC_CLASSES, last]),
        ("encoder.fc.bias", vec![FC_CLASSES]),
    ] {
        let n: usize = shape.iter().product();
        encoder.push(Entry {
            name: name.into(),
            dtype: safetensors::Dtype::F32,
            shape,
            bytes: vec![0u8; n * 4],
        });
    }
    let layers = match backbone {
        Backbone::Resnet18 => "18",
        Backbone::Resnet50 => "50",
    };
    let common = |extra: &[(&str, String)]| -> HashMap<String, String> {
        let mut m: HashMap<String, String> = [
            ("format", "pt".to_string()),
            ("height", height.to_string()),
            ("width", width.to_string()),
            ("backbone", backbone.name().to_string()),
            ("num_layers", layers.to_string()),
            ("scales", "0,1,2".to_string()),
            (
                "producer",
                format!("cbw {} export", env!("CARGO_PKG_VERSION")),
            ),
            ("source_run", run_dir.display().to_string()),
            ("source_checkpoint", step.clone()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        m.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
        m
    };
    std::fs::create_dir_all(out).map_err(|e| CbwError::io(out, e))?;
    let enc_path = out.join("encoder.safetensors");
    let dec_path = out.join("depth.safetensors");
    write_safetensors(
        &enc_path,
        &encoder,
        common(&[(
            "fc",
            "zeros: cbw's encoder has no ImageNet classifier; present so that strict \
             load_state_dict works, never used for depth"
                .to_string(),
        )]),
    )?;
    write_safetensors(
        &dec_path,
        &decoder,
        common(&[(
            "disparity_to_depth",
            "cbw: depth = 1 / (10 disp + 0.01); monodepth2's disp_to_depth(disp, 0.1, 100) \
             gives 1 / (0.01 + 9.99 disp), 0.999-1 times cbw's"
                .to_string(),
        )]),
    )?;
    Ok(ExportSummary {
        files: vec![enc_path, dec_path],
        backbone,
        height,
        width,
    })
}
