//! The classifiers on generated brick walls: train the seven on one synthetic frame, score them
//! on another wall, and check the LUT fast path against the exact models on the held-out
//! pixels (issue 4: at least 99.5 % agreement and at most 0.002 F1 lost).
//!
//! Two frames are rendered (about a second each in a test build), so this file stays quick.

use std::sync::OnceLock;

use brickseg::classify::bundle::{Bundle, BundleEntry, Scores, TrainingMeta};
use brickseg::classify::data::{self, ClassBalance, SampleOptions};
use brickseg::classify::features::{DepthFeature, DepthInput, FeatureDomain, extract};
use brickseg::classify::lut::{ExtraAxis, Lut, LutSpec};
use brickseg::classify::model::{Classifier, ModelKind, PixelModel, TrainParams, TrainingSet};
use brickseg::classify::train::{
    FrameAdapter, LabelledFrame, TrainConfig, labelled_test_block_start, segment, test_block_start,
    train_bundle,
};
use brickseg::classify::{ClassifyError, FeatureMatrix};
use brickseg::frame::{Frame, MASK_IGNORE};
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::score::{Confusion, MetricsOptions, confusion};
use brickseg::synth::{DEPTH_UNITS_UM, Generator, HEIGHT, Scenario, WIDTH};
use rand::Rng;

const W: usize = WIDTH as usize;
const H: usize = HEIGHT as usize;
/// Training rows: a few thousand keeps linfa's SVM (dense N x N kernel, rust-crates.md 1.3) fast.
const TRAIN_ROWS: usize = 3000;
/// Held-out pixels scored per model.
const TEST_ROWS: usize = 20_000;

fn render(scenario: &str, seed: u64, index: u32) -> Frame {
    let mut f = Frame::default();
    Generator::new(&Scenario::by_name(scenario).unwrap(), seed).render(index, &mut f);
    f
}

/// The colour domain each model uses here: the paper's, with random forest's HSV-D taken as
/// HSV (no depth aligned to colour on this branch; see the report).
fn domain(kind: ModelKind) -> FeatureDomain {
    match kind.paper_domain() {
        FeatureDomain::HsvD(_) => FeatureDomain::Hsv,
        d => d,
    }
}

struct Setup {
    train_frame: Frame,
    test_frame: Frame,
    /// Held-out pixel indices of the test frame (labelled, not ignore).
    test_pixels: Vec<usize>,
    models: Vec<(ModelKind, Classifier, f64)>,
    train_rows: (usize, usize),
}

fn features(f: &Frame, d: FeatureDomain) -> FeatureMatrix {
    extract(d, W, H, &f.color, None).unwrap()
}

fn setup() -> &'static Setup {
    static S: OnceLock<Setup> = OnceLock::new();
    S.get_or_init(|| {
        let train_frame = render("red-clean", 1, 0);
        let test_frame = render("red-clean", 2, 5);
        let mask = train_frame.mask.as_ref().unwrap();
        let params = TrainParams::default();
        let opts = SampleOptions { max_per_image: TRAIN_ROWS, balance: ClassBalance::Equal };
        let mut models = Vec::new();
        let mut train_rows = (0, 0);
        for kind in ModelKind::ALL {
            let d = domain(kind);
            let mut set = TrainingSet::new(d.dim());
            data::sample_pixels(&features(&train_frame, d), mask, &opts, &mut data::rng(17), &mut set)
                .unwrap();
            train_rows = set.class_counts();
            let t = std::time::Instant::now();
            let c = Classifier::train(kind, d, &set, &params, 17).unwrap();
            models.push((kind, c, t.elapsed().as_secs_f64()));
        }
        let tmask = test_frame.mask.as_ref().unwrap();
        let mut rng = data::rng(99);
        let mut test_pixels = Vec::with_capacity(TEST_ROWS);
        while test_pixels.len() < TEST_ROWS {
            let i = rng.gen_range(0..W * H);
            if tmask[i] != MASK_IGNORE {
                test_pixels.push(i);
            }
        }
        Setup { train_frame, test_frame, test_pixels, models, train_rows }
    })
}

fn score(pred: &[u8], truth: &[u8]) -> Confusion {
    confusion(pred.len(), 1, pred, truth, &MetricsOptions::default()).unwrap()
}

