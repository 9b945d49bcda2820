//! Pre-processing timings on one 848x480 frame: each filter, the author's chain, alignment,
//! colour conversion, features and the plane fit, each next to its plain reference version
//! measured in the same run (or, where there is no separate fast path, a memcpy of the frame for
//! scale).
//!
//! Run: `cargo bench --bench preprocess` (`-- --quick` for 11 runs instead of 41; `-- --only
//! WORD` to run just the rows whose name contains WORD, e.g. for `perf record`).
//! Prints, per row, the median over the runs of the benchmark thread's CPU time
//! (`CLOCK_THREAD_CPUTIME_ID`: the one-core figure) and in brackets the median wall time, which
//! on a shared machine also counts time spent waiting for a core.
//! Input: `shared/reference/librealsense_filters/u100um_full_frame0.npy` (100 um units) and a
//! deterministic synthetic brick-coloured RGB frame of the same size.
//!
//! Goal (issue 3): the default chain + alignment + HSV + plane-relative depth in at most 10 ms
//! per frame on one core, with no allocation per frame. The binary counts heap allocations (a
//! counting global allocator) over steady-state `Preprocessor::process` calls and exits with an
//! error if there is any.

use std::hint::black_box;

use brickseg::frame::{DistortionModel, Extrinsics, Intrinsics, PixelFormat, StreamDescription};
use brickseg::pixel::yuyv_to_rgb;
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::preprocess::chain::DepthChain;
use brickseg::preprocess::color::{rgb_to_hsv, rgb_to_hsv_pixel, rgb_to_hsv_reference};
use brickseg::preprocess::config::{ChainConfig, PreprocessConfig};
use brickseg::preprocess::depth_units_m_from_um;
use brickseg::preprocess::features::{N_PLANES, TextureFeatures};
use brickseg::preprocess::filters::{
    DecimationFilter, DisparityTransform, HoleFillMode, HoleFillingFilter, SpatialFilter, SpatialParams,
    TemporalFilter, TemporalParams, ThresholdFilter,
};
use brickseg::preprocess::pipeline::Preprocessor;
use brickseg::preprocess::plane::PlaneFitter;

mod common;
use common::median_ms;

const W: usize = 848;
const H: usize = 480;

#[path = "../common/counting_alloc.rs"]
mod counting_alloc;

/// Medians of one measurement, in ms: thread CPU time and wall time.
#[derive(Debug, Clone, Copy, Default)]
struct Timing {
    cpu: f64,
    wall: f64,
}

impl std::ops::Add for Timing {
    type Output = Timing;
    fn add(self, o: Timing) -> Timing {
        Timing { cpu: self.cpu + o.cpu, wall: self.wall + o.wall }
    }
}

struct Bench {
    runs: usize,
    only: Option<String>,
}

impl Bench {
    fn wanted(&self, name: &str) -> bool {
        self.only.as_deref().is_none_or(|w| name.contains(w))
    }

    /// Median over `runs` calls after one warm-up call (buffers grow to size there).
    fn measure(&self, f: impl FnMut()) -> Timing {
        let (cpu, wall) = median_ms(self.runs, true, f);
        Timing { cpu, wall }
    }

    /// Measures `fast` and `reference` (if any) and prints one row; returns both timings.
    fn row(
        &self,
        name: &str,
        fast: impl FnMut(),
        reference: Option<(&str, &mut dyn FnMut())>,
    ) -> (Timing, Timing) {
        if !self.wanted(name) {
            return (Timing::default(), Timing::default());
        }
        let f = self.measure(fast);
        let main = format!("{name:<44} {:>7.3} ms (wall {:>7.3})", f.cpu, f.wall);
        match reference {
            Some((what, r)) => {
                let r = self.measure(r);
                println!("{main}   {what}: {:>7.3} ms (wall {:>7.3})  x{:.1}", r.cpu, r.wall, r.cpu / f.cpu);
                (f, r)
            }
            None => {
                println!("{main}");
                (f, f)
            }
        }
    }
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l[l.find(':').map_or(0, |i| i + 2)..].to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load = load.split_whitespace().take(3).collect::<Vec<_>>().join(" ");
    let avx2 =
        if cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx2") { ", AVX2" } else { "" };
    format!("{cpu}{avx2}, {cores} cores, load average {load}")
}

