//! The outputs of the shipped config, models and sample capture, committed as golden files
//! (issue 15 item 8): what each model decided, what was fused, the confidence and the flags,
//! frame by frame. The other end-to-end tests check that the ways of running the stages agree
//! with each other (daemon, `segment`, the stages by hand); these check that they still give
//! what they gave when the files were made, so moving code is proven to change no output.
//!
//! - the sample capture through the daemon's stages (`Segmenter::new`, depth bundle and UNet);
//! - its first colour frame as a photo (`Segmenter::for_photo`, colour bundle and UNet at its
//!   working size).
//!
//! The replay's result-message bytes are checked in `tests/daemon.rs`
//! (`golden_a_replay_sends_the_committed_result_bytes`). Rewriting the files:
//! `BRICKSEG_BLESS=1 cargo test --test golden --test daemon golden` (see `common/golden.rs`).

#[path = "common/golden.rs"]
mod golden;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use brickseg::capture::CaptureReader;
use brickseg::capture::images::{color_as_rgb, write_grey_png};
use brickseg::classify::bundle::Bundle;
use brickseg::config::Config;
use brickseg::frame::Frame;
use brickseg::segment::{Segmented, Segmenter};
use brickseg::stages::StageSettings;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn path(rel: &str) -> PathBuf {
    Path::new(ROOT).join(rel)
}

/// One frame's images, stacked top to bottom in the golden PNG, each `width` x `height`:
/// every model's mask as the classify stage wrote it, the same after cleaning, the fused mask
/// (masks 255 brick, 0 mortar), the fused confidence.
fn stack(out: &Segmented<'_>, names: &[String]) -> (Vec<String>, Vec<u8>) {
    let mut labels = Vec::new();
    let mut pixels = Vec::new();
    let mut push = |label: String, img: &[u8], is_mask: bool| {
        labels.push(label);
        pixels.extend(img.iter().map(|&v| if is_mask { if v == 0 { 0 } else { 255 } } else { v }));
    };
    for (name, m) in names.iter().zip(out.model_masks) {
        push(format!("{name} (classified)"), m, true);
    }
    for (name, m) in names.iter().zip(out.cleaned_masks) {
        push(format!("{name} (cleaned)"), m, true);
    }
    push("fused".into(), out.fused, true);
    push("confidence".into(), out.confidence, false);
    (labels, pixels)
}

/// What the golden text file holds for a frame besides the images.
fn describe(text: &mut String, index: usize, out: &Segmented<'_>) {
    writeln!(
        text,
        "frame {index}: flags {:#x}, failed models {:#x}, wall distance {} mm (f32 bits {:#010x}), implausible {:?}",
        out.flags,
        out.failed_models,
        out.wall_distance_mm,
        out.wall_distance_mm.to_bits(),
        out.implausible
    )
    .unwrap();
}

/// Compares (or, blessing, writes) frame `index`'s stack against `STEM.frame-N.png`, naming
/// every image that differs and by how many pixels.
fn check_stack(stem: &str, index: usize, size: (usize, usize), labels: &[String], pixels: &[u8]) {
    let (w, h) = size;
    let name = format!("{stem}.frame-{index}.png");
    let file = golden::dir().join(&name);
    if golden::blessing() {
        std::fs::create_dir_all(golden::dir()).unwrap();
        write_grey_png(&file, pixels, w as u32, (h * labels.len()) as u32).unwrap();
    }
    let want = image::open(&file)
        .unwrap_or_else(|e| panic!("{}: {e} (make it with BRICKSEG_BLESS=1 and commit it)", file.display()))
        .to_luma8();
    assert_eq!(
        (want.width() as usize, want.height() as usize),
        (w, h * labels.len()),
        "{name}: the stack's size (one {w}x{h} image per row: {labels:?})"
    );
    let want = want.into_raw();
    let differ: Vec<String> = labels
        .iter()
        .enumerate()
        .filter_map(|(i, label)| {
            let r = i * w * h..(i + 1) * w * h;
            let n = want[r.clone()].iter().zip(&pixels[r]).filter(|(a, b)| a != b).count();
            (n > 0).then(|| format!("{label}: {n} px"))
        })
        .collect();
    assert!(differ.is_empty(), "{name} differs from the golden file in {}", differ.join(", "));
}

fn settings() -> StageSettings {
    Config::load(&path("config/brickseg.toml")).unwrap().stage_settings()
}

#[test]
fn golden_the_sample_capture_gives_the_committed_masks_model_by_model() {
    let config = Config::load(&path("config/brickseg.toml")).unwrap();
    let bundle_path = config.models.clone().expect("the shipped config names a bundle");
    let bundle = Bundle::load(&bundle_path).unwrap();
    let mut reader = CaptureReader::open(&path("captures/red-clean.bsc")).unwrap();
    let desc = reader.description().clone();
    let mut seg = Segmenter::new(&settings(), Some((&bundle, &bundle_path)), &desc).unwrap();
    let names = seg.model_names().to_vec();
    assert_eq!(names.len(), 8, "the seven of the bundle and the UNet: {names:?}");
    let size = seg.size();
    let mut text = format!("models {names:?}\nweights {:?}\n", seg.weights());
    let mut frame = Frame::default();
    let mut index = 0;
    while reader.next_frame(&mut frame).unwrap() {
        let out = seg.process(&frame).unwrap();
        let (labels, pixels) = stack(&out, &names);
        check_stack("red-clean", index, size, &labels, &pixels);
        describe(&mut text, index, &out);
        index += 1;
    }
    assert_eq!(index, 2, "the sample capture has two frames");
    let want = golden::expected("red-clean.txt", text.as_bytes());
    assert_eq!(String::from_utf8_lossy(&want), text, "tests/golden/red-clean.txt");
}

#[test]
fn golden_the_sample_frame_as_a_photo_gives_the_committed_masks() {
    let bundle_path = path("config/models-color.json");
    let bundle = Bundle::load(&bundle_path).unwrap();
    let mut reader = CaptureReader::open(&path("captures/red-clean.bsc")).unwrap();
    let desc = reader.description().clone();
    let mut frame = Frame::default();
    assert!(reader.next_frame(&mut frame).unwrap());
    let rgb = color_as_rgb(&desc, &frame).unwrap();
    let (w, h) = (desc.color.width, desc.color.height);
    let mut seg =
        Segmenter::for_photo(&settings(), (&bundle, &bundle_path), w, h, "the sample frame").unwrap();
    let names = seg.model_names().to_vec();
    let size = seg.size();
    let mut text = format!("models {names:?}\nweights {:?}\n", seg.weights());
    let photo = Frame { color: rgb, ..Frame::default() };
    let out = seg.process(&photo).unwrap();
    let (labels, pixels) = stack(&out, &names);
    check_stack("red-clean-photo", 0, size, &labels, &pixels);
    describe(&mut text, 0, &out);
    let want = golden::expected("red-clean-photo.txt", text.as_bytes());
    assert_eq!(String::from_utf8_lossy(&want), text, "tests/golden/red-clean-photo.txt");
}
