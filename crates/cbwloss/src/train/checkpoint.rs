//! Checkpoints: model + optimizer + training position, written atomically and durably, with a
//! manifest that lets every load verify what it reads.
//!
//! About 600 lines as one idea: the write, the verified load and the retention of one format.
//!
//! Layout inside a run directory:
//! ```text
//! checkpoints/step-00000123/{model.mpk, optimizer.mpk, state.json, config.toml, manifest.json}
//! checkpoints/latest            the name of the newest complete checkpoint
//! ```
//! (A checkpoint written by `cbw import`, [`save_model_only`], has no `optimizer.mpk`; one of a run
//! with a weight average, [`save_with_average`], also holds `average.mpk`.)
//! The guarantees:
//! - A checkpoint is written into `checkpoints/.tmp-step-…`, every file fsync'ed, the folder
//!   fsync'ed, renamed into place (the parent fsync'ed), and only then named in `latest`
//!   (itself written, fsync'ed and renamed), so a crash or a power loss at any point leaves the
//!   previous checkpoint intact and `latest` never names a partial one.
//! - The checkpoint `latest` names is never removed or rewritten in place: saving the same step
//!   again keeps it; older ones are pruned only after `latest` moved past them.
//! - `manifest.json` holds the SHA-256 and size of every file and the shape of every parameter:
//!   a load verifies every file of the folder (a changed byte, a missing or an unlisted file
//!   is an error naming the file; a folder without a manifest is refused) and compares the
//!   shapes with the network it loads into (another architecture is an error naming the first
//!   tensors that differ) before it touches the weights.
//! - `latest` may only name a checkpoint folder of its own run (a plain folder name).

use std::{
    collections::BTreeMap,
    io::Write,
    path::{Path, PathBuf},
};

use burn::{
    module::{AutodiffModule, Module, ModuleVisitor, Param},
    optim::Optimizer,
    record::{FullPrecisionSettings, NamedMpkBytesRecorder, Recorder},
    tensor::{
        backend::{AutodiffBackend, Backend},
        Device, Tensor,
    },
};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::error::{CbwError, Result};

/// Where the loop stands.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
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
    /// The running average of the clipped global gradient norm
    /// ([`crate::train::clip::GlobalClip`]); none before the first step.
    #[serde(default)]
    pub grad_norm_average: Option<f64>,
}

impl TrainState {
    /// Checks the position against the run's schedule (`steps_per_epoch` batches per epoch):
    /// a state that another dataset or a hand edit produced is refused before anything of the
    /// run is touched.
    pub fn validate(&self, steps_per_epoch: usize) -> std::result::Result<(), String> {
        if self.batch_in_epoch >= steps_per_epoch {
            return Err(format!(
                "batch_in_epoch = {} but an epoch has {steps_per_epoch} batches",
                self.batch_in_epoch
            ));
        }
        let expected = self
            .epoch
            .checked_mul(steps_per_epoch)
            .and_then(|v| v.checked_add(self.batch_in_epoch));
        if expected != Some(self.step) {
            return Err(format!(
                "step = {} does not match epoch {} x {steps_per_epoch} batches + {}: was the \
                 dataset changed since this checkpoint?",
                self.step, self.epoch, self.batch_in_epoch
            ));
        }
        if self.skipped_in_a_row > self.skipped_updates || self.skipped_updates > self.step {
            return Err(format!(
                "skipped_updates = {}, skipped_in_a_row = {} do not fit step {}",
                self.skipped_updates, self.skipped_in_a_row, self.step
            ));
        }
        Ok(())
    }
}

/// Folder of checkpoints inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoints";
/// The manifest of a checkpoint folder.
pub const MANIFEST_FILE: &str = "manifest.json";
const LATEST: &str = "latest";
const TMP_PREFIX: &str = ".tmp-";
const LATEST_TMP: &str = ".latest.tmp";
const MODEL_FILE: &str = "model.mpk";
const OPTIMIZER_FILE: &str = "optimizer.mpk";
/// The weight average's file in a checkpoint folder (`train.weight_average`).
pub const AVERAGE_FILE: &str = "average.mpk";
const STATE_FILE: &str = "state.json";

