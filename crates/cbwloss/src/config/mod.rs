//! The run configuration: defaults written once here; a TOML file overrides them (unknown keys
//! are an error naming the key); the resolved configuration is saved in the run directory
//! before step 0 and read back by resume, evaluation and inference.
//!
//! Longer than 600 lines as one idea: every setting, its default and its check, in one place.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod legacy;

pub use crate::losses::{Automask, DscEpsilon, LossConfig, SmoothnessOn};

use crate::{
    data::{
        augment::AugmentConfig,
        datasets::{DatasetKind, OpenOptions},
    },
    error::{CbwError, Result},
    models::{Backbone, PoseInit, PoseNetKind},
};

/// How `T_ref_to_tgt` is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InversePose {
    /// Closed-form inverse of CameraNet's `T_tgt_to_ref` (the paper's "Cinv", default).
    Computed,
    /// A second CameraNet pass with each reference as the anchor (the paper's "Pinv").
    Predicted,
}

impl std::str::FromStr for InversePose {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "computed" => Ok(InversePose::Computed),
            "predicted" => Ok(InversePose::Predicted),
            _ => Err(format!(
                "unknown inverse pose `{s}`; expected computed or predicted"
            )),
        }
    }
}

/// Data settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DataConfig {
    /// The dataset root (layouts in [`crate::data::datasets`]).
    pub path: PathBuf,
    /// Which reader: `synthetic` (the sequence layout), `kitti-raw`, `kitti-odom`, `ddad`,
    /// `folder`.
    pub dataset: DatasetKind,
    /// Input height (a multiple of 32); frames of another size are resized to it.
    pub height: usize,
    /// Input width (a multiple of 32).
    pub width: usize,
    /// Frames per snippet, target in the middle: 3 or 5.
    pub snippet_length: usize,
    /// Frames between a snippet's neighbours (1: consecutive frames). A slow camera moves
    /// too little between consecutive frames for the warp to see its motion; a stride of k
    /// widens every snippet's baseline k times.
    pub frame_stride: usize,
    /// When > 0, each sequence gets its own stride instead of `frame_stride`: the smallest
    /// (up to [`crate::data::datasets::MAX_MOTION_STRIDE`]) at which the median mean absolute
    /// grey difference between a snippet's neighbours reaches this value
    /// ([`crate::data::datasets::motion_stride`]). 0: off.
    pub motion_stride: f64,
    /// KITTI raw: a split file (e.g. the Eigen test list) whose drives are never trained on.
    pub split_file: Option<PathBuf>,
    /// KITTI raw: train only on the frames this split file lists (`DATE/DRIVE FRAME [l|r]`
    /// per line, as monodepth2's `train_files.txt`); snippets are formed from consecutive
    /// listed frames of a drive, so a gap in the list is never bridged. Unset: every frame of
    /// every drive not held out.
    pub train_split: Option<PathBuf>,
    /// KITTI raw: validation frames (same format), never trained on, whose depth is scored
    /// against their velodyne scans every `train.val_lidar_every` steps (Eigen protocol) into
    /// `metrics.jsonl`, TensorBoard and the loss picture.
    pub val_split: Option<PathBuf>,
    /// Real data: drop frames that differ from the last kept one by at most this mean grey
    /// difference (0 keeps all).
    pub static_threshold: f64,
    /// KITTI raw: every N-th training drive is held out for validation (0: none).
    pub val_every: usize,
    /// Folder from a video: decode at this frame rate (unset: every frame).
    pub fps: Option<f64>,
    /// DDAD: the camera to read (`CAMERA_01`, the front camera; `CAMERA_05` ... `CAMERA_09`).
    pub camera: String,
    /// Training augmentation (SPEC §7).
    pub augment: AugmentConfig,
}

impl Default for DataConfig {
    fn default() -> Self {
        let open = OpenOptions::default();
        Self {
            path: PathBuf::new(),
            dataset: DatasetKind::Synthetic,
            height: 128,
            width: 416,
            snippet_length: 3,
            frame_stride: 1,
            motion_stride: 0.0,
            split_file: None,
            train_split: None,
            val_split: None,
            static_threshold: open.static_threshold,
            val_every: open.val_every,
            fps: None,
            camera: open.camera,
            augment: AugmentConfig::default(),
        }
    }
}

