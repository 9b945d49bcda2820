//! `brickseg::segment` and `brickseg segment`: the daemon's stages run offline.
//!
//! - The segmenter's results equal the daemon pipeline's, the same stage list on its threads, on
//!   the sample capture, frame after frame.
//! - `brickseg segment` on the capture writes exactly the segmenter's masks; on a folder of
//!   photos exactly `Segmenter::for_photo`'s.
//! - `train --images` / `eval --images --overlays` on a folder of photo + mask pairs made from
//!   synthetic frames: a colour-only bundle with its lookup table cached, Table 1 with the
//!   fusion, overlays whose error pixels carry the documented colours.
//! - Errors: a photo without a mask, a mask of the wrong size, a depth model on photos.
//! - Fail-safe: a UNet whose output is not finite on a frame votes brick there, and the frame
//!   goes out degraded.
//! - `synth-photos` -> `train --colour frame-normalised` -> `eval --masks-from --boundary-band`.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "common/broken_onnx.rs"]
mod broken_onnx;

use brickseg::adaptive::AdaptiveConfig;
use brickseg::capture::images::{read_photo, read_photo_mask, write_grey_png, write_mask_png, write_rgb_png};
use brickseg::capture::{CaptureReader, CaptureSource, Pacing, ReplayOptions};
use brickseg::classify::bundle::{Bundle, BundleEntry, LutOrigin, Scores, TrainingMeta};
use brickseg::classify::features::{DepthFeature, FeatureDomain};
use brickseg::classify::lut::LutSpec;
use brickseg::classify::model::{Classifier, ModelKind, TrainParams, TrainingSet};
use brickseg::classify::stage::DAEMON_RGB_BITS;
use brickseg::config::Config;
use brickseg::frame::{Frame, MASK_BRICK, MASK_MORTAR};
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, JointKind, WallGeometry};
use brickseg::output::protocol::FLAG_DEGRADED;
use brickseg::pipeline::{Pipeline, PipelineConfig, Sink, Slot};
use brickseg::postprocess::fusion::Fuser;
use brickseg::preprocess::normalise::ColourInput;
use brickseg::score::Confusion;
use brickseg::segment::{OVERLAY_BRICK_AS_MORTAR, OVERLAY_MORTAR_AS_BRICK, Segmenter, error_overlay};
use brickseg::stages::{DaemonStages, FrameProducts, StageSettings, fusion_weights};
use brickseg::synth::{Generator, Scenario, WIDTH};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn brickseg() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_brickseg"));
    c.current_dir(ROOT);
    c
}

fn path(rel: &str) -> PathBuf {
    Path::new(ROOT).join(rel)
}

