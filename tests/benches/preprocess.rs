//! Pre-processing timings on one 848x480 frame: each filter, the author's chain, alignment,
//! colour conversion, features and the plane fit, next to baselines measured in the same run
//! (a memcpy of the frame, and the plain reference version where there is a fast path).
//!
//! Run: `cargo bench --bench preprocess` (prints medians of repeated runs, in ms per frame).
//! Input: `shared/reference/librealsense_filters/u100um_full_frame0.npy` (100 um units) and a
//! deterministic synthetic brick-coloured RGB frame of the same size.

use std::hint::black_box;
use std::time::Instant;

use brickseg::frame::{DistortionModel, Extrinsics, Intrinsics, PixelFormat, StreamDescription};
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::preprocess::chain::DepthChain;
use brickseg::preprocess::color::{rgb_to_hsv, rgb_to_hsv_reference, yuyv_to_rgb};
use brickseg::preprocess::config::{ChainConfig, PreprocessConfig};
use brickseg::preprocess::depth_units_m_from_um;
use brickseg::preprocess::features::{N_PLANES, TextureFeatures};
use brickseg::preprocess::filters::{
    DecimationFilter, DisparityTransform, HoleFillMode, HoleFillingFilter, SpatialFilter, SpatialParams,
    TemporalFilter, TemporalParams, ThresholdFilter,
};
use brickseg::preprocess::pipeline::Preprocessor;
use brickseg::preprocess::plane::PlaneFitter;

const W: usize = 848;
const H: usize = 480;

/// Median and minimum of repeated runs, in ms. The machine is shared, so the minimum is printed
/// too: it is the better estimate of the uncontended cost.
#[derive(Debug, Clone, Copy)]
struct Timing {
    med: f64,
    min: f64,
}

fn measure(reps: usize, mut f: impl FnMut()) -> Timing {
    f(); // warm-up
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    Timing { med: t[reps / 2], min: t[0] }
}

fn row(name: &str, t: Timing, baseline: Option<(&str, Timing)>) {
    let main = format!("{name:<46} {:>8.3} ms (min {:>7.3})", t.med, t.min);
    match baseline {
        Some((b, bt)) => println!("{main}   [{b}: {:.3} (min {:.3})]", bt.med, bt.min),
        None => println!("{main}"),
    }
}

