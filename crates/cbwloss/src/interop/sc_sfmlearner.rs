//! SC-SfMLearner's checkpoints (Bian et al., NeurIPS 2019 / IJCV 2021;
//! github.com/JiawangBian/SC-SfMLearner-Release): `cbw import sc-sfmlearner`.
//!
//! Its training saves `dispnet_*.pth.tar` and `exp_pose_*.pth.tar`, each
//! `torch.save({"epoch": N, "state_dict": net.state_dict()})`:
//! - `dispnet` is `DispResNet`: monodepth2's `ResnetEncoder` (ResNet-18 or -50) and
//!   `DepthDecoder` as the fields `encoder` and `decoder`, so its keys are monodepth2's under one
//!   more prefix (`encoder.encoder.conv1.weight`, `decoder.decoder.0.conv.conv.weight`). It
//!   normalises the image outside the network with the same `(x - 0.45) / 0.225`, and its
//!   output is the disparity `10 σ + 0.01`, depth `1 / (10 σ + 0.01)`: exactly cbw's
//!   DepthNet, depth included. Its fourth head (scale 3) is dropped as for monodepth2. The
//!   checkpoint does not store the training size: `--size` gives it (its KITTI models: 256x832).
//! - `exp_pose` is `PoseResNet`: a ResNet-18 over a frame *pair* (6 channels) and the same pose
//!   decoder as cbw's RN18 CameraNet, with cbw's parametrisation (translation then Euler angles,
//!   scaled by 0.01). It still does not map: it sees one pair per pass, cbw's CameraNet the
//!   whole snippet at once, and one network over the stacked snippet cannot compute two
//!   independent pair functions with the same widths. `--exp-pose` is refused.
//! - SC-SfMLearner's first release used SfMLearner's `DispNetS` (a plain conv encoder-decoder,
//!   `conv1.0.weight` .. `predict_disp1.weight`): not cbw's architecture; refused, naming it.

use std::path::Path;

use burn::tensor::backend::Backend;

use super::{
    check_leftovers, detect_backbone, fail, import_size, imported_config, load_depth_net,
    monodepth2::{torch_name, ImportSummary},
    source_files, write_run, ImportRecord, TensorFile,
};
use crate::{
    error::{CbwError, Result},
    models::{Backbone, DepthNet},
};

/// Reads a checkpoint's state dict: under `state_dict` as SC-SfMLearner saves it, or at the top
/// level (a bare `state_dict()`). Returns the file and the key prefix in front of its names
/// (`module.` when it was saved from a `DataParallel`).
fn read_state_dict(path: &Path) -> Result<(TensorFile, String)> {
    let file = match TensorFile::read(path, Some("state_dict")) {
        Ok(f) if !f.is_empty() => f,
        // No `state_dict` entry: a bare state dict, read from the top.
        _ if path.is_file() => TensorFile::read(path, None)?,
        other => other?,
    };
    let prefix = if file.names().next().is_some() && file.names().all(|n| n.starts_with("module."))
    {
        "module.".to_string()
    } else {
        String::new()
    };
    Ok((file, prefix))
}

