//! Classifier benchmark (issue 4, "Benchmark"): per model, training time, exact ms per 848x480
//! frame, and the LUT fast path for all seven at once, in the same run; bundle size. One thread.
//!
//! Run: `cargo bench --bench classify` (`-- --quick` runs the slow exact models once and the
//! fast ones 3 times; the LUT 20 times either way).
//! Trains on a synthetic red-clean frame (3000 pixels, equal classes, the paper's settings) and
//! times prediction on a frame of the `shadow` scenario. Figures are medians of the benchmark
//! thread's CPU time (the one-core figure), wall time in brackets. The baseline is a plain copy
//! of the frame's colour bytes, the floor of any per-pixel pass.
//!
//! Goal (issue 4): all seven on the fast path in at most 5 ms per frame on one core.

use std::hint::black_box;
use std::time::{Duration, Instant};

use brickseg::classify::bundle::{Bundle, BundleEntry, TrainingMeta};
use brickseg::classify::data::{self, ClassBalance, SampleOptions};
use brickseg::classify::features::{FeatureDomain, extract};
use brickseg::classify::lut::{Lut, LutSpec};
use brickseg::classify::model::{Classifier, ModelKind, PixelModel, TrainParams, TrainingSet};
use brickseg::frame::Frame;
use brickseg::synth::{Generator, HEIGHT, Scenario, WIDTH};

const W: usize = WIDTH as usize;
const H: usize = HEIGHT as usize;

fn thread_cpu() -> Duration {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always available
    // on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Medians over `runs` calls (after one warm-up call when `warm`): (CPU, wall) in ms.
fn median_ms(runs: usize, warm: bool, mut f: impl FnMut()) -> (f64, f64) {
    if warm {
        f();
    }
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

fn render(scenario: &str, seed: u64, index: u32) -> Frame {
    let mut f = Frame::default();
    Generator::new(&Scenario::by_name(scenario).unwrap(), seed).render(index, &mut f);
    f
}

fn domain(kind: ModelKind) -> FeatureDomain {
    match kind.paper_domain() {
        FeatureDomain::HsvD(_) => FeatureDomain::Hsv,
        d => d,
    }
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let train = render("red-clean", 1, 0);
    let test = render("shadow", 3, 0);
    let params = TrainParams::default();
    let opts = SampleOptions { max_per_image: 3000, balance: ClassBalance::Equal };

    let (copy_ms, copy_wall) = median_ms(20, true, || {
        black_box(black_box(&test.color).clone());
    });
    println!("baseline: copy of one RGB8 frame {copy_ms:.3} ms [{copy_wall:.3}]");

    let mut models = Vec::new();
    println!(
        "{:>14} {:>6} {:>10} {:>16} {:>14}",
        "model", "domain", "train ms", "exact ms/frame", "features ms"
    );
    for kind in ModelKind::ALL {
        let d = domain(kind);
        let fm = extract(d, W, H, &train.color, None).unwrap();
        let mut set = TrainingSet::new(d.dim());
        data::sample_pixels(&fm, train.mask.as_ref().unwrap(), &opts, &mut data::rng(17), &mut set).unwrap();
        let mut c = None;
        let (train_ms, _) = median_ms(1, false, || {
            c = Some(Classifier::train(kind, d, &set, &params, 17).unwrap());
        });
        let c = c.unwrap();
        let (feat_ms, _) = median_ms(3, true, || {
            black_box(extract(d, W, H, &test.color, None).unwrap());
        });
        let tf = extract(d, W, H, &test.color, None).unwrap();
        let slow = matches!(kind, ModelKind::Knn | ModelKind::Svm);
        let runs = if slow || quick { 1 } else { 3 };
        let mut out = vec![0u8; W * H];
        let (exact_ms, exact_wall) = median_ms(runs, !slow, || {
            c.predict(&tf.data, &mut out).unwrap();
        });
        println!(
            "{:>14} {:>6} {train_ms:>10.1} {:>16} {feat_ms:>14.1}",
            kind.name(),
            d.name(),
            format!("{exact_ms:.1} [{exact_wall:.1}]")
        );
        models.push((kind, c, train_ms));
    }

    let refs: Vec<&Classifier> = models.iter().map(|(_, c, _)| c).collect();
    for bits in [5u8, 6] {
        let spec = LutSpec { rgb_bits: bits, extra: None };
        let mut lut = None;
        let (compile_ms, _) = median_ms(1, false, || lut = Some(Lut::compile(&refs, spec).unwrap()));
        let lut = lut.unwrap();
        let mut packed = vec![0u8; W * H];
        let (ms, wall) = median_ms(20, true, || lut.classify(&test.color, None, &mut packed).unwrap());
        let mut mask = vec![0u8; W * H];
        let (unpack_ms, _) = median_ms(20, true, || {
            for bit in 0..refs.len() {
                Lut::unpack(&packed, bit, None, &mut mask);
                black_box(&mask);
            }
        });
        println!(
            "LUT {bits} bits/channel ({} cells, {} KiB): compile {compile_ms:.0} ms; all seven per frame {ms:.2} ms [{wall:.2}]; unpacking seven masks {unpack_ms:.2} ms",
            lut.table.len(),
            lut.table.len() / 1024
        );
    }

    let entries = models
        .iter()
        .map(|(k, c, ms)| BundleEntry {
            name: k.name().into(),
            classifier: c.clone(),
            train_rows: (1500, 1500),
            train_seconds: ms / 1e3,
            test_scores: None,
        })
        .collect();
    let bundle = Bundle::new(
        TrainingMeta {
            sources: vec!["synth red-clean seed 1 frame 0".into()],
            seed: 17,
            params,
            sampling: "equal classes, 3000 pixels".into(),
            train_frames: 1,
            test_frames: 0,
            brickseg_version: env!("CARGO_PKG_VERSION").into(),
        },
        entries,
    );
    let dir = std::env::temp_dir().join(format!("brickseg-bench-classify-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("models.json");
    bundle.save(&path).unwrap();
    println!("bundle of seven: {} bytes", std::fs::metadata(&path).unwrap().len());
    for e in &bundle.entries {
        println!("  {:>14}: {} bytes", e.name, serde_json::to_vec(&e.classifier).unwrap().len());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
