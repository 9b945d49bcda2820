//! From labelled frames to a scored bundle: the library side of `brickseg train` (issue 4,
//! "Training and evaluation").
//!
//! Steps, all seeded: the 4:1 split per recording ([`data::split_per_recording`]); each training
//! frame plus its augmentations ([`data::default_augmentations`], paper: flips, contrast,
//! brightness); per model, its domain's features of every such frame and a pixel sample of
//! each ([`data::sample_pixels`]), capped at `max_rows` for the model (linfa's SVM builds a dense
//! N x N kernel, rust-crates.md 1.3); training; then every test frame segmented by the exact
//! model and scored with postprocess's metrics (pixels without features, e.g. no depth, left
//! out as ignore).

use std::path::Path;
use std::time::Instant;

use rand::seq::SliceRandom;

use super::bundle::{Bundle, BundleEntry, Scores, TrainingMeta};
use super::data::{self, SampleOptions};
use super::features::{DepthInput, FeatureDomain, extract};
use super::model::{Classifier, ModelKind, PixelModel, TrainParams, TrainingSet};
use super::{ClassifyError, Result};
use crate::capture::images;
use crate::frame::{Frame, Intrinsics, MASK_BRICK, MASK_IGNORE, MASK_MORTAR, PixelFormat, StreamDescription};
use crate::pixel::yuyv_to_rgb;
use crate::preprocess::align::{AlignMode, Aligner};
use crate::preprocess::normalise::{ColourInput, FrameNormaliser};
use crate::score::{Confusion, MetricsOptions, confusion};

/// One labelled frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledFrame {
    /// Which recording it belongs to (the split is 4:1 within each).
    pub recording: String,
    /// This frame in messages and output file names: a photo's stem, `frame-000003` for the
    /// fourth frame of a capture or synthetic recording.
    pub name: String,
    pub width: usize,
    pub height: usize,
    /// RGB8.
    pub color: Vec<u8>,
    /// 1 brick, 0 mortar, 255 ignore.
    pub mask: Vec<u8>,
    /// Z16 depth aligned to colour, when there is depth.
    pub depth: Option<Vec<u16>>,
    pub depth_units_um: f32,
    /// Intrinsics of the colour grid (for the wall-plane fit).
    pub intrinsics: Intrinsics,
}

impl LabelledFrame {
    fn depth_input(&self) -> Option<DepthInput<'_>> {
        self.depth.as_deref().map(|d| DepthInput {
            depth: d,
            units_um: self.depth_units_um,
            intrinsics: &self.intrinsics,
        })
    }
}

/// What to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainConfig {
    /// Each model and its domain; [`TrainConfig::paper`] gives Table 1's.
    pub models: Vec<(ModelKind, FeatureDomain)>,
    pub params: TrainParams,
    pub sample: SampleOptions,
    /// Apply the paper's augmentation to training frames.
    pub augment: bool,
    /// Most training rows per model (a random subset above it); the SVM is the one that needs it.
    pub max_rows: usize,
    pub seed: u64,
    /// How the models see colour: frames (training and test) are normalised after augmentation,
    /// as the classify stage normalises each frame before its tables.
    pub colour: ColourInput,
    /// After a model is scored on the test frames (or blocks), train it again on every labelled
    /// pixel, the test side included, and keep that one with the first fit's scores. For a
    /// single labelled frame the test block is a fifth of what a person labelled, often the
    /// only place a shadow or a stain shows: the fusion weights still come from held-out
    /// pixels, the models learn from all of them.
    pub refit: bool,
}

impl TrainConfig {
    /// Table 1's models and domains; `depth` false swaps HSV-D for HSV (colour-only bundles for
    /// photos). 3000 rows per model (a few thousand keeps the SVM near a second,
    /// rust-crates.md 1.2).
    pub fn paper(depth: bool) -> TrainConfig {
        let models = ModelKind::ALL
            .into_iter()
            .map(|k| {
                let d = match k.paper_domain() {
                    FeatureDomain::HsvD(_) if !depth => FeatureDomain::Hsv,
                    d => d,
                };
                (k, d)
            })
            .collect();
        TrainConfig {
            models,
            params: TrainParams::default(),
            sample: SampleOptions { max_per_image: 2000, balance: data::ClassBalance::Equal },
            augment: true,
            max_rows: 3000,
            seed: 0x6272_6963_6b73,
            colour: ColourInput::Absolute,
            refit: false,
        }
    }
}

