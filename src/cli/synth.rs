//! `brickseg synth`: write a synthetic D435 brick-wall session (colour, depth, ground truth)
//! to a capture file. The same scenario, frame count and seed give a byte-identical file.

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use brickseg::capture::WriterOptions;
use brickseg::synth::{SCENARIOS, Scenario, write_session};
use clap::Args;

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Scenario name: red-clean, shadow, multicolor, dirty-mortar, near, far, tilted.
    #[arg(long, default_value = "red-clean")]
    pub scenario: String,
    /// Number of frames (30 per second of session).
    #[arg(long, default_value_t = 30)]
    pub frames: u32,
    /// Seed of the wall and of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output capture file (created or truncated).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    let scenario = Scenario::by_name(&args.scenario)
        .with_context(|| format!("--scenario (one of {})", SCENARIOS.join(", ")))?;
    let started = Instant::now();
    let file = File::create(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let out = BufWriter::with_capacity(1 << 20, file);
    let (_, bytes) = write_session(&scenario, args.seed, args.frames, out, WriterOptions::default())
        .with_context(|| format!("writing {}", args.out.display()))?;
    let secs = started.elapsed().as_secs_f64();
    println!(
        "{}: {} frames of scenario {} (seed {}), {:.2} MB in {:.1} s ({:.2} s per frame)",
        args.out.display(),
        args.frames,
        scenario.name,
        args.seed,
        bytes as f64 / 1e6,
        secs,
        secs / args.frames.max(1) as f64
    );
    Ok(())
}
