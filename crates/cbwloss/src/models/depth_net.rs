//! DepthNet: a ResNet encoder and the U-Net decoder; multi-scale disparity, depth
//! `1 / (10·x + 0.01)`, and the encoder's max-resolution (stem) features.

use burn::{
    module::Module,
    tensor::{backend::Backend, Device, Tensor},
};
use serde::{Deserialize, Serialize};

use super::{
    depth_decoder::DepthDecoder,
    resnet::{Backbone, ResNet, ResNetConfig},
};
use crate::losses::cbw::resize_bilinear;

/// ImageNet-style input normalisation used by both networks (monodepth2's constants).
pub const INPUT_MEAN: f64 = 0.45;
/// See [`INPUT_MEAN`].
pub const INPUT_STD: f64 = 0.225;

/// Depth from a sigmoid output: `1 / (10·x + 0.01)`, about 0.1 .. 100.
pub fn disparity_to_depth<B: Backend>(sigmoid: Tensor<B, 4>) -> Tensor<B, 4> {
    (sigmoid * 10.0 + 0.01).recip()
}

/// The smallest input side DepthNet takes: the decoder reflection-pads its 1/32-resolution
/// features, which needs at least 2 pixels there.
pub const MIN_INPUT_SIDE: usize = 64;

/// The largest input side DepthNet takes here: a bound on sizes from settings and files
/// (larger is refused before anything is allocated; [`crate::memory`] checks what fits the
/// machine).
pub const MAX_INPUT_SIDE: usize = 16384;

/// Checks that DepthNet can run on `h x w` images (both multiples of 32, at most
/// [`MAX_INPUT_SIDE`], at least
/// [`MIN_INPUT_SIDE`]); the error names the size and the nearest sizes that work.
pub fn check_input_size(h: usize, w: usize) -> crate::Result<()> {
    if h > MAX_INPUT_SIDE || w > MAX_INPUT_SIDE {
        return Err(crate::CbwError::Invalid(format!(
            "DepthNet cannot run on {h}x{w} images: each side may be at most {MAX_INPUT_SIDE} \
             pixels (at that size inference alone takes about 70 GB of memory)"
        )));
    }
    let ok = |v: usize| v >= MIN_INPUT_SIDE && v.is_multiple_of(32);
    if ok(h) && ok(w) {
        return Ok(());
    }
    let fix = |v: usize| (v.div_ceil(32) * 32).max(MIN_INPUT_SIDE);
    Err(crate::CbwError::Invalid(format!(
        "DepthNet cannot run on {h}x{w} images: both sides must be multiples of 32 and at least \
         {MIN_INPUT_SIDE} (e.g. {}x{}); resize the frames (or generate the world at that --size)",
        fix(h),
        fix(w)
    )))
}

/// DepthNet configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthNetConfig {
    /// The encoder.
    pub backbone: Backbone,
}

impl DepthNetConfig {
    /// Builds DepthNet with fresh weights.
    pub fn init<B: Backend>(&self, device: &Device<B>) -> DepthNet<B> {
        let encoder = ResNetConfig {
            backbone: self.backbone,
            in_channels: 3,
        }
        .init(device);
        DepthNet {
            encoder,
            decoder: DepthDecoder::new(self.backbone.channels(), device),
        }
    }
}

/// DepthNet.
#[derive(Module, Debug)]
pub struct DepthNet<B: Backend> {
    /// The ResNet encoder (torchvision names).
    pub encoder: ResNet<B>,
    /// The U-Net decoder.
    pub decoder: DepthDecoder<B>,
}

/// What DepthNet returns for a batch of images.
#[derive(Debug, Clone)]
pub struct DepthOutput<B: Backend> {
    /// Sigmoid disparities per scale, finest first: `[B, 1, H/2^s, W/2^s]`.
    pub disparities: Vec<Tensor<B, 4>>,
    /// The encoder's max-resolution features (the stem), `[B, 64, H/2, W/2]`.
    pub features: Tensor<B, 4>,
}

impl<B: Backend> DepthOutput<B> {
    /// Depth per scale, each upsampled (bilinearly, on disparity) to `(h, w)`: `S × [B, 1, h, w]`.
    pub fn depths_at(&self, h: usize, w: usize) -> Vec<Tensor<B, 4>> {
        self.disparities
            .iter()
            .map(|d| disparity_to_depth(resize_bilinear(d.clone(), h, w)))
            .collect()
    }