fn exact_predictions(s: &Setup, c: &Classifier) -> Vec<u8> {
    let f = features(&s.test_frame, c.domain);
    let mut rows = Vec::with_capacity(s.test_pixels.len() * c.domain.dim());
    for &i in &s.test_pixels {
        rows.extend_from_slice(f.row(i));
    }
    let mut out = vec![0u8; s.test_pixels.len()];
    c.predict(&rows, &mut out).unwrap();
    out
}

#[test]
fn seven_models_segment_a_held_out_wall() {
    let s = setup();
    let tmask = s.test_frame.mask.as_ref().unwrap();
    let truth: Vec<u8> = s.test_pixels.iter().map(|&i| tmask[i]).collect();
    eprintln!("training rows (mortar, brick) = {:?}", s.train_rows);
    for (kind, c, secs) in &s.models {
        let m = score(&exact_predictions(s, c), &truth).metrics();
        eprintln!(
            "{:>14} {:>6}: F1 {:.4} accuracy {:.4} recall {:.4} specificity {:.4} (trained in {:.3} s)",
            kind.name(),
            c.domain.name(),
            m.f1.unwrap(),
            m.accuracy.unwrap(),
            m.recall.unwrap(),
            m.specificity.unwrap(),
            secs
        );
        // red-clean is the easy wall: every model must do far better than chance (the paper's
        // weakest F1 on real walls is 0.85).
        assert!(m.f1.unwrap() > 0.85, "{kind:?}: F1 {:?}", m.f1);
    }
}

#[test]
fn lut_agrees_with_the_exact_models_on_held_out_pixels() {
    let s = setup();
    let tmask = s.test_frame.mask.as_ref().unwrap();
    let truth: Vec<u8> = s.test_pixels.iter().map(|&i| tmask[i]).collect();
    let refs: Vec<&Classifier> = s.models.iter().map(|(_, c, _)| c).collect();
    let t = std::time::Instant::now();
    let lut = Lut::compile(&refs, LutSpec { rgb_bits: 6, extra: None }).unwrap();
    eprintln!(
        "LUT 6 bits/channel, {} cells, compiled in {:.2} s",
        lut.table.len(),
        t.elapsed().as_secs_f64()
    );
    let c = &s.test_frame.color;
    for (bit, (kind, model, _)) in s.models.iter().enumerate() {
        let exact = exact_predictions(s, model);
        let fast: Vec<u8> = s
            .test_pixels
            .iter()
            .map(|&i| (lut.lookup([c[3 * i], c[3 * i + 1], c[3 * i + 2]], 0.0) >> bit) & 1)
            .collect();
        let agree = exact.iter().zip(&fast).filter(|(a, b)| a == b).count() as f64 / exact.len() as f64;
        let f1_exact = score(&exact, &truth).metrics().f1.unwrap();
        let f1_fast = score(&fast, &truth).metrics().f1.unwrap();
        eprintln!(
            "{:>14}: LUT agreement {:.4} %, F1 exact {f1_exact:.5} LUT {f1_fast:.5} (lost {:.5})",
            kind.name(),
            100.0 * agree,
            f1_exact - f1_fast
        );
        assert!(agree >= 0.995, "{kind:?}: agreement {agree}");
        assert!(f1_exact - f1_fast <= 0.002, "{kind:?}: F1 lost {}", f1_exact - f1_fast);
    }
}

