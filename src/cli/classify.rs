//! `brickseg train` and `brickseg eval`: the seven classic classifiers (src/classify/) on labelled
//! frames from capture files (frames with a ground-truth mask) or from the synthetic generator.
//!
//! Sources: `--capture FILE` (one recording per file; frames without a mask are skipped),
//! `--synth SCENARIO[:SEED[:FRAMES]]` (default seed 1, 5 frames, taken 30 frames apart so the
//! wall moves between them; each spec is one recording) and `--images DIR`, a folder of plain
//! photos (one recording): `<name>.png|.jpg|.jpeg` labelled by `<name>.mask.png` (8-bit grey,
//! 0 mortar and 1 or 255 brick; with 1s, 255 is ignore, without, 128 is; same size as the
//! photo), with an optional `<name>.depth.png` (16-bit Z16 aligned to the photo, which needs
//! the folder's capture TOML for units and intrinsics). Photos without depth take colour-only
//! models: `train` trains them when no frame has depth, and both commands refuse a depth model
//! on a frame without depth, naming both.
//!
//! The default bundle with depth: `brickseg train --synth red-clean --synth shadow --synth
//! multicolor --synth dirty-mortar --out models.json`; add `--no-depth` for a colour-only one.
//! `train` also compiles the daemon's lookup table into a colour-only bundle (the bundle's
//! `luts` cache), so the daemon starts without compiling it.
//!
//! `eval` adds the fusion to Table 1 for a colour-only bundle: the daemon's own stages
//! (src/segment.rs) with the settings of `--config`. `eval --overlays DIR` writes, per frame,
//! `<frame>.<model>.overlay.png` and `<frame>.fused.overlay.png`: the photo with the predicted
//! brick tinted green and mortar blue, brick called mortar (the dangerous error) solid red and
//! mortar called brick solid yellow (`brickseg::segment::error_overlay`).
//!
//! Progress bars go to stderr and only when it is a terminal.

use std::path::PathBuf;
use std::time::Instant;

use std::collections::HashMap;
use std::io::IsTerminal;

