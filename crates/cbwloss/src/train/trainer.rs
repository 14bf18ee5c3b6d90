//! The training loop: batches prefetched on a background thread, AdamW, per-step metrics log,
//! validation every epoch, atomic checkpoints, clean stop on request, NaN/Inf detection.
//!
//! Longer than 600 lines as one idea, the loop: a step, its schedule, when to checkpoint, the stop;
//! validation, observers and sinks, splits, gradients and checkpoints are their own modules.

use std::{
    collections::VecDeque,
    path::{Path, PathBuf},
    sync::{atomic::AtomicBool, atomic::Ordering, mpsc},
    time::Instant,
};

use burn::{
    module::AutodiffModule,
    optim::{adaptor::OptimizerAdaptor, GradientsParams, Optimizer},
    tensor::{
        backend::{AutodiffBackend, Backend},
        Device, Tensor,
    },
};
use rand::{seq::SliceRandom, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::kernels::adamw::FusedAdamW;
use crate::train::tensorboard::{EventWriter, TB_DIR};

pub use super::splits::open_splits;
pub use super::tensorboard::write_test_events;
use super::tensorboard::write_validation_events;
use super::{
    average::WeightAverage,
    checkpoint::{self, TrainState},
    metrics_log::{LogRecord, MetricsLog},
    model::{forward_loss, recalibrate_batch_norm, CbwModel},
    observer::{Probe, StepReport, TrainObserver, TrainSummary},
    splits::precheck_data,
};
use crate::{
    config::{Config, RESOLVED_CONFIG_FILE},
    data::{HostBatch, SnippetDataset},
    error::{CbwError, Result},
    eval::kitti_lidar::LidarSplit,
    losses::CbwLoss,
};

/// A batch's mean predicted depth past which training warns that the depth is running to the
/// far end of its range (100, [`crate::models::depth_net`]): half of it.
const RUNAWAY_DEPTH_MEAN: f32 = 50.0;

/// Whether a depth batch `[B, 1, H, W]` holds one value only (relative spread below 1e-6).
fn depth_is_constant<B: Backend>(depth: &Tensor<B, 4>) -> bool {
    let d = depth.clone().detach();
    let both = Tensor::cat(vec![d.clone().max(), d.min()], 0);
    match crate::host_values(both) {
        Ok(v) if v.len() == 2 => v[0] - v[1] <= 1e-6 * v[0].abs(),
        _ => false,
    }
}

/// The batch's mean finest target depth and mean CameraNet translation length (one read-back),
/// for the metrics log: `None` when they cannot be read.
fn scale_diagnostics<B: Backend>(
    pass: &super::model::ForwardPass<B>,
) -> (Option<f32>, Option<f32>) {
    let depth = pass.tgt_depth.clone().detach().mean();
    let t = pass.poses.vectors.clone().detach().narrow(2, 0, 3); // [B, N, 3]
    let length = (t.clone() * t).sum_dim(2).sqrt().mean();
    match crate::host_values(Tensor::cat(vec![depth, length], 0)) {
        Ok(v) if v.len() == 2 => (Some(v[0]), Some(v[1])),
        _ => (None, None),
    }
}

/// The optimiser of a training run.
pub type Optim<B> = OptimizerAdaptor<FusedAdamW, CbwModel<B>, B>;

/// A training run bound to its run directory.
pub struct Trainer<B: AutodiffBackend> {
    pub(super) config: Config,
    pub(super) run_dir: PathBuf,
    pub(super) device: Device<B>,
    pub(super) train: SnippetDataset,
    pub(super) val: Option<SnippetDataset>,
    pub(super) model: Option<CbwModel<B>>,
    /// The weight average evaluations use (`train.weight_average` > 0).
    pub(super) average: Option<WeightAverage<B>>,
    pub(super) optim: Optim<B>,
    pub(super) state: TrainState,
    /// The loss of `[loss]`; each step computes it in the auto-mask's phase of that step.
    pub(super) loss: CbwLoss,
    /// `data.val_split`'s frames with their lidar, scored every `train.val_lidar_every` steps.
    pub(super) lidar: Option<LidarSplit>,
    pub(super) _lock: super::lock::RunLock,
}

/// Where a training loop left off: the model, the optimizer, the position and the weight
/// average.
type Position<B> = (CbwModel<B>, Optim<B>, TrainState, Option<WeightAverage<B>>);

/// Consecutive updates with a non-finite gradient after which training stops with an error.
pub const MAX_SKIPPED_IN_A_ROW: usize = 5;

/// Consecutive steps with DepthNet's output saturated (one depth for every pixel of the batch)
/// after which a run with `train.stop_on_saturation` stops: long enough that one odd batch does
/// not end a run, short against any run's length. No run of issues 15, 40 or 42 that saturated
/// ever came back.
pub const SATURATION_PATIENCE: usize = 20;

/// AdamW with the run's hyper-parameters ([`FusedAdamW`]: burn's formula and state, one pass
/// per parameter on the CPU) and the configured gradient clipping.
pub fn optimizer<B: AutodiffBackend>(config: &Config) -> Optim<B> {
    let t = &config.train;
    let optim = OptimizerAdaptor::from(FusedAdamW::new(
        t.beta1 as f32,
        t.beta2 as f32,
        t.adam_epsilon as f32,
        t.weight_decay as f32,
    ));
    match t.grad_clip_norm {
        Some(n) => optim
            .with_grad_clipping(burn::grad_clipping::GradientClippingConfig::Norm(n as f32).init()),
        None => optim,
    }
}

/// Steps a run of these settings does with `steps_per_epoch` batches an epoch:
/// `train.max_steps` when set, else `train.epochs` epochs.
fn run_length(train: &crate::config::TrainConfig, steps_per_epoch: usize) -> usize {
    train
        .max_steps
        .unwrap_or_else(|| train.epochs.saturating_mul(steps_per_epoch))
}

/// Whether a run saved with `saved` and now at `step` may go on as `wanted`: only its length
/// may change, to no fewer steps than it has done, and not so that its learning-rate decay
/// moves across the steps already done (a schedule that no fresh run of either length has).
fn check_extension(
    saved: &Config,
    wanted: &Config,
    step: usize,
    steps_per_epoch: usize,
) -> std::result::Result<(), String> {
    let mut same_length = wanted.clone();
    same_length.train.max_steps = saved.train.max_steps;
    same_length.train.epochs = saved.train.epochs;
    if &same_length != saved {
        return Err(
            "a resumed run keeps its saved configuration; only its length \
                    (train.max_steps, --max-steps) may change"
                .into(),
        );
    }
    let (old, new) = (
        run_length(&saved.train, steps_per_epoch),
        run_length(&wanted.train, steps_per_epoch),
    );
    if new < step {
        return Err(format!(
            "the run has done {step} steps already; --max-steps {new} would end it before \
             that (its length was {old})"
        ));
    }
    let t = &saved.train;
    for s in 0..step {
        if t.learning_rate_at(s, old) != t.learning_rate_at(s, new) {
            return Err(format!(
                "train.lr_decay_at = {} of {old} steps decayed the learning rate from step {}; \
                 of {new} steps it would decay it from step {}, after the steps already done \
                 at the decayed rate. Start a new run of {new} steps instead",
                t.lr_decay_at.unwrap_or(0.0),
                (0..old)
                    .find(|&s| t.learning_rate_at(s, old) < t.learning_rate)
                    .unwrap_or(s),
                (0..new)
                    .find(|&s| t.learning_rate_at(s, new) < t.learning_rate)
                    .unwrap_or(new),
            ));
        }
    }
    Ok(())
}

impl<B: AutodiffBackend> Trainer<B> {
    /// Prepares a run. A new run checks the data first, then creates `run_dir` and writes the
    /// resolved configuration into it (before step 0); a resumed run reads the configuration
    /// and the newest checkpoint from `run_dir`; a resumed run whose `config` asks for another
    /// length than its saved one (`train.max_steps`, nothing else) is extended to it, when the
    /// steps already done fit the new schedule, and its `config.toml` says the new length.
    pub fn new(config: Config, run_dir: &Path, device: Device<B>, resume: bool) -> Result<Self> {
        let config = config.resolve()?;
        precheck_data(&config)?;
        let (train, val) = open_splits(&config)?;
        if config.train.batch_size > train.len() {
            return Err(CbwError::Config {
                path: None,
                message: format!(
                    "train.batch_size = {} is larger than the training set ({} snippets)",
                    config.train.batch_size,
                    train.len()
                ),
            });
        }
        let (d, t) = (&config.data, &config.train);
        crate::memory::check_fits(
            "training",
            &format!(
                "data.height x data.width = {}x{}, train.batch_size = {}, data.snippet_length = {}",
                d.height, d.width, t.batch_size, d.snippet_length
            ),
            crate::memory::training_bytes(d.height, d.width, t.batch_size, d.snippet_length),
        )?;
        let steps_per_epoch = (train.len() / config.train.batch_size).max(1);
        let lidar = match &config.data.val_split {
            Some(split) => Some(LidarSplit::load(
                &config.data.path,
                split,
                (config.data.height, config.data.width),
                None,
            )?),
            None => None,
        };
        // The weights come first: a bad encoder file is refused before the run directory
        // exists.
        let mut model = CbwModel::<B>::init_seeded(&config, &device, config.train.seed);
        if let Some(path) = &config.model.encoder_weights {
            model.depth =
                crate::models::depth_net::load_encoder_weights(model.depth, path, &device)?;
        }
        // A resumed run's own checkpoint replaces these weights below.
        if let (Some(from), false) = (&config.model.init_from, resume) {
            model = checkpoint::init_from_run(model, from, &device)?;
        }
        // Nothing in the run directory is read or written before the lock is held. A start
        // that fails leaves the directory as it was: one this call created is removed.
        let existed = run_dir.exists();
        let lock_file = run_dir.join(super::lock::LOCK_FILE);
        let had_lock = lock_file.exists();
        let lock = super::lock::RunLock::acquire(run_dir)?;
        // The rest, with the lock held (the closure owns it: a failed start drops it).
        let start = move || -> Result<Self> {
            checkpoint::remove_stale_temporaries(run_dir)?;
            let config_path = run_dir.join(RESOLVED_CONFIG_FILE);
            let mut optim = optimizer::<B>(&config);
            let mut state = TrainState::default();
            let mut resumed_average = None;
            let newest = checkpoint::latest(run_dir)?;
            if resume {
                let ckpt = newest.ok_or_else(|| CbwError::Checkpoint {
                    path: run_dir.to_path_buf(),
                    message:
                        "--resume: the run has no checkpoint yet (it stopped before its first \
                              one); run the same command without --resume to start it over"
                            .into(),
                })?;
                let checkpoint::Loaded {
                    model: m,
                    optim: o,
                    state: s,
                    average,
                } = checkpoint::load(&ckpt, model, optim, &device)?;
                resumed_average = average;
                s.validate(steps_per_epoch)
                    .map_err(|message| CbwError::Checkpoint {
                        path: ckpt.join("state.json"),
                        message,
                    })?;
                let saved = Config::from_run_dir(run_dir)?.resolve()?;
                if saved != config {
                    check_extension(&saved, &config, s.step, steps_per_epoch).map_err(
                        |message| CbwError::Config {
                            path: Some(config_path.clone()),
                            message,
                        },
                    )?;
                    tracing::info!(
                        "extending the run from {} to {} steps (at step {})",
                        run_length(&saved.train, steps_per_epoch),
                        run_length(&config.train, steps_per_epoch),
                        s.step
                    );
                    crate::io::write_atomic(&config_path, config.to_toml().as_bytes())?;
                }
                model = m;
                optim = o;
                state = s;
            } else {
                if config_path.exists() {
                    if let Some(ckpt) = newest {
                        return Err(CbwError::Config {
                            path: Some(config_path),
                            message: format!(
                                "the run directory already holds a run (newest checkpoint {}); pass \
                                 --resume to continue it, or choose another --run-dir",
                                ckpt.display()
                            ),
                        });
                    }
                    tracing::info!(
                        "{} holds a run that stopped before its first checkpoint; starting it over",
                        run_dir.display()
                    );
                    let log = run_dir.join(super::metrics_log::METRICS_FILE);
                    if log.exists() {
                        std::fs::remove_file(&log).map_err(|e| CbwError::io(&log, e))?;
                    }
                }
                crate::io::write_atomic(&config_path, config.to_toml().as_bytes())?;
            }
            let loss = config.loss.build();
            let decay = config.train.weight_average;
            // A run resumed from a checkpoint without an average (one that started without it)
            // starts its average at the resumed weights.
            let average = (decay > 0.0).then(|| match resumed_average {
                Some(avg) => WeightAverage::resume(avg, decay),
                None => WeightAverage::start(&model, decay),
            });
            Ok(Self {
                config,
                run_dir: run_dir.to_path_buf(),
                device,
                train,
                val,
                model: Some(model),
                average,
                optim,
                state,
                loss,
                lidar,
                _lock: lock,
            })
        };
        let started = start();
        if started.is_err() {
            if !existed {
                let _ = std::fs::remove_dir_all(run_dir);
            } else if !had_lock {
                let _ = std::fs::remove_file(&lock_file);
            }
        }
        started
    }

    /// The loss in force at `step`: in the auto-mask's phase of that step
    /// ([`crate::losses::LossConfig::phase_at`]).
    pub(super) fn loss_at(&self, step: usize) -> CbwLoss {
        self.loss.in_phase(self.config.loss.phase_at(step))
    }

    /// The resolved configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Where the loop stands.
    pub fn state(&self) -> TrainState {
        self.state
    }

    /// The current model.
    pub fn model(&self) -> Option<&CbwModel<B>> {
        self.model.as_ref()
    }

    /// The networks evaluations score: the weight average when the run keeps one
    /// (`train.weight_average`), else the trained model.
    pub fn evaluation_model(&self) -> Option<CbwModel<B>> {
        match &self.average {
            Some(avg) => Some(avg.autodiff_model()),
            None => self.model.clone(),
        }
    }

    /// Batches per epoch (the last partial batch is dropped, so every batch has the same size).
    pub fn steps_per_epoch(&self) -> usize {
        (self.train.len() / self.config.train.batch_size).max(1)
    }

    /// Steps the whole run does: `train.max_steps` when set, else `train.epochs` epochs.
    pub fn total_steps(&self) -> usize {
        run_length(&self.config.train, self.steps_per_epoch())
    }

    fn epoch_order(&self, epoch: usize) -> Vec<usize> {
        let mut order: Vec<usize> = (0..self.train.len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(
            self.config.train.seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
        );
        order.shuffle(&mut rng);
        order
    }

    fn batch_indices(&self, order: &[usize], batch_in_epoch: usize) -> Vec<usize> {
        let bs = self.config.train.batch_size.min(order.len());
        order[batch_in_epoch * bs..(batch_in_epoch + 1) * bs].to_vec()
    }

    /// Runs until the end of the schedule or until `stop` is set (then a checkpoint is written
    /// and the summary says `stopped`). A non-finite loss ends the run with
    /// [`CbwError::NonFiniteLoss`] and writes no checkpoint.
    pub fn run(&mut self, stop: &AtomicBool, observer: &dyn TrainObserver) -> Result<TrainSummary> {
        self.run_with_probe(stop, observer, None)
    }

    /// [`Trainer::run`], calling `probe` on the way (see [`Probe`]).
    pub fn run_with_probe(
        &mut self,
        stop: &AtomicBool,
        observer: &dyn TrainObserver,
        mut probe: Option<Probe<'_, B>>,
    ) -> Result<TrainSummary> {
        let total = self.total_steps();
        let spe = self.steps_per_epoch();
        observer.on_start(self.state.step, total);
        let mut log = MetricsLog::open_at(&self.run_dir, self.state.step)?;
        let mut tb = if self.config.train.tensorboard {
            Some(EventWriter::create(&self.run_dir.join(TB_DIR))?)
        } else {
            None
        };
        let mut summary = TrainSummary {
            steps: self.state.step,
            stopped: false,
            last: None,
            losses: Vec::new(),
            checkpoint: None,
            validation: Vec::new(),
            data_wait_ms: 0.0,
            compute_ms: 0.0,
            depth_saturated_at: None,
            stopped_on_saturation: None,
        };
        if self.state.step >= total {
            return Ok(summary);
        }
        let start = self.state;
        let (tx, rx) = mpsc::sync_channel::<Result<HostBatch>>(2);
        let this: &Self = self;
        let result = std::thread::scope(|scope| {
            scope.spawn(move || {
                let (mut epoch, mut bi) = (start.epoch, start.batch_in_epoch);
                let mut order = this.epoch_order(epoch);
                let augment = &this.config.data.augment;
                for step in start.step..total {
                    let indices = this.batch_indices(&order, bi);
                    // A disabled config draws the identity, so one call serves both.
                    let seed = this.config.train.seed
                        ^ (step as u64 + 1).wrapping_mul(0xA076_1D64_78BD_642F);
                    let batch = this.train.load_augmented(&indices, augment, seed);
                    if tx.send(batch).is_err() {
                        return;
                    }
                    bi += 1;
                    if bi == spe {
                        bi = 0;
                        epoch += 1;
                        order = this.epoch_order(epoch);
                    }
                }
            });
            this.consume(
                rx,
                total,
                spe,
                stop,
                observer,
                &mut log,
                &mut tb,
                &mut summary,
                probe.as_mut(),
            )
        });
        let (model, optim, state, average) = result?;
        self.model = Some(model);
        self.average = average;
        self.optim = optim;
        self.state = state;
        summary.steps = state.step;
        self.write_loss_curve(None)?;
        Ok(summary)
    }

    #[allow(clippy::too_many_arguments)]
    fn consume(
        &self,
        rx: mpsc::Receiver<Result<HostBatch>>,
        total: usize,
        spe: usize,
        stop: &AtomicBool,
        observer: &dyn TrainObserver,
        log: &mut MetricsLog,
        tb: &mut Option<EventWriter>,
        summary: &mut TrainSummary,
        mut probe: Option<&mut Probe<'_, B>>,
    ) -> Result<Position<B>> {
        let mut model = self
            .model
            .clone()
            .ok_or_else(|| CbwError::Invalid("trainer has no model".into()))?;
        let mut optim = self.optim.clone();
        let mut average = self.average.clone();
        let mut state = self.state;
        // The last training batches, for the BatchNorm recalibration before evaluations.
        let keep = self.config.train.bn_recalibration;
        let mut recent: VecDeque<HostBatch> = VecDeque::new();
        let clip = self.config.train.global_clip();
        let mut warned_runaway = false;
        let mut saturated_in_a_row = 0usize;
        while state.step < total {
            let lr = self.config.train.learning_rate_at(state.step, total);
            if stop.load(Ordering::SeqCst) {
                self.checkpoint(&model, &optim, average.as_ref(), state, observer, summary)?;
                summary.stopped = true;
                break;
            }
            let t0 = Instant::now();
            let host = rx
                .recv()
                .map_err(|_| CbwError::Dataset("the data loader stopped unexpectedly".into()))??;
            let data_ms = t0.elapsed().as_secs_f64() * 1e3;
            let t1 = Instant::now();
            let batch = host.to_device::<B>(&self.device);
            if keep > 0 {
                recent.push_back(host);
                if recent.len() > keep {
                    recent.pop_front();
                }
            }
            let loss = self.loss_at(state.step);
            let pass = forward_loss(&model, &batch, &loss, self.config.model.inverse_pose);
            let values = pass.loss.breakdown.values();
            let (depth_mean, translation_mean) = scale_diagnostics(&pass);
            if let Some((term, value)) = values.first_non_finite() {
                return Err(CbwError::NonFiniteLoss {
                    step: state.step,
                    term: term.to_string(),
                    value,
                    weights: super::gradients::first_non_finite_param(&model),
                });
            }
            if !warned_runaway && depth_mean.is_some_and(|d| d > RUNAWAY_DEPTH_MEAN) {
                warned_runaway = true;
                let advice = if self.config.loss.automask.is_some() {
                    let t = self.config.data.static_threshold;
                    format!(
                        "With the auto-mask on, this happens where the camera stands or \
                         creeps (a stop at a junction) in frames that real data's static-frame \
                         filter keeps: drop more of them (now {t}: `--set \
                         data.static_threshold={}`)",
                        (2.0 * t).max(0.02),
                    )
                } else {
                    "On slow footage or traffic moving with the camera, train with \
                     `--recipe real-video` (the default on real data) or a frame stride \
                     (`--set data.motion_stride=0.07`)"
                        .to_string()
                };
                tracing::warn!(
                    "step {}: the mean predicted depth is {:.1}, past half the depth range's \
                     far end (100): the depth is running to infinity, where every warp is an \
                     identity and CameraNet stops learning. {advice}",
                    state.step,
                    depth_mean.unwrap_or_default()
                );
            }
            let saturated = depth_is_constant(&pass.tgt_depth);
            saturated_in_a_row = if saturated { saturated_in_a_row + 1 } else { 0 };
            if saturated && summary.depth_saturated_at.is_none() {
                summary.depth_saturated_at = Some(state.step);
                let then = if self.config.train.stop_on_saturation {
                    format!(" (it stops if this lasts {SATURATION_PATIENCE} steps)")
                } else {
                    String::new()
                };
                tracing::error!(
                    "step {}: DepthNet predicts the same depth for every pixel (its sigmoid \
                     output saturated, so no gradient reaches it); this run will not \
                     recover{then}. Restart it with {}",
                    state.step,
                    crate::train::saturation_advice(&self.config)
                );
            }
            let grads = pass.loss.breakdown.total.backward();
            let mut grads = GradientsParams::from_grads(grads, &model);
            // A finite loss can still have a non-finite gradient (an overflow somewhere in the
            // backward pass); applying it would poison every weight. Skip such an update and
            // say so; the run stops only if it keeps happening. The global norm is one read
            // per step; only when it is not finite are the gradients searched for culprits.
            let grad_norm = super::gradients::global_grad_norm(&model, &grads);
            let bad = match grad_norm {
                Some(_) => Vec::new(),
                None => super::gradients::non_finite_grads(&model, &grads),
            };
            let mut grad_clip_factor = None;
            if bad.is_empty() {
                if let Some(norm) = grad_norm {
                    let d = clip.apply(norm, state.grad_norm_average);
                    state.grad_norm_average = Some(d.running);
                    if d.factor < 1.0 {
                        super::gradients::scale_grads(&model, &mut grads, d.factor as f32);
                        grad_clip_factor = Some(d.factor as f32);
                    }
                }
                let pose_factor = if state.step >= self.config.train.pose_lr_from {
                    self.config.train.pose_lr_factor
                } else {
                    1.0
                };
                if pose_factor == 1.0 {
                    model = optim.step(lr, model, grads);
                } else {
                    // CameraNet's gradients go through a second step at its own rate; the
                    // optimizer's state is per parameter, so the split changes nothing else.
                    let camera = super::gradients::take_grads(&model.camera, &mut grads);
                    model = optim.step(lr, model, grads);
                    model = optim.step(lr * pose_factor, model, camera);
                }
                state.skipped_in_a_row = 0;
            } else {
                state.skipped_updates += 1;
                state.skipped_in_a_row += 1;
                tracing::warn!(
                    "step {}: non-finite gradient in {} parameter tensors (first `{}`, last `{}`); update skipped",
                    state.step,
                    bad.len(),
                    bad[0],
                    bad[bad.len() - 1]
                );
                if state.skipped_in_a_row >= MAX_SKIPPED_IN_A_ROW {
                    return Err(CbwError::NonFiniteLoss {
                        step: state.step,
                        term: format!("gradient of `{}`", bad[0]),
                        value: f32::NAN,
                        weights: super::gradients::first_non_finite_param(&model),
                    });
                }
            }
            if let Some(avg) = average.as_mut() {
                avg.update(&model, state.step);
            }
            let step_ms = t1.elapsed().as_secs_f64() * 1e3;
            let epoch = state.epoch;
            state.step += 1;
            state.batch_in_epoch += 1;
            let end_of_epoch = state.batch_in_epoch == spe;
            if end_of_epoch {
                state.epoch += 1;
                state.batch_in_epoch = 0;
            }
            log.write(&LogRecord::Train {
                step: state.step - 1,
                epoch,
                total: values.total,
                terms: values
                    .terms
                    .iter()
                    .map(|(n, v)| (n.name().to_string(), *v))
                    .collect(),
                data_ms,
                step_ms,
                depth_mean,
                translation_mean,
                grad_norm: grad_norm.map(|v| v as f32),
                grad_clip_factor,
            })?;
            if let Some(tb) = tb.as_mut() {
                let mut scalars: Vec<(String, f32)> = vec![("loss/total".into(), values.total)];
                scalars.extend(
                    values
                        .terms
                        .iter()
                        .map(|(n, v)| (format!("loss/{}", n.name()), *v)),
                );
                scalars.extend([
                    ("train/learning_rate".into(), lr as f32),
                    (
                        "train/steps_per_second".into(),
                        (1e3 / (data_ms + step_ms).max(1e-3)) as f32,
                    ),
                    ("train/data_wait_ms".into(), data_ms as f32),
                ]);
                scalars.extend(depth_mean.map(|v| ("train/depth_mean".into(), v)));
                scalars.extend(translation_mean.map(|v| ("train/translation_mean".into(), v)));
                scalars.extend(grad_norm.map(|v| ("train/grad_norm".into(), v as f32)));
                if clip.enabled() {
                    let f = grad_clip_factor.unwrap_or(1.0);
                    scalars.push(("train/grad_clip_factor".into(), f));
                }
                let refs: Vec<(&str, f32)> =
                    scalars.iter().map(|(t, v)| (t.as_str(), *v)).collect();
                tb.scalars(state.step - 1, &refs)?;
            }
            summary.losses.push(values.total);
            summary.data_wait_ms += data_ms;
            summary.compute_ms += step_ms;
            observer.on_step(&StepReport {
                step: state.step,
                total_steps: total,
                epoch,
                values: values.clone(),
                data_ms,
                step_ms,
            });
            summary.last = Some(values);
            // A run whose depth stays saturated ends here as if this were its last step
            // (the final evaluations and checkpoint included).
            let saturation_stop =
                self.config.train.stop_on_saturation && saturated_in_a_row >= SATURATION_PATIENCE;
            let at_end = state.step == total || saturation_stop;
            let probing = probe
                .as_deref()
                .is_some_and(|p| state.step.is_multiple_of(p.every.max(1)) || at_end);
            let validating = end_of_epoch && self.val.is_some();
            let every = self.config.train.val_lidar_every;
            let lidar_now =
                self.lidar.is_some() && (at_end || (every > 0 && state.step.is_multiple_of(every)));
            // Evaluations see the weight average (`weight_average`) and statistics
            // re-estimated with the weights they score (`bn_recalibration`). At the end those
            // statistics are kept (in the average when there is one, else in the model) for
            // the final checkpoint and the caller; the trained weights stay as they are.
            let transformed = keep > 0 || average.is_some();
            let evaluated =
                (transformed && (probing || validating || lidar_now || at_end)).then(|| {
                    let m = self.for_evaluation(&model, average.as_ref(), &recent);
                    if at_end && keep > 0 {
                        match average.as_mut() {
                            Some(avg) => avg.set_model(m.valid()),
                            None => model = m.clone(),
                        }
                    }
                    m
                });
            let eval_model = evaluated.as_ref().unwrap_or(&model);
            if end_of_epoch {
                if let Some(report) = self.validate(eval_model, epoch, state.step)? {
                    log.write(&LogRecord::Validation {
                        step: report.step,
                        epoch: report.epoch,
                        loss: report.loss,
                        depth: report.depth,
                    })?;
                    if let Some(tb) = tb.as_mut() {
                        write_validation_events(tb, &report)?;
                    }
                    observer.on_validation(&report);
                    summary.validation.push(report);
                }
            }
            if let Some(lidar) = self.lidar.as_ref().filter(|_| lidar_now) {
                let record = self.score_lidar(lidar, eval_model, state.step)?;
                if let (Some(tb), LogRecord::Lidar { step, scores, .. }) = (tb.as_mut(), &record) {
                    let m = &scores.metrics;
                    tb.scalars(
                        *step,
                        &[
                            ("lidar/abs_rel", m.abs_rel as f32),
                            ("lidar/rmse", m.rmse as f32),
                            ("lidar/a1", m.a1 as f32),
                        ],
                    )?;
                }
                log.write(&record)?;
                self.write_loss_curve(None)?;
            }
            if let Some(p) = probe.as_deref_mut() {
                if probing {
                    let record = (p.call)(state.step, &eval_model.valid())?;
                    if let (Some(tb), LogRecord::Test { step, depth, ate }) = (tb.as_mut(), &record)
                    {
                        write_test_events(tb, *step, depth, ate)?;
                    }
                    log.write(&record)?;
                }
            }
            if state
                .step
                .is_multiple_of(self.config.train.checkpoint_every)
                || end_of_epoch
                || at_end
            {
                self.checkpoint(&model, &optim, average.as_ref(), state, observer, summary)?;
            }
            if saturation_stop {
                summary.stopped_on_saturation = Some(state.step);
                tracing::error!(
                    "step {}: DepthNet's output has stayed saturated for {SATURATION_PATIENCE} \
                     steps (since step {}); the run stops here instead of training on towards \
                     nothing (`--set train.stop_on_saturation=false` trains on anyway)",
                    state.step,
                    summary.depth_saturated_at.unwrap_or(state.step)
                );
                break;
            }
        }
        Ok((model, optim, state, average))
    }

    /// The model evaluations score: the weight average when there is one (else `model`), its
    /// BatchNorm statistics re-estimated over `recent` (the last training batches; see
    /// [`recalibrate_batch_norm`]) when `bn_recalibration` is set.
    fn for_evaluation(
        &self,
        model: &CbwModel<B>,
        average: Option<&WeightAverage<B>>,
        recent: &VecDeque<HostBatch>,
    ) -> CbwModel<B> {
        let base = match average {
            Some(avg) => avg.autodiff_model(),
            None => model.clone(),
        };
        if recent.is_empty() {
            return base;
        }
        let batches: Vec<_> = recent
            .iter()
            .map(|h| h.to_device::<B>(&self.device))
            .collect();
        recalibrate_batch_norm(&base, &batches, self.config.model.inverse_pose)
    }

    /// Writes a checkpoint of the current position and reports it.
    fn checkpoint(
        &self,
        model: &CbwModel<B>,
        optim: &Optim<B>,
        average: Option<&WeightAverage<B>>,
        state: TrainState,
        observer: &dyn TrainObserver,
        summary: &mut TrainSummary,
    ) -> Result<()> {
        let dir = checkpoint::save_with_average(
            &self.run_dir,
            model,
            optim,
            average.map(|a| a.model()),
            state,
            &self.config.to_toml(),
            self.config.train.keep_checkpoints,
        )?;
        observer.on_checkpoint(&dir);
        summary.checkpoint = Some(dir);
        Ok(())
    }
}