#[test]
fn bundle_of_the_seven_round_trips_with_identical_predictions() {
    let s = setup();
    let tmask = s.test_frame.mask.as_ref().unwrap();
    let truth: Vec<u8> = s.test_pixels.iter().map(|&i| tmask[i]).collect();
    let entries: Vec<BundleEntry> = s
        .models
        .iter()
        .map(|(kind, c, secs)| BundleEntry {
            name: kind.name().into(),
            classifier: c.clone(),
            train_rows: s.train_rows,
            train_seconds: *secs,
            test_scores: Some(Scores::from_confusion(&score(&exact_predictions(s, c), &truth))),
        })
        .collect();
    let bundle = Bundle::new(
        TrainingMeta {
            sources: vec!["synth red-clean seed 1 frame 0".into()],
            seed: 17,
            params: TrainParams::default(),
            sampling: format!("equal classes, {TRAIN_ROWS} pixels per frame"),
            train_frames: 1,
            test_frames: 1,
            brickseg_version: env!("CARGO_PKG_VERSION").into(),
        },
        entries,
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("models.json");
    bundle.save(&path).unwrap();
    eprintln!("bundle of seven: {} bytes", std::fs::metadata(&path).unwrap().len());
    let back = Bundle::load(&path).unwrap();
    assert_eq!(back, bundle);
    for (e, (_, c, _)) in back.entries.iter().zip(&s.models) {
        assert_eq!(exact_predictions(s, &e.classifier), exact_predictions(s, c), "{}", e.name);
    }
    // A truncated copy names the file.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.json");
    std::fs::write(&cut, &bytes[..bytes.len() - 10]).unwrap();
    let e = Bundle::load(&cut).unwrap_err().to_string();
    assert!(e.contains("cut.json"), "{e}");
}

#[test]
fn a_crop_of_one_class_is_refused() {
    // Keep only the brick pixels of a frame's ground truth: training must name the class that
    // is missing.
    let s = setup();
    let f = features(&s.test_frame, FeatureDomain::Hsv);
    let tmask = s.test_frame.mask.as_ref().unwrap();
    let only_brick: Vec<u8> = tmask.iter().map(|&m| if m == 1 { 1 } else { MASK_IGNORE }).collect();
    let mut set = TrainingSet::new(3);
    let opts = SampleOptions { max_per_image: 500, balance: ClassBalance::Natural };
    data::sample_pixels(&f, &only_brick, &opts, &mut data::rng(1), &mut set).unwrap();
    assert_eq!(set.len(), 500);
    let e =
        Classifier::train(ModelKind::Qda, FeatureDomain::Hsv, &set, &TrainParams::default(), 0).unwrap_err();
    assert!(matches!(e, ClassifyError::OneClass { class: "brick", count: 500 }), "{e}");
}

/// Depth aligned to the colour frame by preprocess (the synthetic depth camera sits about 15 mm
/// from the colour camera, so raw depth does not line up with colour).
fn aligned_depth(f: &Frame) -> Vec<u16> {
    let units_m = DEPTH_UNITS_UM as f32 * 1e-6;
    let mut a = Aligner::new(
        &brickseg::synth::depth_intrinsics(),
        &brickseg::synth::color_intrinsics(),
        &brickseg::synth::depth_to_color(),
        units_m,
        AlignMode::Library,
    )
    .unwrap();
    let mut out = vec![0u16; W * H];
    a.depth_to_color(&f.depth, &mut out).unwrap();
    out
}

#[test]
fn plane_relative_depth_models_and_their_lut() {
    let s = setup();
    let intr = brickseg::synth::color_intrinsics();
    let domain = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
    let depth_of = |f: &Frame| {
        let d = aligned_depth(f);
        extract(
            domain,
            W,
            H,
            &f.color,
            Some(DepthInput { depth: &d, units_um: DEPTH_UNITS_UM as f32, intrinsics: &intr }),
        )
        .unwrap()
    };
    let train = depth_of(&s.train_frame);
    let test = depth_of(&s.test_frame);
    let valid = test.valid.iter().filter(|&&v| v).count();
    eprintln!("aligned depth valid on {:.1} % of the test frame", 100.0 * valid as f64 / (W * H) as f64);
    let mut set = TrainingSet::new(4);
    let opts = SampleOptions { max_per_image: TRAIN_ROWS, balance: ClassBalance::Equal };
    data::sample_pixels(&train, s.train_frame.mask.as_ref().unwrap(), &opts, &mut data::rng(5), &mut set)
        .unwrap();
    let kinds = [ModelKind::RandomForest, ModelKind::NaiveBayes, ModelKind::DecisionTree];
    let models: Vec<Classifier> = kinds
        .iter()
        .map(|&k| Classifier::train(k, domain, &set, &TrainParams::default(), 5).unwrap())
        .collect();
    let tmask = s.test_frame.mask.as_ref().unwrap();
    let pixels: Vec<usize> = s.test_pixels.iter().copied().filter(|&i| test.valid[i]).collect();
    let truth: Vec<u8> = pixels.iter().map(|&i| tmask[i]).collect();
    let rows: Vec<f32> = pixels.iter().flat_map(|&i| test.row(i).to_vec()).collect();
    let refs: Vec<&Classifier> = models.iter().collect();
    // Heights from -12 mm (deepest joints, synth: recess 2-10 mm, plus noise) to +4 mm, 0.5 mm cells.
    let spec = LutSpec { rgb_bits: 5, extra: Some(ExtraAxis { lo: -12.0, hi: 4.0, bits: 5 }) };
    let lut = Lut::compile(&refs, spec).unwrap();
    let c = &s.test_frame.color;
    for (bit, (kind, m)) in kinds.iter().zip(&models).enumerate() {
        let mut exact = vec![0u8; pixels.len()];
        m.predict(&rows, &mut exact).unwrap();
        let fast: Vec<u8> = pixels
            .iter()
            .map(|&i| (lut.lookup([c[3 * i], c[3 * i + 1], c[3 * i + 2]], test.row(i)[3]) >> bit) & 1)
            .collect();
        let agree = exact.iter().zip(&fast).filter(|(a, b)| a == b).count() as f64 / exact.len() as f64;
        let f1_exact = score(&exact, &truth).metrics().f1.unwrap();
        let f1_fast = score(&fast, &truth).metrics().f1.unwrap();
        eprintln!(
            "{:>14} {}: F1 exact {f1_exact:.5}, LUT {f1_fast:.5}, agreement {:.3} %",
            kind.name(),
            domain.name(),
            100.0 * agree
        );
        assert!(f1_exact > 0.85, "{kind:?}: F1 {f1_exact}");
        assert!(agree >= 0.995, "{kind:?}: agreement {agree}");
        assert!(f1_exact - f1_fast <= 0.002, "{kind:?}: F1 lost {}", f1_exact - f1_fast);
    }
}

/// A `cw x ch` crop at (x0, y0) of a frame, with aligned depth and the crop's intrinsics.
fn crop(
    f: &Frame,
    depth: &[u16],
    recording: &str,
    x0: usize,
    y0: usize,
    cw: usize,
    ch: usize,
) -> LabelledFrame {
    let mut color = Vec::with_capacity(cw * ch * 3);
    let mut mask = Vec::with_capacity(cw * ch);
    let mut d = Vec::with_capacity(cw * ch);
    let m = f.mask.as_ref().unwrap();
    for y in y0..y0 + ch {
        color.extend_from_slice(&f.color[3 * (y * W + x0)..3 * (y * W + x0 + cw)]);
        mask.extend_from_slice(&m[y * W + x0..y * W + x0 + cw]);
        d.extend_from_slice(&depth[y * W + x0..y * W + x0 + cw]);
    }
    let mut intrinsics = brickseg::synth::color_intrinsics();
    intrinsics.width = cw as u32;
    intrinsics.height = ch as u32;
    intrinsics.ppx -= x0 as f32;
    intrinsics.ppy -= y0 as f32;
    LabelledFrame {
        recording: recording.into(),
        name: format!("crop-{x0}-{y0}"),
        width: cw,
        height: ch,
        color,
        mask,
        depth: Some(d),
        depth_units_um: DEPTH_UNITS_UM as f32,
        intrinsics,
    }
}

#[test]
fn train_bundle_splits_trains_and_scores_all_seven() {
    let s = setup();
    let mut frames = Vec::new();
    for (name, f) in [("a", &s.train_frame), ("b", &s.test_frame)] {
        let d = aligned_depth(f);
        for k in 0..5 {
            frames.push(crop(f, &d, name, 200 + 100 * k, 100 + 50 * k, 240, 180));
        }
    }
    let mut cfg = TrainConfig::paper(true);
    cfg.sample.max_per_image = 400;
    cfg.max_rows = 2000;
    let bundle = train_bundle(&frames, &cfg, vec!["synth crops".into()]).unwrap();
    // 5 frames per recording: 1 test frame each (round(5 / 5)), 4 training frames x 4 (augmented).
    assert_eq!((bundle.training.train_frames, bundle.training.test_frames), (8, 2));
    assert_eq!(bundle.entries.len(), 7);
    for e in &bundle.entries {
        let sc = e.test_scores.unwrap();
        eprintln!(
            "{:>14} {:>6}: rows {:?}, test F1 {:.4}, accuracy {:.4}",
            e.name,
            e.classifier.domain.name(),
            e.train_rows,
            sc.f1.unwrap(),
            sc.accuracy.unwrap()
        );
        assert!(sc.f1.unwrap() > 0.85, "{}: {:?}", e.name, sc);
        assert!(e.train_rows.0 + e.train_rows.1 <= 2000);
        assert_eq!(sc.confusion().scored(), sc.tp + sc.fp + sc.tn + sc.fn_);
    }
    assert_eq!(bundle.entries[5].classifier.domain, FeatureDomain::HsvD(DepthFeature::Raw));
    // The same inputs give the same bundle (seeded split, sampling and bootstrap), apart from
    // training times and linfa-trees' ties: its leaves take the modal class by iterating a
    // std HashMap (random order per process), so a leaf with equal class weights, which
    // bootstrap duplicates make likely, can flip between runs. Trees are compared by their
    // decisions instead.
    let again = train_bundle(&frames, &cfg, vec!["synth crops".into()]).unwrap();
    assert_eq!(again.training, bundle.training);
    for (a, b) in again.entries.iter().zip(&bundle.entries) {
        let trees = matches!(a.classifier.kind(), ModelKind::DecisionTree | ModelKind::RandomForest);
        if !trees {
            assert_eq!(a.classifier, b.classifier, "{} not reproducible", a.name);
            assert_eq!(a.test_scores, b.test_scores, "{}", a.name);
            continue;
        }
        let (mut same, mut n) = (0usize, 0usize);
        for f in &frames {
            let (ma, mb) = (segment(&a.classifier, f).unwrap(), segment(&b.classifier, f).unwrap());
            same += ma.iter().zip(&mb).filter(|(x, y)| x == y).count();
            n += ma.len();
        }
        let agree = same as f64 / n as f64;
        eprintln!("{}: rerun agrees on {:.4} % of pixels", a.name, 100.0 * agree);
        assert!(agree > 0.999, "{}: rerun agrees on {agree}", a.name);
    }
    // Only brick labelled: a typed error naming the missing class.
    let bricks: Vec<LabelledFrame> = frames
        .iter()
        .cloned()
        .map(|mut f| {
            f.mask.iter_mut().for_each(|m| *m = if *m == 1 { 1 } else { MASK_IGNORE });
            f
        })
        .collect();
    assert!(matches!(
        train_bundle(&bricks, &cfg, vec![]),
        Err(ClassifyError::OneClass { class: "brick", .. })
    ));
    assert!(matches!(train_bundle(&[], &cfg, vec![]), Err(ClassifyError::EmptyTrainingSet)));
}

#[test]
fn one_labelled_frame_is_split_into_a_training_and_a_test_block() {
    // One photo of a wall (issue 13): no frame to spare, so the right fifth is the test side.
    let s = setup();
    let d = aligned_depth(&s.train_frame);
    let frame = crop(&s.train_frame, &d, "one photo", 200, 100, 240, 180);
    let mut cfg = TrainConfig::paper(true);
    cfg.sample.max_per_image = 400;
    cfg.max_rows = 2000;
    let bundle = train_bundle(std::slice::from_ref(&frame), &cfg, vec!["one crop".into()]).unwrap();
    assert_eq!((bundle.training.train_frames, bundle.training.test_frames), (1, 1));
    assert!(bundle.training.sampling.contains("right fifth"), "{}", bundle.training.sampling);
    let start = test_block_start(frame.width);
    assert_eq!(start, 240 - 48);
    let in_block = (0..frame.height)
        .flat_map(|y| (start..frame.width).map(move |x| (x, y)))
        .filter(|&(x, y)| frame.mask[y * frame.width + x] != MASK_IGNORE)
        .count();
    assert!(in_block > 0);
    for e in &bundle.entries {
        let sc = e.test_scores.unwrap_or_else(|| panic!("{} has no test scores", e.name));
        // Scored on the block's labelled pixels and nothing else (a depth model leaves out the
        // pixels without depth).
        let scored = sc.confusion().scored();
        if e.classifier.domain.needs_depth() {
            assert!(scored <= in_block as u64 && scored > in_block as u64 * 9 / 10, "{}: {scored}", e.name);
        } else {
            assert_eq!(scored, in_block as u64, "{}", e.name);
        }
        assert!(sc.f1.unwrap() > 0.85, "{}: {:?}", e.name, sc);
    }
    assert_eq!((test_block_start(5), test_block_start(1), test_block_start(0)), (4, 1, 0));

    // Labels in columns 20..=60 only (scribbles, a frame labelled in part): the test block is
    // the right fifth of those columns, so every model still gets test scores.
    let mut part = frame.clone();
    for (i, m) in part.mask.iter_mut().enumerate() {
        if !(20..=60).contains(&(i % part.width)) {
            *m = MASK_IGNORE;
        }
    }
    assert_eq!(labelled_test_block_start(&part.mask, part.width), 20 + test_block_start(41));
    assert_eq!(labelled_test_block_start(&frame.mask, frame.width), start, "a full frame: its right fifth");
    let bundle = train_bundle(std::slice::from_ref(&part), &cfg, vec!["one crop".into()]).unwrap();
    for e in &bundle.entries {
        let sc = e.test_scores.unwrap_or_else(|| panic!("{} has no test scores", e.name));
        assert!(sc.confusion().scored() > 0, "{}", e.name);
    }
}

#[test]
fn frame_adapter_aligns_depth_and_skips_unlabelled_frames() {
    let s = setup();
    let g = Generator::new(&Scenario::by_name("red-clean").unwrap(), 1);
    let mut a = FrameAdapter::new(&g.description()).unwrap();
    let l = a.labelled(&s.train_frame, "r").unwrap().unwrap();
    assert_eq!((l.width, l.height, l.recording.as_str()), (W, H, "r"));
    assert_eq!(&l.mask, s.train_frame.mask.as_ref().unwrap());
    assert_eq!(l.color, s.train_frame.color);
    assert_eq!(l.depth.as_deref(), Some(&aligned_depth(&s.train_frame)[..]));
    let mut unlabelled = s.train_frame.clone();
    unlabelled.mask = None;
    assert!(a.labelled(&unlabelled, "r").unwrap().is_none());
    let mut short = s.train_frame.clone();
    short.mask.as_mut().unwrap().truncate(10);
    assert!(matches!(a.labelled(&short, "r"), Err(ClassifyError::Length { .. })));
}

/// A small photo folder: `p.png` + `p.mask.png` (viewable 0/255 with 128 ignore), `q.jpg`-free
/// `q.png` + `q.mask.png` in brickseg's 0/1/255 values, and `q.depth.png` with the folder's
/// capture TOML.
#[test]
fn photo_folders_read_both_mask_conventions_and_depth_with_its_camera() {
    use brickseg::capture::images::{
        write_folder_description, write_grey_png, write_mask_png, write_rgb_png,
    };
    use brickseg::classify::train::labelled_photos;
    use brickseg::frame::{Extrinsics, Intrinsics, PixelFormat, StreamDescription};
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (6u32, 4u32);
    let n = (w * h) as usize;
    let color: Vec<u8> = (0..n * 3).map(|i| (i * 7 % 256) as u8).collect();
    let mask: Vec<u8> = (0..n).map(|i| [0u8, 1, 255][i % 3]).collect();
    write_rgb_png(&dir.path().join("p.png"), &color, w, h).unwrap();
    write_mask_png(&dir.path().join("p.mask.png"), &mask, w, h).unwrap();
    write_rgb_png(&dir.path().join("q.png"), &color, w, h).unwrap();
    write_grey_png(&dir.path().join("q.mask.png"), &mask, w, h).unwrap();
    std::fs::write(dir.path().join("notes.txt"), "ignored").unwrap();
    // Without depth files no camera description is needed.
    let frames = labelled_photos(dir.path()).unwrap();
    assert_eq!(frames.len(), 2);
    for f in &frames {
        assert_eq!(
            (f.width, f.height, &f.color, &f.mask, &f.depth),
            (6, 4, &color, &mask, &None),
            "{}",
            f.name
        );
    }
    assert_eq!((frames[0].name.as_str(), frames[1].name.as_str()), ("p", "q"));
    assert_eq!(frames[0].recording, frames[1].recording);

    // A depth file needs the camera: refused without a TOML, read with one.
    let depth: Vec<u16> = (0..n as u16).map(|i| 1500 + i).collect();
    let img = brickseg::capture::images::DepthImage { width: w, height: h, data: depth.clone() };
    brickseg::capture::images::write_depth_image(&dir.path().join("q.depth.png"), &img).unwrap();
    let e = labelled_photos(dir.path()).unwrap_err().to_string();
    assert!(e.contains("depth files") && e.contains("0 .toml"), "{e}");
    let i = Intrinsics::pinhole(w, h, 5.0, 5.0, 2.5, 1.5);
    let desc = StreamDescription::bare(i, i, PixelFormat::Rgb8, Extrinsics::IDENTITY, 250.0);
    write_folder_description(&desc, dir.path()).unwrap();
    let frames = labelled_photos(dir.path()).unwrap();
    assert_eq!(frames[0].depth, None);
    assert_eq!(frames[1].depth.as_deref(), Some(&depth[..]));
    assert_eq!((frames[1].depth_units_um, frames[1].intrinsics.width), (250.0, 6));

    // A photo of another size than the camera's intrinsics is refused, naming it.
    write_rgb_png(&dir.path().join("q.png"), &color[..5 * 4 * 3], 5, 4).unwrap();
    write_mask_png(&dir.path().join("q.mask.png"), &mask[..20], 5, 4).unwrap();
    let img = brickseg::capture::images::DepthImage { width: 5, height: 4, data: depth[..20].to_vec() };
    brickseg::capture::images::write_depth_image(&dir.path().join("q.depth.png"), &img).unwrap();
    let e = labelled_photos(dir.path()).unwrap_err().to_string();
    assert!(e.contains("q.png") && e.contains("5x4") && e.contains("6x4"), "{e}");

    // Two photos of one stem.
    write_rgb_png(&dir.path().join("p.PNG"), &color, w, h).unwrap();
    let e = labelled_photos(dir.path()).unwrap_err().to_string();
    assert!(e.contains("\"p\"") && e.contains("more than one"), "{e}");
}

/// A folder still being labelled: photos without a mask are refused by default and, asked to,
/// left out and named; a folder with no mask at all is refused either way.
#[test]
fn a_folder_being_labelled_trains_on_its_labelled_photos_only_when_asked() {
    use brickseg::capture::images::{write_mask_png, write_rgb_png};
    use brickseg::classify::train::{labelled_photos, labelled_photos_in};
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (6u32, 4u32);
    let color = vec![120u8; (w * h * 3) as usize];
    for name in ["a", "b", "c"] {
        write_rgb_png(&dir.path().join(format!("{name}.png")), &color, w, h).unwrap();
    }
    let e = labelled_photos(dir.path()).unwrap_err().to_string();
    assert!(e.contains("a.png") && e.contains("no mask"), "{e}");
    let e = labelled_photos_in(dir.path(), None, true).unwrap_err().to_string();
    assert!(e.contains("3 photos") && e.contains("none has"), "{e}");
    write_mask_png(&dir.path().join("b.mask.png"), &[0u8; 24], w, h).unwrap();
    let (frames, skipped) = labelled_photos_in(dir.path(), None, true).unwrap();
    assert_eq!(frames.iter().map(|f| f.name.as_str()).collect::<Vec<_>>(), ["b"]);
    assert_eq!(skipped, ["a", "c"]);
    assert!(labelled_photos(dir.path()).is_err(), "the default still refuses a photo without a mask");
}

/// The shipped bundle carries the daemon's table, current for its models; a model changed
/// after training makes the cache stale, and the table is compiled afresh from the new model.
#[test]
fn the_shipped_bundle_caches_the_daemons_lut_and_a_stale_cache_is_detected() {
    use brickseg::classify::bundle::LutOrigin;
    use brickseg::classify::stage::DAEMON_RGB_BITS;
    let path = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-color.json"));
    let bundle = Bundle::load(path).unwrap();
    assert_eq!(bundle.version, brickseg::classify::bundle::BUNDLE_VERSION);
    let names: Vec<&str> = bundle.entries.iter().map(|e| e.name.as_str()).collect();
    let spec = LutSpec { rgb_bits: DAEMON_RGB_BITS, extra: None };
    let (cached, origin) = bundle.lut_with_origin(spec, &names, path).unwrap();
    assert_eq!(origin, LutOrigin::Cached);
    let refs: Vec<&Classifier> = bundle.entries.iter().map(|e| &e.classifier).collect();
    let compiled = Lut::compile(&refs, spec).unwrap();
    assert!(cached == compiled, "the cached table differs from a fresh compile");

    let mut edited = bundle.clone();
    let qda = edited.entries.iter_mut().find(|e| e.name == "qda").unwrap();
    qda.classifier.standardiser.mean[1] += 40.0;
    let (fresh, origin) = edited.lut_with_origin(spec, &names, path).unwrap();
    assert_eq!(origin, LutOrigin::Stale);
    let refs: Vec<&Classifier> = edited.entries.iter().map(|e| &e.classifier).collect();
    assert!(fresh == Lut::compile(&refs, spec).unwrap());
    assert!(fresh != cached, "moving QDA's mean changes some cells");
}

#[test]
fn a_refit_learns_what_only_the_held_out_block_shows_and_keeps_the_first_scores() {
    // One labelled photo: red brick and grey mortar everywhere, and an orange mortar (a stained
    // joint, nearer the bricks' colour than the grey) only in the right fifth, the test block.
    // The first fit never sees it; the refit, on every labelled pixel, does.
    let (w, h) = (100usize, 40usize);
    let mut color = Vec::with_capacity(w * h * 3);
    let mut mask = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let joint = y % 10 < 3 || x % 25 < 3;
            let (rgb, m) = match (joint, x >= 80) {
                (false, _) => ([200u8, 60, 40], 1u8),
                (true, false) => ([180, 180, 180], 0),
                (true, true) => ([235, 110, 70], 0),
            };
            color.extend_from_slice(&rgb);
            mask.push(m);
        }
    }
    let frame = LabelledFrame {
        recording: "one photo".into(),
        name: "wall".into(),
        width: w,
        height: h,
        color,
        mask,
        depth: None,
        depth_units_um: DEPTH_UNITS_UM as f32,
        intrinsics: brickseg::frame::Intrinsics::pinhole(w as u32, h as u32, 60.0, 60.0, 50.0, 20.0),
    };
    assert_eq!(test_block_start(w), 80);
    let mut cfg = TrainConfig::paper(false);
    cfg.augment = false;
    let first = train_bundle(std::slice::from_ref(&frame), &cfg, vec![]).unwrap();
    cfg.refit = true;
    let refit = train_bundle(std::slice::from_ref(&frame), &cfg, vec![]).unwrap();
    assert!(refit.training.sampling.contains("refit"), "{}", refit.training.sampling);
    let orange: Vec<usize> = (0..w * h).filter(|&i| frame.color[3 * i] == 235).collect();
    let mortar_share = |c: &Classifier| {
        let m = segment(c, &frame).unwrap();
        orange.iter().filter(|&&i| m[i] == 0).count() as f64 / orange.len() as f64
    };
    let mut learned = Vec::new();
    for (a, b) in first.entries.iter().zip(&refit.entries) {
        // The scores are the first fit's, on the held-out block, which it never saw.
        let (sa, sb) = (a.test_scores.unwrap(), b.test_scores.unwrap());
        if !matches!(a.classifier.kind(), ModelKind::DecisionTree | ModelKind::RandomForest) {
            assert_eq!(sa, sb, "{}", a.name);
        }
        let (before, after) = (mortar_share(&a.classifier), mortar_share(&b.classifier));
        eprintln!("{}: orange mortar called mortar {before:.2} -> {after:.2}", a.name);
        if after > 0.9 && before < 0.5 {
            learned.push(a.name.as_str());
        }
    }
    assert_eq!(learned.len(), 7, "models that learned the orange mortar from the refit: {learned:?}");
}