/// The exact mask of one frame: 0/1, and 255 where the domain's features are undefined.
pub fn segment(c: &Classifier, frame: &LabelledFrame) -> Result<Vec<u8>> {
    let f = extract(c.domain, frame.width, frame.height, &frame.color, frame.depth_input())?;
    let mut out = vec![0u8; frame.width * frame.height];
    c.predict(&f.data, &mut out)?;
    for (o, &ok) in out.iter_mut().zip(&f.valid) {
        if !ok {
            *o = MASK_IGNORE;
        }
    }
    Ok(out)
}

/// Scores a mask of [`segment`] against the frame's ground truth (255s of either left out).
pub fn score(mask: &[u8], frame: &LabelledFrame) -> Result<Confusion> {
    score_with_band(mask, frame, 0)
}

/// [`score`], leaving out also the pixels within `band` px (Chebyshev) of a brick/mortar boundary
/// of the ground truth (`MetricsOptions::boundary_tolerance_px`): hand-drawn masks of real photos
/// are good to a pixel or two at edges.
pub fn score_with_band(mask: &[u8], frame: &LabelledFrame, band: usize) -> Result<Confusion> {
    let ignore: Vec<u8> = mask.iter().map(|&m| if m == MASK_IGNORE { MASK_IGNORE } else { 0 }).collect();
    let pred: Vec<u8> = mask.iter().map(|&m| if m == MASK_IGNORE { 0 } else { m }).collect();
    let opts = MetricsOptions { ignore: Some(&ignore), boundary_tolerance_px: band };
    confusion(frame.width, frame.height, &pred, &frame.mask, &opts).map_err(|e| {
        ClassifyError::InvalidParameter {
            what: format!("scoring a frame of recording {:?}", frame.recording),
            message: e.to_string(),
        }
    })
}

/// Refuses a model that needs depth on a frame without it, naming both.
pub fn require_depth(model: &str, domain: FeatureDomain, frame: &LabelledFrame) -> Result<()> {
    if domain.needs_depth() && frame.depth.is_none() {
        return Err(ClassifyError::FrameWithoutDepth {
            frame: format!("{} ({})", frame.name, frame.recording),
            model: model.to_string(),
            domain: domain.name().to_string(),
        });
    }
    Ok(())
}

/// Trains and scores every model of `cfg` on `frames`; `sources` names them in the metadata.
pub fn train_bundle(frames: &[LabelledFrame], cfg: &TrainConfig, sources: Vec<String>) -> Result<Bundle> {
    train_bundle_with_progress(frames, cfg, sources, &mut |_, _, _| {})
}

