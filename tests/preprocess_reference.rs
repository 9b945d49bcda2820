//! brickseg's pre-processing against librealsense 2.59.1 (pyrealsense2), bit for bit.
//!
//! Inputs and expected outputs are `shared/reference/librealsense_filters` and
//! `librealsense_align` (see their README and manifest.json for every parameter). Integer outputs
//! must be equal; float disparity must be equal to the last bit (our arithmetic is the library's:
//! `f32`, same operation order, no FMA), so no tolerance is needed anywhere.

// The manifest prints float32 values with all the digits of their f64 value; they are copied as
// printed so the tests read the same literals as the manifest.
#![allow(clippy::excessive_precision)]

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

use brickseg::frame::{DistortionModel, Extrinsics, Intrinsics};
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::preprocess::chain::DepthChain;
use brickseg::preprocess::config::ChainConfig;
use brickseg::preprocess::depth_units_m_from_um;
use brickseg::preprocess::filters::{
    DecimationFilter, DisparityTransform, HoleFillMode, HoleFillingFilter, SpatialFilter, SpatialParams,
    TemporalFilter, TemporalParams,
};

const REF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference");

fn load<T: npyz::Deserialize>(rel: &str) -> (Vec<usize>, Vec<T>) {
    let path = format!("{REF}/{rel}");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().iter().map(|&d| d as usize).collect();
    (shape, npy.into_vec::<T>().unwrap())
}

const UNITS: [(&str, f32); 2] = [("u100um", 100.0), ("u1mm", 1000.0)];
/// Sequence window intrinsics (README "Intrinsics").
fn seq_intrinsics() -> Intrinsics {
    Intrinsics {
        model: DistortionModel::BrownConrady,
        ..Intrinsics::pinhole(424, 240, 424.2, 424.2, 422.8, 114.5)
    }
}
fn full_intrinsics() -> Intrinsics {
    Intrinsics {
        model: DistortionModel::BrownConrady,
        ..Intrinsics::pinhole(848, 480, 424.2, 424.2, 422.8, 234.5)
    }
}
const BASELINE_MM: f32 = 50.0;
const W: usize = 424;
const H: usize = 240;

fn frame0(unit: &str) -> Vec<u16> {
    let (shape, data) = load::<u16>(&format!("librealsense_filters/{unit}_input.npy"));
    assert_eq!(shape, vec![6, H, W]);
    data[..W * H].to_vec()
}

/// Number of differing elements, and the first few positions for the failure message.
fn diff_report<T: PartialEq + std::fmt::Debug>(got: &[T], want: &[T], width: usize) -> (usize, String) {
    assert_eq!(got.len(), want.len());
    let bad: Vec<usize> = (0..got.len()).filter(|&i| got[i] != want[i]).collect();
    let first: Vec<String> = bad
        .iter()
        .take(5)
        .map(|&i| format!("(x {}, y {}): got {:?} want {:?}", i % width, i / width, got[i], want[i]))
        .collect();
    (bad.len(), first.join("; "))
}

