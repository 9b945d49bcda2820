//! The UNet through tract: parity with onnxruntime on the fixture saved at export, the training
//! script's normaliser against the Rust one, the frame path (shrink, normalise, network,
//! enlarge) against its parts, refused models (missing, corrupt, wrong input, unknown colour,
//! NaN weights), a frame whose output is not finite refused, and a mask on a held-out synthetic
//! frame that beats the all-brick mask.

#[path = "common/broken_onnx.rs"]
mod broken_onnx;

use std::path::{Path, PathBuf};

use brickseg::capture::IndexedReader;
use brickseg::frame::{Frame, MASK_IGNORE, PixelFormat};
use brickseg::pixel::yuyv_to_rgb;
use brickseg::preprocess::normalise::{ColourInput, FrameNormaliser, normalise_reference};
use brickseg::unet::{MASK_THRESHOLD, Unet, UnetError, quantise};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const W: usize = 848;
const H: usize = 480;

fn model() -> PathBuf {
    Path::new(ROOT).join("config/unet.onnx")
}

fn fixture(name: &str) -> PathBuf {
    Path::new(ROOT).join("tests/fixtures").join(name)
}

fn read_npy<T: npyz::Deserialize>(path: &Path) -> (Vec<u64>, Vec<T>) {
    let bytes = std::fs::read(path).unwrap();
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    let shape = npy.shape().to_vec();
    (shape, npy.into_vec().unwrap())
}

#[test]
fn tract_matches_onnxruntime_on_the_export_fixture() {
    let (in_shape, inputs) = read_npy::<u8>(&fixture("unet-parity-input.npy"));
    let (out_shape, expected) = read_npy::<f32>(&fixture("unet-parity-output.npy"));
    let mut unet = Unet::load(&model(), W, H).unwrap();
    let (ww, wh) = unet.working_size();
    assert_eq!(in_shape, [2, wh as u64, ww as u64, 3]);
    assert_eq!(out_shape, [2, wh as u64, ww as u64]);
    let (n_in, n_out) = (ww * wh * 3, ww * wh);
    let mut worst = 0.0f32;
    for k in 0..2 {
        let got = unet.run_network(&inputs[k * n_in..(k + 1) * n_in]).unwrap();
        let want = &expected[k * n_out..(k + 1) * n_out];
        for (g, w) in got.iter().zip(want) {
            worst = worst.max((g - w).abs());
        }
        // On the real frame (input 0) the output spans brick and mortar: a parity test on a flat
        // plane would prove little.
        let (lo, hi) = want.iter().fold((1.0f32, 0.0f32), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(k == 1 || hi - lo > 0.5, "fixture {k}: outputs span only {lo}..{hi}");
    }
    println!("tract vs onnxruntime: max |diff| = {worst:e}");
    assert!(worst <= 1e-4, "max |diff| {worst} > 1e-4");
}

#[test]
fn the_numpy_normaliser_of_the_training_script_is_the_rust_one() {
    // The training script saved raw working-size images and what its `normalise_u8` made of
    // them: the network was trained on exactly what `Unet::infer` feeds it.
    let (in_shape, raw) = read_npy::<u8>(&fixture("unet-normalise-input.npy"));
    let (out_shape, want) = read_npy::<u8>(&fixture("unet-normalise-output.npy"));
    assert_eq!(in_shape, out_shape);
    let n = (in_shape[1] * in_shape[2] * 3) as usize;
    let mut normaliser = FrameNormaliser::new();
    for k in 0..in_shape[0] as usize {
        let mut got = vec![0u8; n];
        normaliser.normalise(&raw[k * n..(k + 1) * n], &mut got).unwrap();
        assert!(got == want[k * n..(k + 1) * n], "image {k} differs");
    }
}

#[test]
fn the_shipped_model_sees_frame_normalised_colour_at_any_size() {
    let unet = Unet::load(&model(), W, H).unwrap();
    assert_eq!(unet.colour(), ColourInput::FrameNormalised);
    assert_eq!(unet.working_size(), (212, 120));
    // A photo patch runs at its own size, a large photo shrunk by a whole factor.
    assert_eq!(Unet::load(&model(), 224, 224).unwrap().working_size(), (224, 224));
    assert_eq!(Unet::load(&model(), 1280, 720).unwrap().working_size(), (212, 120));
}

#[test]
fn infer_is_shrink_then_normalise_then_the_network_then_enlarge() {
    // A seeded noise photo of 96x64 (working size its own): the frame path against its parts.
    let (w, h) = (96usize, 64usize);
    let mut state = 0x9e37_79b9_u32;
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|i| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            // Bricks of two shades with darker joints, plus noise.
            let (x, y) = ((i / 3) % w, (i / 3) / w);
            let joint = y % 16 < 3 || (x + 24 * ((y / 16) % 2)) % 48 < 3;
            let base = if joint { 90 } else { 170 };
            (base + (state >> 28) as i32) as u8
        })
        .collect();
    let mut unet = Unet::load(&model(), w, h).unwrap();
    assert_eq!(unet.working_size(), (w, h));
    let (mut prob, mut mask) = (vec![0u8; w * h], vec![0u8; w * h]);
    unet.infer(&rgb, &mut prob, &mut mask).unwrap();
    let mut normalised = vec![0u8; rgb.len()];
    normalise_reference(&rgb, &mut normalised).unwrap();
    let direct: Vec<u8> = unet.run_network(&normalised).unwrap().iter().map(|&p| quantise(p)).collect();
    assert_eq!(prob, direct, "same size: the enlargement is the identity");
    // Brightness and contrast do not move a frame-normalised network.
    let dim: Vec<u8> = rgb.iter().map(|&v| (f32::from(v) * 0.6 + 10.0).round() as u8).collect();
    let (mut prob_dim, mut mask_dim) = (vec![0u8; w * h], vec![0u8; w * h]);
    unet.infer(&dim, &mut prob_dim, &mut mask_dim).unwrap();
    let moved = mask.iter().zip(&mask_dim).filter(|(a, b)| a != b).count();
    assert!(moved * 100 <= w * h, "{moved} of {} pixels changed class under a dimmer light", w * h);
}