fn recorder() -> NamedMpkBytesRecorder<FullPrecisionSettings> {
    NamedMpkBytesRecorder::<FullPrecisionSettings>::default()
}

fn ckpt_err(path: &Path, e: impl std::fmt::Display) -> CbwError {
    CbwError::Checkpoint {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// One file of a checkpoint in its manifest.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ManifestFile {
    /// Size in bytes.
    pub bytes: u64,
    /// SHA-256, lower-case hex.
    pub sha256: String,
}

/// What a checkpoint holds, for verification on load.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version of this manifest (1).
    pub version: u32,
    /// Every file of the checkpoint but the manifest.
    pub files: BTreeMap<String, ManifestFile>,
    /// Module path -> shape of every parameter of the model.
    pub parameters: BTreeMap<String, Vec<usize>>,
}

fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The shape of every parameter of `module`, by module path (`depth.encoder.conv1.weight`).
pub fn parameter_shapes<B: Backend, M: Module<B>>(module: &M) -> BTreeMap<String, Vec<usize>> {
    struct Shapes {
        path: Vec<String>,
        out: BTreeMap<String, Vec<usize>>,
    }
    impl<B: Backend> ModuleVisitor<B> for Shapes {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<B, D>>) {
            let mut key = self.path.join(".");
            // Two tensors of one module (a conv's weight and bias) share the path: number the
            // later ones.
            let base = key.clone();
            let mut k = 1;
            while self.out.contains_key(&key) {
                key = format!("{base}#{k}");
                k += 1;
            }
            self.out.insert(key, param.val().dims().to_vec());
        }
    }
    let mut v = Shapes {
        path: Vec::new(),
        out: BTreeMap::new(),
    };
    module.visit(&mut v);
    v.out
}

/// Writes `bytes` to `path` and fsyncs it. A full disk says so, with the path.
fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = std::fs::File::create(path).map_err(|e| CbwError::io(path, e))?;
    f.write_all(bytes)
        .and_then(|_| f.sync_all())
        .map_err(|e| CbwError::io(path, e))
}

/// fsyncs a directory, so the renames inside it survive a power loss.
pub(crate) fn sync_dir(dir: &Path) -> Result<()> {
    std::fs::File::open(dir)
        .and_then(|f| f.sync_all())
        .map_err(|e| CbwError::io(dir, e))
}

/// The name `latest` holds, if the file exists. It may only name a checkpoint folder of this
/// run: a plain folder name (`step-00000123`), never a path that leads elsewhere.
fn latest_name(root: &Path) -> Result<Option<String>> {
    let path = root.join(LATEST);
    let name = match std::fs::read_to_string(&path) {
        Ok(name) => name.trim().to_string(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(CbwError::io(&path, e)),
    };
    let plain = !name.is_empty()
        && name != "."
        && name != ".."
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if !plain {
        return Err(ckpt_err(
            &path,
            format!(
                "names `{}`: it may only name a checkpoint folder of this run (a plain name such \
                 as step-00000123), not a path to another place",
                name.escape_debug()
            ),
        ));
    }
    Ok(Some(name))
}

/// Test-only fault injection: with `CBW_FAULT=checkpoint:STAGE:STEP` in the environment the
/// process aborts (as a `kill -9` would stop it) at that stage of the save of that step, so the
/// crash tests can hit every window of a checkpoint write.
fn fault_point(stage: &str, step: usize) {
    if let Ok(spec) = std::env::var("CBW_FAULT") {
        if spec == format!("checkpoint:{stage}:{step}") {
            std::process::abort();
        }
    }
}

/// Writes a checkpoint (with the run's resolved configuration `config_toml`, so a checkpoint
/// folder is usable on its own) and prunes all but the `keep` newest. Returns its folder.
///
/// Saving a step whose checkpoint `latest` already names (a stop request during that step's
/// save) keeps the existing one: the folder `latest` names is never rewritten.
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
    save_with_average(run_dir, model, optim, None, state, config_toml, keep)
}