/// [`train_bundle`], calling `progress(done, total, model)` before each model is trained and
/// `progress(total, total, "")` at the end (for a progress bar).
pub fn train_bundle_with_progress(
    frames: &[LabelledFrame],
    cfg: &TrainConfig,
    sources: Vec<String>,
    progress: &mut dyn FnMut(usize, usize, &str),
) -> Result<Bundle> {
    if frames.is_empty() {
        return Err(ClassifyError::EmptyTrainingSet);
    }
    for &(kind, domain) in &cfg.models {
        for f in frames {
            require_depth(kind.name(), domain, f)?;
        }
    }
    let names: Vec<&str> = frames.iter().map(|f| f.recording.as_str()).collect();
    let (train_idx, mut test_idx) = data::split_per_recording(&names, cfg.seed);
    // With no frame to spare for testing (every recording a single frame: one labelled photo of
    // a wall), every frame lends its right fifth to the test side instead: a block, not random
    // pixels, which would sit beside training pixels and score them twice.
    let blocks = test_idx.is_empty();
    if blocks {
        test_idx.clone_from(&train_idx);
        tracing::info!(
            frames = frames.len(),
            "no recording has a frame to spare for testing: the right fifth of each frame's labelled columns is held out"
        );
    }
    let mut normaliser = FrameNormaliser::new();
    let mut colour = |f: &mut LabelledFrame| -> Result<()> {
        if cfg.colour == ColourInput::FrameNormalised {
            normaliser.normalise_in_place(&mut f.color).map_err(|e| ClassifyError::InvalidParameter {
                what: format!("normalising frame {} of {}", f.name, f.recording),
                message: e.to_string(),
            })?;
        }
        Ok(())
    };
    // Augmented training frames.
    let mut prepare = |indices: &[usize], hold_out: bool| -> Result<Vec<LabelledFrame>> {
        let mut out = Vec::new();
        for &i in indices {
            let augs = if cfg.augment { data::default_augmentations(i, cfg.seed) } else { vec![None] };
            for aug in augs {
                let mut f = frames[i].clone();
                if hold_out {
                    // Before augmenting, so a flipped copy leaves out the same pixels.
                    hold_out_block(&mut f, true);
                }
                if let Some(a) = aug {
                    data::augment(a, f.width, f.height, &mut f.color, &mut f.mask, f.depth.as_deref_mut())?;
                }
                colour(&mut f)?;
                out.push(f);
            }
        }
        Ok(out)
    };
    let train_frames = prepare(&train_idx, blocks)?;
    // The refit sees every frame whole: with blocks the test frames are the training frames.
    let refit_frames = if cfg.refit {
        let mut all = train_idx.clone();
        if !blocks {
            all.extend_from_slice(&test_idx);
            all.sort_unstable();
        }
        Some(prepare(&all, false)?)
    } else {
        None
    };
    let mut test_frames = Vec::with_capacity(test_idx.len());
    for &i in &test_idx {
        let mut f = frames[i].clone();
        if blocks {
            hold_out_block(&mut f, false);
        }
        colour(&mut f)?;
        test_frames.push(f);
    }
    let mut entries = Vec::new();
    for (m, &(kind, domain)) in cfg.models.iter().enumerate() {
        progress(m, cfg.models.len(), kind.name());
        let mut rng = data::rng(cfg.seed.wrapping_add(m as u64));
        let set = training_rows(&train_frames, domain, cfg, &mut rng)?;
        let train_rows = set.class_counts();
        let t = Instant::now();
        let mut classifier = Classifier::train(kind, domain, &set, &cfg.params, cfg.seed)?;
        let mut train_seconds = t.elapsed().as_secs_f64();
        let mut total = Confusion::default();
        for f in &test_frames {
            total.add(&score(&segment(&classifier, f)?, f)?);
        }
        let test_scores = (!test_frames.is_empty()).then(|| Scores::from_confusion(&total));
        let train_rows = match &refit_frames {
            Some(all) => {
                let set = training_rows(all, domain, cfg, &mut rng)?;
                let t = Instant::now();
                classifier = Classifier::train(kind, domain, &set, &cfg.params, cfg.seed)?;
                train_seconds += t.elapsed().as_secs_f64();
                set.class_counts()
            }
            None => train_rows,
        };
        tracing::info!(
            model = kind.name(),
            domain = domain.name(),
            rows = train_rows.0 + train_rows.1,
            train_seconds,
            refit = cfg.refit,
            "trained"
        );
        let name = if cfg.models.iter().filter(|(k, _)| *k == kind).count() > 1 {
            format!("{}-{}", kind.name(), domain.name())
        } else {
            kind.name().to_string()
        };
        entries.push(BundleEntry { name, classifier, train_rows, train_seconds, test_scores });
    }
    progress(cfg.models.len(), cfg.models.len(), "");
    let mut bundle = Bundle::new(
        TrainingMeta {
            sources,
            seed: cfg.seed,
            params: cfg.params,
            sampling: format!(
                "{:?}, at most {} pixels per frame, {} rows per model, augmentation {}{}{}",
                cfg.sample.balance,
                cfg.sample.max_per_image,
                cfg.max_rows,
                if cfg.augment { "on (flip, contrast, brightness)" } else { "off" },
                if blocks {
                    "; tested on the right fifth of each frame's labelled columns, trained on the rest"
                } else {
                    ""
                },
                if cfg.refit { "; then refit on every labelled pixel, test side included" } else { "" }
            ),
            train_frames: train_idx.len(),
            test_frames: test_idx.len(),
            brickseg_version: env!("CARGO_PKG_VERSION").into(),
        },
        entries,
    );
    bundle.colour = cfg.colour;
    Ok(bundle)
}

