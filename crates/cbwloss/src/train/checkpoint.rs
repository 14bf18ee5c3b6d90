//! Checkpoints: model + optimizer + training position, written atomically.
//!
//! Layout inside a run directory:
//! ```text
//! checkpoints/step-00000123/{model.mpk, optimizer.mpk, state.json, config.toml}
//! checkpoints/latest            the name of the newest complete checkpoint
//! ```
//! A checkpoint is written into `checkpoints/.tmp-step-…`, renamed into place, and only then
//! named in `latest` (itself replaced by rename), so a crash at any point leaves the previous
//! checkpoint intact and `latest` never names a partial one.

use std::path::{Path, PathBuf};

use burn::{
    module::{AutodiffModule, Module},
    optim::Optimizer,
    record::{FullPrecisionSettings, NamedMpkFileRecorder, Recorder},
    tensor::{backend::AutodiffBackend, Device},
};
use serde::{Deserialize, Serialize};

use crate::error::{CbwError, Result};

/// Where the loop stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimisation steps done.
    pub step: usize,
    /// The epoch of the next step.
    pub epoch: usize,
    /// Batches of that epoch already done.
    pub batch_in_epoch: usize,
    /// Updates skipped because their gradient was non-finite (over the whole run).
    #[serde(default)]
    pub skipped_updates: usize,
    /// Consecutive skipped updates just before this point.
    #[serde(default)]
    pub skipped_in_a_row: usize,
}

/// Folder of checkpoints inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoints";
const LATEST: &str = "latest";

fn recorder() -> NamedMpkFileRecorder<FullPrecisionSettings> {
    NamedMpkFileRecorder::<FullPrecisionSettings>::new()
}

fn ckpt_err(path: &Path, e: impl std::fmt::Display) -> CbwError {
    CbwError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Writes a checkpoint (with the run's resolved configuration `config_toml`, so a checkpoint
/// folder is usable on its own) and prunes all but the `keep` newest. Returns its folder.
pub fn save<B, M, O>(
    run_dir: &Path,
    model: &M,
    optim: &O,
    state: TrainState,
    config_toml: &str,
    keep: usize,
) -> Result<PathBuf>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let root = run_dir.join(CHECKPOINT_DIR);
    std::fs::create_dir_all(&root).map_err(|e| CbwError::io(&root, e))?;
    let name = format!("step-{:08}", state.step);
    let tmp = root.join(format!(".tmp-{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| CbwError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| CbwError::io(&tmp, e))?;
    model
        .clone()
        .save_file(tmp.join("model"), &recorder())
        .map_err(|e| ckpt_err(&tmp, e))?;
    Recorder::<B>::record(&recorder(), optim.to_record(), tmp.join("optimizer"))
        .map_err(|e| ckpt_err(&tmp, e))?;
    let state_path = tmp.join("state.json");
    let text = serde_json::to_string_pretty(&state).map_err(|e| ckpt_err(&state_path, e))?;
    std::fs::write(&state_path, text).map_err(|e| CbwError::io(&state_path, e))?;
    let config_path = tmp.join(crate::config::RESOLVED_CONFIG_FILE);
    std::fs::write(&config_path, config_toml).map_err(|e| CbwError::io(&config_path, e))?;
    let dest = root.join(&name);
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(|e| CbwError::io(&dest, e))?;
    }
    std::fs::rename(&tmp, &dest).map_err(|e| CbwError::io(&dest, e))?;
    let latest_tmp = root.join(".latest.tmp");
    std::fs::write(&latest_tmp, &name).map_err(|e| CbwError::io(&latest_tmp, e))?;
    std::fs::rename(&latest_tmp, root.join(LATEST))
        .map_err(|e| CbwError::io(root.join(LATEST), e))?;
    prune(&root, keep)?;
    Ok(dest)
}

fn prune(root: &Path, keep: usize) -> Result<()> {
    let mut done: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| CbwError::io(root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step-"))
        })
        .collect();
    done.sort();
    let n = done.len();
    for old in done.into_iter().take(n.saturating_sub(keep)) {
        std::fs::remove_dir_all(&old).map_err(|e| CbwError::io(&old, e))?;
    }
    Ok(())
}

/// The newest complete checkpoint of a run, if any.
pub fn latest(run_dir: &Path) -> Result<Option<PathBuf>> {
    let root = run_dir.join(CHECKPOINT_DIR);
    let path = root.join(LATEST);
    if !path.exists() {
        return Ok(None);
    }
    let name = std::fs::read_to_string(&path).map_err(|e| CbwError::io(&path, e))?;
    let dir = root.join(name.trim());
    if !dir.join("state.json").exists() {
        return Err(ckpt_err(
            &path,
            format!("names {} which is not a complete checkpoint", dir.display()),
        ));
    }
    Ok(Some(dir))
}

/// Loads the model of a checkpoint folder into `model` (any backend).
pub fn load_model<B: burn::tensor::backend::Backend, M: Module<B>>(
    dir: &Path,
    model: M,
    device: &Device<B>,
) -> Result<M> {
    model
        .load_file(dir.join("model"), &recorder(), device)
        .map_err(|e| ckpt_err(&dir.join("model.mpk"), e))
}

/// The model of a run directory's newest checkpoint, with the run's resolved configuration
/// (so inference and evaluation never repeat training flags).
pub fn load_run<B: burn::tensor::backend::Backend>(
    run_dir: &Path,
    device: &Device<B>,
) -> Result<(crate::config::Config, crate::train::CbwModel<B>)> {
    let config = crate::config::Config::from_run_dir(run_dir)?;
    let dir = latest(run_dir)?
        .ok_or_else(|| ckpt_err(run_dir, "the run directory has no checkpoint yet"))?;
    let model = load_model(&dir, crate::train::CbwModel::init(&config, device), device)?;
    Ok((config, model))
}

/// Loads model, optimizer and state of a checkpoint folder.
pub fn load<B, M, O>(
    dir: &Path,
    model: M,
    optim: O,
    device: &Device<B>,
) -> Result<(M, O, TrainState)>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let model = load_model(dir, model, device)?;
    let record = Recorder::<B>::load(&recorder(), dir.join("optimizer"), device)
        .map_err(|e| ckpt_err(&dir.join("optimizer.mpk"), e))?;
    let optim = optim.load_record(record);
    let state_path = dir.join("state.json");
    let text = std::fs::read_to_string(&state_path).map_err(|e| CbwError::io(&state_path, e))?;
    let state = serde_json::from_str(&text).map_err(|e| ckpt_err(&state_path, e))?;
    Ok((model, optim, state))
}
