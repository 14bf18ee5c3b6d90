//! Checkpoints of the field's PyTorch projects in, cbw's DepthNet out.
//!
//! About 600 lines as one idea: reading a foreign checkpoint file by tensor name (`.pth`,
//! `.safetensors`) and loading DepthNet from it, shared by both importers.
//!
//! cbw's DepthNet is monodepth2's depth network (a torchvision ResNet-18/50 encoder and the
//! U-Net decoder of reflection-padded 3x3 convs with ELU, sigmoid disparity heads), so its
//! weights move between the two by name alone: [`monodepth2`] reads monodepth2's
//! `encoder.pth` + `depth.pth` (and refuses its pose network, which does not map) and writes
//! cbw's DepthNet under monodepth2's and torchvision's names as `.safetensors`;
//! [`sc_sfmlearner`] reads SC-SfMLearner-Release's `dispnet` checkpoints (the same network
//! under one more prefix) and refuses its `exp_pose` pair network.
//!
//! What comes in becomes a cbw run directory (`config.toml`, a model-only checkpoint from
//! [`crate::train::checkpoint::save_model_only`], and `import.json` saying where the weights
//! came from) that `cbw infer`, `cbw eval depth --checkpoint` and `cbw explain` take like a
//! trained run. CameraNet is not imported: the run's CameraNet is freshly initialised, and
//! the pose commands refuse such a run ([`untrained_camera`]).

pub mod monodepth2;
pub mod onnx;
pub mod sc_sfmlearner;
mod torch_save;

use std::{
    collections::BTreeMap,
    path::{Path, PathBuf},
};

use burn::{
    module::ParamId,
    tensor::{backend::Backend, DType, TensorData},
};
use burn_store::{ModuleSnapshot, TensorSnapshot};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{
    config::{Config, RESOLVED_CONFIG_FILE},
    error::{CbwError, Result},
    models::{Backbone, DepthNet, DepthNetConfig},
    train::{checkpoint, checkpoint::TrainState, lock::RunLock, CbwModel},
};

/// The provenance file of an imported run.
pub const IMPORT_FILE: &str = "import.json";

fn fail(path: &Path, message: impl Into<String>) -> CbwError {
    CbwError::Checkpoint {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// A non-tensor entry of a checkpoint (monodepth2's `height`, `width`, `use_stereo`;
/// SC-SfMLearner's `epoch`; a `.safetensors` file's metadata).
#[derive(Debug, Clone, PartialEq)]
pub enum Scalar {
    /// An integer.
    Int(i64),
    /// A boolean.
    Bool(bool),
    /// A float.
    Float(f64),
    /// Text (every `.safetensors` metadata value).
    Text(String),
}

/// A checkpoint file read by name: its float tensors (lazily: the data is read when used) and
/// the scalar entries beside them.
pub struct TensorFile {
    /// The file.
    pub path: PathBuf,
    tensors: BTreeMap<String, TensorSnapshot>,
    /// Top-level non-tensor entries.
    pub scalars: BTreeMap<String, Scalar>,
}

impl std::fmt::Debug for TensorFile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TensorFile")
            .field("path", &self.path)
            .field("tensors", &self.tensors.len())
            .field("scalars", &self.scalars)
            .finish()
    }
}