use anyhow::{Context, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use brickseg::capture::CaptureReader;
use brickseg::capture::images::write_rgb_png;
use brickseg::classify::bundle::{Bundle, Scores};
use brickseg::classify::data::ClassBalance;
use brickseg::classify::features::ExtraKind;
use brickseg::classify::stage::cache_daemon_tables;
use brickseg::classify::train::{
    FrameAdapter, LabelledFrame, TrainConfig, labelled_photos_in, require_depth, score_with_band, segment,
    train_bundle_with_progress,
};
use brickseg::config::Config;
use brickseg::frame::{Frame, StreamDescription};
use brickseg::postprocess::plausible::Implausible;
use brickseg::preprocess::normalise::{ColourInput, FrameNormaliser};
use brickseg::score::Confusion;
use brickseg::segment::{Segmenter, error_overlay};
use brickseg::stages::StageSettings;
use brickseg::synth::{Generator, SCENARIOS, Scenario};

/// Frames between two synthetic training frames (one second of session: the rig has moved
/// several centimetres, so the frames show different bricks).
pub(crate) const SYNTH_FRAME_STEP: u32 = 30;

/// Where labelled frames come from.
#[derive(Debug, Clone, Args)]
pub struct Sources {
    /// A capture file with ground-truth masks (repeatable; one recording each).
    #[arg(long = "capture", value_name = "FILE")]
    pub captures: Vec<PathBuf>,
    /// A synthetic recording, SCENARIO[:SEED[:FRAMES]] (repeatable).
    #[arg(long = "synth", value_name = "SPEC")]
    pub synth: Vec<String>,
    /// A folder of photos, each with its <name>.mask.png (repeatable; one recording each).
    #[arg(long = "images", value_name = "DIR")]
    pub images: Vec<PathBuf>,
    /// Read every --images folder's <name>.mask.png from this folder instead of beside the
    /// photos (a read-only photo set with its labels elsewhere, e.g. ../shared/real-photos/labels).
    #[arg(long = "masks-from", value_name = "DIR")]
    pub masks_from: Option<PathBuf>,
    /// Of --images folders: leave out photos without a mask (a folder still being labelled
    /// with `brickseg label`) instead of refusing them; each one left out is listed.
    #[arg(long)]
    pub labelled_only: bool,
}

/// `brickseg train`: train the seven classifiers and write a scored bundle.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub sources: Sources,
    /// Output bundle (JSON).
    #[arg(long, value_name = "FILE", required_unless_present = "proposals_only")]
    pub out: Option<PathBuf>,
    /// Colour-only models (HSV instead of HSV-D), for photos without depth.
    #[arg(long)]
    pub no_depth: bool,
    /// Skip the paper's augmentation (flips, contrast, brightness).
    #[arg(long)]
    pub no_augment: bool,
    /// How the models see colour: `absolute` (the camera's, the paper) or `frame-normalised`
    /// (each channel by the frame's own median and spread: colour relative to the wall in view).
    #[arg(long, value_name = "MODE", default_value = "absolute", value_parser = parse_colour)]
    pub colour: ColourInput,
    /// Pixels drawn per training frame.
    #[arg(long, default_value_t = 2000)]
    pub per_frame: usize,
    /// How they are drawn: `equal` (half brick, half mortar: the paper) or `natural` (uniformly
    /// over the labelled pixels, each class at its share of the wall).
    #[arg(long, value_name = "MODE", default_value = "equal", value_parser = parse_balance)]
    pub balance: ClassBalance,
    /// After scoring each model on the held-out frames or block, train it again on every
    /// labelled pixel (the held-out ones included) and keep its first scores: for one labelled
    /// frame of a wall, where the held-out fifth may be the only place a shadow shows.
    #[arg(long)]
    pub refit: bool,
    /// Most training rows per model (the SVM's kernel matrix is rows^2).
    #[arg(long, default_value_t = 3000)]
    pub max_rows: usize,
    /// Seed of the split, the sampling and the forest.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also score this UNet (ONNX, trained by `src/unet/train/train_unet.py`) on the same
    /// held-out frames, so the table compares all eight (it is not stored in the bundle).
    #[arg(long, value_name = "FILE")]
    pub unet: Option<PathBuf>,
    #[command(flatten)]
    pub auto: super::autolabel::AutoLabelArgs,
}

/// `brickseg eval`: score a bundle's classifiers on labelled frames (the paper's Table 1).
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub sources: Sources,
    /// The bundle to score.
    #[arg(long, value_name = "FILE")]
    pub models: PathBuf,
    /// Also write the table as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Also write the table as CSV.
    #[arg(long, value_name = "FILE")]
    pub csv: Option<PathBuf>,
    /// Write error overlays (Fig. 8 of the paper) per frame, model and fusion into this folder.
    #[arg(long, value_name = "DIR")]
    pub overlays: Option<PathBuf>,
    /// The daemon's config, for the fusion's postprocess, threshold and rectangle settings.
    #[arg(long, default_value = "config/brickseg.toml")]
    pub config: PathBuf,
    /// Also score this UNet (ONNX, `src/unet/train/`) as the eighth row, on frames of the size
    /// it was made for (848x480).
    #[arg(long, value_name = "FILE")]
    pub unet: Option<PathBuf>,
    /// Leave out the pixels within N px of a brick/mortar boundary of the ground truth
    /// (hand-drawn masks of real photos are good to 1-2 px at edges).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub boundary_band: usize,
    /// Print the fused result's scores frame by frame (and why a frame went out as the
    /// fail-safe), before the pooled table.
    #[arg(long)]
    pub per_frame: bool,
    /// Score the fusion (the daemon's stages) only, not each model exactly: quick, for
    /// comparing fusion settings.
    #[arg(long)]
    pub fused_only: bool,
    /// Score the joint geometry (centre lines, widths, recess, corridors) of `--synth`
    /// recordings against what synth drew, instead of the pixel table.
    #[arg(long)]
    pub geometry: bool,
    /// With --geometry: measure the geometry on the ground-truth mask instead of the fused one
    /// (the geometry's own error, without the classifiers').
    #[arg(long, requires = "geometry")]
    pub geometry_from_truth: bool,
}

