//! Pre-processing timings on one 848x480 frame: each filter, the author's chain, alignment,
//! colour conversion, features and the plane fit, next to baselines measured in the same run
//! (a memcpy of the frame, and the plain reference version where there is a fast path).
//!
//! Run: `cargo bench --bench preprocess` (prints medians of repeated runs, in ms per frame).
//! Input: `shared/reference/librealsense_filters/u100um_full_frame0.npy` (100 um units) and a
//! deterministic synthetic brick-coloured RGB frame of the same size.

use std::hint::black_box;
use std::time::Instant;

use brickseg::frame::{DistortionModel, Extrinsics, Intrinsics};
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::preprocess::chain::DepthChain;
use brickseg::preprocess::color::{rgb_to_hsv, rgb_to_hsv_reference, yuyv_to_rgb};
use brickseg::preprocess::config::ChainConfig;
use brickseg::preprocess::depth_units_m_from_um;
use brickseg::preprocess::features::{N_PLANES, TextureFeatures};
use brickseg::preprocess::filters::{
    DecimationFilter, DisparityTransform, HoleFillMode, HoleFillingFilter, SpatialFilter, SpatialParams,
    TemporalFilter, TemporalParams, ThresholdFilter,
};
use brickseg::preprocess::plane::PlaneFitter;

const W: usize = 848;
const H: usize = 480;

fn median_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    f(); // warm-up
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[reps / 2]
}