fn run_ok(c: &mut Command) -> String {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn run_err(c: &mut Command) -> String {
    let out = c.output().unwrap();
    assert!(!out.status.success(), "{}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn settings() -> StageSettings {
    Config::load(&path("config/brickseg.toml")).unwrap().stage_settings()
}

#[test]
fn the_shipped_fusion_calls_mortar_only_where_the_unet_and_most_of_the_bundle_agree() {
    // Every vote pattern of the seven and the UNet through the daemon's fuser as the shipped
    // config and bundles build it (the README's rule for `[unet] fusion_share` with threshold 76).
    let s = settings();
    let capture = path("captures/red-clean.bsc");
    let desc = CaptureReader::open(&capture).unwrap().description().clone();
    for bundle_path in [path("config/models-depth.json"), path("config/models-color.json")] {
        let bundle = Bundle::load(&bundle_path).unwrap();
        let seg = Segmenter::new(&s, Some((&bundle, &bundle_path)), &desc).unwrap();
        let weights = seg.weights();
        assert_eq!(weights.len(), 8);
        assert!((weights[7] - 0.4).abs() < 1e-12, "{weights:?}");
        assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let mut fuser = Fuser::from_weights(weights, s.threshold).unwrap();
        for code in 0u32..256 {
            let votes: Vec<[u8; 1]> = (0..8).map(|i| [((code >> i) & 1) as u8]).collect();
            let masks: Vec<Option<&[u8]>> = votes.iter().map(|v| Some(&v[..])).collect();
            let mut out = [9u8];
            fuser.fuse(1, 1, &masks, &mut out, None).unwrap();
            let unet_mortar = code & 0x80 == 0;
            let bundle_mortar = (0..7).filter(|i| code & (1 << i) == 0).count();
            let want = if unet_mortar && bundle_mortar >= 4 { MASK_MORTAR } else { MASK_BRICK };
            assert_eq!(out[0], want, "{}: votes {code:08b}", bundle_path.display());
        }
    }
    // Without a share, the paper's softmax over all eight.
    let scores: Vec<_> =
        [0.9, 0.95, 0.99].iter().map(|&v| brickseg::score::ModelScore { f1: v, accuracy: v }).collect();
    let paper = brickseg::postprocess::fusion::softmax_weights(&scores).unwrap();
    assert_eq!(fusion_weights(&scores, None, 1.0).unwrap(), paper);
    let shared = fusion_weights(&scores, Some(0.25), 1.0).unwrap();
    let rest = brickseg::postprocess::fusion::softmax_weights(&scores[..2]).unwrap();
    assert!((shared[0] - 0.75 * rest[0]).abs() < 1e-12 && (shared[1] - 0.75 * rest[1]).abs() < 1e-12);
    assert_eq!(shared[2], 0.25);
    // One model alone takes all the weight, share or not.
    assert_eq!(fusion_weights(&scores[..1], Some(0.25), 1.0).unwrap(), vec![1.0]);
    // A low temperature gives the weight to the best test scores; the UNet's share stays.
    let sharp = fusion_weights(&scores, None, 0.01).unwrap();
    // exp(-9) and exp(-4) of the best's weight.
    assert!(sharp[2] > 0.98 && sharp[0] < 2e-4, "{sharp:?}");
    let sharp_shared = fusion_weights(&scores, Some(0.25), 0.01).unwrap();
    // 0.75 x exp(-5) / (1 + exp(-5)) for the first.
    assert!(sharp_shared[1] > 0.74 && sharp_shared[0] < 0.006 && sharp_shared[2] == 0.25, "{sharp_shared:?}");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(fusion_weights(&scores, None, bad).is_err(), "temperature {bad}");
    }
}

#[test]
fn the_score_temperature_reaches_the_segmenters_weights() {
    // `[fusion] score_temperature` from the config to the fuse stage: without the UNet, the
    // bundle's softmax at that temperature; with it, the same scaled to share 1 - fusion_share.
    let capture = path("captures/red-clean.bsc");
    let desc = CaptureReader::open(&capture).unwrap().description().clone();
    let bundle_path = path("config/models-color.json");
    let bundle = Bundle::load(&bundle_path).unwrap();
    let scores: Vec<_> = bundle
        .entries
        .iter()
        .map(|e| {
            let m = e.test_scores.unwrap().confusion().metrics();
            brickseg::score::ModelScore { f1: m.f1.unwrap(), accuracy: m.accuracy.unwrap() }
        })
        .collect();
    let mut s = settings();
    s.score_temperature = 0.01;
    let with_unet = Segmenter::new(&s, Some((&bundle, &bundle_path)), &desc).unwrap();
    let sharp = brickseg::postprocess::fusion::softmax_weights_at(&scores, 0.01).unwrap();
    for (got, want) in with_unet.weights()[..7].iter().zip(&sharp) {
        assert!((got - 0.6 * want).abs() < 1e-12, "{:?} against {sharp:?}", with_unet.weights());
    }
    s.unet = None;
    let alone = Segmenter::new(&s, Some((&bundle, &bundle_path)), &desc).unwrap();
    assert_eq!(alone.weights(), &sharp[..]);
    let paper = brickseg::postprocess::fusion::softmax_weights(&scores).unwrap();
    assert_ne!(sharp, paper, "the shipped bundle's scores differ, so the temperature matters");
}

fn read_mask(p: &Path, w: u32, h: u32) -> Vec<u8> {
    read_photo_mask(p, w, h).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// What the pipeline's sink saw of one frame: fused mask, confidence, flags, failed models and
/// the cleaned votes.
type SinkFrame = (Vec<u8>, Vec<u8>, u32, u32, Vec<Vec<u8>>);

#[derive(Clone, Default)]
struct Collect(std::sync::Arc<std::sync::Mutex<Vec<SinkFrame>>>);

impl Sink<FrameProducts> for Collect {
    fn consume(&mut self, slot: &Slot<FrameProducts>) {
        let p = &slot.products;
        let f = &p.fused;
        let frame = (f.mask.clone(), f.confidence.clone(), f.flags, f.failed_models, p.votes.masks.clone());
        self.0.lock().unwrap().push(frame);
    }
}

#[test]
fn segmenter_equals_the_daemon_pipeline_and_the_cli_writes_it() {
    let capture = path("captures/red-clean.bsc");
    let bundle_path = path("config/models-color.json");
    let bundle = Bundle::load(&bundle_path).unwrap();
    let s = settings();
    let mut reader = CaptureReader::open(&capture).unwrap();
    let desc = reader.description().clone();
    let (w, h) = (desc.color.width as usize, desc.color.height as usize);

    // The one stage list, on the daemon's threads (one per stage, lossless replay) ...
    let stages = DaemonStages::build(&s, Some((&bundle, &bundle_path)), &desc, true).unwrap();
    let mut names: Vec<String> = bundle.entries.iter().map(|e| e.name.clone()).collect();
    // The shipped config's UNet, the eighth model, after the bundle's seven.
    assert!(s.unet.is_some(), "the shipped config has a [unet] section");
    names.push("unet".into());
    assert_eq!(stages.model_names, names);
    let stages = stages.into_stages();
    let order: Vec<&str> = stages.iter().map(|s| s.name()).collect();
    assert_eq!(order, ["preprocess", "classify", "unet", "fuse"]);
    let sink = Collect::default();
    let options = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false };
    let config = PipelineConfig { queue_capacity: 2, lossless: true, workers: 0 };
    let source = CaptureSource::open(&capture, options).unwrap();
    Pipeline::start(Box::new(source), stages, Box::new(sink.clone()), config).unwrap().finish().unwrap();
    let daemon = sink.0.lock().unwrap().clone();

    // ... and in sequence, offline.
    let mut seg = Segmenter::new(&s, Some((&bundle, &bundle_path)), &desc).unwrap();
    assert_eq!(seg.model_names(), &names[..]);
    let mut frame = Frame::default();
    let mut fused = Vec::new();
    let mut confidences = Vec::new();
    let mut models = Vec::new();
    let mut geometries = Vec::new();
    while reader.next_frame(&mut frame).unwrap() {
        let r = seg.process(&frame).unwrap();
        let i = fused.len();
        let (mask, confidence, flags, failed, cleaned) = &daemon[i];
        assert_eq!(r.fused, &mask[..], "fused mask of frame {i}");
        assert_eq!(r.confidence, &confidence[..]);
        assert_eq!((r.flags, r.failed_models), (*flags, *failed));
        assert_eq!(r.failed_models, 0, "all eight ran");
        assert_eq!(r.cleaned_masks, &cleaned[..]);
        assert_eq!(r.model_masks.len(), 8);
        assert_ne!(r.model_masks, r.cleaned_masks, "the raw votes are kept from before the cleaning");
        assert!(r.wall_distance_mm > 100.0 && r.wall_distance_mm < 250.0, "{}", r.wall_distance_mm);
        // Not a trivial mask: both classes, mostly right.
        let truth = frame.mask.as_ref().unwrap();
        let agree = r.fused.iter().zip(truth).filter(|(a, b)| a == b).count();
        assert!(agree as f64 > 0.8 * (w * h) as f64, "{agree} of {} pixels agree", w * h);
        // The margin only grows bricks: every brick pixel before it is brick after it.
        assert!(s.safety_margin_mm > 0.0);
        assert!(r.before_margin.iter().zip(r.fused).all(|(&b, &f)| f >= b));
        assert!(r.before_margin.iter().zip(r.fused).any(|(&b, &f)| f > b), "the margin grew no brick");
        // The joints `segment` writes: measured on the mask before the margin.
        let cfg = GeometryConfig { safety_margin_mm: s.safety_margin_mm, ..GeometryConfig::default() };
        let mut geo = WallGeometry::default();
        GeometryWorkspace::new()
            .extract(
                &cfg,
                r.before_margin,
                r.aligned_depth,
                desc.depth_units_um,
                &desc.color_intrinsics,
                &mut geo,
            )
            .unwrap();
        assert!(geo.count(JointKind::Bed) >= 2 && geo.count(JointKind::Head) >= 1, "{:?}", geo.joints);
        geometries.push(serde_json::to_value(&geo).unwrap());
        fused.push(r.fused.to_vec());
        confidences.push(r.confidence.to_vec());
        models.push(r.model_masks.to_vec());
    }
    assert_eq!(daemon.len(), 2);
    assert_eq!(fused.len(), 2);

    let out = tempfile::tempdir().unwrap();
    let text = run_ok(
        brickseg()
            .args(["segment", "--in"])
            .arg(&capture)
            .arg("--out")
            .arg(out.path())
            .arg("--cleaned")
            .arg("--models")
            .arg(&bundle_path),
    );
    assert!(text.contains("2 frames"), "{text}");
    for (i, f) in fused.iter().enumerate() {
        let stem = format!("frame-{i:06}");
        assert_eq!(&read_mask(&out.path().join(format!("{stem}.fused.png")), w as u32, h as u32), f);
        for (k, name) in names.iter().enumerate() {
            let m = read_mask(&out.path().join(format!("{stem}.{name}.png")), w as u32, h as u32);
            assert_eq!(m, models[i][k], "{stem} {name}");
            assert!(out.path().join(format!("{stem}.{name}.clean.png")).exists());
        }
        let conf = image::open(out.path().join(format!("{stem}.confidence.png"))).unwrap().into_luma8();
        assert_eq!(conf.into_raw(), confidences[i]);
        let joints: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.path().join(format!("{stem}.joints.json"))).unwrap())
                .unwrap();
        assert_eq!(joints["frame"], stem);
        assert_eq!(joints["degraded"], false);
        assert_eq!(joints["geometry"], geometries[i], "{stem}");
        let drawing = image::open(out.path().join(format!("{stem}.joints.png"))).unwrap();
        assert_eq!((drawing.width(), drawing.height()), (w as u32, h as u32));
    }
}