impl DataConfig {
    /// The reader options these settings give.
    pub fn open_options(&self) -> OpenOptions {
        OpenOptions {
            static_threshold: self.static_threshold,
            split_file: self.split_file.clone(),
            train_split: self.train_split.clone(),
            val_split: self.val_split.clone(),
            val_every: self.val_every,
            fps: self.fps,
            camera: self.camera.clone(),
        }
    }
}

/// Network settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// DepthNet's encoder.
    pub backbone: Backbone,
    /// CameraNet's kind.
    pub pose_net: PoseNetKind,
    /// PN7's initialisation.
    pub pose_init: PoseInit,
    /// How the inverse pose is obtained.
    pub inverse_pose: InversePose,
    /// torchvision-named ImageNet weights for DepthNet's encoder (`.safetensors` or `.pth`).
    pub encoder_weights: Option<PathBuf>,
    /// A run directory whose newest checkpoint (its weight average when it keeps one) starts
    /// DepthNet and CameraNet: fine-tuning. The networks must be the same (backbone, CameraNet);
    /// the step count, optimizer and schedule start afresh.
    pub init_from: Option<PathBuf>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            backbone: Backbone::Resnet18,
            pose_net: PoseNetKind::Pn7,
            pose_init: PoseInit::default(),
            inverse_pose: InversePose::Computed,
            encoder_weights: None,
            init_from: None,
        }
    }
}

/// Optimisation settings (SPEC §7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Epochs (the paper: 150), when `max_steps` is unset.
    pub epochs: usize,
    /// The run's length in optimisation steps, if set (then `epochs` does not count: the data
    /// order goes on epoch after epoch until the last step).
    pub max_steps: Option<usize>,
    /// Snippets per batch (the paper: 2).
    pub batch_size: usize,
    /// AdamW learning rate (the paper: 1e-4).
    pub learning_rate: f64,
    /// AdamW decoupled weight decay (PyTorch's default 1e-2; burn's default differs).
    pub weight_decay: f64,
    /// AdamW ε (PyTorch's default 1e-8; burn's default differs).
    pub adam_epsilon: f64,
    /// AdamW β1.
    pub beta1: f64,
    /// AdamW β2.
    pub beta2: f64,
    /// Seed of the weight initialisation and the data order.
    pub seed: u64,
    /// Write a checkpoint every this many steps (and at the end of every epoch).
    pub checkpoint_every: usize,
    /// Keep this many most recent checkpoints.
    pub keep_checkpoints: usize,
    /// Validate on at most this many validation snippets per epoch (all if unset).
    pub val_max_snippets: Option<usize>,
    /// Linear learning-rate warm-up over this many first steps (the paper: 0, none).
    pub warmup_steps: usize,
    /// Clip each parameter's gradient to this L2 norm (the paper: unset, no clipping).
    pub grad_clip_norm: Option<f64>,
    /// Beyond the paper: clip the L2 norm of all the gradients together to this value
    /// (PyTorch's `clip_grad_norm_`; [`crate::train::clip`]). Unset: off.
    pub grad_clip_global: Option<f64>,
    /// Beyond the paper: clip the global gradient norm to this many times (>= 1) its running
    /// average over about the last 50 steps (of the clipped norms, so a spike does not raise
    /// the bar; [`crate::train::clip`]). Guards against the one-batch collapses of long runs.
    /// Unset: off.
    pub grad_clip_relative: Option<f64>,
    /// Step decay: after this fraction of the run's steps (in (0, 1)), the learning rate is
    /// multiplied by `lr_decay_factor` (monodepth2: 0.75 of the run, ×0.1). Unset: constant
    /// (the paper).
    pub lr_decay_at: Option<f64>,
    /// The factor of the step decay (in (0, 1]).
    pub lr_decay_factor: f64,
    /// Beyond the paper: CameraNet's learning rate as a multiple of DepthNet's (in [0, 1];
    /// 1: one learning rate for both, as the paper). Applied on top of the warm-up and the
    /// decay.
    pub pose_lr_factor: f64,
    /// Beyond the paper: the step from which `pose_lr_factor` applies; before it both networks
    /// learn at one rate (0: from the start). E.g. CameraNet learns at the full rate while the
    /// depth's scale forms, then slower.
    pub pose_lr_from: usize,
    /// Write TensorBoard event files into `RUN/tb/` as the run goes.
    pub tensorboard: bool,
    /// Before each validation and test evaluation and at the end of the run, re-estimate the
    /// BatchNorm running statistics with the current weights as the plain average over the
    /// last this many training batches ([`crate::train::recalibrate_batch_norm`]); the final
    /// checkpoint keeps them. 0 (the paper, and PyTorch's practice): the exponential average
    /// training leaves (momentum 0.1, i.e. mostly the last ~10 batches, at earlier weights).
    pub bn_recalibration: usize,
    /// Evaluate an exponential moving average of the weights with this decay, in [0, 1)
    /// ([`crate::train::WeightAverage`]: about the last 1/(1 - decay) steps): validation, the
    /// demo's test points and the end of the run, whose final checkpoint holds the average.
    /// Training itself is unchanged. 0 (the paper): the weights of the last step.
    pub weight_average: f64,
    /// With `data.val_split`: score the validation frames against their lidar every this many
    /// steps (and at the end of the run; 0: only at the end).
    pub val_lidar_every: usize,
    /// Stop the run when DepthNet's output has stayed saturated (one depth for every pixel: no
    /// gradient passes a saturated sigmoid, so such a run never recovers) for
    /// [`crate::train::SATURATION_PATIENCE`] steps in a row, after a last checkpoint; `cbw train`
    /// then exits with an error that says how to restart. False: train on to the end anyway.
    pub stop_on_saturation: bool,
}

