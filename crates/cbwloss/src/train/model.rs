//! The jointly trained model (DepthNet + CameraNet) and the forward pass of the loss.

use burn::{
    module::{Module, ModuleVisitor, Param, RunningState},
    nn::BatchNorm,
    tensor::{
        backend::{AutodiffBackend, Backend},
        Device, Tensor,
    },
};

use crate::{
    config::{Config, InversePose},
    data::batch::DeviceBatch,
    geometry::{invert_pose, pose_vec_to_mat},
    losses::{CbwLoss, LossInputs, LossOutput},
    models::{CameraNet, CameraNetConfig, DepthNet, DepthNetConfig},
};

/// DepthNet and CameraNet, optimised together.
#[derive(Module, Debug)]
pub struct CbwModel<B: Backend> {
    /// DepthNet.
    pub depth: DepthNet<B>,
    /// CameraNet.
    pub camera: CameraNet<B>,
}

/// Reads every float parameter, which makes burn draw the lazily initialised ones.
struct DrawNow;

impl<B: Backend> ModuleVisitor<B> for DrawNow {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
        let _ = param.val();
    }
}

/// Serialises seeded initialisations: a backend's RNG may be global (the patched CPU backend's
/// is per thread, vendor/patches row 18; others' are not), so two models initialised at once
/// (threads, parallel tests) would otherwise interleave their draws.
static SEEDED_INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl<B: Backend> CbwModel<B> {
    /// Fresh networks drawn from the backend RNG seeded with `seed`; the same seed gives the
    /// same weights, whatever else runs concurrently.
    pub fn init_seeded(config: &Config, device: &Device<B>, seed: u64) -> Self {
        let _guard = SEEDED_INIT.lock().unwrap_or_else(|e| e.into_inner());
        B::seed(device, seed);
        let model = Self::init(config, device);
        // burn draws a parameter's initial values when it is first read, not when the module
        // is built; read every one now, under the lock and right after seeding, so that the
        // weights depend on the seed alone (not on what else draws from the RNG before the
        // first forward pass), and so that clones share the weights rather than each drawing
        // its own.
        model.visit(&mut DrawNow);
        model
    }

    /// Fresh networks for a configuration (from the backend RNG's current state).
    pub fn init(config: &Config, device: &Device<B>) -> Self {
        Self {
            depth: DepthNetConfig {
                backbone: config.model.backbone,
            }
            .init(device),
            camera: CameraNetConfig {
                kind: config.model.pose_net,
                num_refs: config.num_refs(),
                init: config.model.pose_init,
            }
            .init(device),
        }
    }
}

impl<B: Backend> CbwModel<B> {
    /// Every BatchNorm of both networks: DepthNet's encoder, then CameraNet's (RN18 only).
    pub fn batch_norms_mut(&mut self) -> Vec<&mut BatchNorm<B>> {
        let mut out = self.depth.encoder.batch_norms_mut();
        out.extend(self.camera.batch_norms_mut());
        out
    }
}

/// A copy of `model` whose BatchNorm running statistics are re-estimated with its current
/// weights: the plain average of the batch statistics over `batches` (each batch's network
/// input through DepthNet, all its frames at once as in training, and through CameraNet),
/// instead of the exponential average that training leaves, taken over earlier weights
/// ("precise BN", Wu & Johnson 2021). `model` itself, whose running statistics the copy no
/// longer shares, is unchanged. Needs an autodiff backend (BatchNorm uses batch statistics
/// only there); with no batches, or no BatchNorm, the copy keeps the statistics it had.
pub fn recalibrate_batch_norm<B: AutodiffBackend>(
    model: &CbwModel<B>,
    batches: &[DeviceBatch<B>],
    inverse: InversePose,
) -> CbwModel<B> {
    let mut copy = model.clone();
    let momenta: Vec<f64> = copy
        .batch_norms_mut()
        .iter()
        .map(|bn| bn.momentum)
        .collect();
    if batches.is_empty() || momenta.is_empty() {
        return copy;
    }
    for bn in copy.batch_norms_mut() {
        // A clone shares its running statistics' storage: give the copy its own.
        bn.running_mean = RunningState::from_record(bn.running_mean.clone().into_record());
        bn.running_var = RunningState::from_record(bn.running_var.clone().into_record());
    }
    for (k, batch) in batches.iter().enumerate() {
        // Momentum 1/(k+1): after batch k the statistic is the mean over batches 0..=k.
        for bn in copy.batch_norms_mut() {
            bn.momentum = 1.0 / (k + 1) as f64;
        }
        let (tgt, refs) = batch.network_input();
        let mut all = vec![tgt.clone()];
        all.extend(refs.iter().cloned());
        let _ = copy.depth.forward(Tensor::cat(all, 0));
        if !copy.camera.batch_norms_mut().is_empty() {
            let _ = predict_poses(&copy.camera, tgt, refs, inverse);
        }
    }
    for (bn, m) in copy.batch_norms_mut().into_iter().zip(momenta) {
        bn.momentum = m;
    }
    copy
}

/// The poses of a batch in both directions.
#[derive(Debug, Clone)]
pub struct PoseOutput<B: Backend> {
    /// CameraNet's pose vectors, `[B, N_ref, 6]`.
    pub vectors: Tensor<B, 3>,
    /// `T_tgt_to_ref` per reference, `N_ref × [B, 3, 4]`.
    pub tgt_to_ref: Vec<Tensor<B, 3>>,
    /// `T_ref_to_tgt` per reference, `N_ref × [B, 3, 4]`.
    pub ref_to_tgt: Vec<Tensor<B, 3>>,
}

