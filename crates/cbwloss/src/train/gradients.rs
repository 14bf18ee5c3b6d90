//! Gradient and parameter checks of the training step: the global gradient norm (and its
//! clipping), non-finite gradients and parameters named by their module paths, and CameraNet's
//! gradients taken apart for its own learning rate.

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
