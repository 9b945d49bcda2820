//! Post-processing benchmark: each fast path next to its plain reference, in the same run, on a
//! generated 848x480 brick-pattern mask with classifier-like noise. One thread.
//!
//! Run: `cargo bench --bench postprocess` (add `-- --quick` for 10 runs instead of 50).
//! Prints the median over the runs of each measurement in milliseconds: the benchmark thread's
//! CPU time (the one-core figure), and in brackets the wall time, which on a shared machine also
//! counts time spent waiting for a core.
//!
//! Goals (issue 6): post-processing of one mask <= 2 ms, eight masks + fusion <= 10 ms, one core.
//! For scale, the issue quotes OpenCV on this kind of machine at 848x480: closing 0.15-1 ms,
//! connected components 1.5-4.5 ms, close + island removal + hole filling 9-16 ms.

use std::hint::black_box;
use std::time::{Duration, Instant};

use brickseg::frame::Intrinsics;
use brickseg::postprocess::components::remove_small_components_reference;
use brickseg::postprocess::{
    Components, ComponentsWorkspace, Fuser, KernelShape, MarginDepth, ModelScore, MorphWorkspace,
    PostprocessConfig, Postprocessor, RunWorkspace, StructuringElement, Target, close_reference,
    fuse_reference, grow_bricks, grow_bricks_reference, label_components_reference,
};

const W: usize = 848;
const H: usize = 480;

/// xorshift64*: a small deterministic generator, enough for test patterns.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn chance(&mut self, p: f64) -> bool {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }
}

/// A wall as a pixel-wise classifier sees it: courses every ~65 px, bricks ~230 px wide and
/// staggered, joints 8-14 px (the reference scene's figures, shared/reference/README.md), plus
/// 2 % salt-and-pepper flips, mortar-coloured blobs inside bricks and brick-coloured blobs in
/// the joints, and a ragged invalid band on the left 12 % called mortar.
fn brick_mask(seed: u64) -> Vec<u8> {
    let mut r = Rng(seed | 1);
    let mut m = vec![0u8; W * H];
    let mut y0 = 0usize;
    let mut course = 0;
    while y0 < H {
        let joint_h = 8 + r.below(7) as usize;
        let face_h = 65 - joint_h;
        let mut x0 = if course % 2 == 0 { 0 } else { 115 };
        let mut first = true;
        while x0 < W + 230 {
            let joint_w = 8 + r.below(7) as usize;
            let face_w = 222 + r.below(17) as usize - joint_w;
            let start = if first && course % 2 == 1 { 0 } else { x0 };
            for y in y0..(y0 + face_h).min(H) {
                for x in start..(x0 + face_w).min(W) {
                    m[y * W + x] = 1;
                }
            }
            x0 += face_w + joint_w;
            first = false;
        }
        y0 += face_h + joint_h;
        course += 1;
    }
    for _ in 0..60 {
        let (cx, cy, rad) = (r.below(W as u64) as isize, r.below(H as u64) as isize, 1 + r.below(6) as isize);
        let v = (r.below(2)) as u8;
        for y in (cy - rad).max(0)..(cy + rad).min(H as isize) {
            for x in (cx - rad).max(0)..(cx + rad).min(W as isize) {
                if (x - cx).pow(2) + (y - cy).pow(2) <= rad * rad {
                    m[y as usize * W + x as usize] = v;
                }
            }
        }
    }
    for v in m.iter_mut() {
        if r.chance(0.02) {
            *v ^= 1;
        }
    }
    for y in 0..H {
        let band = W * 12 / 100 + r.below(5) as usize;
        m[y * W..y * W + band].fill(0);
    }
    m
}

/// CPU time of the calling thread.
fn thread_cpu() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always available
    // on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Medians over `runs` calls (after one warm-up call): (thread CPU time, wall time), in ms.
/// On a machine shared with other builds, the wall time of a multi-millisecond call includes
/// time spent waiting for a core; the thread's CPU time does not, so it is the "one core" figure.
fn median_ms(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    f(); // warm-up: buffers grow to size
    let (mut cpu, mut wall): (Vec<Duration>, Vec<Duration>) = (0..runs)
        .map(|_| {
            let (c, s) = (thread_cpu(), Instant::now());
            f();
            (thread_cpu() - c, s.elapsed())
        })
        .unzip();
    cpu.sort();
    wall.sort();
    (cpu[runs / 2].as_secs_f64() * 1e3, wall[runs / 2].as_secs_f64() * 1e3)
}