fn main() {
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
    let reps = 31;
    println!("brickseg preprocess bench, 848x480, median (and min) of {reps} runs, ms per frame");

    let mut buf = depth.clone();
    let memcpy = measure(reps, || {
        buf.copy_from_slice(black_box(&depth));
        black_box(&buf);
    });
    row("baseline: memcpy depth frame", memcpy, None);

    let t = ThresholdFilter::new(0.1, 0.246, units).unwrap();
    let fast = measure(reps, || {
        buf.copy_from_slice(&depth);
        t.apply(black_box(&mut buf));
    });
    let plain = measure(reps, || {
        buf.copy_from_slice(&depth);
        t.apply_reference(black_box(&mut buf));
    });
    row("threshold (integer range), incl. copy", fast, Some(("float test per pixel", plain)));

    let dt = DisparityTransform::new(50.0, 424.2, units).unwrap();
    let mut disp = vec![0f32; W * H];
    let ms = measure(reps, || dt.depth_to_disparity(black_box(&depth), &mut disp).unwrap());
    row("depth -> disparity", ms, Some(("memcpy", memcpy)));
    dt.depth_to_disparity(&depth, &mut disp).unwrap();
    let disp0 = disp.clone();
    let ms = measure(reps, || dt.disparity_to_depth(black_box(&disp0), &mut buf).unwrap());
    row("disparity -> depth", ms, Some(("memcpy", memcpy)));

    let mut sp = SpatialFilter::new(SpatialParams::AUTHOR).unwrap();
    let fast = measure(reps, || {
        buf.copy_from_slice(&depth);
        sp.process_z16(black_box(&mut buf), W, H).unwrap();
    });
    let plain = measure(reps, || {
        buf.copy_from_slice(&depth);
        sp.process_z16_reference(black_box(&mut buf), W, H).unwrap();
    });
    row("spatial Z16 (0.7, 10, 2), 8 rows interleaved", fast, Some(("row by row reference", plain)));
    let fast = measure(reps, || {
        disp.copy_from_slice(&disp0);
        sp.process_disparity(black_box(&mut disp), W, H).unwrap();
    });
    let plain = measure(reps, || {
        disp.copy_from_slice(&disp0);
        sp.process_disparity_reference(black_box(&mut disp), W, H).unwrap();
    });
    row("spatial disparity (0.7, 10, 2), row-wise", fast, Some(("column-wise reference", plain)));

    let mut tf = TemporalFilter::<f32>::new(TemporalParams::AUTHOR).unwrap();
    let ms = measure(reps, || {
        disp.copy_from_slice(&disp0);
        tf.process(black_box(&mut disp), W, H).unwrap();
    });
    row("temporal disparity (0.7, 10, 2)", ms, Some(("memcpy", memcpy)));

    let hf = HoleFillingFilter::new(HoleFillMode::FillFromLeft);
    let ms = measure(reps, || {
        buf.copy_from_slice(&depth);
        hf.process(black_box(&mut buf), W, H).unwrap();
    });
    row("hole filling fill_from_left, incl. copy", ms, Some(("memcpy", memcpy)));

    let dec = DecimationFilter::new(2).unwrap();
    let mut small = vec![0u16; 424 * 240];
    let ms = measure(reps, || dec.process(black_box(&depth), W, H, &mut small).unwrap());
    row("decimation 2", ms, Some(("memcpy", memcpy)));

    let mut chain = DepthChain::new(&ChainConfig::author_default(), &di, units, 50.0).unwrap();
    let chain_ms = measure(reps, || {
        black_box(chain.process(black_box(&depth)).unwrap());
    });
    row("author chain (thr, disp, spatial, temporal, ...)", chain_ms, Some(("memcpy", memcpy)));

    let mut aligned = vec![0u16; W * H];
    let mut al = Aligner::new(&di, &ci, &e, units, AlignMode::Library).unwrap();
    let align_ms = measure(reps, || al.depth_to_color(black_box(&depth), &mut aligned).unwrap());
    let mut sc = Aligner::new(&di, &ci, &e, units, AlignMode::Scalar).unwrap();
    let scalar_ms = measure(reps, || sc.depth_to_color(black_box(&depth), &mut aligned).unwrap());
    row("align depth->colour (library, cached rays)", align_ms, Some(("scalar rsutil per pixel", scalar_ms)));
    let mut back = vec![0u8; W * H * 3];
    let ms = measure(reps, || al.color_to_depth(black_box(&depth), &rgb, 3, &mut back).unwrap());
    row("align colour->depth (library)", ms, None);

    let yuyv: Vec<u8> = rgb[..W * H * 2].to_vec();
    let mut rgb2 = vec![0u8; W * H * 3];
    let ms = measure(reps, || yuyv_to_rgb(black_box(&yuyv), W, H, &mut rgb2).unwrap());
    row("YUYV -> RGB", ms, None);
    let mut hsv = vec![0u8; W * H * 3];
    let hsv_ms = measure(reps, || rgb_to_hsv(black_box(&rgb), &mut hsv).unwrap());
    let plain = measure(reps, || rgb_to_hsv_reference(black_box(&rgb), &mut hsv).unwrap());
    row("RGB -> HSV (OpenCV fixed point)", hsv_ms, Some(("float formula", plain)));

    rgb_to_hsv(&rgb, &mut hsv).unwrap();
    let mut tex = TextureFeatures::new(2).unwrap();
    let mut planes = vec![0f32; N_PLANES * W * H];
    let fast = measure(reps, || tex.compute(black_box(&hsv), W, H, &mut planes).unwrap());
    let plain = measure(5, || tex.compute_reference(black_box(&hsv), W, H, &mut planes).unwrap());
    row("texture features 5x5 (integral images)", fast, Some(("direct window sums", plain)));

    al.depth_to_color(&depth, &mut aligned).unwrap();
    let pi = Intrinsics { model: DistortionModel::None, ..ci };
    let mut pf = PlaneFitter::new(&pi, units, 1.5, 7).unwrap();
    let mut heights = vec![0f32; W * H];
    let plane_ms = measure(reps, || {
        let p = pf.fit(black_box(&aligned)).unwrap();
        pf.heights(&p, &aligned, &mut heights).unwrap();
    });
    row("wall plane fit + heights", plane_ms, None);

    let total = chain_ms.med + align_ms.med + hsv_ms.med + plane_ms.med;
    let total_min = chain_ms.min + align_ms.min + hsv_ms.min + plane_ms.min;
    println!(
        "{:<46} {total:>8.3} ms (min {total_min:>7.3})   [goal: <= 10 ms on one core]",
        "sum: chain + align + HSV + plane height"
    );

    let desc = description(di, ci, e);
    let mut cfg = PreprocessConfig::author_default();
    cfg.features.texture = false;
    let mut pre = Preprocessor::new(&cfg, &desc).unwrap();
    let t = measure(reps, || {
        black_box(pre.process(black_box(&depth), &rgb).unwrap());
    });
    row("Preprocessor: chain+align+HSV+plane, one call", t, None);
    cfg.features.texture = true;
    let mut pre = Preprocessor::new(&cfg, &desc).unwrap();
    let t = measure(reps, || {
        black_box(pre.process(black_box(&depth), &rgb).unwrap());
    });
    row("Preprocessor: the same + texture features", t, None);
}

fn description(depth: Intrinsics, color: Intrinsics, depth_to_color: Extrinsics) -> StreamDescription {
    StreamDescription::bare(depth, color, PixelFormat::Rgb8, depth_to_color, 100.0)
}
