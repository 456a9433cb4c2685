//! How the process's allocator treats freed memory during training.
//!
//! A conv-VAE training step allocates and frees about 1 GiB of activations and gradients. With
//! glibc's defaults the heap is trimmed after the large frees and grown again by the next step,
//! so each step pays ≈ 630 000 fresh page faults (≈ 1.7 s of kernel time per step on the
//! project's 2-core machine; docs/PERFORMANCE.md). [`keep_freed_memory`] makes glibc grow the
//! heap by 1 GiB at a time and keep 1 GiB of freed memory at the top instead of returning it
//! (`M_TOP_PAD`), and serve blocks up to 32 MiB from the heap rather than from fresh mappings
//! (`M_MMAP_THRESHOLD`, glibc's largest; setting the pad alone would pin the threshold at its
//! 128 KiB start). Peak RSS stays the same (only touched pages count); the process keeps what
//! it has used. The `ptrank` command calls it once at start, before any other thread exists; a
//! host process (Python) may set `MALLOC_TOP_PAD_=1073741824 MALLOC_MMAP_THRESHOLD_=33554432`
//! in the environment for the same settings.

/// Bytes glibc adds to each heap extension and keeps when trimming.
pub const TOP_PAD_BYTES: usize = 1 << 30;
/// Blocks up to this size come from the heap (glibc's upper limit on 64-bit targets).
pub const MMAP_THRESHOLD_BYTES: usize = 32 << 20;

/// Keep freed heap memory (up to [`TOP_PAD_BYTES`]) and serve blocks up to
/// [`MMAP_THRESHOLD_BYTES`] from the heap. Process-wide: call it before other threads start.
/// Each setting is left alone when its glibc environment variable (`MALLOC_TOP_PAD_`,
/// `MALLOC_MMAP_THRESHOLD_`) is set — the user's choice wins — and nothing happens on other C
/// libraries. Returns whether both were applied.
pub fn keep_freed_memory() -> bool {
    let mut applied = true;
    for (var, param, bytes) in [
        ("MALLOC_MMAP_THRESHOLD_", Param::MmapThreshold, MMAP_THRESHOLD_BYTES),
        ("MALLOC_TOP_PAD_", Param::TopPad, TOP_PAD_BYTES),
    ] {
        applied &= std::env::var_os(var).is_none() && set(param, bytes);
    }
    applied
}

#[derive(Clone, Copy)]
enum Param {
    TopPad,
    MmapThreshold,
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn set(param: Param, bytes: usize) -> bool {
    let Ok(value) = libc::c_int::try_from(bytes) else {
        return false;
    };
    let param = match param {
        Param::TopPad => libc::M_TOP_PAD,
        Param::MmapThreshold => libc::M_MMAP_THRESHOLD,
    };
    // SAFETY: mallopt only changes a parameter of glibc's allocator and accepts these values
    // (both within glibc's bounds); it is called before other threads allocate.
    unsafe { libc::mallopt(param, value) == 1 }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn set(_param: Param, _bytes: usize) -> bool {
    false
}

#[cfg(test)]
mod tests {
    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn glibc_accepts_both_settings() {
        // The test harness may have set neither variable; when it has, the call must leave that
        // setting alone and say so.
        let set_by_env =
            std::env::var_os("MALLOC_TOP_PAD_").is_some() || std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_some();
        assert_eq!(super::keep_freed_memory(), !set_by_env);
    }
}