/// Crops of synthetic frames as photos: (colour, mask) at `cw x ch`.
fn crops(cw: usize, ch: usize) -> Vec<(Vec<u8>, Vec<u8>)> {
    let w = WIDTH as usize;
    let mut out = Vec::new();
    for (scenario, seed) in [("red-clean", 4u64), ("multicolor", 5)] {
        let mut f = Frame::default();
        Generator::new(&Scenario::by_name(scenario).unwrap(), seed).render(0, &mut f);
        let m = f.mask.as_ref().unwrap();
        for (x0, y0) in [(100usize, 80usize), (400, 200), (600, 300)] {
            let mut color = Vec::new();
            let mut mask = Vec::new();
            for y in y0..y0 + ch {
                color.extend_from_slice(&f.color[3 * (y * w + x0)..3 * (y * w + x0 + cw)]);
                mask.extend_from_slice(&m[y * w + x0..y * w + x0 + cw]);
            }
            out.push((color, mask));
        }
    }
    out
}

const CW: usize = 160;
const CH: usize = 120;

/// A folder of labelled photos: `wall-i.png` + `wall-i.mask.png`, the even ones in the
/// viewable 0/255 convention, the odd ones in brickseg's 0/1 values.
fn photo_folder(dir: &Path) -> Vec<(Vec<u8>, Vec<u8>)> {
    let c = crops(CW, CH);
    for (i, (color, mask)) in c.iter().enumerate() {
        write_rgb_png(&dir.join(format!("wall-{i}.png")), color, CW as u32, CH as u32).unwrap();
        let m = dir.join(format!("wall-{i}.mask.png"));
        if i % 2 == 0 {
            write_mask_png(&m, mask, CW as u32, CH as u32).unwrap();
        } else {
            write_grey_png(&m, mask, CW as u32, CH as u32).unwrap();
        }
    }
    c
}