fn row(what: &str, fast: (f64, f64), reference: Option<(f64, f64)>) {
    let (fc, fw) = fast;
    match reference {
        Some((rc, rw)) => println!(
            "{what:<44} {fc:>8.3} ms (wall {fw:>7.3})   reference {rc:>8.3} ms (wall {rw:>8.3})   x{:>6.1}",
            rc / fc
        ),
        None => println!("{what:<44} {fc:>8.3} ms (wall {fw:>7.3})"),
    }
}

fn main() {
    let runs = if std::env::args().any(|a| a == "--quick") { 10 } else { 50 };
    let masks: Vec<Vec<u8>> = (0..8).map(|i| brick_mask(0x9e37_79b9 + i)).collect();
    let m0 = &masks[0];
    println!(
        "postprocess bench: {W}x{H}, median of {runs} runs, one thread; mask 0 has {:.1} % brick",
        100.0 * m0.iter().filter(|&&v| v == 1).count() as f64 / (W * H) as f64
    );
    let mut out = vec![0u8; W * H];

    // Closing: bit-packed vs per-pixel definition.
    let mut morph = MorphWorkspace::new();
    for (shape, k) in [(KernelShape::Rect, 5), (KernelShape::Ellipse, 7)] {
        let se = StructuringElement::new(shape, k).unwrap();
        let fast = median_ms(runs, || morph.close(&se, W, H, black_box(m0), &mut out).unwrap());
        let slow = median_ms(runs.min(10), || close_reference(&se, W, H, black_box(m0), &mut out).unwrap());
        row(&format!("closing {shape} {k}x{k}"), fast, Some(slow));
    }

    // Labelling with stats: 2x2-block union-find vs BFS flood fill.
    let mut cc = ComponentsWorkspace::new();
    let mut comps = Components::default();
    let fast = median_ms(runs, || cc.label(W, H, black_box(m0), Target::Brick, &mut comps).unwrap());
    let slow = median_ms(runs.min(10), || {
        black_box(label_components_reference(W, H, black_box(m0), Target::Brick).unwrap());
    });
    row(&format!("label + stats, bricks ({} components)", comps.count()), fast, Some(slow));

    // Area filter (island removal, A = 500): block areas only vs labelling + per-pixel rewrite.
    let fast = median_ms(runs, || {
        out.copy_from_slice(m0);
        cc.remove_small_islands(W, H, &mut out, 500).unwrap();
    });
    let slow = median_ms(runs.min(10), || {
        black_box(remove_small_components_reference(W, H, black_box(m0), 500, Target::Brick).unwrap());
    });
    row("island removal A=500, 2x2 blocks", fast, Some(slow));
    let mut runs_ws = RunWorkspace::new();
    let fast = median_ms(runs, || {
        out.copy_from_slice(m0);
        runs_ws.filter(W, H, &mut out, 500, Target::Brick).unwrap();
    });
    row("island removal A=500, runs on packed rows", fast, Some(slow));

    // One mask: close rect 5 + islands < 500 + holes < 500.
    let cfg = PostprocessConfig::default();
    let se = cfg.validate().unwrap();
    let mut step = Postprocessor::new(cfg.clone()).unwrap();
    let reference_step = |src: &[u8]| -> Vec<u8> {
        let mut closed = vec![0u8; W * H];
        close_reference(&se, W, H, src, &mut closed).unwrap();
        let a = remove_small_components_reference(W, H, &closed, cfg.min_island_area, Target::Brick).unwrap();
        remove_small_components_reference(W, H, &a, cfg.min_hole_area, Target::Mortar).unwrap()
    };
    step.process(W, H, m0, &mut out).unwrap();
    assert_eq!(out, reference_step(m0), "fast and reference post-processing disagree");
    let fast = median_ms(runs, || {
        step.process(W, H, black_box(m0), &mut out).unwrap();
    });
    let slow = median_ms(runs.min(10), || {
        black_box(reference_step(black_box(m0)));
    });
    row("post-process one mask (close+islands+holes)", fast, Some(slow));
    let per_mask: Vec<String> = masks
        .iter()
        .map(|m| {
            format!(
                "{:.2}",
                median_ms(runs, || {
                    step.process(W, H, black_box(m), &mut out).unwrap();
                })
                .0
            )
        })
        .collect();
    println!("  each of the eight masks alone: [{}] ms", per_mask.join(", "));

    // Eight masks + fusion with the paper's Table 1 scores.
    let table1 = [
        (0.93, 0.94),
        (0.85, 0.90),
        (0.90, 0.93),
        (0.92, 0.94),
        (0.92, 0.94),
        (0.93, 0.95),
        (0.90, 0.93),
        (0.92, 0.94),
    ];
    let scores: Vec<ModelScore> = table1.iter().map(|&(f1, accuracy)| ModelScore { f1, accuracy }).collect();
    let mut fuser = Fuser::from_scores(&scores, 140.0).unwrap();
    let weights = fuser.weights().to_vec();
    let mut cleaned = vec![vec![0u8; W * H]; 8];
    let (mut fused, mut conf) = (vec![0u8; W * H], vec![0u8; W * H]);
    let fast = median_ms(runs, || {
        for (src, dst) in masks.iter().zip(cleaned.iter_mut()) {
            step.process(W, H, black_box(src), dst).unwrap();
        }
        let views: [Option<&[u8]>; 8] = std::array::from_fn(|i| Some(cleaned[i].as_slice()));
        fuser.fuse(W, H, &views, &mut fused, Some(&mut conf)).unwrap();
    });
    let slow = median_ms(runs.min(5), || {
        let refs: Vec<Vec<u8>> = masks.iter().map(|m| reference_step(black_box(m))).collect();
        let views: Vec<Option<&[u8]>> = refs.iter().map(|m| Some(m.as_slice())).collect();
        fuse_reference(&weights, 140.0, W, H, &views, &mut fused, &mut conf).unwrap();
    });
    row("eight masks post-processed + fusion", fast, Some(slow));
    let views: [Option<&[u8]>; 8] = std::array::from_fn(|i| Some(cleaned[i].as_slice()));
    let fast = median_ms(runs, || {
        fuser.fuse(W, H, black_box(&views), &mut fused, Some(&mut conf)).unwrap();
    });
    let slow = median_ms(runs, || {
        fuse_reference(&weights, 140.0, W, H, black_box(&views), &mut fused, &mut conf).unwrap();
    });
    row("fusion alone (8 masks, mask + confidence)", fast, Some(slow));

    // Safety margin 1 mm at 180 mm (fx 600.13, ~3.3 px). The reference is quadratic, so both are
    // timed on a 212x120 crop; the fast path also on the full frame.
    let full = Intrinsics::pinhole(W as u32, H as u32, 600.13, 599.74, 421.09, 244.27);
    let depth = MarginDepth::Constant { z_mm: 180.0 };
    let fast_full = median_ms(runs, || {
        grow_bricks(W, H, black_box(&fused), &mut out, 1.0, &full, depth).unwrap();
    });
    row("safety margin 1 mm, full frame", fast_full, None);
    let (cw, ch) = (212, 120);
    let crop: Vec<u8> =
        (0..ch).flat_map(|y| fused[(200 + y) * W + 300..(200 + y) * W + 300 + cw].to_vec()).collect();
    let ci = Intrinsics::pinhole(cw as u32, ch as u32, 600.13, 599.74, 106.0, 60.0);
    let mut cout = vec![0u8; cw * ch];
    let fast = median_ms(runs, || {
        grow_bricks(cw, ch, black_box(&crop), &mut cout, 1.0, &ci, depth).unwrap();
    });
    let slow = median_ms(runs.min(5), || {
        black_box(grow_bricks_reference(cw, ch, black_box(&crop), 1.0, &ci, depth).unwrap());
    });
    assert_eq!(cout, grow_bricks_reference(cw, ch, &crop, 1.0, &ci, depth).unwrap());
    row(&format!("safety margin 1 mm, {cw}x{ch} crop"), fast, Some(slow));
}