impl TensorFile {
    /// Reads a PyTorch checkpoint (`torch.save` of a dict, zip or legacy format: `.pth`, `.pt`,
    /// `.pth.tar`, ...) or a `.safetensors` file. `key`: the tensors sit in that entry of the
    /// top-level dict (SC-SfMLearner's `state_dict`) rather than at the top.
    pub fn read(path: &Path, key: Option<&str>) -> Result<TensorFile> {
        if !path.is_file() {
            return Err(fail(
                path,
                if path.exists() {
                    "is not a file"
                } else {
                    "no such file"
                },
            ));
        }
        let is_safetensors = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("safetensors"));
        if is_safetensors {
            Self::read_safetensors(path)
        } else {
            Self::read_pytorch(path, key)
        }
    }

    fn read_pytorch(path: &Path, key: Option<&str>) -> Result<TensorFile> {
        use burn_store::pytorch::{reader::PickleValue, PytorchReader};
        torch_save::check(path)?;
        let reader = match key {
            Some(k) => PytorchReader::with_top_level_key(path, k),
            None => PytorchReader::new(path),
        }
        .map_err(|e| {
            fail(
                path,
                format!(
                    "cannot read it as a PyTorch checkpoint{}: {e}",
                    key.map(|k| format!(" with a `{k}` entry"))
                        .unwrap_or_default()
                ),
            )
        })?;
        let mut tensors = BTreeMap::new();
        for (name, t) in reader.into_tensors() {
            if is_float(t.dtype) {
                tensors.insert(name, t);
            }
        }
        // The scalars of the top-level dict (zip format, PyTorch >= 1.6, through burn-store's
        // reader; the legacy format of older PyTorch, in which monodepth2's released models
        // are saved, read here); a file whose pickle holds something else has none.
        let mut scalars = BTreeMap::new();
        if let Ok(PickleValue::Dict(entries)) = PytorchReader::read_pickle_data(path, None) {
            for (k, v) in entries {
                let s = match v {
                    PickleValue::Int(i) => Scalar::Int(i),
                    PickleValue::Bool(b) => Scalar::Bool(b),
                    PickleValue::Float(f) => Scalar::Float(f),
                    PickleValue::String(s) if !s.starts_with("<Tensor") => Scalar::Text(s),
                    _ => continue,
                };
                scalars.insert(k, s);
            }
        } else {
            scalars = legacy_scalars(path);
        }
        Ok(TensorFile {
            path: path.to_path_buf(),
            tensors,
            scalars,
        })
    }

    fn read_safetensors(path: &Path) -> Result<TensorFile> {
        use safetensors::{tensor::Dtype, SafeTensors};
        let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
        let bad = |e: safetensors::SafeTensorError| {
            fail(path, format!("cannot read it as a .safetensors file: {e}"))
        };
        let (_, meta) = SafeTensors::read_metadata(&bytes).map_err(bad)?;
        let file = SafeTensors::deserialize(&bytes).map_err(bad)?;
        let mut tensors = BTreeMap::new();
        for (name, view) in file.tensors() {
            let dtype = match view.dtype() {
                Dtype::F32 => DType::F32,
                Dtype::F64 => DType::F64,
                Dtype::F16 => DType::F16,
                Dtype::BF16 => DType::BF16,
                // Integer buffers (`num_batches_tracked`) carry nothing a DepthNet uses.
                _ => continue,
            };
            let data = TensorData::from_bytes_vec(view.data().to_vec(), view.shape(), dtype);
            let snapshot =
                TensorSnapshot::from_data(data, vec![name.clone()], Vec::new(), ParamId::new());
            tensors.insert(name, snapshot);
        }
        let scalars = meta
            .metadata()
            .iter()
            .flatten()
            .map(|(k, v)| (k.clone(), Scalar::Text(v.clone())))
            .collect();
        Ok(TensorFile {
            path: path.to_path_buf(),
            tensors,
            scalars,
        })
    }

    /// The tensor names, sorted.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// Number of float tensors.
    pub fn len(&self) -> usize {
        self.tensors.len()
    }

    /// Whether the file holds no float tensor.
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }

    /// Whether the file holds a tensor of that name.
    pub fn has(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    /// The shape of a tensor.
    pub fn shape(&self, name: &str) -> Option<Vec<usize>> {
        self.tensors.get(name).map(|t| t.shape.to_vec())
    }

    /// An integer entry (`Int`, or `Text` holding one as `.safetensors` metadata does).
    pub fn int(&self, key: &str) -> Option<i64> {
        match self.scalars.get(key)? {
            Scalar::Int(i) => Some(*i),
            Scalar::Text(t) => t.trim().parse().ok(),
            _ => None,
        }
    }

    /// A few tensor names, for messages: "`a`, `b`, `c`, ... (N tensors)".
    pub fn sample_names(&self) -> String {
        let names: Vec<String> = self.names().take(3).map(|n| format!("`{n}`")).collect();
        if names.is_empty() {
            return "no float tensors".into();
        }
        format!(
            "{} tensors, e.g. {}",
            self.len(),
            names.join(", ") + if self.len() > 3 { ", ..." } else { "" }
        )
    }

    /// A tensor under a new module path, as f32, its data read now (so a storage that cannot
    /// be read is an error naming the file and the tensor). `None`: no such tensor.
    fn snapshot_as(&self, name: &str, module_path: &str) -> Result<Option<TensorSnapshot>> {
        let Some(t) = self.tensors.get(name) else {
            return Ok(None);
        };
        let data = t.to_data().map_err(|e| {
            fail(
                &self.path,
                format!("cannot read the data of tensor `{name}`: {e:?}"),
            )
        })?;
        Ok(Some(TensorSnapshot::from_data(
            data.convert::<f32>(),
            module_path.split('.').map(str::to_string).collect(),
            Vec::new(),
            ParamId::new(),
        )))
    }
}