/// A valid bundle with one model in a depth domain (HSV-D, plane-relative).
fn depth_bundle(dir: &Path) -> PathBuf {
    let mut set = TrainingSet::new(4);
    for i in 0..200 {
        let brick = i % 2 == 1;
        let v = (i % 50) as f32;
        set.x.extend_from_slice(&[5.0 + v / 10.0, 150.0 + v, 170.0 - v, if brick { 0.2 } else { -4.0 }]);
        set.y.push(u8::from(brick));
    }
    let domain = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
    let c = Classifier::train(ModelKind::NaiveBayes, domain, &set, &TrainParams::default(), 1).unwrap();
    let scores = Scores::from_confusion(&Confusion { tp: 9, fp: 1, tn: 9, fn_: 1, ..Default::default() });
    let entry = BundleEntry {
        name: "naive_bayes".into(),
        classifier: c,
        train_rows: (100, 100),
        train_seconds: 0.0,
        test_scores: Some(scores),
    };
    let meta = TrainingMeta {
        sources: vec!["hand-made rows".into()],
        seed: 1,
        params: TrainParams::default(),
        sampling: "none".into(),
        train_frames: 0,
        test_frames: 0,
        brickseg_version: "test".into(),
    };
    let p = dir.join("depth-models.json");
    Bundle::new(meta, vec![entry]).save(&p).unwrap();
    p
}

