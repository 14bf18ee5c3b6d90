//! The networks (SPEC §3): DepthNet (ResNet encoder + U-Net decoder) and CameraNet (PN7,
//! PN7 with GroupNorm, ResNet-18 pose encoder).

pub mod depth_decoder;
pub mod depth_net;
pub mod pose_net;
pub mod resnet;

pub use depth_net::{disparity_to_depth, DepthNet, DepthNetConfig, DepthOutput};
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

/// Whether a tensor holds a NaN or an infinity (`x - x` is NaN exactly there; one reduction).
pub fn has_non_finite<B: burn::tensor::backend::Backend, const D: usize>(
    t: burn::tensor::Tensor<B, D>,
) -> bool {
    crate::host_values((t.clone() - t).sum())
        .map(|v| v.first().is_none_or(|x| !x.is_finite()))
        .unwrap_or(true)
}

/// The module path of the first parameter (or BatchNorm statistic) holding a NaN or an
/// infinity, if any: tells a non-finite loss caused by the weights (a previous update) from one
/// produced by the forward pass.
pub fn first_non_finite_param<B: burn::tensor::backend::Backend, M: burn::module::Module<B>>(
    module: &M,
) -> Option<String> {
    struct Find {
        path: Vec<String>,
        found: Option<String>,
    }
    impl<B: burn::tensor::backend::Backend> burn::module::ModuleVisitor<B> for Find {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            if self.found.is_some() {
                return;
            }
            if has_non_finite(param.val()) {
                self.found = Some(self.path.join("."));
            }
        }
    }
    let mut f = Find {
        path: Vec::new(),
        found: None,
    };
    module.visit(&mut f);
    f.found
}

/// One 1-element reduction of each of `module`'s gradients in `grads` (flattened to 1-D), with
/// the parameter's module path, in visiting order; nothing is read from the device.
fn grad_reductions<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
    grads: &burn::optim::GradientsParams,
    reduce: fn(GradVector<B>) -> GradVector<B>,
) -> Vec<(String, GradVector<B>)> {
    struct Reduce<'a, B: burn::tensor::backend::AutodiffBackend> {
        path: Vec<String>,
        grads: &'a burn::optim::GradientsParams,
        reduce: fn(GradVector<B>) -> GradVector<B>,
        out: Vec<(String, GradVector<B>)>,
    }
    impl<B: burn::tensor::backend::AutodiffBackend> burn::module::ModuleVisitor<B> for Reduce<'_, B> {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            if let Some(g) = self.grads.get::<B::InnerBackend, D>(param.id) {
                let flat: GradVector<B> = g.reshape([-1]);
                self.out.push((self.path.join("."), (self.reduce)(flat)));
            }
        }
    }
    let mut r = Reduce::<B> {
        path: Vec::new(),
        grads,
        reduce,
        out: Vec::new(),
    };
    module.visit(&mut r);
    r.out
}

/// A gradient flattened to 1-D, or a reduction of one, on the inner backend.
type GradVector<B> =
    burn::tensor::Tensor<<B as burn::tensor::backend::AutodiffBackend>::InnerBackend, 1>;

/// The module paths of the parameters whose gradient holds a NaN or an infinity.
///
/// Reads one number back from the device when all is well: the sum of every gradient's sum
/// (non-finite exactly when some element is, barring an overflow past f32::MAX); only then are
/// the per-parameter sums read to name the culprits. The trainer calls it only when
/// [`global_grad_norm`] found no finite norm.
pub fn non_finite_grads<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
    grads: &burn::optim::GradientsParams,
) -> Vec<String> {
    let finite = |t: GradVector<B>| {
        crate::host_values(t)
            .map(|v| v.first().is_some_and(|x| x.is_finite()))
            .unwrap_or(false)
    };
    let sums = grad_reductions(module, grads, |g| g.sum());
    let total = sums.iter().map(|(_, s)| s.clone()).reduce(|a, b| a + b);
    if total.is_none_or(finite) {
        return Vec::new();
    }
    sums.into_iter()
        .filter(|(_, s)| !finite(s.clone()))
        .map(|(p, _)| p)
        .collect()
}

/// The L2 norm of all of `module`'s gradients in `grads` taken together (one read from the
/// device). `None` when there is none or the norm is not finite. A finite norm means every
/// element is finite and, since each element is then below sqrt(f32::MAX), that no sum of
/// [`non_finite_grads`] overflows either: it would find nothing.
pub fn global_grad_norm<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
    grads: &burn::optim::GradientsParams,
) -> Option<f64> {
    let total = grad_reductions(module, grads, |g| (g.clone() * g).sum())
        .into_iter()
        .map(|(_, s)| s)
        .reduce(|a, b| a + b)?;
    let squares = crate::host_values(total).ok()?.first().copied()?;
    let norm = f64::from(squares).sqrt();
    norm.is_finite().then_some(norm)
}

/// Multiplies every one of `module`'s gradients in `grads` by `factor`.
pub fn scale_grads<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
    grads: &mut burn::optim::GradientsParams,
    factor: f32,
) {
    struct Scale<'a> {
        grads: &'a mut burn::optim::GradientsParams,
        factor: f32,
    }
    impl<B: burn::tensor::backend::AutodiffBackend> burn::module::ModuleVisitor<B> for Scale<'_> {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            if let Some(g) = self.grads.remove::<B::InnerBackend, D>(param.id) {
                self.grads.register(param.id, g.mul_scalar(self.factor));
            }
        }
    }
    module.visit(&mut Scale { grads, factor });
}

/// Moves every one of `module`'s gradients out of `grads` into a new set (to step a part of a
/// model at its own learning rate).
pub fn take_grads<B: burn::tensor::backend::AutodiffBackend, M: burn::module::Module<B>>(
    module: &M,
    grads: &mut burn::optim::GradientsParams,
) -> burn::optim::GradientsParams {
    struct Take<'a> {
        from: &'a mut burn::optim::GradientsParams,
        to: burn::optim::GradientsParams,
    }
    impl<B: burn::tensor::backend::AutodiffBackend> burn::module::ModuleVisitor<B> for Take<'_> {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<B, D>>,
        ) {
            if let Some(g) = self.from.remove::<B::InnerBackend, D>(param.id) {
                self.to.register(param.id, g);
            }
        }
    }
    let mut take = Take {
        from: grads,
        to: burn::optim::GradientsParams::new(),
    };
    module.visit(&mut take);
    take.to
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