/// The scalar entries of the top-level dict of a legacy-format `torch.save` file (PyTorch
/// before 1.6: four pickles — magic number, protocol version, system info, the object — then
/// the storages). The object is parsed with a data source that is never read (its tensors are
/// references; only the scalars are taken). Empty for any other file.
fn legacy_scalars(path: &Path) -> BTreeMap<String, Scalar> {
    use burn_store::pytorch::{
        lazy_data::LazyDataSource,
        pickle_reader::{read_pickle, read_pickle_with_data, Object},
    };
    let object = (|| {
        let mut r = std::io::BufReader::new(std::fs::File::open(path).ok()?);
        for _ in 0..3 {
            read_pickle(&mut r).ok()?;
        }
        let unused = std::sync::Arc::new(LazyDataSource::from_legacy_multi_storage(path, 0, 0));
        read_pickle_with_data(&mut r, unused).ok()
    })();
    let Some(Object::Dict(entries)) = object else {
        return BTreeMap::new();
    };
    entries
        .into_iter()
        .filter_map(|(k, v)| {
            let s = match v {
                Object::Int(i) => Scalar::Int(i),
                Object::Bool(b) => Scalar::Bool(b),
                Object::Float(f) => Scalar::Float(f),
                Object::String(s) => Scalar::Text(s),
                _ => return None,
            };
            Some((k, s))
        })
        .collect()
}

/// A module tensor's values as f32 (`path`: its module path, for the error).
pub(crate) fn snapshot_values(s: &TensorSnapshot, path: &str) -> Result<Vec<f32>> {
    s.to_data()
        .map_err(|e| CbwError::Invalid(format!("cannot read `{path}`: {e:?}")))?
        .convert::<f32>()
        .to_vec::<f32>()
        .map_err(|e| CbwError::Invalid(format!("cannot read `{path}`: {e:?}")))
}

fn is_float(d: DType) -> bool {
    matches!(d, DType::F32 | DType::F64 | DType::F16 | DType::BF16)
}

/// Where each DepthNet tensor comes from: `(file, name in it)` for a DepthNet module path, or
/// `None` when the layout has no name for it (a bug in the mapping).
pub(crate) type SourceOf<'a> = dyn Fn(&str) -> Option<(&'a TensorFile, String)> + 'a;

/// The tensor names taken from each file, by file.
pub(crate) type UsedNames = BTreeMap<PathBuf, Vec<String>>;

/// Builds a DepthNet with `backbone` and fills every tensor from the files by `source`;
/// every tensor must be there with the right shape. Returns the net and the names read from
/// each file (for the caller's check of what was left over).
pub(crate) fn load_depth_net<'a, B: Backend>(
    backbone: Backbone,
    source: &SourceOf<'a>,
    device: &B::Device,
) -> Result<(DepthNet<B>, UsedNames)> {
    let mut net = DepthNetConfig { backbone }.init::<B>(device);
    let mut snapshots = Vec::new();
    let mut used = UsedNames::new();
    let mut missing: BTreeMap<PathBuf, Vec<String>> = BTreeMap::new();
    let mut wrong: Vec<String> = Vec::new();
    for own in net.collect(None, None, false) {
        let path = own.full_path();
        let (file, name) = source(&path).ok_or_else(|| {
            CbwError::Invalid(format!("no peer name for DepthNet tensor `{path}` (a bug)"))
        })?;
        match file.shape(&name) {
            None => missing
                .entry(file.path.clone())
                .or_default()
                .push(format!("`{name}`")),
            Some(s) if s != own.shape.to_vec() => wrong.push(format!(
                "{}: `{name}` is {s:?}, DepthNet's {} needs {:?}",
                file.path.display(),
                backbone.name(),
                own.shape.to_vec()
            )),
            Some(_) => {
                let snapshot = file.snapshot_as(&name, &path)?.ok_or_else(|| {
                    CbwError::Invalid(format!("`{name}` vanished from its file (a bug)"))
                })?;
                snapshots.push(snapshot);
                used.entry(file.path.clone()).or_default().push(name);
            }
        }
    }
    if let Some((file, names)) = missing.into_iter().next() {
        return Err(fail(
            &file,
            format!(
                "{} tensors of the {} depth network missing: {}{}",
                names.len(),
                backbone.name(),
                names[..names.len().min(4)].join(", "),
                if names.len() > 4 { ", ..." } else { "" }
            ),
        ));
    }
    if !wrong.is_empty() {
        return Err(CbwError::Invalid(format!(
            "{} tensors have another shape: {}{}",
            wrong.len(),
            wrong[..wrong.len().min(3)].join("; "),
            if wrong.len() > 3 { "; ..." } else { "" }
        )));
    }
    let result = net.apply(snapshots, None, None, false);
    if !result.errors.is_empty() || !result.missing.is_empty() || !result.unused.is_empty() {
        return Err(CbwError::Invalid(format!(
            "DepthNet did not take the tensors (a bug): errors {:?}, missing {:?}, unused {:?}",
            result.errors, result.missing, result.unused
        )));
    }
    Ok((net, used))
}

