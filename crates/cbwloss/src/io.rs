//! File helpers shared by every writer: atomic writes (nothing half-written on failure) and
//! NumPy `.npy` arrays (format versions 1-3, little-endian `f4`/`f8`, C order), the exchange
//! format for predictions scored by `cbw eval depth --pred` and written by inference.

use std::path::{Path, PathBuf};

use crate::error::{CbwError, Result};

/// The temporary sibling a file is written to before it is renamed into place.
fn temporary_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// The path a data file names, `name`, relative to the folder `dir` of the file that names it
/// (a DDAD index naming its scenes, a scene naming its images): the one rule for paths read
/// from data files. `Err` says why it is refused: an absolute path, or one whose `..` leads
/// out of `dir` (no file may make cbw read outside the dataset). Checked on the names alone,
/// before anything is opened.
pub fn path_within(dir: &Path, name: &str) -> std::result::Result<PathBuf, String> {
    use std::path::Component;
    let rel = Path::new(name);
    let mut depth = 0usize;
    for c in rel.components() {
        match c {
            Component::Prefix(_) | Component::RootDir => {
                return Err(format!(
                    "`{name}` is an absolute path: a data file may only name files inside its \
                     own folder, by paths relative to it"
                ))
            }
            Component::CurDir => {}
            Component::ParentDir => {
                depth = depth.checked_sub(1).ok_or_else(|| {
                    format!(
                        "`{name}` leads out of {} (through `..`): a data file may only name \
                         files inside its own folder",
                        dir.display()
                    )
                })?;
            }
            Component::Normal(_) => depth += 1,
        }
    }
    if depth == 0 {
        return Err(format!("`{name}` names no file inside {}", dir.display()));
    }
    Ok(dir.join(rel))
}

/// Writes `bytes` to `path` through a temporary file in the same folder (fsync'ed) and a
/// rename, so readers never see a partial file. On failure (a full disk: "No space left on
/// device", naming `path`) the temporary is removed and nothing is left under `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let tmp = temporary_sibling(path);
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(CbwError::io(path, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        CbwError::io(path, e)
    })
}

/// Writes a folder through a scratch folder `tmp` (a sibling of its final place): `tmp` is
/// made fresh, `write(tmp)` fills it and `publish(tmp)` moves it into place. When either fails
/// (a full disk, a file over the size limit) `tmp` is removed, so nothing half-written is left
/// behind, and the error is returned.
pub fn write_dir_via<T>(
    tmp: &Path,
    write: impl FnOnce(&Path) -> Result<T>,
    publish: impl FnOnce(&Path) -> Result<()>,
) -> Result<T> {
    if tmp.exists() {
        std::fs::remove_dir_all(tmp).map_err(|e| CbwError::io(tmp, e))?;
    }
    let result = std::fs::create_dir_all(tmp)
        .map_err(|e| CbwError::io(tmp, e))
        .and_then(|()| write(tmp))
        .and_then(|v| publish(tmp).map(|()| v));
    if result.is_err() && tmp.exists() {
        let _ = std::fs::remove_dir_all(tmp);
    }
    result
}

/// An n-dimensional float array read from or written to `.npy`.
///
/// Ours rather than the `npyz` crate (checked for issue 18 against npyz 0.9.1, the newest): npyz
/// computes the element count of a header's shape with an unchecked `shape.iter().product()`
/// while it parses the header (`NpyHeader::from_parts`), before a caller sees the shape. A
/// file whose shape overflows u64 — `(4611686018427387904, 4, 4)`, 12 bytes of header text —
/// panics there ("attempt to multiply with overflow") in any build with overflow checks (a
/// debug build, `cargo run` without `--release`), and in a release build wraps to a wrong count
/// (`(2^64-1, 2^64-1)` reads as one element). Arbitrary bytes must never panic a reader
/// (`tests/all/readers.rs`), and no caller-side check can run first, so the ~100 lines below
/// stay: every size is computed with checked arithmetic. For `.npz` (an archive of `.npy`
/// members), read the members with the `zip` crate already in the tree (burn-store's) and
/// decode each here; npyz's `npz` feature would also add zip 0.6 with bzip2 and zstd C builds.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    /// The shape, outermost first.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order, converted to f32.
    pub data: Vec<f32>,
}

