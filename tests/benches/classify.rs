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
//!
//! Peak memory, two ways: `heap` is the most heap bytes live at once above what was live when
//! the step began, counted by a global allocator wrapped around the system one (exact, and
//! blind to everything but the step); `RSS` is the process's peak resident set (VmHWM of
//! /proc/self/status) after resetting it by writing 5 to /proc/self/clear_refs (Linux
//! Documentation/admin-guide/mm/soft-dirty.rst and proc.rst), which includes the frames, the
//! models and the program itself ("-" where the reset is not allowed).

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};

use brickseg::classify::bundle::{Bundle, BundleEntry, TrainingMeta};
use brickseg::classify::data::{self, ClassBalance, SampleOptions};
use brickseg::classify::features::{FeatureDomain, extract};
use brickseg::classify::lut::{Lut, LutSpec};
use brickseg::classify::model::{Classifier, ModelKind, PixelModel, TrainParams, TrainingSet};
use brickseg::frame::Frame;
use brickseg::synth::{Generator, HEIGHT, Scenario, WIDTH};

mod common;
use common::median_ms;

const W: usize = WIDTH as usize;
const H: usize = HEIGHT as usize;

/// Heap bytes live now, and the most live since the last [`peak_memory`] reset.
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting live bytes.
struct Counting;

fn grew(by: usize) {
    let now = LIVE.fetch_add(by, Ordering::Relaxed) + by;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

// SAFETY: every call is forwarded to the system allocator unchanged; the counters are only
// updated around it.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's layout.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: forwarded with the caller's layout.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` was allocated by `System` with `layout` (every allocation goes through
        // this allocator).
        unsafe { System.dealloc(ptr, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: forwarded unchanged; `ptr` and `layout` come from this allocator.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            if new_size >= layout.size() {
                grew(new_size - layout.size());
            } else {
                LIVE.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// VmHWM of /proc/self/status in KiB.
fn vm_hwm_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Peak memory while `f` runs: (heap bytes above the start, RSS high-water mark in KiB when
/// it could be reset).
fn peak_memory(f: impl FnOnce()) -> (usize, Option<u64>) {
    let reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    let start = LIVE.load(Ordering::Relaxed);
    PEAK.store(start, Ordering::Relaxed);
    f();
    let heap = PEAK.load(Ordering::Relaxed).saturating_sub(start);
    (heap, if reset { vm_hwm_kib() } else { None })
}

fn mib(bytes: usize) -> String {
    format!("{:.2}", bytes as f64 / (1 << 20) as f64)
}

fn rss(kib: Option<u64>) -> String {
    kib.map_or("-".into(), |k| format!("{:.0}", k as f64 / 1024.0))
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
        "{:>14} {:>6} {:>10} {:>16} {:>14} {:>24} {:>24}",
        "model",
        "domain",
        "train ms",
        "exact ms/frame",
        "features ms",
        "train peak heap/RSS MiB",
        "exact peak heap/RSS MiB"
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
        let (train_heap, train_rss) = peak_memory(|| {
            black_box(Classifier::train(kind, d, &set, &params, 17).unwrap());
        });
        // The exact path per frame: features, then the model.
        let (exact_heap, exact_rss) = peak_memory(|| {
            let f = extract(d, W, H, &test.color, None).unwrap();
            c.predict(&f.data, &mut out).unwrap();
        });
        println!(
            "{:>14} {:>6} {train_ms:>10.1} {:>16} {feat_ms:>14.1} {:>24} {:>24}",
            kind.name(),
            d.name(),
            format!("{exact_ms:.1} [{exact_wall:.1}]"),
            format!("{} / {}", mib(train_heap), rss(train_rss)),
            format!("{} / {}", mib(exact_heap), rss(exact_rss)),
        );
        models.push((kind, c, train_ms));
    }

    let refs: Vec<&Classifier> = models.iter().map(|(_, c, _)| c).collect();
    for bits in [5u8, 6] {
        let spec = LutSpec { rgb_bits: bits, extra: None };
        let mut lut = None;
        let (compile_ms, _) = median_ms(1, false, || lut = Some(Lut::compile(&refs, spec).unwrap()));
        let (compile_heap, compile_rss) = peak_memory(|| {
            black_box(Lut::compile(&refs, spec).unwrap());
        });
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
        // The fast path per frame: the table read for all seven, then seven masks unpacked,
        // into buffers that exist already (as in the daemon's classify stage).
        let (fast_heap, fast_rss) = peak_memory(|| {
            lut.classify(&test.color, None, &mut packed).unwrap();
            for bit in 0..refs.len() {
                Lut::unpack(&packed, bit, None, &mut mask);
            }
        });
        println!(
            "LUT {bits} bits/channel ({} cells, {} KiB): compile {compile_ms:.0} ms, peak heap/RSS {} / {} MiB; all seven per frame {ms:.2} ms [{wall:.2}], peak heap/RSS {} / {} MiB; unpacking seven masks {unpack_ms:.2} ms",
            lut.table.len(),
            lut.table.len() / 1024,
            mib(compile_heap),
            rss(compile_rss),
            mib(fast_heap),
            rss(fast_rss),
        );
    }

    let entries: Vec<BundleEntry> = models
        .iter()
        .map(|(k, c, ms)| BundleEntry {
            name: k.name().into(),
            classifier: c.clone(),
            train_rows: (1500, 1500),
            train_seconds: ms / 1e3,
            test_scores: None,
        })
        .collect();
    let mut bundle = Bundle::new(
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
    let names: Vec<String> = bundle.entries.iter().map(|e| e.name.clone()).collect();
    let names: Vec<&str> = names.iter().map(String::as_str).collect();
    let spec = LutSpec { rgb_bits: brickseg::classify::stage::DAEMON_RGB_BITS, extra: None };
    bundle.cache_lut(spec, &names, &path).unwrap();
    bundle.save(&path).unwrap();
    let (cached_ms, _) = median_ms(5, true, || {
        black_box(bundle.lut(spec, &names, &path).unwrap());
    });
    println!(
        "with the daemon's table cached: {} bytes; the table from the cache in {cached_ms:.1} ms",
        std::fs::metadata(&path).unwrap().len()
    );
    for e in &bundle.entries {
        println!("  {:>14}: {} bytes", e.name, serde_json::to_vec(&e.classifier).unwrap().len());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