/// Refuses leftover tensors: every tensor of `file` must be in `used` or `ignorable`.
pub(crate) fn check_leftovers(
    file: &TensorFile,
    used: &UsedNames,
    ignorable: impl Fn(&str) -> bool,
    what: &str,
) -> Result<()> {
    let used: std::collections::BTreeSet<&str> = used
        .get(&file.path)
        .map(|v| v.iter().map(String::as_str).collect())
        .unwrap_or_default();
    let left: Vec<String> = file
        .names()
        .filter(|n| !used.contains(n) && !ignorable(n))
        .map(|n| format!("`{n}`"))
        .collect();
    if left.is_empty() {
        return Ok(());
    }
    Err(fail(
        &file.path,
        format!(
            "{} tensors that {what} does not have: {}{}",
            left.len(),
            left[..left.len().min(4)].join(", "),
            if left.len() > 4 { ", ..." } else { "" }
        ),
    ))
}

/// The ResNet of a torchvision-named encoder under `prefix` (`encoder.` for monodepth2), from
/// its block counts and block type; anything but ResNet-18/50 with 3 input channels is an
/// error that names it.
pub(crate) fn detect_backbone(file: &TensorFile, prefix: &str) -> Result<Backbone> {
    let conv1 = format!("{prefix}conv1.weight");
    let Some(shape) = file.shape(&conv1) else {
        return Err(fail(&file.path, format!("no `{conv1}`")));
    };
    if shape.len() != 4 || shape[0] != 64 {
        return Err(fail(
            &file.path,
            format!("`{conv1}` is {shape:?}: not a torchvision ResNet's first convolution"),
        ));
    }
    if shape[1] != 3 {
        return Err(fail(
            &file.path,
            format!(
                "`{conv1}` takes {} input channels: this encoder reads {} stacked frames (a \
                 pose encoder), a depth encoder reads one RGB image (3 channels)",
                shape[1],
                shape[1] as f64 / 3.0
            ),
        ));
    }
    let mut blocks = [0usize; 4];
    for (l, n) in blocks.iter_mut().enumerate() {
        while file.has(&format!("{prefix}layer{}.{}.conv1.weight", l + 1, *n)) {
            *n += 1;
        }
    }
    let bottleneck = file.has(&format!("{prefix}layer1.0.conv3.weight"));
    match (blocks, bottleneck) {
        ([2, 2, 2, 2], false) => Ok(Backbone::Resnet18),
        ([3, 4, 6, 3], true) => Ok(Backbone::Resnet50),
        (b, bottle) => {
            let name = match (b, bottle) {
                ([3, 4, 6, 3], false) => "ResNet-34",
                ([3, 4, 23, 3], true) => "ResNet-101",
                ([3, 8, 36, 3], true) => "ResNet-152",
                _ => "a ResNet",
            };
            Err(fail(
                &file.path,
                format!(
                    "the encoder is {name} ({} blocks {b:?}): cbw's DepthNet has ResNet-18 and \
                     ResNet-50 encoders",
                    if bottle { "bottleneck" } else { "basic" }
                ),
            ))
        }
    }
}

/// One input file of an import, for `import.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourceFile {
    /// The path as given.
    pub path: PathBuf,
    /// Its size in bytes.
    pub bytes: u64,
    /// Its SHA-256, lower-case hex.
    pub sha256: String,
}

impl SourceFile {
    fn of(path: &Path) -> Result<SourceFile> {
        let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
        Ok(SourceFile {
            path: path.to_path_buf(),
            bytes: bytes.len() as u64,
            sha256: Sha256::digest(&bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect(),
        })
    }
}

/// `import.json`: where an imported run's weights came from and what was not carried over.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImportRecord {
    /// The project whose checkpoint this is (`monodepth2`, `sc-sfmlearner`).
    pub source: String,
    /// The files read.
    pub files: Vec<SourceFile>,
    /// DepthNet's encoder as found in the files.
    pub backbone: Backbone,
    /// The input size (`height` x `width`).
    pub height: usize,
    /// See `height`.
    pub width: usize,
    /// Where the size came from (the file's entries, or `--size`).
    pub size_from: String,
    /// Tensors of the files not used, and why.
    pub dropped: Vec<String>,
    /// How the imported disparity becomes depth, against the source project's conversion.
    pub depth_note: String,
    /// Why CameraNet is not imported; the run's CameraNet is freshly initialised.
    pub camera_net: String,
}