/// [`save`], plus the run's weight average ([`crate::train::WeightAverage`]) in
/// `average.mpk` when there is one, so that a resumed run goes on with the same average.
pub fn save_with_average<B, M, O>(
    run_dir: &Path,
    model: &M,
    optim: &O,
    average: Option<&M::InnerModule>,
    state: TrainState,
    config_toml: &str,
    keep: usize,
) -> Result<PathBuf>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    commit(run_dir, state, keep, |tmp| {
        let optim_bytes = Recorder::<B>::record(&recorder(), optim.to_record(), ())
            .map_err(|e| ckpt_err(&tmp.join(OPTIMIZER_FILE), e))?;
        let mut extra = vec![(OPTIMIZER_FILE, optim_bytes)];
        if let Some(avg) = average {
            let bytes =
                Recorder::<B::InnerBackend>::record(&recorder(), avg.clone().into_record(), ())
                    .map_err(|e| ckpt_err(&tmp.join(AVERAGE_FILE), e))?;
            extra.push((AVERAGE_FILE, bytes));
        }
        write_folder(tmp, model, extra, state, config_toml)
    })
}

/// Writes a checkpoint that holds a model and no optimizer state — weights that come from
/// elsewhere (`cbw import`), not from a training run — with every guarantee of [`save`]: the
/// temporary folder, the fsyncs, the rename, then `latest`, and the manifest with checksums and
/// parameter shapes. [`load_model`] and [`load_run`] (inference, evaluation, explain) read it
/// like any other; [`load`] (resuming training) refuses it, naming what is missing.
pub fn save_model_only<B, M>(
    run_dir: &Path,
    model: &M,
    state: TrainState,
    config_toml: &str,
) -> Result<PathBuf>
where
    B: Backend,
    M: Module<B>,
{
    commit(run_dir, state, 1, |tmp| {
        write_folder(tmp, model, Vec::new(), state, config_toml)
    })
}

/// The protocol of every checkpoint write: `fill` writes the files into a fresh temporary
/// folder, which is renamed into place and then named in `latest`; older checkpoints beyond
/// `keep` are pruned last.
fn commit(
    run_dir: &Path,
    state: TrainState,
    keep: usize,
    fill: impl FnOnce(&Path) -> Result<()>,
) -> Result<PathBuf> {
    let root = run_dir.join(CHECKPOINT_DIR);
    std::fs::create_dir_all(&root).map_err(|e| CbwError::io(&root, e))?;
    let name = format!("step-{:08}", state.step);
    let dest = root.join(&name);
    if latest_name(&root)?.as_deref() == Some(name.as_str()) && dest.join(STATE_FILE).exists() {
        return Ok(dest);
    }
    let tmp = root.join(format!("{TMP_PREFIX}{name}"));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| CbwError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| CbwError::io(&tmp, e))?;
    // A failed write (a full disk) removes the partial folder at once: it would only hold
    // the space the next attempt needs.
    fill(&tmp).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&tmp);
    })?;
    if dest.exists() {
        // A complete folder of this step that `latest` does not name (a crash between its
        // rename and the move of `latest`): replaced.
        std::fs::remove_dir_all(&dest).map_err(|e| CbwError::io(&dest, e))?;
    }
    fault_point("before-rename", state.step);
    std::fs::rename(&tmp, &dest).map_err(|e| CbwError::io(&dest, e))?;
    sync_dir(&root)?;
    fault_point("before-latest", state.step);
    let latest_tmp = root.join(LATEST_TMP);
    write_synced(&latest_tmp, name.as_bytes())?;
    std::fs::rename(&latest_tmp, root.join(LATEST))
        .map_err(|e| CbwError::io(root.join(LATEST), e))?;
    sync_dir(&root)?;
    fault_point("before-prune", state.step);
    prune(&root, keep, &name)?;
    Ok(dest)
}

