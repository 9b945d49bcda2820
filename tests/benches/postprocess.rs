//! Post-processing benchmark: each fast path next to its plain reference, in the same run, on a
//! generated 848x480 brick wall with eight classifier-like noisy masks of it. One thread.
//!
//! Run: `cargo bench --bench postprocess` (add `-- --quick` for 10 runs instead of 50;
//! `-- --regularisation` instead scores the rectangle completion on synthetic walls).
//! Prints the median over the runs of each measurement in milliseconds: the benchmark thread's
//! CPU time (the one-core figure), and in brackets the wall time, which on a shared machine also
//! counts time spent waiting for a core.
//!
//! Goals (issue 6): post-processing of one mask <= 2 ms, eight masks + fusion <= 10 ms, one core.
//! For scale, the issue quotes OpenCV on this kind of machine at 848x480: closing 0.15-1 ms,
//! connected components 1.5-4.5 ms, close + island removal + hole filling 9-16 ms.

use std::hint::black_box;

use brickseg::frame::Intrinsics;
use brickseg::postprocess::components::remove_small_components_reference;

mod common;
use brickseg::postprocess::{
    Components, ComponentsWorkspace, Fuser, KernelShape, MarginDepth, MarginWorkspace, MorphWorkspace,
    PostprocessConfig, Postprocessor, RectangleFill, RunWorkspace, StructuringElement, Target,
    close_reference, fill_rectangles, fill_rectangles_reference, fuse_reference, grow_bricks,
    grow_bricks_reference, label_components_reference,
};
use brickseg::score::{Confusion, MetricsOptions, ModelScore, confusion};
use common::median_ms;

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

/// Ground truth of a wall: courses every 65 px, bricks ~230 px wide and staggered by half a
/// brick, joints 8-14 px (the reference scene's figures, shared/reference/README.md).
fn wall_truth(r: &mut Rng) -> Vec<u8> {
    let mut m = vec![0u8; W * H];
    let mut y0 = 0usize;
    let mut course = 0;
    while y0 < H {
        let joint_h = 8 + r.below(7) as usize;
        let face_h = 65 - joint_h;
        let mut x0: isize = if course % 2 == 0 { 0 } else { -115 } - r.below(40) as isize;
        while x0 < W as isize {
            let joint_w = 8 + r.below(7) as isize;
            let face_w = 222 + r.below(17) as isize - joint_w;
            for y in y0..(y0 + face_h).min(H) {
                for x in x0.max(0)..(x0 + face_w).min(W as isize) {
                    m[y * W + x as usize] = 1;
                }
            }
            x0 += face_w + joint_w;
        }
        y0 += face_h + joint_h;
        course += 1;
    }
    m
}

/// Sets the pixels of a disc to `v` (only where `only` is None or the pixel equals it).
fn disc(m: &mut [u8], cx: isize, cy: isize, rad: isize, v: u8, only: Option<u8>) {
    for y in (cy - rad).max(0)..(cy + rad + 1).min(H as isize) {
        for x in (cx - rad).max(0)..(cx + rad + 1).min(W as isize) {
            let i = y as usize * W + x as usize;
            if (x - cx).pow(2) + (y - cy).pow(2) <= rad * rad && only.is_none_or(|o| m[i] == o) {
                m[i] = v;
            }
        }
    }
}

/// Eight classifier-like masks of one wall: each model shifts the brick edges by -1, 0 or +1 px,
/// misses some of a set of dark patches on the bricks that all models see (shared), adds its
/// own blobs of both classes and 2 % salt-and-pepper flips; on half the walls the right 30 % is
/// in shadow, where every model loses blobs of brick (the paper's failure case b).
fn model_masks(truth: &[u8], r: &mut Rng) -> Vec<Vec<u8>> {
    let shadow = r.chance(0.5);
    let patches: Vec<(isize, isize, isize)> = (0..12)
        .map(|_| (r.below(W as u64) as isize, r.below(H as u64) as isize, 4 + r.below(11) as isize))
        .collect();
    let mut morph = MorphWorkspace::new();
    let k3 = StructuringElement::new(KernelShape::Rect, 3).unwrap();
    (0..8)
        .map(|_| {
            let mut m = truth.to_vec();
            match r.below(4) {
                0 => morph.dilate(&k3, W, H, truth, &mut m).unwrap(),
                1 => morph.erode(&k3, W, H, truth, &mut m).unwrap(),
                _ => {}
            }
            for &(cx, cy, rad) in &patches {
                if r.chance(0.6) {
                    disc(&mut m, cx, cy, rad, 0, None);
                }
            }
            for _ in 0..40 {
                let (cx, cy) = (r.below(W as u64) as isize, r.below(H as u64) as isize);
                let (rad, v) = (1 + r.below(6) as isize, r.below(2) as u8);
                disc(&mut m, cx, cy, rad, v, None);
            }
            if shadow {
                for _ in 0..80 {
                    let cx = (W * 7 / 10) as isize + r.below((W * 3 / 10) as u64) as isize;
                    let cy = r.below(H as u64) as isize;
                    disc(&mut m, cx, cy, 3 + r.below(8) as isize, 0, Some(1));
                }
            }
            for v in m.iter_mut() {
                if r.chance(0.02) {
                    *v ^= 1;
                }
            }
            m
        })
        .collect()
}