/// The import record of a run directory, if it was made by `cbw import`.
pub fn import_record(run_dir: &Path) -> Result<Option<ImportRecord>> {
    let path = run_dir.join(IMPORT_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| fail(&path, format!("unreadable import record: {e}"))),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(CbwError::io(&path, e)),
    }
}

/// Why the run's CameraNet must not be used, when it was imported without one: the pose
/// commands refuse it with this text, `cbw explain` warns with it.
pub fn untrained_camera(run_dir: &Path) -> Result<Option<String>> {
    Ok(import_record(run_dir)?.map(|r| {
        format!(
            "{}: this run was made by `cbw import {}` from a depth network alone; its \
             CameraNet is untrained (freshly initialised), so its poses mean nothing ({})",
            run_dir.display(),
            r.source,
            r.camera_net
        )
    }))
}

/// Writes an imported DepthNet as a cbw run directory: the resolved `config.toml`, a
/// model-only checkpoint (step 0; CameraNet freshly initialised, as `config.model.pose_net`
/// describes it) and `import.json`. Refuses a folder that already
/// holds a run; holds the run's lock while writing.
pub(crate) fn write_run<B: Backend>(
    out: &Path,
    config: &Config,
    depth: DepthNet<B>,
    record: &ImportRecord,
    device: &B::Device,
) -> Result<PathBuf> {
    for existing in [
        RESOLVED_CONFIG_FILE,
        checkpoint::CHECKPOINT_DIR,
        IMPORT_FILE,
    ] {
        if out.join(existing).exists() {
            return Err(fail(
                out,
                format!(
                    "already holds a run (`{existing}`); choose another --out, or remove it first"
                ),
            ));
        }
    }
    let _lock = RunLock::acquire(out)?;
    let mut model = CbwModel::<B>::init_seeded(config, device, 0);
    model.depth = depth;
    let toml = config.to_toml();
    crate::io::write_atomic(&out.join(RESOLVED_CONFIG_FILE), toml.as_bytes())?;
    let record_text = serde_json::to_string_pretty(record)
        .map_err(|e| CbwError::Invalid(format!("cannot encode the import record: {e}")))?;
    crate::io::write_atomic(&out.join(IMPORT_FILE), record_text.as_bytes())?;
    checkpoint::save_model_only(out, &model, TrainState::default(), &toml)
}

/// The configuration of an imported DepthNet: cbw's defaults with the size and backbone.
pub(crate) fn imported_config(height: usize, width: usize, backbone: Backbone) -> Result<Config> {
    let mut config = Config::default();
    config.data.height = height;
    config.data.width = width;
    config.model.backbone = backbone;
    let config = config.resolve()?;
    crate::memory::check_fits(
        "inference",
        &format!("the import's size {height}x{width}"),
        crate::memory::inference_bytes(height, width),
    )?;
    Ok(config)
}

/// The `(height, width)` an import runs at: `size` when given, else the file's `height` and
/// `width` entries; with where it came from.
pub(crate) fn import_size(
    file: &TensorFile,
    size: Option<(usize, usize)>,
    missing_hint: &str,
) -> Result<((usize, usize), String)> {
    let from_file = match (file.int("height"), file.int("width")) {
        (Some(h), Some(w)) if h > 0 && w > 0 => Some((h as usize, w as usize)),
        _ => None,
    };
    match (size, from_file) {
        (Some(s), Some(f)) if s != f => {
            tracing::warn!(
                "{} was trained at {}x{}; running it at {}x{} as --size asks",
                file.path.display(),
                f.0,
                f.1,
                s.0,
                s.1
            );
            Ok((s, "--size".into()))
        }
        (Some(s), _) => Ok((s, "--size".into())),
        (None, Some(f)) => Ok((
            f,
            format!("`height` and `width` of {}", file.path.display()),
        )),
        (None, None) => Err(fail(&file.path, missing_hint.to_string())),
    }
}

/// Reads the files of an import and records them.
pub(crate) fn source_files(paths: &[&Path]) -> Result<Vec<SourceFile>> {
    paths.iter().map(|p| SourceFile::of(p)).collect()
}