/// Writes every file of a checkpoint (the optimizer's record when there is one) and its
/// manifest into `tmp`, each fsync'ed, then the folder.
fn write_folder<B, M>(
    tmp: &Path,
    model: &M,
    extra: Vec<(&str, Vec<u8>)>,
    state: TrainState,
    config_toml: &str,
) -> Result<()>
where
    B: Backend,
    M: Module<B>,
{
    let model_bytes = Recorder::<B>::record(&recorder(), model.clone().into_record(), ())
        .map_err(|e| ckpt_err(&tmp.join(MODEL_FILE), e))?;
    let state_text = serde_json::to_string_pretty(&state).map_err(|e| ckpt_err(tmp, e))?;
    let mut files: Vec<(&str, &[u8])> = vec![(MODEL_FILE, &model_bytes)];
    for (name, bytes) in &extra {
        files.push((name, bytes));
    }
    files.push((STATE_FILE, state_text.as_bytes()));
    files.push((crate::config::RESOLVED_CONFIG_FILE, config_toml.as_bytes()));
    let mut manifest = Manifest {
        version: 1,
        files: BTreeMap::new(),
        parameters: parameter_shapes(model),
    };
    for (i, (file, bytes)) in files.iter().enumerate() {
        write_synced(&tmp.join(file), bytes)?;
        manifest.files.insert(
            file.to_string(),
            ManifestFile {
                bytes: bytes.len() as u64,
                sha256: sha256_hex(bytes),
            },
        );
        if i == 0 {
            fault_point("files", state.step);
        }
    }
    let manifest_text = serde_json::to_string_pretty(&manifest).map_err(|e| ckpt_err(tmp, e))?;
    write_synced(&tmp.join(MANIFEST_FILE), manifest_text.as_bytes())?;
    sync_dir(tmp)
}

/// Removes all but the `keep` newest complete checkpoints; never `protect` (the one `latest`
/// names).
fn prune(root: &Path, keep: usize, protect: &str) -> Result<()> {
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
    for old in done.into_iter().take(n.saturating_sub(keep.max(1))) {
        if old.file_name().is_some_and(|n| n == protect) {
            continue;
        }
        std::fs::remove_dir_all(&old).map_err(|e| CbwError::io(&old, e))?;
    }
    Ok(())
}

/// Removes what an interrupted save of this run left behind (`checkpoints/.tmp-*`,
/// `checkpoints/.latest.tmp`). Call it only while holding the run's lock.
pub fn remove_stale_temporaries(run_dir: &Path) -> Result<()> {
    let root = run_dir.join(CHECKPOINT_DIR);
    let Ok(entries) = std::fs::read_dir(&root) else {
        return Ok(());
    };
    for e in entries.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with(TMP_PREFIX) {
            tracing::info!("removing {} (left by an interrupted save)", p.display());
            std::fs::remove_dir_all(&p).map_err(|e| CbwError::io(&p, e))?;
        } else if name == LATEST_TMP {
            std::fs::remove_file(&p).map_err(|e| CbwError::io(&p, e))?;
        }
    }
    Ok(())
}

/// The newest complete checkpoint of a run, if any.
pub fn latest(run_dir: &Path) -> Result<Option<PathBuf>> {
    let root = run_dir.join(CHECKPOINT_DIR);
    let Some(name) = latest_name(&root)? else {
        return Ok(None);
    };
    let dir = root.join(&name);
    if !dir.join(STATE_FILE).exists() {
        return Err(ckpt_err(
            &root.join(LATEST),
            format!("names {} which is not a complete checkpoint", dir.display()),
        ));
    }
    Ok(Some(dir))
}

/// The manifest of a checkpoint folder. Every checkpoint cbw writes has one; a folder without
/// it cannot be verified, and is refused.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(ckpt_err(
                &path,
                "missing: every checkpoint cbw writes lists the SHA-256 of its files there, \
                 and without it nothing in the folder can be verified",
            ))
        }
        Err(e) => return Err(CbwError::io(&path, e)),
    };
    serde_json::from_str(&text).map_err(|e| ckpt_err(&path, format!("unreadable manifest: {e}")))
}