/// A progress bar on stderr, hidden when stderr is not a terminal (tests, CI, logs); a
/// spinner when `len` is 0 (unknown).
pub(crate) fn progress_bar(len: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = if len == 0 { ProgressBar::new_spinner() } else { ProgressBar::new(len) };
    let style = if len == 0 {
        ProgressStyle::with_template("{prefix} {spinner} {pos} {msg} [{elapsed}]")
    } else {
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg} [{elapsed} < {eta}]")
    };
    if let Ok(style) = style {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(what.to_string());
    bar
}

/// `SCENARIO[:SEED[:FRAMES]]`: the scenario, its seed (1) and how many frames (5).
pub(crate) fn synth_spec(spec: &str) -> anyhow::Result<(Scenario, u64, u32)> {
    let mut parts = spec.split(':');
    let name = parts.next().unwrap_or_default();
    let scenario = Scenario::by_name(name)
        .with_context(|| format!("--synth {spec} (one of {})", SCENARIOS.join(", ")))?;
    let seed: u64 = parts
        .next()
        .map(str::parse)
        .transpose()
        .with_context(|| format!("--synth {spec}: seed"))?
        .unwrap_or(1);
    let frames: u32 = parts
        .next()
        .map(str::parse)
        .transpose()
        .with_context(|| format!("--synth {spec}: frame count"))?
        .unwrap_or(5);
    if parts.next().is_some() {
        bail!("--synth {spec}: expected SCENARIO[:SEED[:FRAMES]]");
    }
    Ok((scenario, seed, frames))
}

/// A synthetic recording as rendered: its description and raw frames (depth not aligned),
/// kept for what needs the daemon's own stages on them (eval's fusion of a depth bundle).
struct RawRecording {
    spec: String,
    description: StreamDescription,
    frames: Vec<Frame>,
}

fn synth_frames(
    spec: &str,
    out: &mut Vec<LabelledFrame>,
    raw: Option<&mut Vec<RawRecording>>,
) -> anyhow::Result<()> {
    let (scenario, seed, frames) = synth_spec(spec)?;
    let mut g = Generator::new(&scenario, seed);
    let description = g.description();
    let mut adapter = FrameAdapter::new(&description)?;
    let mut kept = Vec::new();
    let mut frame = Frame::default();
    for k in 0..frames {
        g.render(k * SYNTH_FRAME_STEP, &mut frame);
        out.extend(adapter.labelled(&frame, spec)?.map(|mut f| {
            f.name = format!("frame-{k:06}");
            f
        }));
        if raw.is_some() {
            kept.push(frame.clone());
        }
    }
    if let Some(raw) = raw {
        raw.push(RawRecording { spec: spec.to_string(), description, frames: kept });
    }
    Ok(())
}

