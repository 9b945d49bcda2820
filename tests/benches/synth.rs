//! Render time of synthetic frames (`brickseg::synth`), per scenario, median of a few frames.
//!
//! Baseline in the same run: the plain single-threaded path (`set_threads(1)`) on the same
//! frames; the threaded path is read against it. On a shared machine the wall time includes
//! waiting for a core, so the single-threaded path also reports its thread CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`), the "one idle core" figure.
//! Run: `cargo bench --bench synth [scenario]` (env SYNTH_BENCH_FRAMES, default 5).

use brickseg::frame::Frame;
use brickseg::synth::{Generator, SCENARIOS, Scenario};

mod common;
use common::median_ms;

/// Medians (wall ms, thread CPU ms) of rendering frames 1..=frames after a warm-up frame 0.
fn time_frames(g: &mut Generator, frames: u32) -> (f64, f64) {
    let mut f = Frame::default();
    let mut k = 0;
    let (cpu, wall) = median_ms(frames.max(1) as usize, true, || {
        g.render(k, &mut f);
        k += 1;
    });
    std::hint::black_box(&f);
    (wall, cpu)
}

fn main() {
    let frames: u32 = std::env::var("SYNTH_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let only = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "synth render, 848x480 depth + colour + mask, median of {frames} frames, {threads} threads available"
    );
    println!(
        "{:<14} {:>16} {:>16} {:>16} {:>8}",
        "scenario", "1 thread wall ms", "1 thread cpu ms", "threaded wall ms", "speed-up"
    );
    for name in SCENARIOS {
        if only.as_deref().is_some_and(|o| o != *name) {
            continue;
        }
        let sc = Scenario::by_name(name).expect("built-in scenario");
        let mut g = Generator::new(&sc, 1);
        g.set_threads(1);
        let (base, cpu) = time_frames(&mut g, frames);
        g.set_threads(threads);
        let (fast, _) = time_frames(&mut g, frames);
        println!("{:<14} {:>16.1} {:>16.1} {:>16.1} {:>8.2}", name, base, cpu, fast, base / fast);
    }
}