impl TrainConfig {
    /// The run's global gradient-norm clipping.
    pub fn global_clip(&self) -> crate::train::clip::GlobalClip {
        crate::train::clip::GlobalClip {
            max_norm: self.grad_clip_global,
            relative: self.grad_clip_relative,
        }
    }

    /// The learning rate of step `step` (0-based) of a run of `total` steps: the linear
    /// warm-up, then the base rate, then the decayed rate.
    pub fn learning_rate_at(&self, step: usize, total: usize) -> f64 {
        let base = self.learning_rate;
        if step < self.warmup_steps {
            return base * (step + 1) as f64 / self.warmup_steps as f64;
        }
        match self.lr_decay_at {
            Some(at) if step as f64 >= at * total as f64 => base * self.lr_decay_factor,
            _ => base,
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 150,
            max_steps: None,
            batch_size: 2,
            learning_rate: 1e-4,
            weight_decay: 1e-2,
            adam_epsilon: 1e-8,
            beta1: 0.9,
            beta2: 0.999,
            seed: 0,
            checkpoint_every: 500,
            keep_checkpoints: 2,
            val_max_snippets: None,
            warmup_steps: 0,
            grad_clip_norm: None,
            grad_clip_global: None,
            grad_clip_relative: None,
            lr_decay_at: None,
            lr_decay_factor: 0.1,
            pose_lr_factor: 1.0,
            pose_lr_from: 0,
            tensorboard: true,
            bn_recalibration: 0,
            weight_average: 0.0,
            val_lidar_every: 100,
            stop_on_saturation: true,
        }
    }
}

/// The whole configuration of a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Data.
    pub data: DataConfig,
    /// Networks.
    pub model: ModelConfig,
    /// Loss.
    pub loss: LossConfig,
    /// Optimisation.
    pub train: TrainConfig,
}

/// Merges the TOML table `from` into `into`, key by key: a table merges with the table below
/// it (so a layer that sets `loss.automask.from` keeps the other `[loss]` keys); any other value
/// replaces the one below.
pub(crate) fn merge_toml(into: &mut toml::Value, from: toml::Table) {
    let Some(table) = into.as_table_mut() else {
        *into = toml::Value::Table(from);
        return;
    };
    for (k, v) in from {
        match (table.get_mut(&k), v) {
            (Some(existing @ toml::Value::Table(_)), toml::Value::Table(t)) => {
                merge_toml(existing, t)
            }
            (_, v) => {
                table.insert(k, v);
            }
        }
    }
}

