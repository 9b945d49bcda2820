//! Render time of synthetic frames (`brickseg::synth`), per scenario, median of a few frames.
//! Baseline in the same run: the plain single-threaded path (`set_threads(1)`) on the same
//! frames, so the figure of the threaded path is read against it.
//! Run: `cargo bench --bench synth` (env SYNTH_BENCH_FRAMES, default 5).

use std::time::Instant;

use brickseg::frame::Frame;
use brickseg::synth::{Generator, SCENARIOS, Scenario};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn time_frames(g: &mut Generator, frames: u32) -> f64 {
    let mut f = Frame::default();
    g.render(0, &mut f); // warm-up: buffers grow to size
    let mut t = Vec::new();
    for k in 1..=frames {
        let s = Instant::now();
        g.render(k, &mut f);
        t.push(s.elapsed().as_secs_f64());
    }
    std::hint::black_box(&f);
    median(t)
}

fn main() {
    let frames: u32 = std::env::var("SYNTH_BENCH_FRAMES").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let only = std::env::args().nth(1).filter(|a| !a.starts_with('-'));
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!(
        "synth render, 848x480 depth + colour + mask, median of {frames} frames, {threads} threads available"
    );
    println!("{:<14} {:>14} {:>14} {:>8}", "scenario", "1 thread ms", "threaded ms", "speed-up");
    for name in SCENARIOS {
        if only.as_deref().is_some_and(|o| o != *name) {
            continue;
        }
        let sc = Scenario::by_name(name).unwrap();
        let mut g = Generator::new(&sc, 1);
        g.set_threads(1);
        let base = time_frames(&mut g, frames);
        g.set_threads(threads);
        let fast = time_frames(&mut g, frames);
        println!("{:<14} {:>14.1} {:>14.1} {:>8.2}", name, base * 1e3, fast * 1e3, base / fast);
    }
}
