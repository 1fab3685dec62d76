//! Process-wide allocator settings for the learner and worker binaries.
//!
//! A TRPO update allocates and frees buffers of a few MB per pass over the batch
//! (activations, gradients, Fisher-vector products). glibc's malloc serves blocks
//! above 128 KiB with a fresh `mmap` and unmaps them on free, so every pass paid
//! page faults and zeroing in the kernel: 20% of a GRU run's time was system time.
//! Raising the thresholds keeps those blocks in the heap for reuse (measured on a
//! 30-iteration GRU run at batch 4000: 7.6 s -> 5.9 s wall, 1.6 s -> 0.03 s system).
//! The results do not change: only where memory comes from does.

/// Keep blocks of up to 32 MiB (glibc's largest mmap threshold) on the heap, and do
/// not trim the heap after frees. A no-op off glibc.
pub fn keep_large_blocks_on_heap() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        // From glibc's <malloc.h>.
        const M_TRIM_THRESHOLD: i32 = -1;
        const M_MMAP_THRESHOLD: i32 = -3;
        unsafe extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        // SAFETY: mallopt only changes malloc's tunables; it is called at start-up,
        // before other threads allocate.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, 32 * 1024 * 1024);
            mallopt(M_TRIM_THRESHOLD, 256 * 1024 * 1024);
        }
    }
}
