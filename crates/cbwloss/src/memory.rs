//! Memory: what a training run or an inference needs and whether the machine has it; the
//! process's allocator settings for training (glibc on Linux).
//!
//! A training step allocates and frees the same large buffers every step (activations,
//! gradients, the fused kernels' outputs: megabytes each). glibc's malloc serves allocations
//! above its mmap threshold (128 KiB, raised as large blocks are freed, up to 32 MiB) with
//! fresh `mmap`s and unmaps them on `free`, and trims the heap's top back to the kernel, so the
//! next step faults every page in again. Measured on the 2-core VM (`cbw bench --size 128x416`,
//! `getrusage` over 4 extra steps, 2026-12-18): 60-77 thousand minor page faults and 285-300 ms
//! of kernel CPU time per step with glibc's defaults, against ~300 faults and 0-60 ms with the
//! heap kept ([`keep_freed_memory`]); the peak resident size of a step was the same (780 MiB).

/// Tells glibc's malloc to serve large blocks from its heap and keep what is freed (mmap
/// threshold 1 GiB, no trimming), so buffers freed by one training step are reused by the next
/// instead of being unmapped and faulted in again. Returns whether the settings were applied:
/// `false` on other C libraries and platforms, and when `GLIBC_TUNABLES` already sets malloc's
/// parameters (the user's choice wins). Call it once, at start-up.
pub fn keep_freed_memory() -> bool {
    if std::env::var("GLIBC_TUNABLES").is_ok_and(|v| v.contains("glibc.malloc.")) {
        return false;
    }
    set_glibc_malloc()
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn set_glibc_malloc() -> bool {
    // SAFETY: `mallopt` only changes malloc's tuning parameters (under malloc's own lock); it
    // takes plain integers and touches no memory of ours.
    unsafe {
        let mmap = libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 30);
        let trim = libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        mmap == 1 && trim == 1
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set_glibc_malloc() -> bool {
    false
}

/// Peak resident memory of training, measured (2026-12-24, AMD EPYC, `/usr/bin/time -v` over two
/// steps of `cbw train` on the synthetic world, batch 2, 3-frame snippets): 632 MB at 64x160,
/// 830 MB at 128x416, 2475 MB at 256x832, i.e. about 0.28 GB plus 1716 bytes per pixel of every
/// frame of a batch, and never below about 0.63 GB (rounded up below).
const TRAIN_BASE_BYTES: u128 = 300_000_000;
/// See [`TRAIN_BASE_BYTES`].
const TRAIN_BYTES_PER_FRAME_PIXEL: u128 = 1800;
/// See [`TRAIN_BASE_BYTES`].
const TRAIN_FLOOR_BYTES: u128 = 680_000_000;
/// Peak resident memory of `cbw infer depth`, measured the same way: 385 MB at 512x1664,
/// 1097 MB at 1024x3328, i.e. about 148 MB plus 279 bytes per pixel (rounded up below).
const INFER_BASE_BYTES: u128 = 160_000_000;
/// See [`INFER_BASE_BYTES`].
const INFER_BYTES_PER_PIXEL: u128 = 290;

/// The estimated peak memory of training at `h x w` with `batch` snippets of `frames` frames.
pub fn training_bytes(h: usize, w: usize, batch: usize, frames: usize) -> u128 {
    let pixels = (h as u128) * (w as u128) * (batch as u128) * (frames as u128);
    (TRAIN_BASE_BYTES + TRAIN_BYTES_PER_FRAME_PIXEL * pixels).max(TRAIN_FLOOR_BYTES)
}

/// The estimated peak memory of DepthNet's inference on one `h x w` image.
pub fn inference_bytes(h: usize, w: usize) -> u128 {
    INFER_BASE_BYTES + INFER_BYTES_PER_PIXEL * (h as u128) * (w as u128)
}

/// The memory the machine has available now (Linux: `MemAvailable` of `/proc/meminfo`);
/// `None` where it cannot be known.
pub fn available_bytes() -> Option<u128> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u128 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// An error when `need` bytes (what `what` would take, with `settings` naming the settings
/// that size it) exceed the memory the machine has available.
pub fn check_fits(what: &str, settings: &str, need: u128) -> crate::Result<()> {
    let Some(have) = available_bytes() else {
        return Ok(());
    };
    if need <= have {
        return Ok(());
    }
    let gib = |b: u128| {
        let g = b as f64 / (1u64 << 30) as f64;
        if g >= 1e5 {
            format!("{g:.2e}")
        } else {
            format!("{g:.1}")
        }
    };
    Err(crate::CbwError::Config {
        path: None,
        message: format!(
            "{settings}: {what} would take about {} GiB of memory, and this machine has {} GiB \
             available; choose a smaller size or batch",
            gib(need),
            gib(have)
        ),
    })
}