/// Runs CameraNet on a snippet batch and derives both directions.
///
/// `Computed` inverts `T_tgt_to_ref` in closed form; `Predicted` runs CameraNet a second time
/// (one batched pass) with each reference as the anchor, `[ref_i, tgt, other refs]`, and takes
/// its first output as `T_ref_i_to_tgt`.
pub fn predict_poses<B: Backend>(
    camera: &CameraNet<B>,
    tgt: &Tensor<B, 4>,
    refs: &[Tensor<B, 4>],
    inverse: InversePose,
) -> PoseOutput<B> {
    let [b, ..] = tgt.dims();
    let n = refs.len();
    let mut stack = vec![tgt.clone()];
    stack.extend(refs.iter().cloned());
    let vectors = camera.forward(Tensor::cat(stack, 1)); // [B, N, 6]
    let tgt_to_ref: Vec<_> = (0..n)
        .map(|i| pose_vec_to_mat(vectors.clone().narrow(1, i, 1).reshape([b, 6])))
        .collect();
    let ref_to_tgt = match inverse {
        InversePose::Computed => tgt_to_ref.iter().map(|t| invert_pose(t.clone())).collect(),
        InversePose::Predicted => {
            let anchored: Vec<Tensor<B, 4>> = (0..n)
                .map(|i| {
                    let mut s = vec![refs[i].clone(), tgt.clone()];
                    s.extend(
                        refs.iter()
                            .enumerate()
                            .filter(|(j, _)| *j != i)
                            .map(|(_, r)| r.clone()),
                    );
                    Tensor::cat(s, 1)
                })
                .collect();
            let out = camera.forward(Tensor::cat(anchored, 0)); // [N·B, N, 6]
            (0..n)
                .map(|i| {
                    pose_vec_to_mat(
                        out.clone()
                            .narrow(0, i * b, b)
                            .narrow(1, 0, 1)
                            .reshape([b, 6]),
                    )
                })
                .collect()
        }
    };
    PoseOutput {
        vectors,
        tgt_to_ref,
        ref_to_tgt,
    }
}

/// What one forward pass of training computes.
#[derive(Debug, Clone)]
pub struct ForwardPass<B: Backend> {
    /// The loss terms (and maps, when the loss collects them).
    pub loss: LossOutput<B>,
    /// The target's finest depth, `[B, 1, H, W]`.
    pub tgt_depth: Tensor<B, 4>,
    /// The poses in both directions.
    pub poses: PoseOutput<B>,
}

/// The loss of one batch: DepthNet (on the target, and on the references when an active term
/// needs them, in one batched pass), CameraNet, then every active CbwLoss term.
pub fn forward_loss<B: Backend>(
    model: &CbwModel<B>,
    batch: &DeviceBatch<B>,
    loss: &CbwLoss,
    inverse: InversePose,
) -> ForwardPass<B> {
    let (net_tgt, net_refs) = batch.network_input();
    let poses = predict_poses(&model.camera, net_tgt, net_refs, inverse);
    forward_loss_given_poses(model, batch, loss, poses)
}

/// [`forward_loss`] with the poses given (e.g. ground truth, for diagnosing the depth alone):
/// DepthNet runs as in [`forward_loss`], CameraNet does not run.
pub fn forward_loss_given_poses<B: Backend>(
    model: &CbwModel<B>,
    batch: &DeviceBatch<B>,
    loss: &CbwLoss,
    poses: PoseOutput<B>,
) -> ForwardPass<B> {
    let [b, _, h, w] = batch.tgt.dims();
    let n = batch.refs.len();
    let with_refs = loss.weights.needs_reference_depth();
    // The networks see the (possibly colour-jittered) input; the losses the clean frames.
    let (net_tgt, net_refs) = batch.network_input();
    let input = if with_refs {
        let mut all = vec![net_tgt.clone()];
        all.extend(net_refs.iter().cloned());
        Tensor::cat(all, 0)
    } else {
        net_tgt.clone()
    };
    let out = model.depth.forward(input);
    let mut depths = out.depths_at(h, w); // S × [(1+N)·B, 1, H, W]
    let frame = |t: &Tensor<B, 4>, f: usize| t.clone().narrow(0, f * b, b);
    if loss.options.normalize_depth {
        // Every depth of a snippet divided by the target's mean finest depth: one factor per
        // snippet keeps target and references consistent, and the loss no longer sees the
        // depth's overall scale (which CameraNet's translations otherwise have to follow).
        let frames = depths[0].dims()[0] / b;
        let mean = frame(&depths[0], 0).mean_dims(&[1, 2, 3]).clamp_min(1e-6); // [B, 1, 1, 1]
        let mean = mean.repeat_dim(0, frames);
        depths = depths.into_iter().map(|d| d / mean.clone()).collect();
    }
    let tgt_depth: Vec<_> = depths.iter().map(|d| frame(d, 0)).collect();
    let (ref_depth, ref_features) = if with_refs {
        (
            (1..=n)
                .map(|f| depths.iter().map(|d| frame(d, f)).collect())
                .collect(),
            (1..=n).map(|f| frame(&out.features, f)).collect(),
        )
    } else {
        (Vec::new(), Vec::new())
    };
    let finest = tgt_depth[0].clone();
    let inputs = LossInputs {
        tgt_image: batch.tgt.clone(),
        ref_images: batch.refs.clone(),
        tgt_depth,
        ref_depth,
        tgt_features: frame(&out.features, 0),
        ref_features,
        k: batch.k.clone(),
        k_inv: batch.k_inv.clone(),
        tgt_to_ref: poses.tgt_to_ref.clone(),
        ref_to_tgt: poses.ref_to_tgt.clone(),
    };
    ForwardPass {
        loss: loss.forward(&inputs),
        tgt_depth: finest,
        poses,
    }
}
