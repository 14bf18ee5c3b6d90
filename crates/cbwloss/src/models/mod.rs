//! The networks (SPEC §3): DepthNet (ResNet encoder + U-Net decoder) and CameraNet (PN7,
//! PN7 with GroupNorm, ResNet-18 pose encoder).

pub mod depth_decoder;
pub mod depth_net;
pub mod fast;
pub mod pose_net;
pub mod resnet;

pub use depth_net::{disparity_to_depth, DepthNet, DepthNetConfig, DepthOutput};
pub use fast::FastDepthNet;
pub use pose_net::{CameraNet, CameraNetConfig, PoseInit, PoseNetKind, POSE_SCALE};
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

/// Counts trainable parameters (BatchNorm running statistics are state, not parameters —
/// burn's `num_params` counts them too). Needs an autodiff backend to tell them apart.
pub fn trainable_params<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
) -> usize {
    struct Count(usize);
    impl<B: burn::tensor::backend::AutodiffBackend> burn::module::ModuleVisitor<B> for Count {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            let t = param.val();
            if t.is_require_grad() {
                self.0 += t.shape().num_elements();
            }
        }
    }
    let mut c = Count(0);
    module.visit(&mut c);
    c.0
}

/// ELU (α = 1) with a gradient that stays finite for large inputs: `relu(x) + exp(min(x, 0)) - 1`.
///
/// burn's `activation::elu` evaluates `exp(x)` everywhere and masks afterwards, so for an input
/// above ~88 the forward value is right but the backward pass multiplies a zero gradient by
/// `exp(x) = inf` and returns NaN. That is what stopped training once decoder activations grew.
///
/// On the CPU backends one fused op ([`crate::kernels::elu`]); [`elu_reference`] is the composed
/// path every other backend takes.
pub fn elu<B: burn::tensor::backend::Backend, const D: usize>(
    x: burn::tensor::Tensor<B, D>,
) -> burn::tensor::Tensor<B, D> {
    match crate::kernels::elu::try_elu(x) {
        Ok(y) => y,
        Err(x) => elu_reference(x),
    }
}

/// [`elu`] composed from burn's tensor ops (any backend).
pub fn elu_reference<B: burn::tensor::backend::Backend, const D: usize>(
    x: burn::tensor::Tensor<B, D>,
) -> burn::tensor::Tensor<B, D> {
    burn::tensor::activation::relu(x.clone()) + x.clamp_max(0.0).exp() - 1.0
}