/// Paper Table 1 (F1, accuracy): kNN, NB, QDA, SVM, DT, RF, AdaBoost, UNet.
const TABLE1: [(f64, f64); 8] = [
    (0.93, 0.94),
    (0.85, 0.90),
    (0.90, 0.93),
    (0.92, 0.94),
    (0.92, 0.94),
    (0.93, 0.95),
    (0.90, 0.93),
    (0.92, 0.94),
];

fn table1_scores() -> Vec<ModelScore> {
    TABLE1.iter().map(|&(f1, accuracy)| ModelScore { f1, accuracy }).collect()
}

/// Post-processes and fuses the eight masks of each wall in `seeds`; returns (truth, fused).
fn fused_walls(seeds: std::ops::Range<u64>) -> Vec<(Vec<u8>, Vec<u8>)> {
    let mut step = Postprocessor::new(PostprocessConfig::default()).unwrap();
    let mut fuser = Fuser::from_scores(&table1_scores(), 140.0).unwrap();
    seeds
        .map(|seed| {
            let mut r = Rng(0x5eed_0000 + seed * 7919);
            let truth = wall_truth(&mut r);
            let mut masks = model_masks(&truth, &mut r);
            for m in masks.iter_mut() {
                step.process_in_place(W, H, m).unwrap();
            }
            let views: Vec<Option<&[u8]>> = masks.iter().map(|m| Some(m.as_slice())).collect();
            let mut fused = vec![0u8; W * H];
            fuser.fuse(W, H, &views, &mut fused, None).unwrap();
            (truth, fused)
        })
        .collect()
}

/// Summed confusion over walls, with and without rectangle completion.
fn score_walls(walls: &[(Vec<u8>, Vec<u8>)], fill: Option<&RectangleFill>) -> Confusion {
    let (mut ws, mut comps) = (ComponentsWorkspace::new(), Components::default());
    let mut total = Confusion::default();
    for (truth, fused) in walls {
        let mut m = fused.clone();
        if let Some(cfg) = fill {
            fill_rectangles(W, H, &mut m, cfg, &mut ws, &mut comps).unwrap();
        }
        total.add(&confusion(W, H, &m, truth, &MetricsOptions::default()).unwrap());
    }
    total
}

fn describe(c: &Confusion) -> String {
    let m = c.metrics();
    format!(
        "F1 {:.4}, brick called mortar {:.3} %, mortar called brick {:.3} %",
        m.f1.unwrap_or(f64::NAN),
        100.0 * m.fn_fraction.unwrap_or(f64::NAN),
        100.0 * m.fp_fraction.unwrap_or(f64::NAN)
    )
}

