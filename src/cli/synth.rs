//! `brickseg synth`: write a synthetic D435 brick-wall session (colour, depth, ground truth)
//! to a capture file. The same scenario, frame count and seed give a byte-identical file.
//!
//! `brickseg synth-photos`: views of photo-scanned textures (`synth::photo`) as a photo folder.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use brickseg::capture::images::{read_photo, read_photo_mask, write_mask_png, write_rgb_png};
use brickseg::capture::{WriterOptions, write_rendered};
use brickseg::synth::photo::{TextureWall, render_view};
use brickseg::synth::{Generator, SCENARIOS, Scenario};
use clap::Args;

#[derive(Debug, Args)]
pub struct SynthArgs {
    /// Scenario name: red-clean, shadow, multicolor, dirty-mortar, near, far, tilted (the paper's
    /// walls), purple-brown, yellow-stock, dark-fired, grey-brick, tan-dark-mortar, painted,
    /// green-stained, thin-joints, wide-joints.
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
    let mut generator = Generator::new(&scenario, args.seed);
    let desc = generator.description().clone();
    let (_, bytes) =
        write_rendered(out, &desc, WriterOptions::default(), args.frames, |k, f| generator.render(k, f))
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

/// `brickseg synth-photos`.
#[derive(Debug, Args)]
pub struct SynthPhotosArgs {
    /// A folder of scans, one subfolder each with `color.jpg|png` (or `shaded_preview.jpg`, used
    /// instead where present: painted scans whose colour map is flat paint) and `mask.png`
    /// (255 brick, 0 mortar), as ../shared/textures.
    #[arg(long, value_name = "DIR")]
    pub textures: PathBuf,
    /// Views per scan.
    #[arg(long, default_value_t = 12)]
    pub per_texture: u32,
    /// Output size of a view, pixels.
    #[arg(long, default_value_t = 424)]
    pub width: usize,
    #[arg(long, default_value_t = 240)]
    pub height: usize,
    /// Seed of the views.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Leave this scan out (repeatable): held-out scans to score on.
    #[arg(long = "exclude", value_name = "NAME")]
    pub exclude: Vec<String>,
    /// Only this scan (repeatable): the held-out side of a split.
    #[arg(long = "only", value_name = "NAME")]
    pub only: Vec<String>,
    /// Output photo folder (created): `SCAN-NNN.png` with `SCAN-NNN.mask.png`.
    #[arg(long)]
    pub out: PathBuf,
}

/// Reads one scan folder.
fn read_scan(dir: &Path, name: &str) -> anyhow::Result<Option<TextureWall>> {
    let mask_path = dir.join("mask.png");
    if !mask_path.is_file() {
        return Ok(None);
    }
    let colour = ["shaded_preview.jpg", "color.jpg", "color.png"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.is_file())
        .with_context(|| {
            format!("{} has mask.png but no color.jpg, color.png or shaded_preview.jpg", dir.display())
        })?;
    let (w, h, rgb) = read_photo(&colour).with_context(|| format!("reading {}", colour.display()))?;
    let mask =
        read_photo_mask(&mask_path, w, h).with_context(|| format!("reading {}", mask_path.display()))?;
    if let Some((i, v)) = mask.iter().enumerate().find(|(_, v)| **v == brickseg::frame::MASK_IGNORE) {
        anyhow::bail!(
            "{}: pixel {} is {v} (ignore): a scan's mask must be all brick or mortar",
            mask_path.display(),
            i
        );
    }
    let wall = TextureWall::new(name, w as usize, h as usize, rgb, mask)
        .with_context(|| dir.display().to_string())?;
    Ok(Some(wall))
}

pub fn run_photos(args: &SynthPhotosArgs) -> anyhow::Result<()> {
    if args.width < 16 || args.height < 16 {
        anyhow::bail!("--width and --height must be at least 16 (got {}x{})", args.width, args.height);
    }
    let mut names: Vec<String> = std::fs::read_dir(&args.textures)
        .with_context(|| format!("reading {}", args.textures.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|n| !n.starts_with('_') && !args.exclude.contains(n))
        .filter(|n| args.only.is_empty() || args.only.contains(n))
        .collect();
    names.sort();
    for n in args.exclude.iter().chain(&args.only) {
        if !args.textures.join(n).is_dir() {
            anyhow::bail!("--exclude/--only {n}: no such scan in {}", args.textures.display());
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let started = Instant::now();
    let mut written = 0u32;
    for name in &names {
        let Some(wall) = read_scan(&args.textures.join(name), name)? else { continue };
        for i in 0..args.per_texture {
            let v = render_view(&wall, args.seed, i, args.width, args.height);
            let stem = format!("{name}-{i:03}");
            let photo = args.out.join(format!("{stem}.png"));
            write_rgb_png(&photo, &v.rgb, v.width as u32, v.height as u32)
                .with_context(|| format!("writing {}", photo.display()))?;
            let mask = args.out.join(format!("{stem}.mask.png"));
            write_mask_png(&mask, &v.mask, v.width as u32, v.height as u32)
                .with_context(|| format!("writing {}", mask.display()))?;
            written += 1;
        }
    }
    if written == 0 {
        anyhow::bail!("no scan with a mask.png in {} (after --exclude/--only)", args.textures.display());
    }
    println!(
        "{}: {written} views of {} scans ({}x{}, seed {}) in {:.1} s",
        args.out.display(),
        names.len(),
        args.width,
        args.height,
        args.seed,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