#[test]
fn an_unknown_colour_in_the_metadata_is_refused_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let odd = dir.path().join("odd.onnx");
    broken_onnx::break_unet(&model(), &odd, broken_onnx::Break::Colour("hsv"));
    let err = Unet::load(&odd, W, H).unwrap_err();
    assert!(matches!(err, UnetError::Colour { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("odd.onnx") && text.contains("hsv") && text.contains("colour_input"), "{text}");
    let plain = dir.path().join("plain.onnx");
    broken_onnx::break_unet(&model(), &plain, broken_onnx::Break::Colour("absolute"));
    assert_eq!(Unet::load(&plain, W, H).unwrap().colour(), ColourInput::Absolute);
}

#[test]
fn a_missing_model_is_a_read_error_naming_the_file() {
    let path = Path::new(ROOT).join("config/no-such-unet.onnx");
    let err = Unet::load(&path, W, H).unwrap_err();
    assert!(matches!(err, UnetError::Read { .. }), "{err:?}");
    assert!(err.to_string().contains("no-such-unet.onnx"), "{err}");
}

#[test]
fn a_truncated_or_garbage_model_is_a_model_error_naming_the_file() {
    let bytes = std::fs::read(model()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (name, content) in [
        ("truncated.onnx", bytes[..bytes.len() / 2].to_vec()),
        ("garbage.onnx", b"this is not a protobuf \x00\xff\xfe".repeat(40)),
        ("empty.onnx", Vec::new()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, content).unwrap();
        let err = Unet::load(&path, W, H).unwrap_err();
        assert!(matches!(err, UnetError::Model { .. }), "{name}: {err:?}");
        assert!(err.to_string().contains(name), "{err}");
    }
}

#[test]
fn a_model_with_the_wrong_input_is_refused_at_load() {
    // Four input channels (RGB-D) where the UNet takes RGB.
    let path = fixture("unet-wrong-input.onnx");
    let err = Unet::load(&path, W, H).unwrap_err();
    assert!(matches!(err, UnetError::InputShape { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("unet-wrong-input.onnx") && text.contains("1x4x"), "{text}");
    // A model of fixed size (212x120) on frames of another aspect ratio, and on frames smaller
    // than its input.
    let dir = tempfile::tempdir().unwrap();
    let fixed = dir.path().join("fixed.onnx");
    broken_onnx::break_unet(&model(), &fixed, broken_onnx::Break::FixedSize { width: 212, height: 120 });
    assert_eq!(Unet::load(&fixed, W, H).unwrap().working_size(), (212, 120));
    for (w, h) in [(640, 480), (106, 60)] {
        let err = Unet::load(&fixed, w, h).unwrap_err();
        assert!(matches!(err, UnetError::InputShape { .. }), "{w}x{h}: {err:?}");
    }
    // The shipped model is of free size, but needs a frame of at least 4x4.
    let err = Unet::load(&model(), 3, 480).unwrap_err();
    assert!(matches!(err, UnetError::InputShape { .. }), "{err:?}");
    assert!(err.to_string().contains("3x480"), "{err}");
    let err = Unet::load(&model(), 0, 480).unwrap_err();
    assert!(matches!(err, UnetError::FrameSize { .. }), "{err:?}");
}

#[test]
fn a_model_with_nan_weights_is_refused_at_load_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan-weights.onnx");
    broken_onnx::break_unet(&model(), &path, broken_onnx::Break::NanWeights);
    let err = Unet::load(&path, W, H).unwrap_err();
    assert!(matches!(err, UnetError::NonFiniteWeights { .. }), "{err:?}");
    let text = err.to_string();
    assert!(text.contains("nan-weights.onnx") && text.contains("not finite"), "{text}");
}

#[test]
fn a_frame_whose_output_is_not_finite_is_an_error_and_the_next_frame_still_runs() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan-on-light.onnx");
    broken_onnx::break_unet(&model(), &path, broken_onnx::Break::NanOnLight);
    // Finite on the black start-up frame: it loads.
    let mut unet = Unet::load(&path, W, H).unwrap();
    let (mut prob, mut mask) = (vec![7u8; W * H], vec![7u8; W * H]);
    let lit = vec![200u8; W * H * 3];
    let err = unet.infer(&lit, &mut prob, &mut mask).unwrap_err();
    assert!(matches!(err, UnetError::NonFinite { at_load: false, .. }), "{err:?}");
    assert!(err.to_string().contains("nan-on-light.onnx"), "{err}");
    // Nothing was written that a caller could take for a mask.
    assert!(mask.iter().all(|&m| m == 7) && prob.iter().all(|&p| p == 7));
    // A black frame afterwards runs again.
    unet.infer(&vec![0u8; W * H * 3], &mut prob, &mut mask).unwrap();
}

#[test]
fn wrong_buffer_sizes_are_errors_not_panics() {
    let mut unet = Unet::load(&model(), W, H).unwrap();
    let rgb = vec![0u8; W * H * 3];
    let (mut prob, mut mask) = (vec![0u8; W * H], vec![0u8; W * H]);
    let short = vec![0u8; W * H];
    assert!(matches!(unet.infer(&rgb[1..], &mut prob, &mut mask), Err(UnetError::Buffer { .. })));
    assert!(matches!(unet.infer(&rgb, &mut prob[1..], &mut mask), Err(UnetError::Buffer { .. })));
    assert!(matches!(unet.infer(&rgb, &mut prob, &mut mask[1..]), Err(UnetError::Buffer { .. })));
    assert!(matches!(unet.run_network(&short), Err(UnetError::Buffer { .. })));
    unet.infer(&rgb, &mut prob, &mut mask).unwrap();
}

/// F1 of `pred` (0/1) against `truth` (0/1/255 ignored).
fn f1(pred: &[u8], truth: &[u8]) -> f64 {
    let (mut tp, mut fp, mut fneg) = (0u64, 0u64, 0u64);
    for (&p, &t) in pred.iter().zip(truth) {
        if t == MASK_IGNORE {
            continue;
        }
        match (p == 1, t == 1) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fneg += 1,
            _ => {}
        }
    }
    2.0 * tp as f64 / (2 * tp + fp + fneg) as f64
}

#[test]
fn the_mask_on_a_held_out_synthetic_frame_beats_all_brick() {
    // captures/red-clean.bsc is seed 1; the shipped model was trained on seeds 101..108.
    let mut reader = IndexedReader::open(&Path::new(ROOT).join("captures/red-clean.bsc")).unwrap();
    let desc = reader.description().clone();
    assert_eq!((desc.color.width as usize, desc.color.height as usize), (W, H));
    let mut frame = Frame::default();
    reader.read_frame(0, &mut frame).unwrap();
    let rgb = match desc.color.format {
        PixelFormat::Rgb8 => frame.color.clone(),
        PixelFormat::Yuyv => {
            let mut rgb = vec![0u8; W * H * 3];
            yuyv_to_rgb(&frame.color, W, H, &mut rgb).unwrap();
            rgb
        }
        other => panic!("colour format {other:?}"),
    };
    let truth = frame.mask.expect("the sample capture has ground truth");
    let mut unet = Unet::load(&model(), W, H).unwrap().with_threads(2);
    let (mut prob, mut mask) = (vec![0u8; W * H], vec![0u8; W * H]);
    unet.infer(&rgb, &mut prob, &mut mask).unwrap();
    for (&m, &p) in mask.iter().zip(&prob) {
        assert_eq!(m, u8::from(p >= MASK_THRESHOLD));
    }
    let ones = vec![1u8; W * H];
    let (ours, baseline) = (f1(&mask, &truth), f1(&ones, &truth));
    println!("UNet F1 {ours:.4}, all-brick F1 {baseline:.4}");
    assert!(ours > baseline + 0.02, "UNet F1 {ours:.4} does not beat all-brick {baseline:.4}");
    // Same result on one thread: the pool changes only who computes, not what.
    let mut one = Unet::load(&model(), W, H).unwrap();
    let (mut prob1, mut mask1) = (vec![0u8; W * H], vec![0u8; W * H]);
    one.infer(&rgb, &mut prob1, &mut mask1).unwrap();
    let differ = prob.iter().zip(&prob1).filter(|(a, b)| a.abs_diff(**b) > 1).count();
    assert_eq!(differ, 0, "1 and 2 threads differ by more than 1 on {differ} pixels");
}