/// The labelled frames of every source and a name per source; with `keep_raw`, also the
/// synthetic recordings' raw frames (captures can be read again, photos have no raw stream).
fn load(
    sources: &Sources,
    mut keep_raw: Option<&mut Vec<RawRecording>>,
) -> anyhow::Result<(Vec<LabelledFrame>, Vec<String>)> {
    let mut frames = Vec::new();
    let mut names = Vec::new();
    let n = sources.synth.len() + sources.captures.len() + sources.images.len();
    let bar = progress_bar(n as u64, "load");
    for spec in &sources.synth {
        bar.set_message(format!("synth {spec}"));
        bar.inc(1);
        let t = Instant::now();
        let before = frames.len();
        synth_frames(spec, &mut frames, keep_raw.as_deref_mut())?;
        bar.suspend(|| {
            println!("synth {spec}: {} frames in {:.1} s", frames.len() - before, t.elapsed().as_secs_f64())
        });
        names.push(format!("synth {spec}"));
    }
    for path in &sources.captures {
        bar.set_message(path.display().to_string());
        bar.inc(1);
        let mut reader = CaptureReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        let mut adapter =
            FrameAdapter::new(reader.description()).with_context(|| format!("{}", path.display()))?;
        let recording = path.display().to_string();
        let mut frame = Frame::default();
        let (mut seen, before) = (0usize, frames.len());
        while reader.next_frame(&mut frame).with_context(|| format!("reading {}", path.display()))? {
            seen += 1;
            frames.extend(
                adapter.labelled(&frame, &recording).with_context(|| format!("{recording} frame {seen}"))?,
            );
        }
        bar.suspend(|| println!("{recording}: {} of {seen} frames have ground truth", frames.len() - before));
        names.push(recording);
    }
    for dir in &sources.images {
        bar.set_message(dir.display().to_string());
        bar.inc(1);
        let before = frames.len();
        let (photos, skipped) =
            labelled_photos_in(dir, sources.masks_from.as_deref(), sources.labelled_only)?;
        frames.extend(photos);
        bar.suspend(|| {
            println!("{}: {} labelled photos", dir.display(), frames.len() - before);
            if !skipped.is_empty() {
                println!(
                    "{}: {} photos without a mask left out: {}",
                    dir.display(),
                    skipped.len(),
                    skipped.join(", ")
                );
            }
        });
        names.push(format!("photos {}", dir.display()));
    }
    bar.finish_and_clear();
    if frames.is_empty() {
        bail!("no labelled frames: give --capture files with masks, --synth recordings or --images folders");
    }
    Ok((frames, names))
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.4}"))
}

/// Brick pixels called mortar as a share of the scored pixels (the paper's "false negative"
/// figure, the error that sends the mill into a brick).
fn brick_as_mortar(s: &Scores) -> Option<f64> {
    let scored = s.tp + s.fp + s.tn + s.fn_;
    (scored > 0).then(|| s.fn_ as f64 / scored as f64)
}

fn print_table(rows: &[(String, String, Scores)]) {
    println!(
        "{:>14} {:>12} {:>8} {:>9} {:>11} {:>8} {:>8} {:>8} {:>12}",
        "model", "domain", "recall", "precision", "specificity", "NPV", "F1", "accuracy", "brick->mortar"
    );
    for (name, domain, s) in rows {
        println!(
            "{name:>14} {domain:>12} {:>8} {:>9} {:>11} {:>8} {:>8} {:>8} {:>12}",
            fmt(s.recall),
            fmt(s.precision),
            fmt(s.specificity),
            fmt(s.npv),
            fmt(s.f1),
            fmt(s.accuracy),
            brick_as_mortar(s).map_or("-".to_string(), |v| format!("{:.2} %", v * 100.0))
        );
    }
}

fn parse_balance(s: &str) -> Result<ClassBalance, String> {
    match s {
        "equal" => Ok(ClassBalance::Equal),
        "natural" => Ok(ClassBalance::Natural),
        _ => Err(format!("{s:?} is not a class balance: equal or natural")),
    }
}

fn parse_colour(s: &str) -> Result<ColourInput, String> {
    ColourInput::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
        let names: Vec<&str> = ColourInput::ALL.iter().map(|c| c.name()).collect();
        format!("{s:?} is not a colour mode: {}", names.join(" or "))
    })
}