#[test]
fn photos_train_eval_overlays_and_segment_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("photos");
    std::fs::create_dir(&photos).unwrap();
    let truth = photo_folder(&photos);
    let bundle = dir.path().join("photo-models.json");
    let text = run_ok(
        brickseg()
            .args(["train", "--images"])
            .arg(&photos)
            .args(["--per-frame", "300", "--max-rows", "600", "--seed", "2", "--out"])
            .arg(&bundle),
    );
    assert!(text.contains("6 labelled photos") && text.contains("colour-only"), "{text}");
    let b = Bundle::load(&bundle).unwrap();
    assert_eq!(b.entries.len(), 7);
    assert!(b.entries.iter().all(|e| !e.classifier.domain.needs_depth()));
    assert_eq!((b.training.train_frames, b.training.test_frames), (5, 1));
    // The daemon's table is cached and current.
    let names: Vec<&str> = b.entries.iter().map(|e| e.name.as_str()).collect();
    let spec = LutSpec { rgb_bits: DAEMON_RGB_BITS, extra: None };
    assert_eq!(b.lut_with_origin(spec, &names, &bundle).unwrap().1, LutOrigin::Cached);

    // eval with overlays: Table 1 with the fusion, an overlay per photo per model and fused.
    let overlays = dir.path().join("overlays");
    let json = dir.path().join("table.json");
    let text = run_ok(
        brickseg()
            .args(["eval", "--images"])
            .arg(&photos)
            .arg("--models")
            .arg(&bundle)
            .arg("--overlays")
            .arg(&overlays)
            .arg("--json")
            .arg(&json),
    );
    assert!(text.contains("fused"), "{text}");
    let table: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(table.as_array().unwrap().len(), 8);
    assert_eq!(table[7]["model"], "fused");

    // Each model's overlay is the library's overlay of its exact mask; errors carry their colour.
    let frames = brickseg::classify::train::labelled_photos(&photos).unwrap();
    let mut seen = [false; 2];
    for e in &b.entries {
        for (f, (color, mask)) in frames.iter().zip(&truth) {
            assert_eq!((&f.color, &f.mask), (color, mask), "{} read back", f.name);
            let pred = brickseg::classify::train::segment(&e.classifier, f).unwrap();
            let (ow, oh, o) =
                read_photo(&overlays.join(format!("{}.{}.overlay.png", f.name, e.name))).unwrap();
            assert_eq!((ow, oh), (CW as u32, CH as u32));
            assert_eq!(o, error_overlay(color, &pred, Some(mask)), "{} {}", f.name, e.name);
            for (i, (&p, &t)) in pred.iter().zip(mask).enumerate() {
                if (p, t) == (MASK_MORTAR, MASK_BRICK) {
                    assert_eq!(o[3 * i..3 * i + 3], OVERLAY_BRICK_AS_MORTAR);
                    seen[0] = true;
                } else if (p, t) == (MASK_BRICK, MASK_MORTAR) {
                    assert_eq!(o[3 * i..3 * i + 3], OVERLAY_MORTAR_AS_BRICK);
                    seen[1] = true;
                }
            }
        }
    }
    assert_eq!(seen, [true, true], "both kinds of error occur somewhere");

    // segment on the folder: the fused masks equal the segmenter's, and so do the overlays of
    // eval's fusion.
    let out = dir.path().join("segmented");
    let text = run_ok(
        brickseg().args(["segment", "--in"]).arg(&photos).arg("--out").arg(&out).arg("--models").arg(&bundle),
    );
    assert!(text.contains("6 photos"), "{text}");
    let s = settings();
    let mut seg = Segmenter::for_photo(&s, (&b, &bundle), CW as u32, CH as u32, "test").unwrap();
    for (f, (color, mask)) in frames.iter().zip(&truth) {
        let r = seg.process(&Frame { color: color.clone(), ..Frame::default() }).unwrap();
        assert_eq!(read_mask(&out.join(format!("{}.fused.png", f.name)), CW as u32, CH as u32), r.fused);
        let (_, _, o) = read_photo(&overlays.join(format!("{}.fused.overlay.png", f.name))).unwrap();
        assert_eq!(o, error_overlay(color, r.fused, Some(mask)));
        for name in &names {
            assert!(out.join(format!("{}.{name}.png", f.name)).exists());
        }
    }
    // One photo alone gives the same file.
    let one = dir.path().join("one");
    run_ok(
        brickseg()
            .args(["segment", "--in"])
            .arg(photos.join("wall-3.png"))
            .arg("--out")
            .arg(&one)
            .arg("--models")
            .arg(&bundle),
    );
    assert_eq!(
        std::fs::read(one.join("wall-3.fused.png")).unwrap(),
        std::fs::read(out.join("wall-3.fused.png")).unwrap()
    );
}

