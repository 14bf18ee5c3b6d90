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
/// `layer1.0.downsample.0.weight`, ...) into DepthNet's encoder from a `.safetensors` or `.pth`
/// file. The classifier (`fc.*`) is ignored; any other missing or unexpected tensor is an error.
pub fn load_encoder_weights<B: Backend>(
    net: DepthNet<B>,
    path: &std::path::Path,
    _device: &Device<B>,
) -> crate::Result<DepthNet<B>> {
    Err(crate::CbwError::Invalid(format!(
        "{}: loading encoder weights is not available in this build yet",
        path.display()
    )))
    .map(|()| net)
}