/// File name of the resolved configuration inside a run directory.
pub const RESOLVED_CONFIG_FILE: &str = "config.toml";

impl Config {
    /// Parses a TOML override file on top of the defaults. Unknown keys are an error that names
    /// the key (and its line).
    pub fn from_toml_file(path: &Path) -> Result<Config> {
        let text = std::fs::read_to_string(path).map_err(|e| CbwError::io(path, e))?;
        Self::from_toml_str(&text).map_err(|message| CbwError::Config {
            path: Some(path.to_path_buf()),
            message,
        })
    }

    /// Parses TOML text on top of the defaults. The flat `[loss]` keys of earlier versions
    /// (`automask = true`, `automask_from = 100`, `relative_dsc_epsilon = true`, ...) are read
    /// as today's `[loss.automask]` and `loss.dsc_epsilon` ([`legacy`]).
    pub fn from_toml_str(text: &str) -> std::result::Result<Config, String> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        if !legacy::has_old_keys(&table) {
            // Parsed from the text, so that an error gives its line.
            return toml::from_str(text).map_err(|e| e.to_string());
        }
        legacy::upgrade(&mut table, false)?;
        toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| e.to_string())
    }

    /// This configuration with one setting changed by its dotted key, as `--set KEY=VALUE`
    /// writes it: `train.learning_rate=5e-5`, `loss.automask.from=100`, `data.val_split=val.txt`.
    /// A key of `[loss.automask]` turns the auto-mask on (with the table's other defaults);
    /// `loss.automask=true` / `false` turns it on / off.
    /// `loss.preset=NAME` drops explicit weights (the preset's apply); `loss.weights.NAME=W`
    /// changes one weight and keeps the preset's others.
    /// The value is read as a TOML value (number, boolean, string, array) and, when it is not
    /// one, as a string. An unknown key or a value of the wrong type is an error naming it.
    pub fn with_set(&self, assignment: &str) -> Result<Config> {
        let invalid = |message: String| CbwError::Config {
            path: None,
            message,
        };
        let (key, raw) = assignment.split_once('=').ok_or_else(|| {
            invalid(format!(
                "--set `{assignment}`: expected KEY=VALUE, e.g. train.learning_rate=5e-5"
            ))
        })?;
        let (key, raw) = (key.trim(), raw.trim());
        let parts: Vec<&str> = key.split('.').collect();
        if parts.iter().any(|p| p.is_empty()) {
            return Err(invalid(format!(
                "--set `{assignment}`: `{key}` is not a dotted key such as train.seed"
            )));
        }
        let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(raw.to_string()));
        let mut root = toml::Value::try_from(self)
            .map_err(|e| invalid(format!("cannot represent the configuration: {e}")))?;
        if let Some(loss) = root.get_mut("loss").and_then(|l| l.as_table_mut()) {
            match parts[..] {
                // A new preset brings its own weights, as `--preset` does.
                ["loss", "preset"] => {
                    loss.remove("weights");
                }
                // One weight changed on top of the preset's others.
                ["loss", "weights", _] if !loss.contains_key("weights") => {
                    let weights = toml::Value::try_from(self.loss.resolved_weights())
                        .map_err(|e| invalid(format!("cannot represent the weights: {e}")))?;
                    loss.insert("weights".into(), weights);
                }
                _ => {}
            }
        }
        // A value on the way is not a section.
        let mut node = &root;
        for (i, part) in parts[..parts.len() - 1].iter().enumerate() {
            match node.get(part) {
                Some(v @ toml::Value::Table(_)) => node = v,
                Some(_) => {
                    return Err(invalid(format!(
                        "--set `{assignment}`: `{}` is a value, not a section",
                        parts[..=i].join(".")
                    )))
                }
                None => break,
            }
        }
        // The assignment as a layer: the innermost table first.
        let mut layer = toml::Table::new();
        layer.insert(parts[parts.len() - 1].to_string(), value);
        for part in parts[..parts.len() - 1].iter().rev() {
            let mut outer = toml::Table::new();
            outer.insert(part.to_string(), toml::Value::Table(layer));
            layer = outer;
        }
        legacy::upgrade(&mut layer, true)
            .map_err(|e| invalid(format!("--set `{assignment}`: {e}")))?;
        merge_toml(&mut root, layer);
        let text =
            toml::to_string(&root).map_err(|e| invalid(format!("--set `{assignment}`: {e}")))?;
        Self::from_toml_str(&text).map_err(|e| invalid(format!("--set `{assignment}`: {e}")))
    }

    /// Reads `layer` (a recipe, a `--config` file, one `--set`) for merging: the keys of
    /// earlier versions in today's shape ([`legacy`]).
    pub(crate) fn upgrade_layer(layer: &mut toml::Table) -> std::result::Result<(), String> {
        legacy::upgrade(layer, true)
    }

    /// The TOML text of this configuration.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }

    /// Fills derived values (the weights of the preset) and checks every value.
    pub fn resolve(mut self) -> Result<Config> {
        let invalid = |message: String| CbwError::Config {
            path: None,
            message,
        };
        if self.loss.weights.is_none() {
            self.loss.weights = Some(self.loss.preset.weights());
        }
        self.loss.validate().map_err(invalid)?;
        let d = &self.data;
        crate::models::depth_net::check_input_size(d.height, d.width).map_err(|e| {
            invalid(format!(
                "data.height x data.width = {}x{}: {}",
                d.height,
                d.width,
                e.to_string().replace("invalid input: ", "")
            ))
        })?;
        for (key, value) in [("train_split", &d.train_split), ("val_split", &d.val_split)] {
            if value.is_some() && d.dataset != DatasetKind::KittiRaw {
                return Err(invalid(format!(
                    "data.{key} is set for a {} dataset: split files list KITTI raw frames \
                     (`DATE/DRIVE FRAME [l|r]`), so it needs data.dataset = \"kitti-raw\"",
                    d.dataset
                )));
            }
        }
        if self.model.init_from.is_some() && self.model.encoder_weights.is_some() {
            return Err(invalid(
                "model.init_from and model.encoder_weights are both set: a run's checkpoint \
                 already holds DepthNet's encoder; choose one"
                    .into(),
            ));
        }
        if d.frame_stride == 0 || d.frame_stride > 30 {
            return Err(invalid(format!(
                "data.frame_stride = {}: must be a number of frames in 1..=30 (1: consecutive \
                 frames)",
                d.frame_stride
            )));
        }
        if !(d.motion_stride.is_finite() && (0.0..1.0).contains(&d.motion_stride)) {
            return Err(invalid(format!(
                "data.motion_stride = {}: must be a mean grey difference in [0, 1) (e.g. 0.07; \
                 0: off)",
                d.motion_stride
            )));
        }
        if d.camera.trim().is_empty() {
            return Err(invalid(
                "data.camera is empty: name a camera (DDAD: CAMERA_01 ... CAMERA_09)".into(),
            ));
        }
        if d.snippet_length != 3 && d.snippet_length != 5 {
            return Err(invalid(format!(
                "data.snippet_length = {}: must be 3 or 5",
                d.snippet_length
            )));
        }
        d.augment
            .validate()
            .map_err(|e| invalid(e.to_string().replace("invalid input: ", "")))?;
        if !(d.static_threshold >= 0.0 && d.static_threshold < 1.0) {
            return Err(invalid(format!(
                "data.static_threshold = {} must be in [0, 1)",
                d.static_threshold
            )));
        }
        if let Some(f) = d.fps {
            if !(f > 0.0 && f.is_finite()) {
                return Err(invalid(format!("data.fps = {f} must be > 0")));
            }
        }
        let t = &self.train;
        if t.batch_size == 0 {
            return Err(invalid("train.batch_size must be at least 1".into()));
        }
        if !(t.learning_rate > 0.0 && t.learning_rate.is_finite()) {
            return Err(invalid(format!(
                "train.learning_rate = {} must be > 0",
                t.learning_rate
            )));
        }
        if let Some(at) = t.lr_decay_at {
            if !(at > 0.0 && at < 1.0) {
                return Err(invalid(format!(
                    "train.lr_decay_at = {at} must be a fraction of the run in (0, 1)"
                )));
            }
        }
        if !(t.lr_decay_factor > 0.0 && t.lr_decay_factor <= 1.0) {
            return Err(invalid(format!(
                "train.lr_decay_factor = {} must be in (0, 1]",
                t.lr_decay_factor
            )));
        }
        if !(t.pose_lr_factor >= 0.0 && t.pose_lr_factor <= 1.0) {
            return Err(invalid(format!(
                "train.pose_lr_factor = {} must be in [0, 1] (CameraNet's learning rate as a \
                 multiple of DepthNet's)",
                t.pose_lr_factor
            )));
        }
        if t.pose_lr_from > 0 && t.pose_lr_factor == 1.0 {
            return Err(invalid(format!(
                "train.pose_lr_from = {} needs train.pose_lr_factor below 1 (the rate it \
                 switches CameraNet to)",
                t.pose_lr_from
            )));
        }
        let finite_in = |name: &str, v: f64, lo: f64, hi: f64, hi_open: bool| {
            let ok = v.is_finite() && v >= lo && if hi_open { v < hi } else { v <= hi };
            if ok {
                Ok(())
            } else {
                Err(invalid(format!(
                    "train.{name} = {v} must be in [{lo}, {hi}{}",
                    if hi_open { ")" } else { "]" }
                )))
            }
        };
        finite_in("weight_decay", t.weight_decay, 0.0, 1.0, false)?;
        finite_in("beta1", t.beta1, 0.0, 1.0, true)?;
        finite_in("beta2", t.beta2, 0.0, 1.0, true)?;
        finite_in("weight_average", t.weight_average, 0.0, 1.0, true)?;
        if !(t.adam_epsilon > 0.0 && t.adam_epsilon < 1.0) {
            return Err(invalid(format!(
                "train.adam_epsilon = {} must be in (0, 1)",
                t.adam_epsilon
            )));
        }
        if let Some(n) = t.grad_clip_norm {
            if !(n > 0.0 && n.is_finite()) {
                return Err(invalid(format!("train.grad_clip_norm = {n} must be > 0")));
            }
        }
        if let Some(n) = t.grad_clip_global {
            if !(n > 0.0 && n.is_finite()) {
                return Err(invalid(format!("train.grad_clip_global = {n} must be > 0")));
            }
        }
        if let Some(k) = t.grad_clip_relative {
            if !(k >= 1.0 && k.is_finite()) {
                return Err(invalid(format!(
                    "train.grad_clip_relative = {k} must be at least 1 (a bar below the running \
                     average would shrink every step's gradient towards zero)"
                )));
            }
        }
        if t.val_max_snippets == Some(0) {
            return Err(invalid(
                "train.val_max_snippets must be at least 1 (leave it out to validate on all)"
                    .into(),
            ));
        }
        if t.epochs == 0 {
            return Err(invalid(
                "train.epochs must be at least 1 (train.max_steps, when set, ends the run \
                 first)"
                    .into(),
            ));
        }
        if t.max_steps == Some(0) {
            return Err(invalid(
                "train.max_steps = 0: nothing would train (leave it out to train for \
                 train.epochs)"
                    .into(),
            ));
        }
        if t.checkpoint_every == 0 || t.keep_checkpoints == 0 {
            return Err(invalid(
                "train.checkpoint_every and train.keep_checkpoints must be at least 1".into(),
            ));
        }
        Ok(self)
    }

    /// Reads the resolved configuration of a run directory.
    pub fn from_run_dir(run_dir: &Path) -> Result<Config> {
        let path = run_dir.join(RESOLVED_CONFIG_FILE);
        if !path.exists() {
            return Err(CbwError::Config {
                path: Some(path),
                message: "not a run directory (no resolved config.toml)".into(),
            });
        }
        Self::from_toml_file(&path)
    }

    /// Number of reference frames per snippet.
    pub fn num_refs(&self) -> usize {
        self.data.snippet_length - 1
    }
}
