//! `brickseg train` and `brickseg eval`: the seven classic classifiers (src/classify/) on labelled
//! frames from capture files (frames with a ground-truth mask) or from the synthetic generator.
//!
//! Sources: `--capture FILE` (one recording per file; frames without a mask are skipped) and
//! `--synth SCENARIO[:SEED[:FRAMES]]` (default seed 1, 5 frames, taken 30 frames apart so the
//! wall moves between them; each spec is one recording).
//!
//! The default bundle with depth: `brickseg train --synth red-clean --synth shadow --synth
//! multicolor --synth dirty-mortar --out models.json`; add `--no-depth` for a colour-only one.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;

use brickseg::capture::CaptureReader;
use brickseg::classify::bundle::{Bundle, Scores};
use brickseg::classify::train::{FrameAdapter, LabelledFrame, TrainConfig, score, segment, train_bundle};
use brickseg::frame::Frame;
use brickseg::postprocess::metrics::Confusion;
use brickseg::synth::{Generator, SCENARIOS, Scenario};

/// Frames between two synthetic training frames (one second of session: the rig has moved
/// several centimetres, so the frames show different bricks).
const SYNTH_FRAME_STEP: u32 = 30;

/// Where labelled frames come from.
#[derive(Debug, Clone, Args)]
pub struct Sources {
    /// A capture file with ground-truth masks (repeatable; one recording each).
    #[arg(long = "capture", value_name = "FILE")]
    pub captures: Vec<PathBuf>,
    /// A synthetic recording, SCENARIO[:SEED[:FRAMES]] (repeatable).
    #[arg(long = "synth", value_name = "SPEC")]
    pub synth: Vec<String>,
}

/// `brickseg train`: train the seven classifiers and write a scored bundle.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    #[command(flatten)]
    pub sources: Sources,
    /// Output bundle (JSON).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Colour-only models (HSV instead of HSV-D), for photos without depth.
    #[arg(long)]
    pub no_depth: bool,
    /// Skip the paper's augmentation (flips, contrast, brightness).
    #[arg(long)]
    pub no_augment: bool,
    /// Pixels drawn per training frame (half brick, half mortar).
    #[arg(long, default_value_t = 2000)]
    pub per_frame: usize,
    /// Most training rows per model (the SVM's kernel matrix is rows^2).
    #[arg(long, default_value_t = 3000)]
    pub max_rows: usize,
    /// Seed of the split, the sampling and the forest.
    #[arg(long)]
    pub seed: Option<u64>,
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
}

fn synth_frames(spec: &str, out: &mut Vec<LabelledFrame>) -> anyhow::Result<()> {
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
    let mut g = Generator::new(&scenario, seed);
    let mut adapter = FrameAdapter::new(&g.description())?;
    let mut frame = Frame::default();
    for k in 0..frames {
        g.render(k * SYNTH_FRAME_STEP, &mut frame);
        out.extend(adapter.labelled(&frame, spec)?);
    }
    Ok(())
}

fn load(sources: &Sources) -> anyhow::Result<(Vec<LabelledFrame>, Vec<String>)> {
    let mut frames = Vec::new();
    let mut names = Vec::new();
    for spec in &sources.synth {
        let t = Instant::now();
        let before = frames.len();
        synth_frames(spec, &mut frames)?;
        println!("synth {spec}: {} frames in {:.1} s", frames.len() - before, t.elapsed().as_secs_f64());
        names.push(format!("synth {spec}"));
    }
    for path in &sources.captures {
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
        println!("{recording}: {} of {seen} frames have ground truth", frames.len() - before);
        names.push(recording);
    }
    if frames.is_empty() {
        bail!("no labelled frames: give --capture files with masks or --synth recordings");
    }
    Ok((frames, names))
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.4}"))
}

fn print_table(rows: &[(String, String, Scores)]) {
    println!(
        "{:>14} {:>12} {:>8} {:>9} {:>11} {:>8} {:>8} {:>8}",
        "model", "domain", "recall", "precision", "specificity", "NPV", "F1", "accuracy"
    );
    for (name, domain, s) in rows {
        println!(
            "{name:>14} {domain:>12} {:>8} {:>9} {:>11} {:>8} {:>8} {:>8}",
            fmt(s.recall),
            fmt(s.precision),
            fmt(s.specificity),
            fmt(s.npv),
            fmt(s.f1),
            fmt(s.accuracy)
        );
    }
}

pub fn run_train(args: &TrainArgs) -> anyhow::Result<()> {
    let (frames, names) = load(&args.sources)?;
    let mut cfg = TrainConfig::paper(!args.no_depth);
    cfg.augment = !args.no_augment;
    cfg.sample.max_per_image = args.per_frame;
    cfg.max_rows = args.max_rows;
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    let t = Instant::now();
    let bundle = train_bundle(&frames, &cfg, names)?;
    println!(
        "trained {} models on {} frames ({} test frames) in {:.1} s",
        bundle.entries.len(),
        bundle.training.train_frames,
        bundle.training.test_frames,
        t.elapsed().as_secs_f64()
    );
    let rows: Vec<_> = bundle
        .entries
        .iter()
        .filter_map(|e| e.test_scores.map(|s| (e.name.clone(), e.classifier.domain.name().to_string(), s)))
        .collect();
    print_table(&rows);
    bundle.save(&args.out)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

pub fn run_eval(args: &EvalArgs) -> anyhow::Result<()> {
    let bundle = Bundle::load(&args.models)?;
    let (frames, _) = load(&args.sources)?;
    let mut rows = Vec::new();
    for e in &bundle.entries {
        let t = Instant::now();
        let mut total = Confusion::default();
        for f in &frames {
            let mask = segment(&e.classifier, f).with_context(|| format!("{} on {}", e.name, f.recording))?;
            total.add(&score(&mask, f)?);
        }
        println!("{}: {} frames in {:.1} s", e.name, frames.len(), t.elapsed().as_secs_f64());
        rows.push((e.name.clone(), e.classifier.domain.name().to_string(), Scores::from_confusion(&total)));
    }
    print_table(&rows);
    if let Some(p) = &args.json {
        let json: Vec<_> = rows
            .iter()
            .map(|(n, d, s)| serde_json::json!({ "model": n, "domain": d, "scores": s }))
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