fn row(name: &str, ms: f64, baseline: Option<(&str, f64)>) {
    match baseline {
        Some((b, bms)) => println!("{name:<42} {ms:>8.3} ms   ({b}: {bms:.3} ms, x{:.1})", bms / ms),
        None => println!("{name:<42} {ms:>8.3} ms"),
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
    println!("brickseg preprocess bench, 848x480, median of {reps} runs");

    let mut buf = depth.clone();
    let memcpy = median_ms(reps, || {
        buf.copy_from_slice(black_box(&depth));
        black_box(&buf);
    });
    row("baseline: memcpy depth frame", memcpy, None);

    let t = ThresholdFilter::new(0.1, 0.246, units).unwrap();
    let fast = median_ms(reps, || {
        buf.copy_from_slice(&depth);
        t.apply(black_box(&mut buf));
    });
    let plain = median_ms(reps, || {
        buf.copy_from_slice(&depth);
        t.apply_reference(black_box(&mut buf));
    });
    row("threshold (integer range), incl. copy", fast, Some(("float test per pixel", plain)));

    let dt = DisparityTransform::new(50.0, 424.2, units).unwrap();
    let mut disp = vec![0f32; W * H];
    let ms = median_ms(reps, || dt.depth_to_disparity(black_box(&depth), &mut disp).unwrap());
    row("depth -> disparity", ms, Some(("memcpy", memcpy)));
    dt.depth_to_disparity(&depth, &mut disp).unwrap();
    let disp0 = disp.clone();
    let ms = median_ms(reps, || dt.disparity_to_depth(black_box(&disp0), &mut buf).unwrap());
    row("disparity -> depth", ms, Some(("memcpy", memcpy)));

    let mut sp = SpatialFilter::new(SpatialParams::AUTHOR).unwrap();
    let ms = median_ms(reps, || {
        buf.copy_from_slice(&depth);
        sp.process_z16(black_box(&mut buf), W, H).unwrap();
    });
    row("spatial Z16 (0.7, 10, 2)", ms, Some(("memcpy", memcpy)));
    let fast = median_ms(reps, || {
        disp.copy_from_slice(&disp0);
        sp.process_disparity(black_box(&mut disp), W, H).unwrap();
    });
    let plain = median_ms(reps, || {
        disp.copy_from_slice(&disp0);
        sp.process_disparity_reference(black_box(&mut disp), W, H).unwrap();
    });
    row("spatial disparity (0.7, 10, 2), row-wise", fast, Some(("column-wise reference", plain)));

    let mut tf = TemporalFilter::<f32>::new(TemporalParams::AUTHOR).unwrap();
    let ms = median_ms(reps, || {
        disp.copy_from_slice(&disp0);
        tf.process(black_box(&mut disp), W, H).unwrap();
    });
    row("temporal disparity (0.7, 10, 2)", ms, Some(("memcpy", memcpy)));

    let hf = HoleFillingFilter::new(HoleFillMode::FillFromLeft);
    let ms = median_ms(reps, || {
        buf.copy_from_slice(&depth);
        hf.process(black_box(&mut buf), W, H).unwrap();
    });
    row("hole filling fill_from_left, incl. copy", ms, Some(("memcpy", memcpy)));

    let dec = DecimationFilter::new(2).unwrap();
    let mut small = vec![0u16; 424 * 240];
    let ms = median_ms(reps, || dec.process(black_box(&depth), W, H, &mut small).unwrap());
    row("decimation 2", ms, Some(("memcpy", memcpy)));

    let mut chain = DepthChain::new(&ChainConfig::author_default(), &di, units, 50.0).unwrap();
    let chain_ms = median_ms(reps, || {
        black_box(chain.process(black_box(&depth)).unwrap());
    });
    row("author chain (thr, disp, spatial, temporal, ...)", chain_ms, Some(("memcpy", memcpy)));

    let mut aligned = vec![0u16; W * H];
    let mut al = Aligner::new(&di, &ci, &e, units, AlignMode::Library).unwrap();
    let align_ms = median_ms(reps, || al.depth_to_color(black_box(&depth), &mut aligned).unwrap());
    let mut sc = Aligner::new(&di, &ci, &e, units, AlignMode::Scalar).unwrap();
    let scalar_ms = median_ms(reps, || sc.depth_to_color(black_box(&depth), &mut aligned).unwrap());
    row("align depth->colour (library, cached rays)", align_ms, Some(("scalar rsutil per pixel", scalar_ms)));
    let mut back = vec![0u8; W * H * 3];
    let ms = median_ms(reps, || al.color_to_depth(black_box(&depth), &rgb, 3, &mut back).unwrap());
    row("align colour->depth (library)", ms, None);

    let yuyv: Vec<u8> = rgb[..W * H * 2].to_vec();
    let mut rgb2 = vec![0u8; W * H * 3];
    let ms = median_ms(reps, || yuyv_to_rgb(black_box(&yuyv), W, H, &mut rgb2).unwrap());
    row("YUYV -> RGB", ms, None);
    let mut hsv = vec![0u8; W * H * 3];
    let hsv_ms = median_ms(reps, || rgb_to_hsv(black_box(&rgb), &mut hsv).unwrap());
    let plain = median_ms(reps, || rgb_to_hsv_reference(black_box(&rgb), &mut hsv).unwrap());
    row("RGB -> HSV (OpenCV fixed point)", hsv_ms, Some(("float formula", plain)));

    rgb_to_hsv(&rgb, &mut hsv).unwrap();
    let mut tex = TextureFeatures::new(2).unwrap();
    let mut planes = vec![0f32; N_PLANES * W * H];
    let fast = median_ms(reps, || tex.compute(black_box(&hsv), W, H, &mut planes).unwrap());
    let plain = median_ms(5, || tex.compute_reference(black_box(&hsv), W, H, &mut planes).unwrap());
    row("texture features 5x5 (integral images)", fast, Some(("direct window sums", plain)));

    al.depth_to_color(&depth, &mut aligned).unwrap();
    let pi = Intrinsics { model: DistortionModel::None, ..ci };
    let mut pf = PlaneFitter::new(&pi, units, 1.5, 7).unwrap();
    let mut heights = vec![0f32; W * H];
    let plane_ms = median_ms(reps, || {
        let p = pf.fit(black_box(&aligned)).unwrap();
        pf.heights(&p, &aligned, &mut heights).unwrap();
    });
    row("wall plane fit + heights", plane_ms, None);

    let total = chain_ms + align_ms + hsv_ms + plane_ms;
    println!(
        "{:<42} {total:>8.3} ms   (goal: <= 10 ms on one core)",
        "sum: chain + align + HSV + plane height"
    );
}