impl NpyArray {
    /// Encodes the array as a version 1.0 `.npy` file with `<f4` values.
    pub fn to_npy_bytes(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}");
        // magic (6) + version (2) + header length (2) + header + '\n', padded to 64 bytes.
        let total = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - total % 64) % 64));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.data.len() * 4);
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        for v in &self.data {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Writes the array to `path` atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_npy_bytes())
    }

    /// Reads a `.npy` file of little-endian `f4` or `f8` values in C order.
    pub fn read(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| CbwError::io(path, e))?;
        Self::from_npy_bytes(&bytes).map_err(|message| CbwError::Parse {
            path: path.to_path_buf(),
            line: 0,
            message,
        })
    }

    /// Decodes `.npy` bytes; the error says what is wrong with them.
    pub fn from_npy_bytes(bytes: &[u8]) -> std::result::Result<Self, String> {
        let header = NpyHeader::parse(bytes)?;
        let body = &bytes[header.data_start..];
        if body.len() != header.data_len {
            return Err(format!(
                "shape {:?} needs {} bytes of data, the file has {}",
                header.shape,
                header.data_len,
                body.len()
            ));
        }
        let data = if header.width == 4 {
            body.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        } else {
            body.chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect()
        };
        Ok(Self {
            shape: header.shape,
            data,
        })
    }

    /// Reads the array `name` of a `.npz` archive (NumPy's `savez`, members stored, or
    /// `savez_compressed`, members deflated): the archive's member `NAME.npy`, decoded as
    /// [`Self::from_npy_bytes`]. Errors name the file: not a zip archive, no such array (the
    /// ones it holds are listed), a member that does not decompress or is not a valid `.npy`.
    pub fn read_npz(path: &Path, name: &str) -> Result<Self> {
        let mut archive = open_npz(path)?;
        let member = format!("{name}.npy");
        let mut file = npz_member(&mut archive, path, &member)?;
        let size = file.size();
        if size > NPZ_MEMBER_MAX {
            return Err(npz_err(
                path,
                format!("{member} claims {size} bytes, more than the {NPZ_MEMBER_MAX} we read"),
            ));
        }
        let mut bytes = Vec::with_capacity(size as usize);
        std::io::Read::read_to_end(
            &mut std::io::Read::take(&mut file, NPZ_MEMBER_MAX),
            &mut bytes,
        )
        .map_err(|e| npz_err(path, format!("cannot decompress {member}: {e}")))?;
        Self::from_npy_bytes(&bytes).map_err(|m| npz_err(path, format!("{member}: {m}")))
    }

    /// The shape of the array `name` of a `.npz` archive, from its `.npy` header alone (only
    /// the member's first bytes are decompressed), checked against the member's size: a cheap
    /// check of a large archive. Errors as [`Self::read_npz`].
    pub fn npz_shape(path: &Path, name: &str) -> Result<Vec<usize>> {
        use std::io::Read;
        let mut archive = open_npz(path)?;
        let member = format!("{name}.npy");
        let mut file = npz_member(&mut archive, path, &member)?;
        let size = file.size();
        let read_err =
            |e: std::io::Error| npz_err(path, format!("cannot decompress {member}: {e}"));
        // magic (6) + version (2) + header length (2, or 4 from version 2 on).
        let mut head = Vec::with_capacity(12);
        (&mut file)
            .take(12)
            .read_to_end(&mut head)
            .map_err(read_err)?;
        let header_len = match (head.get(6), head.len()) {
            (Some(1), n) if n >= 10 => u16::from_le_bytes([head[8], head[9]]) as u64 + 10,
            (Some(2 | 3), 12) => {
                u32::from_le_bytes([head[8], head[9], head[10], head[11]]) as u64 + 12
            }
            _ => head.len() as u64,
        };
        let rest = header_len
            .saturating_sub(head.len() as u64)
            .min(NPY_HEADER_MAX);
        (&mut file)
            .take(rest)
            .read_to_end(&mut head)
            .map_err(read_err)?;
        let header =
            NpyHeader::parse(&head).map_err(|m| npz_err(path, format!("{member}: {m}")))?;
        let want = (header.data_start as u64).saturating_add(header.data_len as u64);
        if size != want {
            return Err(npz_err(
                path,
                format!(
                    "{member}: shape {:?} needs {want} bytes with its header, the member has {size}",
                    header.shape
                ),
            ));
        }
        Ok(header.shape)
    }
}

/// Largest `.npz` member decompressed (4 GiB): a damaged size field cannot make us allocate more.
const NPZ_MEMBER_MAX: u64 = 1 << 32;

/// Largest `.npy` header read by [`NpyArray::npz_shape`] (NumPy writes a few hundred bytes).
const NPY_HEADER_MAX: u64 = 1 << 20;

fn npz_err(path: &Path, message: String) -> CbwError {
    CbwError::Parse {
        path: path.to_path_buf(),
        line: 0,
        message,
    }
}

fn open_npz(path: &Path) -> Result<zip::ZipArchive<std::io::BufReader<std::fs::File>>> {
    let file = std::fs::File::open(path).map_err(|e| CbwError::io(path, e))?;
    let archive = zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| npz_err(path, format!("not a .npz (zip) archive: {e}")))?;
    // The zip reader keeps one entry per name, so two arrays of one name would be read as
    // one of them: the count in the end-of-central-directory record says how many there are.
    if let Some(entries) = zip_entry_count(path) {
        if entries != archive.len() {
            return Err(npz_err(
                path,
                format!(
                    "the archive holds {entries} entries under {} names: a name appears twice, \
                     and which of its arrays is meant cannot be told",
                    archive.len()
                ),
            ));
        }
    }
    Ok(archive)
}