/// DepthNet with the weights of an SC-SfMLearner `dispnet` checkpoint, its backbone found from
/// the tensor shapes; returns the file (for its entries) and what was dropped.
pub fn read_depth_net<B: Backend>(
    dispnet: &Path,
    device: &B::Device,
) -> Result<(DepthNet<B>, Backbone, TensorFile, Vec<String>)> {
    let (file, p) = read_state_dict(dispnet)?;
    let conv1 = format!("{p}encoder.encoder.conv1.weight");
    if !file.has(&conv1) {
        let hint = if file.has(&format!("{p}conv1.0.weight"))
            || file.names().any(|n| n.contains("predict_disp"))
        {
            "; this is SfMLearner's DispNetS (a plain convolutional encoder-decoder, used by \
             SC-SfMLearner's first release), which is not cbw's DepthNet and cannot be imported"
        } else if file.has(&format!("{p}encoder.conv1.weight")) {
            "; this looks like monodepth2's encoder.pth: use `cbw import monodepth2`"
        } else {
            ""
        };
        return Err(fail(
            dispnet,
            format!(
                "not an SC-SfMLearner DispResNet checkpoint: no tensor `{conv1}` (the file holds \
                 {}); its dispnet checkpoints hold `state_dict` with `encoder.encoder.*` (a \
                 torchvision ResNet) and `decoder.decoder.*`{hint}",
                file.sample_names()
            ),
        ));
    }
    let backbone = detect_backbone(&file, &format!("{p}encoder.encoder."))?;
    // DispResNet's `encoder` / `decoder` fields in front of monodepth2's names.
    let source = |path: &str| {
        let field = path.split('.').next()?;
        Some((&file, format!("{p}{field}.{}", torch_name(path)?)))
    };
    let (net, used) = load_depth_net::<B>(backbone, &source, device)?;
    let fc = format!("{p}encoder.encoder.fc.");
    let head3 = format!("{p}decoder.decoder.13.");
    check_leftovers(
        &file,
        &used,
        |n| n.starts_with(&fc) || n.starts_with(&head3),
        "cbw's DepthNet",
    )?;
    let mut dropped = Vec::new();
    if file.names().any(|n| n.starts_with(&fc)) {
        dropped.push(format!(
            "{fc}* (torchvision's ImageNet classifier, never run)"
        ));
    }
    if file.names().any(|n| n.starts_with(&head3)) {
        dropped.push(format!(
            "{head3}* (the disparity head of scale 3: cbw has scales 0-2, and no other output \
             depends on it)"
        ));
    }
    Ok((net, backbone, file, dropped))
}

/// Why SC-SfMLearner's pose network is not imported (the file is read first, so a missing or
/// foreign one is reported as such). Always an error.
pub fn pose_refusal(exp_pose: &Path) -> CbwError {
    let (file, p) = match read_state_dict(exp_pose) {
        Ok(f) => f,
        Err(e) => return e,
    };
    let channels = file
        .shape(&format!("{p}encoder.encoder.conv1.weight"))
        .and_then(|s| s.get(1).copied());
    let Some(channels) = channels else {
        return fail(
            exp_pose,
            format!(
                "not an SC-SfMLearner PoseResNet checkpoint: no tensor \
                 `encoder.encoder.conv1.weight` (the file holds {})",
                file.sample_names()
            ),
        );
    };
    CbwError::Invalid(format!(
        "{}: SC-SfMLearner's pose network is not imported: it does not map onto cbw's CameraNet. \
         Its decoder and its pose vector (translation, Euler angles, x 0.01) are cbw's RN18 \
         CameraNet's, but it reads one frame pair per pass ({channels} input channels) while \
         cbw's reads the whole snippet at once (9 channels for 3 frames, 15 for 5) and predicts \
         every reference's pose from it; one network over the stacked snippet cannot compute \
         the pair network's independent per-pair outputs. Leave out --exp-pose to import the \
         depth network alone (the run's CameraNet then stays untrained)",
        exp_pose.display()
    ))
}

/// `cbw import sc-sfmlearner`: writes a cbw run directory `out` from a `dispnet` checkpoint.
pub fn import<B: Backend>(
    dispnet: &Path,
    exp_pose: Option<&Path>,
    size: Option<(usize, usize)>,
    out: &Path,
    device: &B::Device,
) -> Result<ImportSummary> {
    if let Some(p) = exp_pose {
        return Err(pose_refusal(p));
    }
    let (net, backbone, file, dropped) = read_depth_net::<B>(dispnet, device)?;
    let ((height, width), size_from) = import_size(
        &file,
        size,
        "SC-SfMLearner's checkpoints do not store the size the network was trained at: give \
         it with --size HxW (its KITTI models: 256x832)",
    )?;
    let config = imported_config(height, width, backbone)?;
    let record = ImportRecord {
        source: "sc-sfmlearner".into(),
        files: source_files(&[dispnet])?,
        backbone,
        height,
        width,
        size_from,
        dropped,
        depth_note: "SC-SfMLearner's depth 1/(10 s + 0.01) for the sigmoid s is cbw's: the same \
                     depth"
            .into(),
        camera_net: "SC-SfMLearner's pose network reads frame pairs; cbw's CameraNet the whole \
                     snippet"
            .into(),
    };
    let checkpoint = write_run::<B>(out, &config, net, &record, device)?;
    Ok(ImportSummary { checkpoint, record })
}
