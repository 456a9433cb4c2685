//! How the process's allocator treats freed memory during training.
//!
//! A conv-VAE training step allocates and frees about 1 GiB of activations and gradients. With
//! glibc's defaults the heap is trimmed after every large free and grown again by the next step,
//! so each step pays ≈ 630 000 fresh page faults (≈ 1.7 s of kernel time per step on the
//! project's 2-core machine; docs/PERFORMANCE.md). [`keep_freed_memory`]
//! makes glibc grow the heap by 1 GiB at a time and keep 1 GiB of freed memory instead of
//! returning it: peak RSS stays the same (only touched pages count), the process just keeps what
//! it has used. The `ptrank` command calls it once at start; a host process (Python) may call it
//! too or set `MALLOC_TOP_PAD_=1073741824` in the environment, which is the same setting.

/// Bytes glibc adds to each heap extension and keeps when trimming.
pub const TOP_PAD_BYTES: usize = 1 << 30;

/// Keep up to [`TOP_PAD_BYTES`] of freed heap memory instead of returning it to the OS after
/// every large free (glibc's `M_TOP_PAD`). Process-wide; does nothing on other C libraries or
/// when `MALLOC_TOP_PAD_` is set in the environment (the user's choice wins). Returns whether the
/// setting was applied.
pub fn keep_freed_memory() -> bool {
    if std::env::var_os("MALLOC_TOP_PAD_").is_some() {
        return false;
    }
    set_top_pad(TOP_PAD_BYTES)
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn set_top_pad(bytes: usize) -> bool {
    let Ok(value) = libc::c_int::try_from(bytes) else {
        return false;
    };
    // SAFETY: mallopt only changes a parameter of glibc's allocator; M_TOP_PAD accepts any
    // non-negative value and is safe to change while other threads allocate.
    unsafe { libc::mallopt(libc::M_TOP_PAD, value) == 1 }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set_top_pad(_bytes: usize) -> bool {
    false
}