/// The author's chain built from the plain reference version of every filter (the fast chain
/// must give the same frame; checked once below).
struct ReferenceChain {
    threshold: ThresholdFilter,
    to_disparity: DisparityTransform,
    spatial: SpatialFilter,
    temporal: TemporalFilter<f32>,
    holes: HoleFillingFilter,
    z16: Vec<u16>,
    disparity: Vec<f32>,
}

impl ReferenceChain {
    fn new(units: f32) -> Self {
        ReferenceChain {
            threshold: ThresholdFilter::new(0.100, 0.246, units).unwrap(),
            to_disparity: DisparityTransform::new(50.0, 424.2, units).unwrap(),
            spatial: SpatialFilter::new(SpatialParams::AUTHOR).unwrap(),
            temporal: TemporalFilter::new(TemporalParams::AUTHOR).unwrap(),
            holes: HoleFillingFilter::new(HoleFillMode::FillFromLeft),
            z16: vec![0; W * H],
            disparity: vec![0.0; W * H],
        }
    }

    fn process(&mut self, depth: &[u16]) -> &[u16] {
        self.z16.copy_from_slice(depth);
        self.threshold.apply_reference(&mut self.z16);
        self.to_disparity.depth_to_disparity(&self.z16, &mut self.disparity).unwrap();
        self.spatial.process_disparity_reference(&mut self.disparity, W, H).unwrap();
        self.temporal.process(&mut self.disparity, W, H).unwrap();
        self.to_disparity.disparity_to_depth_reference(&self.disparity, &mut self.z16).unwrap();
        self.holes.process(&mut self.z16, W, H).unwrap();
        &self.z16
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "--quick");
    let only = args.iter().position(|a| a == "--only").and_then(|i| args.get(i + 1)).cloned();
    let b = Bench { runs: if quick { 11 } else { 41 }, only };

    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/reference/librealsense_filters/u100um_full_frame0.npy"
    );
    let bytes = std::fs::read(path).expect("reference frame");
    let depth: Vec<u16> = npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap();
    assert_eq!(depth.len(), W * H);
    let units = depth_units_m_from_um(100.0);
    let di = Intrinsics {
        model: DistortionModel::BrownConrady,
        ..Intrinsics::pinhole(848, 480, 424.2, 424.2, 422.8, 234.5)
    };
    let ci = Intrinsics {
        model: DistortionModel::InverseBrownConrady,
        ..Intrinsics::pinhole(848, 480, 600.13, 599.74, 421.09, 244.27)
    };
    // The reference set's depth-to-colour transform: 0.3 degrees about y, t = (15, 0, 0.3) mm.
    let (c, s) = (0.3f32.to_radians().cos(), 0.3f32.to_radians().sin());
    let e = Extrinsics::from_rs2_column_major([c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c], [0.015, 0.0, 0.0003]);
    // Brick-red with mortar-grey joints and deterministic noise.
    let mut seed = 0x1234_5678_9abc_def0u64;
    let rgb: Vec<u8> = (0..W * H)
        .flat_map(|i| {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let n = (seed >> 59) as u8;
            if (i / W) % 65 < 10 { [120 + n, 118 + n, 115 + n] } else { [150 + n, 60 + n, 45 + n] }
        })
        .collect();
    println!("brickseg preprocess bench, {W}x{H}, one thread, median of {} runs, ms per frame", b.runs);
    println!("machine: {}", machine());
    println!("each row: fast path CPU time (wall)   plain reference CPU time (wall)  speed-up");

    let mut buf = depth.clone();
    let (memcpy, _) = b.row(
        "memcpy of the depth frame (for scale)",
        || {
            buf.copy_from_slice(black_box(&depth));
            black_box(&buf);
        },
        None,
    );
    let _ = memcpy;

    let t = ThresholdFilter::new(0.1, 0.246, units).unwrap();
    let mut buf2 = depth.clone();
    b.row(
        "threshold (integer range), incl. copy",
        || {
            buf.copy_from_slice(&depth);
            t.apply(black_box(&mut buf));
        },
        Some(("float test", &mut || {
            buf2.copy_from_slice(&depth);
            t.apply_reference(black_box(&mut buf2));
        })),
    );

    let dt = DisparityTransform::new(50.0, 424.2, units).unwrap();
    let mut disp = vec![0f32; W * H];
    b.row(
        "depth -> disparity (plain only)",
        || dt.depth_to_disparity(black_box(&depth), &mut disp).unwrap(),
        None,
    );
    dt.depth_to_disparity(&depth, &mut disp).unwrap();
    let disp0 = disp.clone();
    b.row(
        "disparity -> depth",
        || dt.disparity_to_depth(black_box(&disp0), &mut buf).unwrap(),
        Some(("reference", &mut || dt.disparity_to_depth_reference(black_box(&disp0), &mut buf2).unwrap())),
    );

    let mut sp = SpatialFilter::new(SpatialParams::AUTHOR).unwrap();
    let sp_ref = sp.clone();
    b.row(
        "spatial Z16 (0.7, 10, 2), incl. copy",
        || {
            buf.copy_from_slice(&depth);
            sp.process_z16(black_box(&mut buf), W, H).unwrap();
        },
        Some(("reference", &mut || {
            buf2.copy_from_slice(&depth);
            sp_ref.process_z16_reference(black_box(&mut buf2), W, H).unwrap();
        })),
    );
    let mut disp2 = disp0.clone();
    b.row(
        "spatial disparity (0.7, 10, 2), incl. copy",
        || {
            disp.copy_from_slice(&disp0);
            sp.process_disparity(black_box(&mut disp), W, H).unwrap();
        },
        Some(("reference", &mut || {
            disp2.copy_from_slice(&disp0);
            sp_ref.process_disparity_reference(black_box(&mut disp2), W, H).unwrap();
        })),
    );

    b.row(
        "spatial disparity, whole-frame transposes",
        || {
            disp.copy_from_slice(&disp0);
            sp.process_disparity_transposed(black_box(&mut disp), W, H).unwrap();
        },
        None,
    );

    let mut tf = TemporalFilter::<f32>::new(TemporalParams::AUTHOR).unwrap();
    b.row(
        "temporal disparity (0.7, 10, 2), incl. copy (plain only)",
        || {
            disp.copy_from_slice(&disp0);
            tf.process(black_box(&mut disp), W, H).unwrap();
        },
        None,
    );

    let hf = HoleFillingFilter::new(HoleFillMode::FillFromLeft);
    b.row(
        "hole filling from left, incl. copy (plain only)",
        || {
            buf.copy_from_slice(&depth);
            hf.process(black_box(&mut buf), W, H).unwrap();
        },
        None,
    );

    let dec = DecimationFilter::new(2).unwrap();
    let mut small = vec![0u16; 424 * 240];
    b.row("decimation 2 (plain only)", || dec.process(black_box(&depth), W, H, &mut small).unwrap(), None);

    let mut chain = DepthChain::new(&ChainConfig::author_default(), &di, units, 50.0).unwrap();
    let mut chain_ref = ReferenceChain::new(units);
    assert_eq!(
        chain.process(&depth).unwrap().depth,
        chain_ref.process(&depth),
        "fast chain = reference chain"
    );
    let (chain_t, chain_rt) = b.row(
        "author chain (threshold .. hole filling)",
        || {
            black_box(chain.process(black_box(&depth)).unwrap());
        },
        Some(("reference filters", &mut || {
            black_box(chain_ref.process(black_box(&depth)));
        })),
    );

    let mut aligned = vec![0u16; W * H];
    let mut aligned2 = vec![0u16; W * H];
    let mut al = Aligner::new(&di, &ci, &e, units, AlignMode::Library).unwrap();
    let mut al_ref = al.clone();
    al.depth_to_color(&depth, &mut aligned).unwrap();
    al_ref.depth_to_color_reference(&depth, &mut aligned2).unwrap();
    assert_eq!(aligned, aligned2, "fast alignment = reference alignment");
    let (align_t, align_rt) = b.row(
        "align depth->colour (library)",
        || al.depth_to_color(black_box(&depth), &mut aligned).unwrap(),
        Some(("reference", &mut || {
            al_ref.depth_to_color_reference(black_box(&depth), &mut aligned2).unwrap()
        })),
    );
    let mut sc = Aligner::new(&di, &ci, &e, units, AlignMode::Scalar).unwrap();
    b.row(
        "align depth->colour (scalar rsutil mode)",
        || sc.depth_to_color(black_box(&depth), &mut aligned).unwrap(),
        None,
    );
    let mut back = vec![0u8; W * H * 3];
    b.row(
        "align colour->depth (library)",
        || al.color_to_depth(black_box(&depth), &rgb, 3, &mut back).unwrap(),
        None,
    );

    let yuyv: Vec<u8> = rgb[..W * H * 2].to_vec();
    let mut rgb2 = vec![0u8; W * H * 3];
    b.row("YUYV -> RGB (plain only)", || yuyv_to_rgb(black_box(&yuyv), W, H, &mut rgb2).unwrap(), None);
    let mut hsv = vec![0u8; W * H * 3];
    let mut hsv2 = vec![0u8; W * H * 3];
    let (hsv_t, hsv_rt) = b.row(
        "RGB -> HSV (OpenCV fixed point)",
        || rgb_to_hsv(black_box(&rgb), &mut hsv).unwrap(),
        Some(("per pixel", &mut || {
            for (s, d) in black_box(&rgb).chunks_exact(3).zip(hsv2.chunks_exact_mut(3)) {
                d.copy_from_slice(&rgb_to_hsv_pixel(s[0], s[1], s[2]));
            }
        })),
    );
    b.row(
        "RGB -> HSV float formula (within 1, for scale)",
        || rgb_to_hsv_reference(black_box(&rgb), &mut hsv2).unwrap(),
        None,
    );

    rgb_to_hsv(&rgb, &mut hsv).unwrap();
    let mut tex = TextureFeatures::new(2).unwrap();
    let tex_ref = tex.clone();
    let mut planes = vec![0f32; N_PLANES * W * H];
    let mut planes2 = vec![0f32; N_PLANES * W * H];
    b.row(
        "texture features 5x5 (integral images)",
        || tex.compute(black_box(&hsv), W, H, &mut planes).unwrap(),
        Some(("direct window sums", &mut || {
            tex_ref.compute_reference(black_box(&hsv), W, H, &mut planes2).unwrap()
        })),
    );

    al.depth_to_color(&depth, &mut aligned).unwrap();
    let pi = Intrinsics { model: DistortionModel::None, ..ci };
    let mut pf = PlaneFitter::new(&pi, units, 1.5, 7).unwrap();
    let mut heights = vec![0f32; W * H];
    let mut heights2 = vec![0f32; W * H];
    let mut pf_ref = pf.clone();
    let (plane_t, plane_rt) = b.row(
        "wall plane fit + heights",
        || {
            let p = pf.fit(black_box(&aligned)).unwrap();
            pf.heights(&p, &aligned, &mut heights).unwrap();
        },
        Some(("reference heights", &mut || {
            let p = pf_ref.fit(black_box(&aligned)).unwrap();
            pf_ref.heights_reference(&p, &aligned, &mut heights2).unwrap();
        })),
    );

    if b.only.is_none() {
        let fast = chain_t + align_t + hsv_t + plane_t;
        let reference = chain_rt + align_rt + hsv_rt + plane_rt;
        println!(
            "{:<44} {:>7.3} ms (wall {:>7.3})   reference: {:>7.3} ms (wall {:>7.3})   [goal <= 10 ms, one core]",
            "sum: chain + align + HSV + plane height", fast.cpu, fast.wall, reference.cpu, reference.wall
        );
    }

    let desc = StreamDescription::bare(di, ci, PixelFormat::Rgb8, e, 100.0);
    let mut cfg = PreprocessConfig::author_default();
    cfg.features.texture = false;
    let mut pre = Preprocessor::new(&cfg, &desc).unwrap();
    b.row(
        "Preprocessor: chain+align+HSV+plane, one call",
        || {
            black_box(pre.process(black_box(&depth), &rgb).unwrap());
        },
        None,
    );
    // No allocation per frame in the steady state (the warm-up frames above grew the buffers).
    let steady_allocations = |pre: &mut Preprocessor| {
        for _ in 0..2 {
            black_box(pre.process(black_box(&depth), &rgb).unwrap());
        }
        let before = counting_alloc::allocations();
        for _ in 0..5 {
            black_box(pre.process(black_box(&depth), &rgb).unwrap());
        }
        counting_alloc::allocations() - before
    };
    let allocs = steady_allocations(&mut pre);
    cfg.features.texture = true;
    let mut pre = Preprocessor::new(&cfg, &desc).unwrap();
    b.row(
        "Preprocessor: the same + texture features",
        || {
            black_box(pre.process(black_box(&depth), &rgb).unwrap());
        },
        None,
    );
    let allocs_tex = steady_allocations(&mut pre);
    println!("allocations in 5 steady-state Preprocessor frames: {allocs} (with texture: {allocs_tex})");
    if allocs + allocs_tex != 0 {
        eprintln!("error: the steady state allocates");
        std::process::exit(1);
    }
}
