//! An exclusive advisory lock on a run directory (`RUN/.lock`, holding the owner's pid), so two
//! processes never train, resume or demo into the same run at once. The operating system
//! releases it when the process ends, however it ends.
//!
//! The lock is std's `File::try_lock` (stable since Rust 1.89, within our `rust-version`), not
//! the `fs4` crate: the same advisory lock (`flock(LOCK_EX | LOCK_NB)` on Unix, `LockFileEx`
//! on Windows), released by the OS when the descriptor closes, with no dependency to keep up.

use std::{
    fs::{File, OpenOptions, TryLockError},
    io::{Read, Seek, SeekFrom, Write},
    path::{Path, PathBuf},
};

use crate::error::{CbwError, Result};

/// The lock file inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// The held lock of a run directory; dropping it releases the lock.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
    path: PathBuf,
}

impl RunLock {
    /// Takes the lock of `run_dir` (creating the folder), or fails naming the pid of the
    /// process holding it.
    pub fn acquire(run_dir: &Path) -> Result<RunLock> {
        std::fs::create_dir_all(run_dir).map_err(|e| CbwError::io(run_dir, e))?;
        let path = run_dir.join(LOCK_FILE);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| CbwError::io(&path, e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let holder = holder.trim();
                return Err(CbwError::Busy {
                    path: run_dir.to_path_buf(),
                    holder: if holder.is_empty() {
                        "another process".into()
                    } else {
                        format!("process {holder}")
                    },
                });
            }
            Err(TryLockError::Error(e)) => return Err(CbwError::io(&path, e)),
        }
        file.set_len(0)
            .and_then(|_| file.seek(SeekFrom::Start(0)))
            .and_then(|_| write!(file, "{}", std::process::id()))
            .and_then(|_| file.flush())
            .map_err(|e| CbwError::io(&path, e))?;
        Ok(RunLock { _file: file, path })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