fn assert_same<T: PartialEq + std::fmt::Debug>(what: &str, got: &[T], want: &[T], width: usize) {
    let (n, first) = diff_report(got, want, width);
    assert_eq!(n, 0, "{what}: {n} of {} values differ: {first}", got.len());
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn disparity_transform_bit_exact() {
    for (unit, um) in UNITS {
        let input = frame0(unit);
        let t = DisparityTransform::new(BASELINE_MM, 424.2, depth_units_m_from_um(um)).unwrap();
        let mut disp = vec![0f32; W * H];
        t.depth_to_disparity(&input, &mut disp).unwrap();
        let (_, want) = load::<f32>(&format!("librealsense_filters/{unit}_frame0_disparity.npy"));
        assert_same(&format!("{unit} disparity bits"), &bits(&disp), &bits(&want), W);
        let mut back = vec![0u16; W * H];
        t.disparity_to_depth(&want, &mut back).unwrap();
        let (_, want_rt) =
            load::<u16>(&format!("librealsense_filters/{unit}_frame0_disparity_roundtrip.npy"));
        assert_same(&format!("{unit} disparity round trip"), &back, &want_rt, W);
    }
}

#[test]
fn spatial_z16_bit_exact() {
    let cases = [
        ("default", SpatialParams::LIBREALSENSE_DEFAULT),
        ("author", SpatialParams::AUTHOR),
        ("holes", SpatialParams { holes_fill: 2, ..SpatialParams::LIBREALSENSE_DEFAULT }),
    ];
    for (unit, _) in UNITS {
        let input = frame0(unit);
        for (name, p) in cases {
            let mut f = SpatialFilter::new(p).unwrap();
            let mut d = input.clone();
            f.process_z16(&mut d, W, H).unwrap();
            let (_, want) = load::<u16>(&format!("librealsense_filters/{unit}_frame0_spatial_{name}.npy"));
            assert_same(&format!("{unit} spatial {name}"), &d, &want, W);
        }
    }
}

#[test]
fn spatial_disparity_bit_exact() {
    for (unit, _) in UNITS {
        let (_, disp) = load::<f32>(&format!("librealsense_filters/{unit}_frame0_disparity.npy"));
        let (_, want) =
            load::<f32>(&format!("librealsense_filters/{unit}_frame0_spatial_disparity_author.npy"));
        let mut f = SpatialFilter::new(SpatialParams::AUTHOR).unwrap();
        let mut fast = disp.clone();
        f.process_disparity(&mut fast, W, H).unwrap();
        assert_same(&format!("{unit} spatial disparity (fast)"), &bits(&fast), &bits(&want), W);
        let mut plain = disp;
        f.process_disparity_reference(&mut plain, W, H).unwrap();
        assert_same(&format!("{unit} spatial disparity (plain)"), &bits(&plain), &bits(&want), W);
    }
}

#[test]
fn temporal_sequences_bit_exact() {
    let cases = [
        ("default", TemporalParams::LIBREALSENSE_DEFAULT),
        ("author", TemporalParams::AUTHOR),
        ("extra", TemporalParams { alpha: 0.5, delta: 15, persistence: 6 }),
    ];
    for (unit, _) in UNITS {
        let (_, input) = load::<u16>(&format!("librealsense_filters/{unit}_input.npy"));
        for (name, p) in cases {
            let (shape, want) = load::<u16>(&format!("librealsense_filters/{unit}_temporal_{name}.npy"));
            assert_eq!(shape, vec![6, H, W]);
            let mut f = TemporalFilter::<u16>::new(p).unwrap();
            for k in 0..6 {
                let mut d = input[k * W * H..(k + 1) * W * H].to_vec();
                f.process(&mut d, W, H).unwrap();
                assert_same(
                    &format!("{unit} temporal {name} frame {k}"),
                    &d,
                    &want[k * W * H..(k + 1) * W * H],
                    W,
                );
            }
        }
    }
}

#[test]
fn hole_filling_bit_exact() {
    let modes = [HoleFillMode::FillFromLeft, HoleFillMode::FarestFromAround, HoleFillMode::NearestFromAround];
    for (unit, _) in UNITS {
        let input = frame0(unit);
        for mode in modes {
            let mut d = input.clone();
            HoleFillingFilter::new(mode).process(&mut d, W, H).unwrap();
            let (_, want) = load::<u16>(&format!(
                "librealsense_filters/{unit}_frame0_hole_filling_mode{}.npy",
                mode.code()
            ));
            assert_same(&format!("{unit} hole filling {mode:?}"), &d, &want, W);
        }
    }
}

#[test]
fn decimation_bit_exact() {
    for (unit, _) in UNITS {
        let (_, full) = load::<u16>(&format!("librealsense_filters/{unit}_full_frame0.npy"));
        for (name, input, w, h) in [("frame0", frame0(unit), W, H), ("full_frame0", full, 848, 480)] {
            for mag in [2u8, 3] {
                let f = DecimationFilter::new(mag).unwrap();
                let (_, _, pw, ph) = f.output_size(w, h);
                let (shape, want) =
                    load::<u16>(&format!("librealsense_filters/{unit}_{name}_decimation_mag{mag}.npy"));
                assert_eq!(shape, vec![ph, pw], "{unit} {name} m{mag} padded size");
                let mut out = vec![0u16; pw * ph];
                f.process(&input, w, h, &mut out).unwrap();
                assert_same(&format!("{unit} {name} decimation {mag}"), &out, &want, pw);
            }
        }
    }
    // Scaled intrinsics as reported by the library (manifest options_readback.output_intrinsics).
    let o = DecimationFilter::new(2).unwrap().output_intrinsics(&full_intrinsics());
    assert_eq!(
        (o.width, o.height, o.fx, o.ppx, o.ppy),
        (424, 240, 212.10000610351562, 211.39999389648438, 117.25)
    );
    let o = DecimationFilter::new(3).unwrap().output_intrinsics(&full_intrinsics());
    assert_eq!((o.width, o.height, o.fx, o.ppy), (284, 160, 141.40000915527344, 78.16666412353516));
}

#[test]
fn author_chain_bit_exact_both_units() {
    let config = ChainConfig::author_default();
    for (unit, um) in UNITS {
        let (_, input) = load::<u16>(&format!("librealsense_filters/{unit}_input.npy"));
        let (_, want) = load::<u16>(&format!("librealsense_filters/{unit}_chain_author.npy"));
        let mut chain =
            DepthChain::new(&config, &seq_intrinsics(), depth_units_m_from_um(um), BASELINE_MM).unwrap();
        for k in 0..6 {
            let out = chain.process(&input[k * W * H..(k + 1) * W * H]).unwrap();
            assert_eq!((out.width, out.height), (W, H));
            assert_same(&format!("{unit} chain frame {k}"), out.depth, &want[k * W * H..(k + 1) * W * H], W);
        }
    }
}

fn colour_intrinsics(coeffs: [f32; 5]) -> Intrinsics {
    Intrinsics {
        model: DistortionModel::InverseBrownConrady,
        coeffs,
        ..Intrinsics::pinhole(848, 480, 600.13, 599.74, 421.09, 244.27)
    }
}

/// The reference extrinsics: the library's float32 values, column-major as rs2 stores them.
fn reference_extrinsics() -> Extrinsics {
    Extrinsics::from_rs2_column_major(
        [
            0.9999862909317017,
            0.0,
            -0.0052359639666974545,
            0.0,
            1.0,
            0.0,
            0.0052359639666974545,
            0.0,
            0.9999862909317017,
        ],
        [0.014999999664723873, 0.0, 0.0003000000142492354],
    )
}

const AUTHOR_COEFFS: [f32; 5] = [0.10588, -0.03982, -0.00062, 0.00163, -0.58355];

#[test]
fn align_depth_to_colour_library_mode_bit_exact() {
    let cases = [
        ("u100um", 100.0, [0.0; 5], "zero"),
        ("u100um", 100.0, AUTHOR_COEFFS, "author"),
        ("u1mm", 1000.0, [0.0; 5], "zero"),
    ];
    for (unit, um, coeffs, name) in cases {
        let (_, depth) = load::<u16>(&format!("librealsense_filters/{unit}_full_frame0.npy"));
        let (_, want) = load::<u16>(&format!("librealsense_align/{unit}_align_coeffs_{name}.npy"));
        let mut a = Aligner::new(
            &full_intrinsics(),
            &colour_intrinsics(coeffs),
            &reference_extrinsics(),
            depth_units_m_from_um(um),
            AlignMode::Library,
        )
        .unwrap();
        assert!(a.uses_both_corners(), "depth has fewer pixels per degree than colour");
        let mut out = vec![0u16; 848 * 480];
        a.depth_to_color(&depth, &mut out).unwrap();
        let (n, first) = diff_report(&out, &want, 848);
        let identical = 1.0 - n as f64 / out.len() as f64;
        println!("align {unit} coeffs {name}: {n} px differ, identical share {identical:.6}");
        assert_eq!(n, 0, "align {unit} {name}: {n} px differ: {first}");
    }
}

/// The generic scalar `align_images` port ([`AlignMode::Scalar`]) differs from the SSE binary
/// exactly as the reference README's numpy model of `align.cpp` says, in all three cases: with
/// zero coefficients only within 2 px of the border (whole rectangles that cross it are
/// dropped); with the author's coefficients almost everywhere (the scalar path distorts).
#[test]
fn align_scalar_mode_differs_exactly_as_the_readme_says() {
    // (unit, um, coeffs, name, px differ, 0 only in library, 0 only in scalar, max |diff| where both set)
    let cases = [
        ("u100um", 100.0, [0.0; 5], "zero", 1349, 0, 310, 48),
        ("u100um", 100.0, AUTHOR_COEFFS, "author", 314221, 1315, 17616, 180),
        ("u1mm", 1000.0, [0.0; 5], "zero", 1020, 0, 284, 5),
    ];
    let (w, h) = (848usize, 480usize);
    for (unit, um, coeffs, name, n_differ, n_zero_lib, n_zero_scalar, max_diff) in cases {
        let (_, depth) = load::<u16>(&format!("librealsense_filters/{unit}_full_frame0.npy"));
        let (_, want) = load::<u16>(&format!("librealsense_align/{unit}_align_coeffs_{name}.npy"));
        let mut a = Aligner::new(
            &full_intrinsics(),
            &colour_intrinsics(coeffs),
            &reference_extrinsics(),
            depth_units_m_from_um(um),
            AlignMode::Scalar,
        )
        .unwrap();
        let mut out = vec![0u16; w * h];
        a.depth_to_color(&depth, &mut out).unwrap();
        let (mut differ, mut inside, mut zero_scalar, mut zero_lib, mut max) = (0, 0, 0, 0, 0u16);
        for i in 0..out.len() {
            if out[i] != want[i] {
                differ += 1;
                let (x, y) = (i % w, i / w);
                if x > 2 && y > 2 && x < w - 3 && y < h - 3 {
                    inside += 1;
                }
                match (out[i], want[i]) {
                    (0, _) => zero_scalar += 1,
                    (_, 0) => zero_lib += 1,
                    (a, b) => max = max.max(a.abs_diff(b)),
                }
            }
        }
        println!(
            "scalar align {unit} {name}: {differ} differ ({inside} more than 2 px inside), {zero_scalar} zero only in scalar, {zero_lib} only in library, max diff {max}"
        );
        assert_eq!(
            (differ, zero_lib, zero_scalar, max),
            (n_differ, n_zero_lib, n_zero_scalar, max_diff),
            "{unit} {name}"
        );
        if name == "zero" {
            assert_eq!(inside, 0, "{unit}: only border pixels differ");
        }
    }
}

fn reference_description(units_um: f32) -> brickseg::frame::StreamDescription {
    use brickseg::frame::*;
    StreamDescription {
        device: DeviceInfo {
            model: "reference set".into(),
            serial: "0".into(),
            firmware: "0".into(),
            usb_speed: UsbSpeed::Unknown,
        },
        depth: StreamInfo { width: 848, height: 480, format: PixelFormat::Z16, fps: 30 },
        color: StreamInfo { width: 848, height: 480, format: PixelFormat::Rgb8, fps: 30 },
        depth_units_um: units_um,
        depth_intrinsics: full_intrinsics(),
        color_intrinsics: colour_intrinsics([0.0; 5]),
        depth_to_color: reference_extrinsics(),
        baseline_mm: BASELINE_MM,
        settings: CameraSettings {
            preset: "synthetic".into(),
            depth_table: DepthTable {
                depth_units_um: units_um as u32,
                depth_clamp_min: 0,
                depth_clamp_max: 65535,
                disparity_shift: 86,
            },
            laser_power_mw: None,
        },
        provenance: vec![],
    }
}

/// The whole per-frame pipeline, with an empty chain, aligns exactly like the library, and its
/// wall-plane height puts the brick faces at 0 and the recessed joints (4-10 mm) below.
#[test]
fn pipeline_aligns_like_the_library_and_exposes_recessed_joints() {
    use brickseg::preprocess::config::PreprocessConfig;
    use brickseg::preprocess::pipeline::Preprocessor;
    let mut cfg = PreprocessConfig::author_default();
    cfg.chain.filters.clear();
    let (_, depth) = load::<u16>("librealsense_filters/u100um_full_frame0.npy");
    let (_, want) = load::<u16>("librealsense_align/u100um_align_coeffs_zero.npy");
    let mut p = Preprocessor::new(&cfg, &reference_description(100.0)).unwrap();
    let colour = vec![0u8; 848 * 480 * 3];
    let out = p.process(&depth, &colour).unwrap();
    assert_same("pipeline aligned depth", &out.depth, &want, 848);
    let plane = out.plane.expect("a plane");
    assert!(plane.normal[2] < -0.99, "wall faces the camera: {plane:?}");
    let mut h: Vec<f32> = out.height_mm.iter().copied().filter(|v| v.is_finite()).collect();
    h.sort_by(f32::total_cmp);
    let median = h[h.len() / 2];
    let recessed = h.iter().filter(|&&v| v < -3.0).count() as f64 / h.len() as f64;
    println!("plane {plane:?}: median height {median:.3} mm, {:.1} % below -3 mm", 100.0 * recessed);
    assert!(median.abs() < 1.0, "brick faces near 0: median {median}");
    assert!((0.05..0.4).contains(&recessed), "joints recessed: {recessed}");
}

/// Steady state: once the buffers have grown, a frame through the whole configured pipeline
/// (author chain, library alignment, HSV, texture, plane fit and heights) allocates nothing.
#[test]
fn steady_state_frame_allocates_nothing() {
    use brickseg::preprocess::config::PreprocessConfig;
    use brickseg::preprocess::pipeline::Preprocessor;
    let (_, depth) = load::<u16>("librealsense_filters/u100um_full_frame0.npy");
    let colour: Vec<u8> = (0..848 * 480 * 3).map(|i| (i * 31 % 251) as u8).collect();
    let mut p =
        Preprocessor::new(&PreprocessConfig::author_default(), &reference_description(100.0)).unwrap();
    for _ in 0..2 {
        p.process(&depth, &colour).unwrap();
    }
    // This thread's count: the other tests of this binary run on other threads.
    let before = counting_alloc::this_thread();
    assert!(before > 0, "the counter sees this thread's allocations (building the stages)");
    let out = p.process(&depth, &colour).unwrap();
    let after = counting_alloc::this_thread();
    assert!(out.plane.is_some());
    assert_eq!(after - before, 0, "allocations in a steady-state frame");
}

/// Colour -> depth is consistent with depth -> colour: feeding the aligned depth back as a
/// 2-byte "colour" image, each depth pixel reads the colour pixel its top-left corner lands on.
/// That pixel is shared with the rectangles of the up-left, up and left neighbours (their
/// bottom-right corners are this pixel's top-left), and depth -> colour kept the minimum there;
/// so the value read is never above the pixel's own depth, and is the minimum of that 2x2
/// neighbourhood except where parallax or rounding lets a further rectangle reach it.
#[test]
fn colour_to_depth_reads_back_the_aligned_depth() {
    let (_, depth) = load::<u16>("librealsense_filters/u100um_full_frame0.npy");
    let (_, aligned) = load::<u16>("librealsense_align/u100um_align_coeffs_zero.npy");
    let mut a = Aligner::new(
        &full_intrinsics(),
        &colour_intrinsics([0.0; 5]),
        &reference_extrinsics(),
        depth_units_m_from_um(100.0),
        AlignMode::Library,
    )
    .unwrap();
    let bytes: Vec<u8> = aligned.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut back = vec![0u8; 848 * 480 * 2];
    a.color_to_depth(&depth, &bytes, 2, &mut back).unwrap();
    let (w, mut checked, mut min2x2) = (848usize, 0usize, 0usize);
    for (i, &z) in depth.iter().enumerate() {
        let got = u16::from_le_bytes([back[2 * i], back[2 * i + 1]]);
        if z == 0 {
            assert_eq!(got, 0, "no depth, nothing fetched at {i}");
            continue;
        }
        assert!(got <= z, "pixel {i}: read {got} above its own depth {z}");
        let (x, y) = (i % w, i / w);
        // 0: the corner lands outside the colour image (the colour stream's field of view is
        // narrower: fx 600 against 424 at the same size).
        if x == 0 || y == 0 || got == 0 {
            continue;
        }
        checked += 1;
        let m = [i - w - 1, i - w, i - 1, i].iter().map(|&j| depth[j]).filter(|&v| v != 0).min().unwrap();
        if got == m {
            min2x2 += 1;
        }
    }
    let share = min2x2 as f64 / checked as f64;
    println!("colour->depth: {min2x2} of {checked} px read the 2x2 minimum ({:.2} %)", 100.0 * share);
    // Measured 87.0 %: the rest sit where the rectangles are shifted by parallax (about 3 px per
    // centimetre of depth at 180 mm with the 15 mm baseline) or span two colour pixels.
    assert!(share > 0.85, "share {share}");
}

/// The per-pixel ray path (a depth stream with an inverse Brown-Conrady model, whose rays are
/// not separable) gives the same alignment as the separable path when the coefficients are zero.
#[test]
fn align_per_pixel_rays_equal_separable_rays() {
    let (_, depth) = load::<u16>("librealsense_filters/u100um_full_frame0.npy");
    let (_, want) = load::<u16>("librealsense_align/u100um_align_coeffs_zero.npy");
    let di = Intrinsics { model: DistortionModel::InverseBrownConrady, ..full_intrinsics() };
    let mut a = Aligner::new(
        &di,
        &colour_intrinsics([0.0; 5]),
        &reference_extrinsics(),
        depth_units_m_from_um(100.0),
        AlignMode::Library,
    )
    .unwrap();
    let mut out = vec![0u16; 848 * 480];
    a.depth_to_color(&depth, &mut out).unwrap();
    assert_same("per-pixel rays", &out, &want, 848);
}

/// On the synthetic wall (`brickseg synth`, scenario red-clean: mortar recessed 3-7 mm), the
/// wall-plane height separates the classes: brick faces sit near 0, mortar below.
#[test]
fn plane_height_separates_mortar_on_the_synthetic_wall() {
    use brickseg::frame::{Frame, MASK_BRICK, MASK_MORTAR};
    use brickseg::preprocess::config::PreprocessConfig;
    use brickseg::preprocess::pipeline::Preprocessor;
    use brickseg::synth::{Generator, Scenario};
    let mut g = Generator::new(&Scenario::by_name("red-clean").unwrap(), 1);
    let mut frame = Frame::default();
    g.render(0, &mut frame);
    let mut cfg = PreprocessConfig::author_default();
    cfg.features.texture = false;
    let mut p = Preprocessor::new(&cfg, &g.description()).unwrap();
    let out = p.process(&frame.depth, &frame.color).unwrap();
    let mask = frame.mask.as_ref().expect("ground truth");
    let median = |class: u8| {
        let mut v: Vec<f32> = out
            .height_mm
            .iter()
            .zip(mask)
            .filter(|(h, m)| **m == class && h.is_finite())
            .map(|(h, _)| *h)
            .collect();
        v.sort_by(f32::total_cmp);
        (v[v.len() / 2], v.len())
    };
    let (brick, nb) = median(MASK_BRICK);
    let (mortar, nm) = median(MASK_MORTAR);
    println!("synthetic wall: median height brick {brick:.2} mm ({nb} px), mortar {mortar:.2} mm ({nm} px)");
    assert!(brick.abs() < 1.0, "brick faces near the plane: {brick}");
    assert!(mortar < -2.0, "mortar recessed: {mortar}");
    // The height alone, thresholded at -1.5 mm, as a classifier (ignore pixels and NaN left out).
    let (mut right, mut brick_called_mortar, mut n) = (0usize, 0usize, 0usize);
    for (h, &m) in out.height_mm.iter().zip(mask) {
        if !h.is_finite() || (m != MASK_BRICK && m != MASK_MORTAR) {
            continue;
        }
        n += 1;
        let says_mortar = *h < -1.5;
        right += usize::from(says_mortar == (m == MASK_MORTAR));
        brick_called_mortar += usize::from(says_mortar && m == MASK_BRICK);
    }
    let acc = right as f64 / n as f64;
    let fnr = brick_called_mortar as f64 / n as f64;
    println!(
        "height < -1.5 mm as mortar: accuracy {:.2} %, brick called mortar {:.2} % of pixels",
        100.0 * acc,
        100.0 * fnr
    );
    assert!(acc > 0.9, "accuracy {acc}");
}
