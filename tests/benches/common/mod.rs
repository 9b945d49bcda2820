//! What the benchmarks share. Each `tests/benches/*.rs` is its own binary and takes this in
//! with `mod common;`.

use std::time::Duration;

/// CPU time of the calling thread (CLOCK_THREAD_CPUTIME_ID): on a shared 2-core machine it
/// counts only the time the benchmark thread ran, where wall time counts the others too.
pub fn thread_cpu() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always available
    // on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}
