//! `brickseg train --auto-label CAPTURE`: labelled frames from depth alone
//! (src/label/proposal.rs), scored against the capture's ground truth when it has one, written
//! as a photo folder for the labelling page on request.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

use brickseg::capture::images::{write_mask_png, write_rgb_png};
use brickseg::classify::train::LabelledFrame;
use brickseg::config::Config;
use brickseg::frame::StreamDescription;
use brickseg::label::export::{Selection, frame_name};
use brickseg::label::proposal::{ProposalConfig, ProposalScore, Proposed, propose_capture};
use brickseg::pixel::png_value_to_mask;

/// The `--auto-label` options of `train`.
#[derive(Debug, Clone, Args)]
pub struct AutoLabelArgs {
    /// Train from labels proposed from this capture's depth alone (repeatable): recessed
    /// behind the wall plane is mortar, on it brick, the rest unlabelled. Colour-only models.
    #[arg(long = "auto-label", value_name = "CAPTURE")]
    pub auto_label: Vec<PathBuf>,
    /// Of an --auto-label capture: every this many frames.
    #[arg(long, default_value_t = 10)]
    pub auto_every: u64,
    /// Of an --auto-label capture: at most this many frames.
    #[arg(long, default_value_t = 30)]
    pub auto_frames: u64,
    /// Depth proposal: mortar this far behind the plane or more, mm.
    #[arg(long, default_value_t = ProposalConfig::default().recess_mm)]
    pub auto_recess_mm: f32,
    /// Depth proposal: brick within this of the plane, mm.
    #[arg(long, default_value_t = ProposalConfig::default().face_mm)]
    pub auto_face_mm: f32,
    /// Depth proposal: labels kept only this many px away from any other label.
    #[arg(long, default_value_t = ProposalConfig::default().margin_px)]
    pub auto_margin_px: usize,
    /// The config whose preprocess settings (filters, alignment, wall plane) the proposal uses.
    #[arg(long, default_value = "config/brickseg.toml")]
    pub auto_config: PathBuf,
    /// Also write the proposals as a photo folder (`frame-NNNNNN.png` and `.mask.png`) to open
    /// and correct with `brickseg label --in DIR` (one --auto-label capture).
    #[arg(long, value_name = "DIR")]
    pub proposals_out: Option<PathBuf>,
    /// Stop after proposing (scores and --proposals-out): train nothing.
    #[arg(long)]
    pub proposals_only: bool,
}

impl AutoLabelArgs {
    fn proposal(&self) -> ProposalConfig {
        ProposalConfig {
            recess_mm: self.auto_recess_mm,
            face_mm: self.auto_face_mm,
            margin_px: self.auto_margin_px,
        }
    }
}

/// The proposed frames of every --auto-label capture as training frames, and their recording
/// names; prints each capture's proposal scores.
pub fn load(args: &AutoLabelArgs) -> anyhow::Result<(Vec<LabelledFrame>, Vec<String>)> {
    if args.proposals_out.is_some() && args.auto_label.len() != 1 {
        bail!("--proposals-out writes one capture's frames: give exactly one --auto-label");
    }
    if args.proposals_only && args.auto_label.is_empty() {
        bail!("--proposals-only: give an --auto-label capture");
    }
    let config = Config::load(&args.auto_config)?;
    let settings = config.stage_settings();
    let cfg = args.proposal();
    let mut frames = Vec::new();
    let mut names = Vec::new();
    let mut pooled = ProposalScore::default();
    let mut with_truth = 0;
    for path in &args.auto_label {
        let proposed = propose_capture(
            path,
            &settings.preprocess,
            &cfg,
            Selection { every: args.auto_every, frames: args.auto_frames },
        )
        .with_context(|| format!("--auto-label {}", path.display()))?;
        report(path, &proposed, &mut pooled, &mut with_truth);
        if let Some(dir) = &args.proposals_out {
            write_folder(dir, &proposed)?;
        }
        let recording = format!("auto-label {}", path.display());
        for p in proposed {
            let mask: Vec<u8> =
                p.labels.iter().map(|&v| png_value_to_mask(v).expect("proposal values")).collect();
            let d = StreamDescription::photo(p.width, p.height);
            frames.push(LabelledFrame {
                recording: recording.clone(),
                name: frame_name(p.index),
                width: p.width as usize,
                height: p.height as usize,
                color: p.rgb,
                mask,
                depth: None,
                depth_units_um: d.depth_units_um,
                intrinsics: d.color_intrinsics,
            });
        }
        names.push(recording);
    }
    if with_truth > 1 {
        print_score("pooled", &pooled);
    }
    Ok((frames, names))
}

fn report(path: &Path, proposed: &[Proposed], pooled: &mut ProposalScore, with_truth: &mut usize) {
    let mut score = ProposalScore::default();
    let mut truth = 0;
    for p in proposed {
        if let Some(t) = &p.truth {
            score.add(&p.labels, t);
            truth += 1;
        }
    }
    if truth == 0 {
        let labelled = proposed.iter().flat_map(|p| &p.labels).filter(|&&v| v != 128).count();
        let all: usize = proposed.iter().map(|p| p.labels.len()).sum();
        println!(
            "{}: {} frames proposed from depth, {:.1} % of the pixels labelled (no ground truth to score them)",
            path.display(),
            proposed.len(),
            100.0 * labelled as f64 / all.max(1) as f64
        );
        return;
    }
    print_score(&format!("{} ({} frames)", path.display(), proposed.len()), &score);
    *with_truth += 1;
    pooled.merge(&score);
}

fn print_score(what: &str, s: &ProposalScore) {
    println!(
        "{what}: depth proposal labels {:.1} % of the pixels ({:.1} % of the mortar), right on {:.3} % of them (brick proposed mortar {:.3} %, mortar proposed brick {:.3} % of the labelled)",
        100.0 * s.coverage(),
        100.0 * s.mortar_coverage(),
        100.0 * s.precision(),
        100.0 * s.brick_as_mortar as f64 / s.scored.max(1) as f64,
        100.0 * s.mortar_as_brick as f64 / s.scored.max(1) as f64,
    );
}

fn write_folder(dir: &Path, proposed: &[Proposed]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    for p in proposed {
        let name = frame_name(p.index);
        let mask_path = dir.join(format!("{name}.mask.png"));
        if mask_path.exists() {
            bail!("{} exists: --proposals-out never overwrites labels", mask_path.display());
        }
        write_rgb_png(&dir.join(format!("{name}.png")), &p.rgb, p.width, p.height)?;
        let mask: Vec<u8> =
            p.labels.iter().map(|&v| png_value_to_mask(v).expect("proposal values")).collect();
        write_mask_png(&mask_path, &mask, p.width, p.height)?;
    }
    println!("{} frames and their proposed labels written into {}", proposed.len(), dir.display());
    Ok(())
}