/// Verifies a checkpoint folder as a whole: every file the manifest lists is there with its
/// size and SHA-256, and the folder holds no file the manifest does not list.
pub fn verify_folder(dir: &Path, manifest: &Manifest) -> Result<()> {
    verify_keeping(dir, manifest, &[]).map(|_| ())
}

/// [`verify_folder`], returning the bytes of the files named in `keep` (each file is read from
/// disk once: the others are hashed as they stream by).
fn verify_keeping(
    dir: &Path,
    manifest: &Manifest,
    keep: &[&str],
) -> Result<BTreeMap<String, Vec<u8>>> {
    let mut kept = BTreeMap::new();
    for name in manifest.files.keys() {
        if keep.contains(&name.as_str()) {
            kept.insert(name.clone(), read_verified(dir, name, manifest)?);
        } else {
            hash_verified(dir, name, manifest)?;
        }
    }
    let entries = std::fs::read_dir(dir).map_err(|e| CbwError::io(dir, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| CbwError::io(dir, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if name != MANIFEST_FILE && !manifest.files.contains_key(&name) {
            return Err(ckpt_err(
                &entry.path(),
                "is not listed in the checkpoint's manifest (a checkpoint holds only the \
                 files cbw wrote into it)",
            ));
        }
    }
    Ok(kept)
}

/// A checkpoint folder verified as a whole against its manifest, holding the bytes of the
/// files it was opened for.
struct Verified {
    dir: PathBuf,
    manifest: Manifest,
    bytes: BTreeMap<String, Vec<u8>>,
}

impl Verified {
    fn open(dir: &Path, keep: &[&str]) -> Result<Verified> {
        let manifest = read_manifest(dir)?;
        let bytes = verify_keeping(dir, &manifest, keep)?;
        Ok(Verified {
            dir: dir.to_path_buf(),
            manifest,
            bytes,
        })
    }

    /// The verified bytes of `file`, which the folder was opened for.
    fn take(&mut self, file: &str) -> Result<Vec<u8>> {
        self.bytes.remove(file).ok_or_else(|| {
            ckpt_err(
                &self.dir.join(file),
                "not listed in the checkpoint's manifest",
            )
        })
    }

    /// A record file decoded and handed to `apply` (a module's or an optimizer's
    /// `load_record`). burn panics when a record does not fit (the shapes were checked; kept
    /// as a guard).
    fn load_into<B: Backend, R: burn::record::Record<B>, T>(
        &mut self,
        file: &str,
        device: &Device<B>,
        apply: impl FnOnce(R) -> T,
    ) -> Result<T> {
        let path = self.dir.join(file);
        let bytes = self.take(file)?;
        let record =
            Recorder::<B>::load(&recorder(), bytes, device).map_err(|e| ckpt_err(&path, e))?;
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| apply(record)))
            .map_err(|_| ckpt_err(&path, "does not fit this network's architecture"))
    }

    /// A record file loaded into `module`.
    fn record<B: Backend, M: Module<B>>(
        &mut self,
        file: &str,
        module: M,
        device: &Device<B>,
    ) -> Result<M> {
        self.load_into(file, device, |r| module.load_record(r))
    }

    /// An optimizer's record file loaded into `optim`.
    fn record_optimizer<B, M, O>(&mut self, file: &str, optim: O, device: &Device<B>) -> Result<O>
    where
        B: AutodiffBackend,
        M: AutodiffModule<B>,
        O: Optimizer<M, B>,
    {
        self.load_into(file, device, |r| optim.load_record(r))
    }

    /// The model, after checking the network's parameter shapes against the recorded ones.
    fn model<B: Backend, M: Module<B>>(&mut self, model: M, device: &Device<B>) -> Result<M> {
        let diff = shape_differences(&self.manifest.parameters, &parameter_shapes(&model));
        if !diff.is_empty() {
            return Err(ckpt_err(
                &self.dir,
                format!(
                    "written for another architecture ({} tensors differ: {}{}); the run's \
                     config.toml must match the network that trained it",
                    diff.len(),
                    diff[..diff.len().min(3)].join("; "),
                    if diff.len() > 3 { "; ..." } else { "" }
                ),
            ));
        }
        self.record(MODEL_FILE, model, device)
    }

    /// The weight average, when the checkpoint holds one.
    fn average<B: Backend, M: Module<B>>(
        &mut self,
        model: M,
        device: &Device<B>,
    ) -> Result<Option<M>> {
        if !self.manifest.files.contains_key(AVERAGE_FILE) {
            return Ok(None);
        }
        self.record(AVERAGE_FILE, model, device).map(Some)
    }
}