#[test]
fn bad_photo_folders_and_depth_models_on_photos_are_named_errors() {
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("photos");
    std::fs::create_dir(&photos).unwrap();
    let (color, mask) = crops(CW, CH).swap_remove(0);
    write_rgb_png(&photos.join("a.png"), &color, CW as u32, CH as u32).unwrap();
    write_mask_png(&photos.join("a.mask.png"), &mask, CW as u32, CH as u32).unwrap();
    let depth = depth_bundle(dir.path());

    // A depth model on photos: eval and segment name the model and the photo.
    let e = run_err(brickseg().args(["eval", "--images"]).arg(&photos).arg("--models").arg(&depth));
    assert!(
        e.contains("naive_bayes") && e.contains("hsv-d-plane") && e.contains("a (") && e.contains("no depth"),
        "{e}"
    );
    let e = run_err(
        brickseg()
            .args(["segment", "--in"])
            .arg(photos.join("a.png"))
            .arg("--out")
            .arg(dir.path().join("o"))
            .arg("--models")
            .arg(&depth),
    );
    assert!(e.contains("naive_bayes") && e.contains("a.png") && e.contains("needs depth"), "{e}");

    // A mask of the wrong size names the mask file.
    write_mask_png(&photos.join("b.mask.png"), &mask[..(CW - 1) * CH], CW as u32 - 1, CH as u32).unwrap();
    write_rgb_png(&photos.join("b.png"), &color, CW as u32, CH as u32).unwrap();
    let e = run_err(
        brickseg().args(["train", "--images"]).arg(&photos).arg("--out").arg(dir.path().join("x.json")),
    );
    assert!(e.contains("b.mask.png") && e.contains("159x120") && e.contains("160x120"), "{e}");

    // A photo without a mask names the photo.
    std::fs::remove_file(photos.join("b.mask.png")).unwrap();
    let e = run_err(
        brickseg().args(["train", "--images"]).arg(&photos).arg("--out").arg(dir.path().join("x.json")),
    );
    assert!(e.contains("b.png") && e.contains("no mask") && e.contains("b.mask.png"), "{e}");

    // A mask without its photo, and a grey level that is no mask value.
    std::fs::remove_file(photos.join("b.png")).unwrap();
    write_mask_png(&photos.join("c.mask.png"), &mask, CW as u32, CH as u32).unwrap();
    let e = run_err(
        brickseg().args(["train", "--images"]).arg(&photos).arg("--out").arg(dir.path().join("x.json")),
    );
    assert!(e.contains("\"c\"") && e.contains("photo"), "{e}");
    std::fs::remove_file(photos.join("c.mask.png")).unwrap();
    let mut grey: Vec<u8> = mask.iter().map(|&m| if m == MASK_BRICK { 255 } else { 0 }).collect();
    grey[CW + 2] = 77;
    write_grey_png(&photos.join("a.mask.png"), &grey, CW as u32, CH as u32).unwrap();
    let e = run_err(
        brickseg().args(["train", "--images"]).arg(&photos).arg("--out").arg(dir.path().join("x.json")),
    );
    assert!(e.contains("a.mask.png") && e.contains("(2, 1)") && e.contains("77"), "{e}");
}

#[test]
fn segment_reads_the_real_photos() {
    // The unlabelled real photos (../shared/real-photos): every one gets a fused mask of its
    // size; no claim about quality (the models are trained on synthetic walls).
    let real = Path::new(ROOT).join("../shared/real-photos");
    let dir = tempfile::tempdir().unwrap();
    let photos = dir.path().join("in");
    std::fs::create_dir(&photos).unwrap();
    for name in ["dais_a_0_10.png", "dais_a_10_1.png"] {
        std::fs::copy(real.join(name), photos.join(name)).unwrap();
    }
    let out = dir.path().join("out");
    // Photos have no depth: the colour-only bundle (the config's is the depth one).
    run_ok(
        brickseg()
            .args(["segment", "--in"])
            .arg(&photos)
            .arg("--out")
            .arg(&out)
            .arg("--models")
            .arg(path("config/models-color.json")),
    );
    for stem in ["dais_a_0_10", "dais_a_10_1"] {
        let (w, h, _) = read_photo(&photos.join(format!("{stem}.png"))).unwrap();
        let m = read_mask(&out.join(format!("{stem}.fused.png")), w, h);
        assert_eq!(m.len(), (w * h) as usize);
        assert!(out.join(format!("{stem}.confidence.png")).exists());
    }
}