/// One model's training rows from `frames`: each frame's pixels drawn as `cfg.sample` says, then
/// at most `cfg.max_rows` of them at random.
fn training_rows(
    frames: &[LabelledFrame],
    domain: FeatureDomain,
    cfg: &TrainConfig,
    rng: &mut rand_xoshiro::Xoshiro256PlusPlus,
) -> Result<TrainingSet> {
    let mut set = TrainingSet::new(domain.dim());
    for f in frames {
        let feats = extract(domain, f.width, f.height, &f.color, f.depth_input())?;
        data::sample_pixels(&feats, &f.mask, &cfg.sample, rng, &mut set)?;
    }
    if set.is_empty() {
        // Equal balance takes nothing from a frame that lacks a class: say which is missing.
        let brick: usize = frames.iter().map(|f| f.mask.iter().filter(|&&m| m == MASK_BRICK).count()).sum();
        let mortar: usize = frames.iter().map(|f| f.mask.iter().filter(|&&m| m == MASK_MORTAR).count()).sum();
        return Err(match (brick, mortar) {
            (b, 0) if b > 0 => ClassifyError::OneClass { class: "brick", count: b },
            (0, m) if m > 0 => ClassifyError::OneClass { class: "mortar", count: m },
            _ => ClassifyError::EmptyTrainingSet,
        });
    }
    if set.len() > cfg.max_rows {
        let mut idx: Vec<usize> = (0..set.len()).collect();
        idx.shuffle(rng);
        idx.truncate(cfg.max_rows);
        idx.sort_unstable();
        let mut sub = TrainingSet::new(set.dim);
        for i in idx {
            sub.x.extend_from_slice(&set.x[i * set.dim..(i + 1) * set.dim]);
            sub.y.push(set.y[i]);
        }
        set = sub;
    }
    Ok(set)
}

/// Where a frame is split into a training and a test block: the first column of the test block,
/// the right fifth of the frame (at least one column, none of a one-column frame).
pub fn test_block_start(width: usize) -> usize {
    width - (width / 5).max(1).min(width.saturating_sub(1))
}

/// The first column of a single labelled frame's test block: the right fifth
/// ([`test_block_start`]) of the columns its labels span, so scribbles or a partly labelled
/// frame (all labels in the left half, say) still leave labels on both sides. A fully labelled
/// frame's block is the frame's right fifth.
pub fn labelled_test_block_start(mask: &[u8], width: usize) -> usize {
    let mut span: Option<(usize, usize)> = None;
    for row in mask.chunks_exact(width.max(1)) {
        if let (Some(a), Some(b)) =
            (row.iter().position(|&m| m != MASK_IGNORE), row.iter().rposition(|&m| m != MASK_IGNORE))
        {
            span = Some(span.map_or((a, b), |(x0, x1)| (x0.min(a), x1.max(b))));
        }
    }
    match span {
        Some((x0, x1)) => x0 + test_block_start(x1 - x0 + 1),
        None => test_block_start(width),
    }
}

/// Leaves out (as ignore) the test block of `f` when `train`, everything else when not.
fn hold_out_block(f: &mut LabelledFrame, train: bool) {
    let start = labelled_test_block_start(&f.mask, f.width);
    for row in f.mask.chunks_exact_mut(f.width) {
        let (left, right) = row.split_at_mut(start);
        let out = if train { right } else { left };
        out.fill(MASK_IGNORE);
    }
}