/// Hashes one file of a checkpoint as it streams by and checks it against the manifest.
fn hash_verified(dir: &Path, file: &str, manifest: &Manifest) -> Result<()> {
    use std::io::Read;
    let path = dir.join(file);
    let entry = manifest
        .files
        .get(file)
        .ok_or_else(|| ckpt_err(&path, "not listed in the checkpoint's manifest"))?;
    let mut f = std::fs::File::open(&path).map_err(|e| CbwError::io(&path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut len = 0u64;
    loop {
        let n = f.read(&mut buf).map_err(|e| CbwError::io(&path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
        len += n as u64;
    }
    let hex: String = hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    check_entry(&path, entry, len, &hex)
}

/// The size and SHA-256 of a file against its manifest entry.
fn check_entry(path: &Path, entry: &ManifestFile, len: u64, sha256: &str) -> Result<()> {
    if entry.bytes != len || entry.sha256 != sha256 {
        return Err(ckpt_err(
            path,
            format!(
                "checksum mismatch: the file changed after the checkpoint was written \
                 ({len} bytes, manifest says {})",
                entry.bytes
            ),
        ));
    }
    Ok(())
}

/// Reads one file of a checkpoint and checks it against the manifest.
fn read_verified(dir: &Path, file: &str, manifest: &Manifest) -> Result<Vec<u8>> {
    let path = dir.join(file);
    let entry = manifest
        .files
        .get(file)
        .ok_or_else(|| ckpt_err(&path, "not listed in the checkpoint's manifest"))?;
    let bytes = std::fs::read(&path).map_err(|e| CbwError::io(&path, e))?;
    check_entry(&path, entry, bytes.len() as u64, &sha256_hex(&bytes))?;
    Ok(bytes)
}

/// The differences between the parameter shapes a checkpoint recorded and a network's.
fn shape_differences(
    recorded: &BTreeMap<String, Vec<usize>>,
    here: &BTreeMap<String, Vec<usize>>,
) -> Vec<String> {
    let mut out = Vec::new();
    for (k, v) in recorded {
        match here.get(k) {
            Some(h) if h == v => {}
            Some(h) => out.push(format!("`{k}` is {v:?} in the checkpoint, {h:?} here")),
            None => out.push(format!("`{k}` {v:?} is in the checkpoint, not here")),
        }
    }
    for (k, h) in here {
        if !recorded.contains_key(k) {
            out.push(format!("`{k}` {h:?} is here, not in the checkpoint"));
        }
    }
    out
}

/// Loads the model of a checkpoint folder into `model` (any backend), after verifying the
/// whole folder against its manifest ([`verify_folder`]) and the network's parameter shapes
/// against the shapes it recorded.
pub fn load_model<B: Backend, M: Module<B>>(dir: &Path, model: M, device: &Device<B>) -> Result<M> {
    Verified::open(dir, &[MODEL_FILE])?.model(model, device)
}

/// The model of a run directory's newest checkpoint, with the run's resolved configuration
/// (so inference and evaluation never repeat training flags): its weight average when the
/// checkpoint holds one (`train.weight_average`), else its trained weights.
pub fn load_run<B: Backend>(
    run_dir: &Path,
    device: &Device<B>,
) -> Result<(crate::config::Config, crate::train::CbwModel<B>)> {
    let config = crate::config::Config::from_run_dir(run_dir)?;
    let (h, w) = (config.data.height, config.data.width);
    crate::memory::check_fits(
        "inference",
        &format!(
            "data.height x data.width = {h}x{w} in {}",
            run_dir.join(crate::config::RESOLVED_CONFIG_FILE).display()
        ),
        crate::memory::inference_bytes(h, w),
    )?;
    let dir = latest(run_dir)?
        .ok_or_else(|| ckpt_err(run_dir, "the run directory has no checkpoint yet"))?;
    let mut folder = Verified::open(&dir, &[MODEL_FILE, AVERAGE_FILE])?;
    let model = folder.model(crate::train::CbwModel::init(&config, device), device)?;
    // A run that keeps a weight average is evaluated (and so run) with it.
    let model = match folder.average(model.clone(), device)? {
        Some(avg) => {
            tracing::info!("{}: the run's weight average (average.mpk)", dir.display());
            avg
        }
        None => model,
    };
    Ok((config, model))
}

/// `model` with the weights of `run_dir`'s newest checkpoint ([`load_run`]: its weight average
/// when it keeps one): the start of a fine-tuning run (`model.init_from`). The two networks
/// must have the same parameters, shape for shape (an error naming the run and the first
/// differences otherwise); BatchNorm's running statistics come along.
pub fn init_from_run<B: Backend>(
    model: crate::train::CbwModel<B>,
    run_dir: &Path,
    device: &Device<B>,
) -> Result<crate::train::CbwModel<B>> {
    let (_, loaded) = load_run::<B>(run_dir, device).map_err(|e| match e {
        CbwError::Checkpoint { path, message } => CbwError::Checkpoint {
            path,
            message: format!("model.init_from: {message}"),
        },
        other => ckpt_err(run_dir, format!("model.init_from: {other}")),
    })?;
    let diffs = shape_differences(&parameter_shapes(&loaded), &parameter_shapes(&model));
    if !diffs.is_empty() {
        return Err(ckpt_err(
            run_dir,
            format!(
                "model.init_from: that run's networks are not this run's ({} differences, \
                 e.g. {}); model.backbone and model.pose_net must match",
                diffs.len(),
                diffs.iter().take(3).cloned().collect::<Vec<_>>().join("; ")
            ),
        ));
    }
    tracing::info!(
        "DepthNet and CameraNet start from {} (fine-tuning: steps, optimizer and schedule start afresh)",
        run_dir.display()
    );
    Ok(loaded)
}

/// What [`load`] gives: a checkpoint's model, optimizer, position and weight average.
pub struct Loaded<B: AutodiffBackend, M: AutodiffModule<B>, O> {
    /// The trained model.
    pub model: M,
    /// The optimizer with its state.
    pub optim: O,
    /// Where training stood.
    pub state: TrainState,
    /// The weight average (`train.weight_average`), when the checkpoint holds one, on the
    /// inner backend.
    pub average: Option<M::InnerModule>,
}

/// Loads model, optimizer, state and weight average of a checkpoint folder, the whole folder
/// verified against the manifest first (each file read once).
pub fn load<B, M, O>(dir: &Path, model: M, optim: O, device: &Device<B>) -> Result<Loaded<B, M, O>>
where
    B: AutodiffBackend,
    M: AutodiffModule<B>,
    O: Optimizer<M, B>,
{
    let manifest = read_manifest(dir)?;
    if !manifest.files.contains_key(OPTIMIZER_FILE) {
        return Err(ckpt_err(
            dir,
            "holds a model and no optimizer state (weights brought in by `cbw import`, not \
             trained here): `cbw infer`, `cbw eval` and `cbw explain` run it, but training \
             cannot resume from it",
        ));
    }
    let mut folder = Verified::open(dir, &[STATE_FILE, MODEL_FILE, OPTIMIZER_FILE, AVERAGE_FILE])?;
    let state_bytes = folder.take(STATE_FILE)?;
    let state: TrainState =
        serde_json::from_slice(&state_bytes).map_err(|e| ckpt_err(&dir.join(STATE_FILE), e))?;
    let model = folder.model(model, device)?;
    let average = folder.average(model.valid(), device)?;
    let optim = folder.record_optimizer(OPTIMIZER_FILE, optim, device)?;
    Ok(Loaded {
        model,
        optim,
        state,
        average,
    })
}
