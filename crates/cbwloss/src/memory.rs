//! The process's allocator settings for training (glibc on Linux).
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
