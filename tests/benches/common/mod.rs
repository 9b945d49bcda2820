//! What the benchmarks share. Each `tests/benches/*.rs` is its own binary and takes this in
//! with `mod common;`.

use std::time::{Duration, Instant};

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

/// Medians over `runs` calls of `f`, after one warm-up call when `warm` (buffers grow to size
/// there): (CPU time of this thread, wall time), in ms. On a machine shared with other builds
/// the wall time includes waiting for a core; the thread's CPU time is the "one core" figure.
pub fn median_ms(runs: usize, warm: bool, mut f: impl FnMut()) -> (f64, f64) {
    if warm {
        f();
    }
    let (mut cpu, mut wall): (Vec<Duration>, Vec<Duration>) = (0..runs.max(1))
        .map(|_| {
            let (c, s) = (thread_cpu(), Instant::now());
            f();
            (thread_cpu() - c, s.elapsed())
        })
        .unzip();
    cpu.sort();
    wall.sort();
    let mid = cpu.len() / 2;
    (cpu[mid].as_secs_f64() * 1e3, wall[mid].as_secs_f64() * 1e3)
}