/// The intrinsics of depth aligned in library mode: the colour grid without its distortion,
/// because librealsense's SSE path ignores the colour stream's inverse Brown-Conrady
/// coefficients (reference/README.md, "Align", step 5). The preprocess stage deprojects its
/// aligned depth through the same, so training and the daemon fit the same wall plane.
pub fn aligned_grid(color: &Intrinsics) -> Intrinsics {
    Intrinsics { model: crate::frame::DistortionModel::None, ..*color }
}

/// Turns frames of one session (a capture or a generator) into [`LabelledFrame`]s: colour to
/// RGB8 (YUYV through preprocess's librealsense formula), depth aligned to colour through
/// preprocess's aligner (library mode), the colour intrinsics for the plane fit.
pub struct FrameAdapter {
    description: StreamDescription,
    aligner: Option<Aligner>,
}

impl FrameAdapter {
    pub fn new(description: &StreamDescription) -> Result<FrameAdapter> {
        description
            .validate()
            .map_err(|m| ClassifyError::InvalidParameter { what: "stream description".into(), message: m })?;
        let d = description;
        let aligner = Aligner::new(
            &d.depth_intrinsics,
            &d.color_intrinsics,
            &d.depth_to_color,
            d.depth_scale_m(),
            AlignMode::Library,
        )?;
        Ok(FrameAdapter { description: description.clone(), aligner: Some(aligner) })
    }

    /// The labelled frame, or `None` when the frame carries no ground truth.
    pub fn labelled(&mut self, frame: &Frame, recording: &str) -> Result<Option<LabelledFrame>> {
        let Some(mask) = &frame.mask else { return Ok(None) };
        let d = &self.description;
        let (w, h) = (d.color.width as usize, d.color.height as usize);
        let color = match d.color.format {
            PixelFormat::Rgb8 => frame.color.clone(),
            PixelFormat::Yuyv => {
                let mut rgb = vec![0u8; w * h * 3];
                yuyv_to_rgb(&frame.color, w, h, &mut rgb)?;
                rgb
            }
            PixelFormat::Z16 => {
                return Err(ClassifyError::InvalidParameter {
                    what: "colour stream".into(),
                    message: "format is Z16".into(),
                });
            }
        };
        if mask.len() != w * h {
            return Err(ClassifyError::Length {
                what: format!("mask of frame {}", frame.counter),
                expected: w * h,
                got: mask.len(),
            });
        }
        let depth = match (&mut self.aligner, frame.depth.is_empty()) {
            (Some(a), false) => {
                let mut out = vec![0u16; w * h];
                a.depth_to_color(&frame.depth, &mut out)?;
                Some(out)
            }
            _ => None,
        };
        Ok(Some(LabelledFrame {
            recording: recording.to_string(),
            name: format!("frame-{:06}", frame.counter),
            width: w,
            height: h,
            color,
            mask: mask.clone(),
            depth,
            depth_units_um: d.depth_units_um,
            intrinsics: aligned_grid(&d.color_intrinsics),
        }))
    }
}

/// The labelled photos of a folder (`brickseg train/eval --images DIR`): each
/// `<stem>.png|.jpg|.jpeg` with its `<stem>.mask.png` ([`images::read_photo_mask`]: 0/1 or
/// 0/255, same size as the photo) and, optionally, `<stem>.depth.png` (16-bit Z16 aligned to
/// the photo). Depth needs the camera it came from: a folder with depth files must hold the
/// capture-folder TOML of `capture import` ([`images::FolderDescription`]), whose colour
/// intrinsics (the photo size) and depth units are used. All photos of the folder are one
/// recording (the 4:1 split runs over them). A photo without a mask is an error naming it.
pub fn labelled_photos(dir: &Path) -> Result<Vec<LabelledFrame>> {
    labelled_photos_with_masks(dir, None)
}

/// [`labelled_photos`], with each photo's `<stem>.mask.png` read from `masks` instead of beside
/// it when given (a read-only photo set whose labels live elsewhere, as `../shared/real-photos`
/// and its `labels/`). A photo without a mask there is an error naming the file looked for.
pub fn labelled_photos_with_masks(dir: &Path, masks: Option<&Path>) -> Result<Vec<LabelledFrame>> {
    Ok(labelled_photos_in(dir, masks, false)?.0)
}