pub fn run_train(args: &TrainArgs) -> anyhow::Result<()> {
    let s = &args.sources;
    let only_auto = s.captures.is_empty()
        && s.synth.is_empty()
        && s.images.is_empty()
        && !args.auto.auto_label.is_empty();
    // Proposals only: nothing is trained, so the other sources are not loaded.
    let skip_sources = only_auto || args.auto.proposals_only;
    let (mut frames, mut names) = if skip_sources { (Vec::new(), Vec::new()) } else { load(s, None)? };
    if !args.auto.auto_label.is_empty() {
        let (f, n) = super::autolabel::load(&args.auto)?;
        if args.auto.proposals_only {
            return Ok(());
        }
        frames.extend(f);
        names.extend(n);
    }
    let no_depth = args.no_depth || frames.iter().all(|f| f.depth.is_none());
    if no_depth && !args.no_depth {
        println!("no frame has depth: training colour-only models (as --no-depth)");
    }
    let mut cfg = TrainConfig::paper(!no_depth);
    cfg.augment = !args.no_augment;
    cfg.colour = args.colour;
    cfg.sample.max_per_image = args.per_frame;
    cfg.sample.balance = args.balance;
    cfg.max_rows = args.max_rows;
    cfg.refit = args.refit;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    let t = Instant::now();
    let bar = progress_bar(cfg.models.len() as u64, "train");
    let mut bundle = train_bundle_with_progress(&frames, &cfg, names, &mut |done, _, model| {
        bar.set_position(done as u64);
        bar.set_message(model.to_string());
    })?;
    bar.finish_and_clear();
    println!(
        "trained {} models on {} frames ({} test frames) in {:.1} s",
        bundle.entries.len(),
        bundle.training.train_frames,
        bundle.training.test_frames,
        t.elapsed().as_secs_f64()
    );
    let mut rows: Vec<_> = bundle
        .entries
        .iter()
        .filter_map(|e| e.test_scores.map(|s| (e.name.clone(), e.classifier.domain.name().to_string(), s)))
        .collect();
    if let Some(path) = &args.unet {
        // The very split train_bundle made (per recording, same seed).
        let recordings: Vec<&str> = frames.iter().map(|f| f.recording.as_str()).collect();
        let (_, test) = brickseg::classify::data::split_per_recording(&recordings, cfg.seed);
        let held_out: Vec<LabelledFrame> = test.iter().map(|&i| frames[i].clone()).collect();
        let labels: Vec<String> = held_out.iter().map(|f| f.name.clone()).collect();
        rows.push(("unet".into(), "rgb".into(), eval_unet(path, &held_out, &labels, None, 0)?));
    }
    print_table(&rows);
    let out = args.out.as_ref().context("train needs --out")?;
    cache_daemon_lut(&mut bundle, out)?;
    bundle.save(out)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// Compiles the daemon's tables (`classify::stage::table_plan`: one for the colour models, one
/// per depth column) into the bundle's cache, for the default depth table (`[camera.depth]` as
/// shipped; a daemon with another compiles its raw-depth table at start-up). A bundle the daemon
/// cannot serve (colour + texture models) is left without a cache, and says so.
fn cache_daemon_lut(bundle: &mut Bundle, path: &std::path::Path) -> anyhow::Result<()> {
    let t = Instant::now();
    let d = uvc::depth_config::DepthConfig::default();
    let table = brickseg::frame::DepthTable {
        depth_units_um: d.depth_units_um,
        depth_clamp_min: d.clamp_min,
        depth_clamp_max: d.clamp_max,
        disparity_shift: d.disparity_shift.max(0) as u32,
    };
    match cache_daemon_tables(bundle, path, table.working_range_mm()) {
        Ok(tables) => {
            let bytes: usize = bundle.luts.iter().map(|c| c.table_lz4_base64.len()).sum();
            for (names, cells) in &tables {
                println!("cached the daemon's lookup table over {cells} cells for {}", names.join(", "));
            }
            println!("tables compiled in {:.1} s, {bytes} bytes in the bundle", t.elapsed().as_secs_f64());
        }
        Err(e) => println!("lookup tables not cached: {e}"),
    }
    Ok(())
}

/// A file-name-safe label of a frame: the photo's stem, or `<recording>.<frame>`.
fn frame_label(f: &LabelledFrame, photo_recordings: &[String]) -> String {
    if photo_recordings.contains(&f.recording) {
        return f.name.clone();
    }
    let rec: String = f
        .recording
        .rsplit('/')
        .next()
        .unwrap_or_default()
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '.' { c } else { '-' })
        .collect();
    format!("{rec}.{}", f.name)
}