/// The total entry count of a zip file's end-of-central-directory record; `None` when it
/// cannot be found or the archive is ZIP64 (whose count lives elsewhere).
fn zip_entry_count(path: &Path) -> Option<usize> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).ok()?;
    let len = f.metadata().ok()?.len();
    // The record is 22 bytes plus a comment of at most 65535.
    let tail = len.min(22 + 65535);
    f.seek(SeekFrom::Start(len - tail)).ok()?;
    let mut buf = Vec::with_capacity(tail as usize);
    f.take(tail).read_to_end(&mut buf).ok()?;
    let at = (0..buf.len().checked_sub(21)?)
        .rev()
        .find(|&i| buf[i..i + 4] == [0x50, 0x4b, 0x05, 0x06])?;
    let total = u16::from_le_bytes([buf[at + 10], buf[at + 11]]);
    (total != 0xFFFF).then_some(total as usize)
}

fn npz_member<'a>(
    archive: &'a mut zip::ZipArchive<std::io::BufReader<std::fs::File>>,
    path: &Path,
    member: &str,
) -> Result<zip::read::ZipFile<'a, std::io::BufReader<std::fs::File>>> {
    let names: Vec<String> = archive.file_names().map(str::to_string).collect();
    archive.by_name(member).map_err(|e| match e {
        zip::result::ZipError::FileNotFound => {
            let mut names = names;
            names.sort();
            npz_err(
                path,
                format!(
                    "no `{}` array in the archive (it holds: {})",
                    member.trim_end_matches(".npy"),
                    if names.is_empty() {
                        "nothing".to_string()
                    } else {
                        names.join(", ")
                    }
                ),
            )
        }
        e => npz_err(path, format!("cannot open {member}: {e}")),
    })
}

/// What a `.npy` header says: the value width (4 or 8 bytes), the shape, where the values
/// start and how many bytes they take.
struct NpyHeader {
    width: usize,
    shape: Vec<usize>,
    data_start: usize,
    data_len: usize,
}

impl NpyHeader {
    /// Parses the header at the start of `bytes` (which need hold no more than the header).
    fn parse(bytes: &[u8]) -> std::result::Result<Self, String> {
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            return Err("not a .npy file (no \\x93NUMPY magic)".into());
        }
        let (header_len, start): (usize, usize) = match bytes[6] {
            1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
            2 | 3 if bytes.len() >= 12 => (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            ),
            2 | 3 => return Err("truncated .npy header".into()),
            v => return Err(format!("unsupported .npy format version {v}")),
        };
        let header = start
            .checked_add(header_len)
            .and_then(|end| bytes.get(start..end))
            .ok_or("truncated .npy header")?;
        let header = std::str::from_utf8(header).map_err(|_| "the .npy header is not text")?;
        let field = |key: &str| -> std::result::Result<&str, String> {
            let at = header
                .find(&format!("'{key}'"))
                .ok_or(format!("the .npy header has no '{key}'"))?;
            let rest = &header[at + key.len() + 2..];
            let colon = rest.find(':').ok_or("malformed .npy header")?;
            Ok(rest[colon + 1..].trim_start())
        };
        let descr = field("descr")?;
        let width = if descr.starts_with("'<f4'") {
            4
        } else if descr.starts_with("'<f8'") {
            8
        } else {
            let d = descr.split(',').next().unwrap_or(descr);
            return Err(format!(
                "values of type {d}: expected little-endian float32 ('<f4') or float64 ('<f8')"
            ));
        };
        if field("fortran_order")?.starts_with("True") {
            return Err("Fortran-ordered arrays are not supported; save with C order".into());
        }
        let shape_text = field("shape")?;
        let inner = shape_text
            .strip_prefix('(')
            .and_then(|t| t.split_once(')'))
            .map(|(inner, _)| inner)
            .ok_or("malformed shape in the .npy header (expected a tuple like (2, 3))")?;
        let shape = inner
            .split(',')
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .map(|t| {
                t.parse::<usize>()
                    .map_err(|_| format!("bad dimension `{t}` in the .npy shape"))
            })
            .collect::<std::result::Result<Vec<usize>, String>>()?;
        // The byte count, without wrapping: a shape like (2^62, 1, 1) is refused here.
        let data_len = shape
            .iter()
            .try_fold(width as usize, |acc: usize, d| acc.checked_mul(*d))
            .ok_or_else(|| format!("shape {shape:?} is too large"))?;
        Ok(Self {
            width,
            shape,
            data_start: start + header_len,
            data_len,
        })
    }
}