#[test]
fn the_adaptive_vote_joins_last_and_an_abstention_changes_nothing() {
    let mut s = settings();
    let share = 0.25;
    s.adaptive = Some(AdaptiveConfig { fusion_share: share, ..AdaptiveConfig::default() });
    let bundle_path = path("config/models-color.json");
    let bundle = Bundle::load(&bundle_path).unwrap();
    // A photo of one material with a faint gradient: no joint network, so the vote abstains.
    let (w, h) = (160u32, 120u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
        let x = (i as u32 % w) as u8;
        px.copy_from_slice(&[150 + x / 8, 90, 70]);
    }
    let frame = Frame { color: rgb, ..Frame::default() };
    let mut with = Segmenter::for_photo(&s, (&bundle, &bundle_path), w, h, "flat").unwrap();
    let names = with.model_names().to_vec();
    assert_eq!(names.len(), 9, "{names:?}");
    assert_eq!(names[7..], ["unet".to_string(), "adaptive".to_string()]);
    let weights = with.weights().to_vec();
    assert!(
        (weights[8] - share).abs() < 1e-12 && (weights[7] - 0.4 * (1.0 - share)).abs() < 1e-12,
        "{weights:?}"
    );
    assert!((weights.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    let mut without = Segmenter::for_photo(&settings(), (&bundle, &bundle_path), w, h, "flat").unwrap();
    let a = with.process(&frame).unwrap();
    let (mask, confidence, flags) = (a.fused.to_vec(), a.confidence.to_vec(), a.flags);
    assert!(a.model_masks[8].iter().all(|&m| m == MASK_BRICK), "an abstaining vote claims no mortar");
    let b = without.process(&frame).unwrap();
    assert_eq!(mask, b.fused);
    assert_eq!(confidence, b.confidence);
    assert_eq!(flags, b.flags);
}

/// A 320x200 scan folder `dir/NAME/` (color.png, mask.png): bricks of `brick` colour 60x24 px,
/// 6 px joints of `joint` colour, a little per-pixel texture.
fn write_scan(dir: &Path, name: &str, brick: [u8; 3], joint: [u8; 3]) {
    let (w, h) = (320usize, 200usize);
    let mut rgb = vec![0u8; w * h * 3];
    let mut mask = vec![MASK_BRICK; w * h];
    for y in 0..h {
        for x in 0..w {
            let is_joint = y % 30 >= 24 || (x + (y / 30) * 33) % 66 >= 60;
            let base = if is_joint { joint } else { brick };
            let t = ((x * 7 + y * 13) % 11) as u8;
            for c in 0..3 {
                rgb[(y * w + x) * 3 + c] = base[c].saturating_add(t);
            }
            if is_joint {
                mask[y * w + x] = MASK_MORTAR;
            }
        }
    }
    let d = dir.join(name);
    std::fs::create_dir_all(&d).unwrap();
    write_rgb_png(&d.join("color.png"), &rgb, w as u32, h as u32).unwrap();
    write_mask_png(&d.join("mask.png"), &mask, w as u32, h as u32).unwrap();
}

#[test]
fn texture_views_train_a_frame_normalised_bundle_that_eval_scores_with_masks_elsewhere() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    write_scan(&scans, "red", [170, 60, 40], [180, 175, 165]);
    write_scan(&scans, "grey", [110, 105, 110], [200, 195, 185]);
    let synth_photos = |scans: &Path, out: &Path| {
        let mut c = brickseg();
        c.args(["synth-photos", "--textures"]).arg(scans);
        c.args(["--per-texture", "4", "--width", "96", "--height", "64", "--seed", "5", "--out"]).arg(out);
        c
    };
    let views = dir.path().join("views");
    let text = run_ok(&mut synth_photos(&scans, &views));
    assert!(text.contains("8 views of 2 scans"), "{text}");
    // Deterministic: the same arguments give the same bytes.
    let again = dir.path().join("again");
    run_ok(&mut synth_photos(&scans, &again));
    for stem in ["red-000", "grey-003"] {
        for ext in [".png", ".mask.png"] {
            let name = format!("{stem}{ext}");
            assert_eq!(
                std::fs::read(views.join(&name)).unwrap(),
                std::fs::read(again.join(&name)).unwrap(),
                "{name}"
            );
        }
    }
    let m = read_photo_mask(&views.join("red-000.mask.png"), 96, 64).unwrap();
    assert!(m.contains(&MASK_BRICK) && m.contains(&MASK_MORTAR));
    // A scan whose mask is not its colour's size is named.
    let bad = dir.path().join("bad-scans");
    write_scan(&bad, "odd", [170, 60, 40], [180, 175, 165]);
    write_mask_png(&bad.join("odd/mask.png"), &[MASK_BRICK; 20 * 10], 20, 10).unwrap();
    let err = run_err(&mut synth_photos(&bad, &dir.path().join("bad-views")));
    assert!(err.contains("odd/mask.png"), "{err}");

    let bundle = dir.path().join("norm.json");
    let text = run_ok(
        brickseg()
            .args(["train", "--images"])
            .arg(&views)
            .args(["--colour", "frame-normalised", "--per-frame", "200", "--max-rows", "400", "--out"])
            .arg(&bundle),
    );
    assert!(text.contains("8 labelled photos"), "{text}");
    let b = Bundle::load(&bundle).unwrap();
    assert_eq!(b.colour, ColourInput::FrameNormalised);
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&bundle).unwrap()).unwrap();
    assert_eq!(json["colour"], "frame_normalised");

    // The photos in one folder, their masks in another (a read-only photo set).
    let photos = dir.path().join("photos");
    let masks = dir.path().join("masks");
    std::fs::create_dir_all(&photos).unwrap();
    std::fs::create_dir_all(&masks).unwrap();
    for i in 0..4 {
        let stem = format!("red-{i:03}");
        std::fs::copy(views.join(format!("{stem}.png")), photos.join(format!("{stem}.png"))).unwrap();
        std::fs::copy(views.join(format!("{stem}.mask.png")), masks.join(format!("{stem}.mask.png")))
            .unwrap();
    }
    let eval = |extra: &[&str]| {
        let mut c = brickseg();
        c.args(["eval", "--images"]).arg(&photos).arg("--masks-from").arg(&masks);
        c.arg("--models").arg(&bundle).args(extra);
        c
    };
    // The fused row's scored pixels and brick-called-mortar share from an eval's JSON.
    let fused_row = |json: &Path| {
        let table: serde_json::Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
        let fused = table.as_array().unwrap().iter().find(|r| r["model"] == "fused").unwrap().clone();
        let s = &fused["scores"];
        let scored = ["tp", "fp", "tn", "fn"].iter().map(|k| s[k].as_u64().unwrap()).sum::<u64>();
        (scored, s["fn"].as_u64().unwrap(), fused["brick_called_mortar_share"].as_f64().unwrap())
    };
    let json = dir.path().join("table.json");
    let text = run_ok(&mut eval(&["--boundary-band", "1", "--per-frame", "--json", json.to_str().unwrap()]));
    assert!(text.contains("colour: frame-normalised"), "{text}");
    assert!(text.contains("brick->mortar"), "{text}");
    for i in 0..4 {
        assert!(text.contains(&format!("fused red-{i:03}: F1")), "{text}");
    }
    assert!(text.contains("frames implausible for a brick wall"), "{text}");
    let (scored, brick_as_mortar, share) = fused_row(&json);
    assert!((share - brick_as_mortar as f64 / scored as f64).abs() < 1e-12);
    // The band leaves pixels out: fewer scored than without it.
    let json0 = dir.path().join("table0.json");
    run_ok(&mut eval(&["--json", json0.to_str().unwrap()]));
    let (scored0, _, _) = fused_row(&json0);
    assert!(scored < scored0, "band 1: {scored} scored pixels, band 0: {scored0}");

    // A photo whose mask is not in the masks folder is named.
    std::fs::remove_file(masks.join("red-002.mask.png")).unwrap();
    let err = run_err(&mut eval(&[]));
    assert!(err.contains("red-002.mask.png"), "{err}");
}