/// [`labelled_photos_with_masks`]; with `skip_unlabelled`, a photo without a mask is left out
/// (a folder being labelled with `brickseg label`: the frames labelled so far) and named in the
/// second list, and only a folder with no mask at all is an error.
pub fn labelled_photos_in(
    dir: &Path,
    masks: Option<&Path>,
    skip_unlabelled: bool,
) -> Result<(Vec<LabelledFrame>, Vec<String>)> {
    let mut files = images::list_photos(dir)?;
    let mut skipped = Vec::new();
    if let Some(masks) = masks {
        for f in &mut files {
            let m = masks.join(format!("{}{}", f.stem, images::PHOTO_MASK_SUFFIX));
            if m.is_file() {
                f.mask = Some(m);
            } else if !skip_unlabelled {
                return Err(ClassifyError::Photo {
                    path: f.photo.clone(),
                    problem: format!("has no mask in the masks folder: expected {}", m.display()),
                });
            }
        }
    }
    if skip_unlabelled {
        let before = files.len();
        files.retain(|f| {
            if f.mask.is_none() {
                skipped.push(f.stem.clone());
            }
            f.mask.is_some()
        });
        if files.is_empty() && before > 0 {
            return Err(ClassifyError::Photo {
                path: dir.to_path_buf(),
                problem: format!("has {before} photos and none has a <name>.mask.png yet"),
            });
        }
    }
    if files.is_empty() {
        return Err(ClassifyError::Photo {
            path: dir.to_path_buf(),
            problem: "holds no photos (<name>.png/.jpg/.jpeg with <name>.mask.png)".into(),
        });
    }
    let camera = if files.iter().any(|f| f.depth.is_some()) { Some(photo_camera(dir)?) } else { None };
    let recording = dir.display().to_string();
    let mut frames = Vec::with_capacity(files.len());
    for f in files {
        let mask_path = f.mask.as_ref().ok_or_else(|| ClassifyError::Photo {
            path: f.photo.clone(),
            problem: format!("has no mask: expected {}{}", f.stem, images::PHOTO_MASK_SUFFIX),
        })?;
        let (w, h, color) = images::read_photo(&f.photo)?;
        let mask = images::read_photo_mask(mask_path, w, h)?;
        let (depth, units, intrinsics) = match (&f.depth, &camera) {
            (Some(p), Some(desc)) => {
                let i = desc.color_intrinsics;
                if (i.width, i.height) != (w, h) {
                    return Err(ClassifyError::Photo {
                        path: f.photo.clone(),
                        problem: format!(
                            "is {w}x{h} but the folder's camera description has {}x{} colour intrinsics",
                            i.width, i.height
                        ),
                    });
                }
                (Some(images::read_photo_depth(p, w, h)?), desc.depth_units_um, i)
            }
            _ => {
                let d = StreamDescription::photo(w, h);
                (None, d.depth_units_um, d.color_intrinsics)
            }
        };
        frames.push(LabelledFrame {
            recording: recording.clone(),
            name: f.stem,
            width: w as usize,
            height: h as usize,
            color,
            mask,
            depth,
            depth_units_um: units,
            intrinsics,
        });
    }
    Ok((frames, skipped))
}

fn photo_camera(dir: &Path) -> Result<StreamDescription> {
    let mut tomls = Vec::new();
    let io = |e: std::io::Error| ClassifyError::Photo { path: dir.to_path_buf(), problem: e.to_string() };
    for e in std::fs::read_dir(dir).map_err(io)? {
        let p = e.map_err(io)?.path();
        if p.extension().is_some_and(|x| x == "toml") {
            tomls.push(p);
        }
    }
    tomls.sort();
    let [path] = tomls.as_slice() else {
        return Err(ClassifyError::Photo {
            path: dir.to_path_buf(),
            problem: format!(
                "has depth files but {} .toml camera descriptions (one is needed: the capture-folder TOML of `capture import`, for the depth units and the intrinsics)",
                tomls.len()
            ),
        });
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| ClassifyError::Photo { path: path.clone(), problem: e.to_string() })?;
    Ok(images::parse_folder_description(&text, path)?)
}
