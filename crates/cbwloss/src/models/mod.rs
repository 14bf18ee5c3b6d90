//! The networks (SPEC §3): DepthNet (ResNet encoder + U-Net decoder) and CameraNet (PN7,
//! PN7 with GroupNorm, ResNet-18 pose encoder).

pub mod depth_decoder;
pub mod depth_net;
pub mod pose_net;
pub mod resnet;

pub use depth_net::{disparity_to_depth, DepthNet, DepthNetConfig, DepthOutput};
pub use pose_net::{CameraNet, CameraNetConfig, PoseNetKind, POSE_SCALE};
pub use resnet::{Backbone, ResNet, ResNetConfig};

use burn::nn::{
    conv::{Conv2d, Conv2dConfig},
    PaddingConfig2d,
};
use burn::tensor::backend::Backend;

/// A `k x k` convolution with zero padding `pad` on every side.
pub(crate) fn conv<B: Backend>(
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
    device: &burn::tensor::Device<B>,
) -> Conv2d<B> {
    Conv2dConfig::new([c_in, c_out], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .init(device)
}