#[test]
fn a_unet_that_fails_on_a_frame_votes_brick_and_the_frame_goes_out_degraded() {
    let dir = tempfile::tempdir().unwrap();
    let broken = dir.path().join("nan-on-light.onnx");
    broken_onnx::break_unet(&path("config/unet.onnx"), &broken, broken_onnx::Break::NanOnLight);
    // The plausibility check off, to compare confidences pixel by pixel (with it, the frame
    // of the failed UNet, all brick, goes out as the fail-safe with confidence 0).
    let mut good_settings = settings();
    good_settings.plausibility.enabled = false;
    let mut bad_settings = good_settings.clone();
    bad_settings.unet.as_mut().expect("the shipped config has a [unet]").model = broken;
    let bundle_path = path("config/models-depth.json");
    let bundle = Bundle::load(&bundle_path).unwrap();
    let mut reader = CaptureReader::open(&path("captures/red-clean.bsc")).unwrap();
    let desc = reader.description().clone();
    let mut good = Segmenter::new(&good_settings, Some((&bundle, &bundle_path)), &desc).unwrap();
    // The broken UNet loads: it is finite on the black start-up frame.
    let mut bad = Segmenter::new(&bad_settings, Some((&bundle, &bundle_path)), &desc).unwrap();
    let unet = good.model_names().len() - 1;
    assert_eq!(good.model_names()[unet], "unet");
    let mut frame = Frame::default();
    assert!(reader.next_frame(&mut frame).unwrap());
    let g = good.process(&frame).unwrap();
    let b = bad.process(&frame).unwrap();
    assert_eq!((g.failed_models, g.flags & FLAG_DEGRADED), (0, 0));
    assert_eq!(b.failed_models, 1 << unet);
    assert_ne!(b.flags & FLAG_DEGRADED, 0);
    assert!(b.cleaned_masks[unet].iter().all(|&m| m == MASK_BRICK), "the failed UNet votes brick");
    // The shipped fusion calls mortar only where the UNet does: without it, nothing is mortar.
    assert!(b.fused.iter().all(|&m| m == MASK_BRICK), "mortar without the UNet's vote");
    assert!(g.fused.contains(&MASK_MORTAR), "the working UNet and the bundle find joints");
    for i in 0..unet {
        assert_eq!(g.cleaned_masks[i], b.cleaned_masks[i], "model {i} is unchanged");
    }
    // Every pixel is at least as brick as with the working UNet, and more where it said mortar.
    let mut raised = 0usize;
    for (p, (&cb, &cg)) in b.confidence.iter().zip(g.confidence).enumerate() {
        assert!(cb >= cg, "pixel {p}: confidence {cb} with the failed UNet, {cg} with the working one");
        if g.cleaned_masks[unet][p] == MASK_MORTAR {
            assert!(cb > cg, "pixel {p}");
            raised += 1;
        }
    }
    assert!(raised > 1000, "the working UNet calls some mortar ({raised} pixels)");
}