pub fn run_eval(args: &EvalArgs) -> anyhow::Result<()> {
    if args.geometry {
        return super::geometry::run(args);
    }
    let bundle = Bundle::load(&args.models)?;
    // A depth bundle's fusion runs the daemon's stages on the raw synthetic frames: keep them
    // rather than render them twice.
    let mut raw = Vec::new();
    let keep_raw = bundle.entries.iter().any(|e| e.classifier.domain.extra() != ExtraKind::None);
    let (frames, _) = load(&args.sources, keep_raw.then_some(&mut raw))?;
    for e in &bundle.entries {
        for f in &frames {
            require_depth(&e.name, e.classifier.domain, f)
                .with_context(|| format!("evaluating {}", args.models.display()))?;
        }
    }
    let photo_recordings: Vec<String> = args.sources.images.iter().map(|d| d.display().to_string()).collect();
    let labels: Vec<String> = frames.iter().map(|f| frame_label(f, &photo_recordings)).collect();
    if let Some(dir) = &args.overlays {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let overlay = |f: &LabelledFrame, label: &str, model: &str, mask: &[u8]| {
        write_overlay(args.overlays.as_deref(), f, label, model, mask)
    };
    // The models see what the classify stage gives them: a frame-normalised bundle's rows score
    // normalised copies (the fused row runs the stages, which normalise, on the frames as read).
    let normalised: Vec<LabelledFrame>;
    let model_frames: &[LabelledFrame] = match bundle.colour {
        ColourInput::Absolute => &frames,
        ColourInput::FrameNormalised => {
            let mut n = FrameNormaliser::new();
            let mut copies = frames.clone();
            for f in &mut copies {
                n.normalise_in_place(&mut f.color).with_context(|| format!("normalising {}", f.name))?;
            }
            normalised = copies;
            &normalised
        }
    };
    println!("colour: {}", bundle.colour.name());
    let mut rows = Vec::new();
    let bar = if args.fused_only {
        ProgressBar::hidden()
    } else {
        progress_bar((bundle.entries.len() * frames.len()) as u64, "eval")
    };
    let scored = if args.fused_only { &[][..] } else { &bundle.entries[..] };
    for e in scored {
        let t = Instant::now();
        bar.set_message(e.name.clone());
        let mut total = Confusion::default();
        for ((f, raw), label) in model_frames.iter().zip(&frames).zip(&labels) {
            let mask = segment(&e.classifier, f).with_context(|| format!("{} on {}", e.name, f.recording))?;
            total.add(&score_with_band(&mask, f, args.boundary_band)?);
            overlay(raw, label, &e.name, &mask)?;
            bar.inc(1);
        }
        bar.suspend(|| println!("{}: {} frames in {:.1} s", e.name, frames.len(), t.elapsed().as_secs_f64()));
        rows.push((e.name.clone(), e.classifier.domain.name().to_string(), Scores::from_confusion(&total)));
    }
    bar.finish_and_clear();
    if let Some(path) = &args.unet {
        rows.push((
            "unet".into(),
            "rgb".into(),
            eval_unet(path, &frames, &labels, args.overlays.as_deref(), args.boundary_band)?,
        ));
    }
    if let Some(fused) = eval_fusion(args, &bundle, &frames, &labels, &raw)? {
        rows.push(("fused".into(), "fusion".into(), fused));
    }
    print_table(&rows);
    if let Some(p) = &args.json {
        let json: Vec<_> = rows
            .iter()
            .map(|(n, d, s)| {
                serde_json::json!({
                    "model": n,
                    "domain": d,
                    "scores": s,
                    "brick_called_mortar_share": brick_as_mortar(s),
                })
            })
            .collect();
        std::fs::write(p, serde_json::to_vec_pretty(&json)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if let Some(p) = &args.csv {
        let mut csv = String::from("model,domain,tp,fp,tn,fn,recall,precision,specificity,npv,f1,accuracy\n");
        for (n, d, s) in &rows {
            let o = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
            csv.push_str(&format!(
                "{n},{d},{},{},{},{},{},{},{},{},{},{}\n",
                s.tp,
                s.fp,
                s.tn,
                s.fn_,
                o(s.recall),
                o(s.precision),
                o(s.specificity),
                o(s.npv),
                o(s.f1),
                o(s.accuracy)
            ));
        }
        std::fs::write(p, csv).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// The fusion's scores for a bundle with depth models: each synthetic scenario and capture goes
/// through the daemon's stages frame by frame, raw depth included, as `brickseg segment` runs
/// them (the temporal filter sees every frame in order); the labelled frames are scored. Photo
/// folders are left out of this row: they have no raw depth stream.
fn eval_fusion_with_depth(
    args: &EvalArgs,
    bundle: &Bundle,
    settings: &StageSettings,
    synth: &[RawRecording],
) -> anyhow::Result<Scores> {
    if !args.sources.images.is_empty() {
        println!("fusion: photo folders are left out (a depth bundle's fusion needs a raw depth stream)");
    }
    let mut total = Confusion::default();
    let mut scored = 0usize;
    let mut fail_safes = FailSafes::default();
    let t = Instant::now();
    let mut run = |desc: &brickseg::frame::StreamDescription,
                   recording: &str,
                   next: &mut dyn FnMut(&mut Frame) -> anyhow::Result<Option<String>>|
     -> anyhow::Result<()> {
        let mut seg = Segmenter::new(settings, Some((bundle, &args.models)), desc)
            .with_context(|| format!("the daemon's stages for {recording}"))?;
        let mut adapter = FrameAdapter::new(desc).with_context(|| recording.to_string())?;
        let mut frame = Frame::default();
        while let Some(name) = next(&mut frame)? {
            let labelled =
                adapter.labelled(&frame, recording).with_context(|| format!("{recording} {name}"))?;
            let r = seg.process(&frame).with_context(|| format!("fusion on {recording} {name}"))?;
            if let Some(mut f) = labelled {
                f.name = name;
                let c = score_with_band(r.fused, &f, args.boundary_band)?;
                total.add(&c);
                let label = frame_label(&f, &[]);
                fail_safes.note(args.per_frame, &label, &c, r.implausible);
                write_overlay(args.overlays.as_deref(), &f, &label, "fused", r.fused)?;
                scored += 1;
            }
        }
        Ok(())
    };
    for rec in synth {
        let mut k = 0usize;
        run(&rec.description, &rec.spec, &mut |frame| {
            let Some(f) = rec.frames.get(k) else { return Ok(None) };
            frame.clone_from(f);
            k += 1;
            Ok(Some(format!("frame-{:06}", k - 1)))
        })?;
    }
    for path in &args.sources.captures {
        let mut reader = CaptureReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        let desc = reader.description().clone();
        let recording = path.display().to_string();
        run(&desc, &recording, &mut |frame| {
            if !reader.next_frame(frame).with_context(|| format!("reading {recording}"))? {
                return Ok(None);
            }
            // The name `load` gives a capture's frame.
            Ok(Some(format!("frame-{:06}", frame.counter)))
        })?;
    }
    println!("fused: {scored} frames through the daemon's stages in {:.1} s", t.elapsed().as_secs_f64());
    fail_safes.report(scored);
    Ok(Scores::from_confusion(&total))
}

/// The fused frames that went out as the fail-safe because their result was implausible, by
/// reason; with `--per-frame` each frame's fused scores as it is scored.
#[derive(Default)]
struct FailSafes {
    by_kind: std::collections::BTreeMap<&'static str, usize>,
}

impl FailSafes {
    fn note(&mut self, print: bool, label: &str, c: &Confusion, implausible: Option<Implausible>) {
        if let Some(v) = implausible {
            *self.by_kind.entry(v.kind()).or_default() += 1;
        }
        if print {
            let s = Scores::from_confusion(c);
            println!(
                "fused {label}: F1 {} specificity {} brick->mortar {}{}",
                fmt(s.f1),
                fmt(s.specificity),
                brick_as_mortar(&s).map_or("-".to_string(), |v| format!("{:.2} %", v * 100.0)),
                implausible.map_or(String::new(), |v| format!("; sent all brick: {v}"))
            );
        }
    }

    fn report(&self, frames: usize) {
        let n: usize = self.by_kind.values().sum();
        let kinds: Vec<String> = self.by_kind.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "fused: {n} of {frames} frames implausible for a brick wall, sent as the fail-safe (all brick){}",
            if kinds.is_empty() { String::new() } else { format!(": {}", kinds.join(", ")) }
        );
    }
}

/// Writes `<label>.<model>.overlay.png` into `dir`, when there is one.
fn write_overlay(
    dir: Option<&std::path::Path>,
    f: &LabelledFrame,
    label: &str,
    model: &str,
    mask: &[u8],
) -> anyhow::Result<()> {
    if let Some(dir) = dir {
        let rgb = error_overlay(&f.color, mask, Some(&f.mask));
        let path = dir.join(format!("{label}.{model}.overlay.png"));
        write_rgb_png(&path, &rgb, f.width as u32, f.height as u32)?;
    }
    Ok(())
}

/// The UNet's scores over `frames`: one loaded network per frame size (its checks refuse sizes
/// it was not made for, naming the frame).
fn eval_unet(
    path: &std::path::Path,
    frames: &[LabelledFrame],
    labels: &[String],
    overlays: Option<&std::path::Path>,
    band: usize,
) -> anyhow::Result<Scores> {
    let t = Instant::now();
    let mut nets: HashMap<(usize, usize), brickseg::unet::Unet> = HashMap::new();
    let mut total = Confusion::default();
    let mut colour = None;
    for (f, label) in frames.iter().zip(labels) {
        let net = match nets.entry((f.width, f.height)) {
            std::collections::hash_map::Entry::Occupied(o) => o.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(
                brickseg::unet::Unet::load(path, f.width, f.height)
                    .with_context(|| format!("the UNet on {} ({}x{})", f.name, f.width, f.height))?,
            ),
        };
        colour = Some(net.colour());
        let (mut prob, mut mask) = (vec![0u8; f.width * f.height], vec![0u8; f.width * f.height]);
        net.infer(&f.color, &mut prob, &mut mask).with_context(|| format!("the UNet on {}", f.name))?;
        total.add(&score_with_band(&mask, f, band)?);
        write_overlay(overlays, f, label, "unet", &mask)?;
    }
    let colour = colour.map_or(String::new(), |c| format!(", colour {}", c.name()));
    println!("unet: {} frames in {:.1} s{colour}", frames.len(), t.elapsed().as_secs_f64());
    Ok(Scores::from_confusion(&total))
}

/// The fusion's scores over `frames` (and its overlays): the daemon's stages on each frame's
/// colour, for a colour-only bundle; `None` (with a note) for a bundle with depth models, whose
/// fused mask needs the raw depth of a capture (`brickseg segment`).
fn eval_fusion(
    args: &EvalArgs,
    bundle: &Bundle,
    frames: &[LabelledFrame],
    labels: &[String],
    synth: &[RawRecording],
) -> anyhow::Result<Option<Scores>> {
    let config = Config::load(&args.config)
        .with_context(|| format!("the fusion's settings come from --config {}", args.config.display()))?;
    let settings = config.stage_settings();
    if bundle.entries.iter().any(|e| e.classifier.domain.extra() != ExtraKind::None) {
        return eval_fusion_with_depth(args, bundle, &settings, synth).map(Some);
    }
    let mut segmenters: HashMap<(usize, usize), Segmenter> = HashMap::new();
    let mut total = Confusion::default();
    let mut fail_safes = FailSafes::default();
    let bar = progress_bar(frames.len() as u64, "fusion");
    for (f, label) in frames.iter().zip(labels) {
        let seg = match segmenters.entry((f.width, f.height)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(Segmenter::for_photo(
                &settings,
                (bundle, &args.models),
                f.width as u32,
                f.height as u32,
                &f.name,
            )?),
        };
        let frame = Frame { color: f.color.clone(), ..Frame::default() };
        let r = seg.process(&frame).with_context(|| format!("fusion on {} ({})", f.name, f.recording))?;
        let c = score_with_band(r.fused, f, args.boundary_band)?;
        total.add(&c);
        let implausible = r.implausible;
        bar.suspend(|| fail_safes.note(args.per_frame, label, &c, implausible));
        write_overlay(args.overlays.as_deref(), f, label, "fused", r.fused)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    fail_safes.report(frames.len());
    Ok(Some(Scores::from_confusion(&total)))
}