/// Rectangle completion on synthetic walls: tuning seeds 0..6 pick the fill ratio, held-out
/// seeds 1000..1008 give the reported numbers.
fn regularisation_eval() {
    let tune = fused_walls(0..6);
    println!("rectangle completion, tuning walls (6): without: {}", describe(&score_walls(&tune, None)));
    for ratio in [0.7, 0.8, 0.85, 0.9, 0.95] {
        let cfg = RectangleFill { min_fill_ratio: ratio, ..RectangleFill::default() };
        println!("  min_fill_ratio {ratio:.2}: {}", describe(&score_walls(&tune, Some(&cfg))));
    }
    let held = fused_walls(1000..1008);
    let cfg = RectangleFill::default();
    println!(
        "rectangle completion, held-out walls (8), min_area {} min_fill_ratio {} max_box_area {}:",
        cfg.min_area, cfg.min_fill_ratio, cfg.max_box_area
    );
    println!("  without: {}", describe(&score_walls(&held, None)));
    println!("  with:    {}", describe(&score_walls(&held, Some(&cfg))));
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
    if std::env::args().any(|a| a == "--regularisation") {
        regularisation_eval();
        return;
    }
    let runs = if std::env::args().any(|a| a == "--quick") { 10 } else { 50 };
    let masks = model_masks(&wall_truth(&mut Rng(0x9e37_79b9)), &mut Rng(0x7f4a_7c15));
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
        let fast = median_ms(runs, true, || morph.close(&se, W, H, black_box(m0), &mut out).unwrap());
        let slow =
            median_ms(runs.min(10), true, || close_reference(&se, W, H, black_box(m0), &mut out).unwrap());
        row(&format!("closing {shape} {k}x{k}"), fast, Some(slow));
    }

    // Labelling with stats: 2x2-block union-find vs BFS flood fill.
    let mut cc = ComponentsWorkspace::new();
    let mut comps = Components::default();
    let fast = median_ms(runs, true, || cc.label(W, H, black_box(m0), Target::Brick, &mut comps).unwrap());
    let slow = median_ms(runs.min(10), true, || {
        black_box(label_components_reference(W, H, black_box(m0), Target::Brick).unwrap());
    });
    row(&format!("label + stats, bricks ({} components)", comps.count()), fast, Some(slow));

    // Area filter (island removal, A = 500): block areas only vs labelling + per-pixel rewrite.
    let fast = median_ms(runs, true, || {
        out.copy_from_slice(m0);
        cc.remove_small_islands(W, H, &mut out, 500).unwrap();
    });
    let slow = median_ms(runs.min(10), true, || {
        black_box(remove_small_components_reference(W, H, black_box(m0), 500, Target::Brick).unwrap());
    });
    row("island removal A=500, 2x2 blocks", fast, Some(slow));
    let mut runs_ws = RunWorkspace::new();
    let fast = median_ms(runs, true, || {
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
    let fast = median_ms(runs, true, || {
        step.process(W, H, black_box(m0), &mut out).unwrap();
    });
    let slow = median_ms(runs.min(10), true, || {
        black_box(reference_step(black_box(m0)));
    });
    row("post-process one mask (close+islands+holes)", fast, Some(slow));
    let per_mask: Vec<String> = masks
        .iter()
        .map(|m| {
            format!(
                "{:.2}",
                median_ms(runs, true, || {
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
    let fast = median_ms(runs, true, || {
        for (src, dst) in masks.iter().zip(cleaned.iter_mut()) {
            step.process(W, H, black_box(src), dst).unwrap();
        }
        let views: [Option<&[u8]>; 8] = std::array::from_fn(|i| Some(cleaned[i].as_slice()));
        fuser.fuse(W, H, &views, &mut fused, Some(&mut conf)).unwrap();
    });
    let slow = median_ms(runs.min(5), true, || {
        let refs: Vec<Vec<u8>> = masks.iter().map(|m| reference_step(black_box(m))).collect();
        let views: Vec<Option<&[u8]>> = refs.iter().map(|m| Some(m.as_slice())).collect();
        fuse_reference(&weights, 140.0, W, H, &views, &mut fused, &mut conf).unwrap();
    });
    row("eight masks post-processed + fusion", fast, Some(slow));
    let views: [Option<&[u8]>; 8] = std::array::from_fn(|i| Some(cleaned[i].as_slice()));
    let fast = median_ms(runs, true, || {
        fuser.fuse(W, H, black_box(&views), &mut fused, Some(&mut conf)).unwrap();
    });
    let slow = median_ms(runs, true, || {
        fuse_reference(&weights, 140.0, W, H, black_box(&views), &mut fused, &mut conf).unwrap();
    });
    row("fusion alone (8 masks, mask + confidence)", fast, Some(slow));

    // Rectangle completion of the fused mask: block labeller vs flood fill.
    let fill = RectangleFill::default();
    let (mut rws, mut rcomps) = (ComponentsWorkspace::new(), Components::default());
    let fast = median_ms(runs, true, || {
        out.copy_from_slice(&fused);
        fill_rectangles(W, H, &mut out, &fill, &mut rws, &mut rcomps).unwrap();
    });
    let slow = median_ms(runs.min(10), true, || {
        black_box(fill_rectangles_reference(W, H, black_box(&fused), &fill).unwrap());
    });
    row("rectangle completion of the fused mask", fast, Some(slow));

    // Safety margin 1 mm at 180 mm (fx 600.13, ~3.3 px). The reference is quadratic, so both are
    // timed on a 212x120 crop; the fast path also on the full frame.
    let full = Intrinsics::pinhole(W as u32, H as u32, 600.13, 599.74, 421.09, 244.27);
    let depth = MarginDepth::Constant { z_mm: 180.0 };
    let mut margin = MarginWorkspace::new();
    let fast_full = median_ms(runs, true, || {
        margin.grow_bricks(W, H, black_box(&fused), &mut out, 1.0, &full, depth).unwrap();
    });
    row("safety margin 1 mm, full frame", fast_full, None);
    let (cw, ch) = (212, 120);
    let crop: Vec<u8> =
        (0..ch).flat_map(|y| fused[(200 + y) * W + 300..(200 + y) * W + 300 + cw].to_vec()).collect();
    let ci = Intrinsics::pinhole(cw as u32, ch as u32, 600.13, 599.74, 106.0, 60.0);
    let mut cout = vec![0u8; cw * ch];
    let fast = median_ms(runs, true, || {
        grow_bricks(cw, ch, black_box(&crop), &mut cout, 1.0, &ci, depth).unwrap();
    });
    let slow = median_ms(runs.min(5), true, || {
        black_box(grow_bricks_reference(cw, ch, black_box(&crop), 1.0, &ci, depth).unwrap());
    });
    assert_eq!(cout, grow_bricks_reference(cw, ch, &crop, 1.0, &ci, depth).unwrap());
    row(&format!("safety margin 1 mm, {cw}x{ch} crop"), fast, Some(slow));
}