    /// The finest depth, `[B, 1, H, W]`.
    pub fn depth(&self) -> Tensor<B, 4> {
        disparity_to_depth(self.disparities[0].clone())
    }
}

impl<B: Backend> DepthNet<B> {
    /// `images`: `[B, 3, H, W]` in [0, 1], `H` and `W` multiples of 32.
    pub fn forward(&self, images: Tensor<B, 4>) -> DepthOutput<B> {
        let x = (images - INPUT_MEAN) / INPUT_STD;
        let features = self.encoder.forward(x);
        let disparities = self.decoder.forward(&features);
        let [stem, ..] = features;
        DepthOutput {
            disparities,
            features: stem,
        }
    }
}

/// Loads torchvision-named ResNet weights (`conv1.weight`, `bn1.running_mean`,
/// `layer1.0.downsample.0.weight`, ...) into DepthNet's encoder from a `.safetensors` or
/// `.pth`/`.pt` file (a monodepth2-style `encoder.` prefix is accepted too). The classifier
/// (`fc.*`) and `num_batches_tracked` are ignored; any missing tensor, any other unexpected
/// tensor, or a shape mismatch is an error naming the file and the tensors.
pub fn load_encoder_weights<B: Backend>(
    mut net: DepthNet<B>,
    path: &std::path::Path,
    _device: &Device<B>,
) -> crate::Result<DepthNet<B>> {
    use burn_store::{ModuleSnapshot, PyTorchToBurnAdapter, PytorchStore, SafetensorsStore};
    let fail = |message: String| crate::CbwError::Checkpoint {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(fail("no such weights file".into()));
    }
    let remaps = [
        (r"^encoder\.", ""),
        (r"\.downsample\.0\.", ".downsample.conv."),
        (r"\.downsample\.1\.", ".downsample.bn."),
    ];
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let result = match ext.as_str() {
        "safetensors" => {
            let mut store = SafetensorsStore::from_file(path)
                .with_from_adapter(PyTorchToBurnAdapter)
                .allow_partial(true);
            for (from, to) in remaps {
                store = store.with_key_remapping(from, to);
            }
            net.encoder
                .load_from(&mut store)
                .map_err(|e| fail(e.to_string()))?
        }
        "pth" | "pt" => {
            let mut store = PytorchStore::from_file(path).allow_partial(true);
            for (from, to) in remaps {
                store = store.with_key_remapping(from, to);
            }
            net.encoder
                .load_from(&mut store)
                .map_err(|e| fail(e.to_string()))?
        }
        _ => return Err(fail("expected a .safetensors, .pth or .pt file".into())),
    };
    // BatchNorm's `weight`/`bias` are applied under burn's names `gamma`/`beta` (the adapter's
    // alternative names) but still listed as unused under the PyTorch names.
    let applied_as = |k: &str| {
        let burn_name = k
            .strip_suffix(".weight")
            .map(|p| format!("{p}.gamma"))
            .or_else(|| k.strip_suffix(".bias").map(|p| format!("{p}.beta")));
        burn_name.is_some_and(|n| result.applied.contains(&n))
    };
    let ignorable =
        |k: &str| k.starts_with("fc.") || k.ends_with("num_batches_tracked") || applied_as(k);
    let unused: Vec<&String> = result.unused.iter().filter(|k| !ignorable(k)).collect();
    if !result.errors.is_empty() {
        return Err(fail(format!("cannot apply tensors: {:?}", result.errors)));
    }
    if !result.missing.is_empty() {
        let names: Vec<&str> = result
            .missing
            .iter()
            .take(5)
            .map(|(k, _)| k.as_str())
            .collect();
        return Err(fail(format!(
            "{} encoder tensors missing (e.g. {}); is this a torchvision ResNet of the configured depth?",
            result.missing.len(),
            names.join(", ")
        )));
    }
    if !unused.is_empty() {
        let names: Vec<&str> = unused.iter().take(5).map(|k| k.as_str()).collect();
        return Err(fail(format!(
            "{} unexpected tensors (e.g. {}); is this a torchvision ResNet of the configured depth?",
            unused.len(),
            names.join(", ")
        )));
    }
    tracing::info!(
        "loaded {} encoder tensors from {}",
        result.applied.len(),
        path.display()
    );
    Ok(net)
}
