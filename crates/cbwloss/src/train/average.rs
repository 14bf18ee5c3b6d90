//! An exponential moving average of the trained weights (Polyak averaging), for evaluation:
//! with a large learning rate and small batches the weights of one step swing from test point
//! to test point; their average over the last ~1/(1 - decay) steps does not.

use std::collections::HashMap;

use burn::{
    module::{AutodiffModule, Module, ModuleMapper, ModuleVisitor, Param, ParamId},
    tensor::{
        backend::{AutodiffBackend, Backend},
        Tensor,
    },
};

use super::CbwModel;

/// The average of a run's weights: after update `t` (0-based), `avg ← d·avg + (1 - d)·w` with
/// `d = min(decay, (1 + t) / (10 + t))`, so the first updates are not dominated by the
/// initial weights. Every float tensor of the model is averaged, BatchNorm's running
/// statistics included (re-estimate those for the averaged weights with
/// [`super::recalibrate_batch_norm`]).
#[derive(Debug, Clone)]
pub struct WeightAverage<B: AutodiffBackend> {
    /// The averaged networks (without autodiff); `None` only inside [`WeightAverage::update`].
    model: Option<CbwModel<B::InnerBackend>>,
    decay: f64,
}

impl<B: AutodiffBackend> WeightAverage<B> {
    /// An average that starts at `model`'s current weights.
    pub fn start(model: &CbwModel<B>, decay: f64) -> Self {
        Self {
            model: Some(model.valid()),
            decay,
        }
    }

    /// An average loaded from a checkpoint (`average.mpk`).
    pub fn resume(model: CbwModel<B::InnerBackend>, decay: f64) -> Self {
        Self {
            model: Some(model),
            decay,
        }
    }

    /// The decay of update `t` (0-based).
    pub fn decay_at(&self, t: usize) -> f64 {
        self.decay.min((1 + t) as f64 / (10 + t) as f64)
    }

    /// Folds `model`'s current weights in, as update `t`.
    pub fn update(&mut self, model: &CbwModel<B>, t: usize) {
        let mut current = Collect::<B::InnerBackend>(HashMap::new());
        model.visit(&mut current);
        let d = self.decay_at(t);
        // Taken out, so that the average's buffers are not shared and the blend writes into
        // them.
        if let Some(avg) = self.model.take() {
            self.model = Some(avg.map(&mut Blend {
                current: current.0,
                d,
            }));
        }
    }

    /// The averaged networks.
    pub fn model(&self) -> &CbwModel<B::InnerBackend> {
        self.model
            .as_ref()
            .expect("the average is only taken out during an update")
    }

    /// Replaces the averaged networks (e.g. with their BatchNorm statistics re-estimated).
    pub fn set_model(&mut self, model: CbwModel<B::InnerBackend>) {
        self.model = Some(model);
    }

    /// The averaged networks on the autodiff backend (e.g. for
    /// [`super::recalibrate_batch_norm`]).
    pub fn autodiff_model(&self) -> CbwModel<B> {
        CbwModel::from_inner(self.model().clone())
    }
}

/// Every float tensor of an autodiff model, flattened, on the inner backend, by parameter id.
struct Collect<I: Backend>(HashMap<ParamId, Tensor<I, 1>>);

impl<B: AutodiffBackend> ModuleVisitor<B> for Collect<B::InnerBackend> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let t = param.val().inner();
        let n = t.shape().num_elements();
        self.0.insert(param.id, t.reshape([n]));
    }
}

/// `avg ← d·avg + (1 - d)·w` for every tensor whose id is in `current`.
struct Blend<I: Backend> {
    current: HashMap<ParamId, Tensor<I, 1>>,
    d: f64,
}

impl<I: Backend> ModuleMapper<I> for Blend<I> {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<I, D>>) -> Param<Tensor<I, D>> {
        let (id, avg, mapper) = param.consume();
        let value = match self.current.get(&id) {
            Some(w) => {
                let w = w.clone().reshape(avg.dims());
                crate::kernels::adamw::blend(avg, w, self.d)
            }
            None => avg,
        };
        Param::from_mapped_value(id, value, mapper)
    }
}
