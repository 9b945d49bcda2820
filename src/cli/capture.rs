//! `brickseg capture ...`: inspect, export and import capture files.

use std::path::PathBuf;

use anyhow::Context;
use brickseg::capture::bag::scan_bag;
use brickseg::capture::images::{
    ViewRange, export_frame_with_view, frame_stem, import_folder, write_folder_description, write_preview,
};
use brickseg::capture::{CaptureReader, CaptureWriter, Ending, IndexSource, IndexedReader, WriterOptions};
use brickseg::frame::Frame;
use clap::{Args, Subcommand};

#[derive(Debug, Subcommand)]
pub enum CaptureCommand {
    /// Print a capture's header, frame count, index state and per-frame statistics.
    Info(InfoArgs),
    /// Write frames out as PNG: colour, 16-bit depth, false-colour depth view, mask; plus a
    /// capture.toml that `capture import` reads back.
    Export(ExportArgs),
    /// Build a capture from a folder of colour PNG/JPG, 16-bit depth PNG, optional mask PNG and
    /// a capture.toml of intrinsics and depth units (the layout `capture export` writes).
    Import(ImportArgs),
    /// Convert a RealSense SDK / Viewer recording (ROS1 .bag) into a capture.
    ImportBag(ImportBagArgs),
}

#[derive(Debug, Args)]
pub struct ExportArgs {
    /// The capture file.
    pub file: PathBuf,
    /// Output folder (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// First frame to export (0-based, file order).
    #[arg(long, default_value_t = 0)]
    pub first: u64,
    /// Number of frames to export (all by default).
    #[arg(long)]
    pub count: Option<u64>,
    /// Colour the depth view over this fixed range in millimetres ("NEAR,FAR", e.g. 100,246)
    /// instead of each frame's 2nd..98th percentile.
    #[arg(long, value_parser = parse_range_mm)]
    pub depth_range_mm: Option<(f32, f32)>,
    /// Also write `<stem>_preview.jpg`: colour, depth view and mask side by side, shrunk by
    /// this factor (e.g. 2 for 424x240 panels).
    #[arg(long, value_name = "SHRINK")]
    pub preview: Option<u32>,
}

#[derive(Debug, Args)]
pub struct ImportArgs {
    /// The folder to import.
    pub dir: PathBuf,
    /// The capture file to write.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct ImportBagArgs {
    /// The .bag recording.
    pub file: PathBuf,
    /// The capture file to write.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_range_mm(s: &str) -> Result<(f32, f32), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?} is not NEAR,FAR"))?;
    let near: f32 = a.trim().parse().map_err(|e| format!("near {a:?}: {e}"))?;
    let far: f32 = b.trim().parse().map_err(|e| format!("far {b:?}: {e}"))?;
    if !(near >= 0.0 && far > near) {
        return Err(format!("range {near}..{far} mm is empty"));
    }
    Ok((near, far))
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// The capture file.
    pub file: PathBuf,
    /// Also print one line per frame.
    #[arg(long)]
    pub frames: bool,
}

pub fn run(cmd: &CaptureCommand) -> anyhow::Result<()> {
    match cmd {
        CaptureCommand::Info(args) => info(args),
        CaptureCommand::Export(args) => export(args),
        CaptureCommand::Import(args) => import(args),
        CaptureCommand::ImportBag(args) => import_bag(args),
    }
}

fn export(args: &ExportArgs) -> anyhow::Result<()> {
    let mut reader =
        IndexedReader::open(&args.file).with_context(|| format!("opening {}", args.file.display()))?;
    let desc = reader.description().clone();
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let view = match args.depth_range_mm {
        Some((near, far)) => ViewRange::Millimetres { near, far },
        None => ViewRange::default(),
    };
    let end = args.count.map_or(reader.len(), |n| (args.first + n).min(reader.len()));
    let mut frame = Frame::default();
    let mut written = 0;
    let mut skipped = Vec::new();
    for i in args.first..end {
        match reader.read_frame(i, &mut frame) {
            Ok(()) => {}
            // A damaged record the index steps over: the frames after it are intact.
            Err(err) if err.is_skippable() => {
                tracing::warn!(file = %args.file.display(), %err, "frame {i} skipped");
                skipped.push(i);
                continue;
            }
            Err(err) => return Err(err).with_context(|| format!("reading {}", args.file.display())),
        }
        let stem = frame_stem(i);
        export_frame_with_view(&desc, &frame, &args.out, &stem, view)
            .with_context(|| format!("exporting frame {i} to {}", args.out.display()))?;
        if let Some(shrink) = args.preview {
            write_preview(&desc, &frame, &args.out, &stem, view, shrink)
                .with_context(|| format!("writing the preview of frame {i}"))?;
        }
        written += 1;
    }
    let toml = write_folder_description(&desc, &args.out)?;
    println!("exported {written} frames to {} (description: {})", args.out.display(), toml.display());
    if !skipped.is_empty() {
        println!("skipped {} damaged frames: {skipped:?}", skipped.len());
    }
    // A file cut short (no footer, and the scan stopped at the damage): every whole frame is
    // out, and the command fails saying where the file ends, as a replay does.
    if let IndexSource::Scanned { stopped: Some(why) } = reader.index_source() {
        anyhow::bail!(
            "{} ends in damage after its {} whole frames: {why}",
            args.file.display(),
            reader.len()
        );
    }
    Ok(())
}

fn import(args: &ImportArgs) -> anyhow::Result<()> {
    let (desc, frames) =
        import_folder(&args.dir).with_context(|| format!("importing {}", args.dir.display()))?;
    let mut w = CaptureWriter::create(&args.out, &desc, WriterOptions::default())
        .with_context(|| format!("creating {}", args.out.display()))?;
    for f in &frames {
        w.write_frame(f)?;
    }
    w.finish()?;
    println!("imported {} frames from {} into {}", frames.len(), args.dir.display(), args.out.display());
    Ok(())
}

fn import_bag(args: &ImportBagArgs) -> anyhow::Result<()> {
    let scan = scan_bag(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let mut w = CaptureWriter::create(&args.out, &scan.description, WriterOptions::default())
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut n = 0u64;
    scan.for_each_frame(|frame, pairing| -> anyhow::Result<()> {
        tracing::debug!(?pairing, "paired");
        w.write_frame(&frame)?;
        n += 1;
        Ok(())
    })
    .with_context(|| format!("converting {}", args.file.display()))?;
    w.finish()?;
    println!("imported {n} frames from {} into {}", args.file.display(), args.out.display());
    Ok(())
}

fn info(args: &InfoArgs) -> anyhow::Result<()> {
    let path = &args.file;
    let indexed = IndexedReader::open(path).with_context(|| format!("opening {}", path.display()))?;
    let desc = indexed.description().clone();
    let file_len = std::fs::metadata(path)?.len();
    println!("file        {} ({:.2} MB)", path.display(), file_len as f64 / 1e6);
    println!(
        "device      {} serial {} firmware {} usb {:?}",
        desc.device.model, desc.device.serial, desc.device.firmware, desc.device.usb_speed
    );
    println!(
        "depth       {}x{} {} @ {} fps, {} um per unit",
        desc.depth.width, desc.depth.height, desc.depth.format, desc.depth.fps, desc.depth_units_um
    );
    println!(
        "colour      {}x{} {} @ {} fps",
        desc.color.width, desc.color.height, desc.color.format, desc.color.fps
    );
    for (name, i) in [("depth K", &desc.depth_intrinsics), ("colour K", &desc.color_intrinsics)] {
        println!(
            "{name:<11} fx {:.2} fy {:.2} ppx {:.2} ppy {:.2} {:?} {:?}",
            i.fx, i.fy, i.ppx, i.ppy, i.model, i.coeffs
        );
    }
    println!("depth->col  R {:?} t {:?} m", desc.depth_to_color.rotation, desc.depth_to_color.translation);
    println!("baseline    {} mm", desc.baseline_mm);
    let t = &desc.settings.depth_table;
    println!(
        "settings    preset {:?}, depth table: units {} um, clamp {}..{}, disparity shift {}",
        desc.settings.preset, t.depth_units_um, t.depth_clamp_min, t.depth_clamp_max, t.disparity_shift
    );
    for (k, v) in &desc.provenance {
        println!("provenance  {k} = {v}");
    }
    let index = match indexed.index_source() {
        IndexSource::Footer => "footer".to_string(),
        IndexSource::Scanned { stopped: None } if indexed.scan_ending() == Ending::DamagedIndex => {
            "rebuilt by scanning (the footer index is damaged; every frame is intact)".to_string()
        }
        IndexSource::Scanned { stopped: None } => {
            "rebuilt by scanning (the writer did not finish)".to_string()
        }
        IndexSource::Scanned { stopped: Some(e) } => format!("rebuilt by scanning, stopped at: {e}"),
    };
    println!("frames      {} (index: {index})", indexed.len());

    // Stream every frame once for statistics, in constant memory.
    let mut reader = CaptureReader::open(path)?;
    let mut frame = Frame::default();
    let (mut n, mut masks, mut zero, mut pixels, mut errors) = (0u64, 0u64, 0u64, 0u64, 0u64);
    let (mut first_ts, mut last_ts) = (None, 0u64);
    loop {
        match reader.next_frame(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                errors += 1;
                println!("damaged     {e}");
                if reader.ending() == Ending::Broken {
                    break;
                }
                continue;
            }
        }
        let zeros = frame.depth.iter().filter(|&&d| d == 0).count() as u64;
        zero += zeros;
        pixels += frame.depth.len() as u64;
        masks += u64::from(frame.mask.is_some());
        first_ts.get_or_insert(frame.device_timestamp_us);
        last_ts = frame.device_timestamp_us;
        if args.frames {
            println!(
                "  #{n:<5} counter {:<8} t {:>12} us  zero depth {:5.1} %  mask {}  metadata {} B",
                frame.counter,
                frame.device_timestamp_us,
                100.0 * zeros as f64 / frame.depth.len().max(1) as f64,
                if frame.mask.is_some() { "yes" } else { "no" },
                frame.metadata.as_ref().map_or(0, Vec::len)
            );
        }
        n += 1;
    }
    let raw = n as f64 * (desc.depth.frame_bytes() + desc.color.frame_bytes()) as f64;
    if n > 1 {
        let span = (last_ts - first_ts.unwrap_or(0)) as f64 * 1e-6;
        println!(
            "rate        {:.2} fps over {:.3} s (device timestamps)",
            (n - 1) as f64 / span.max(1e-9),
            span
        );
    }
    println!("masks       {masks} of {n} frames");
    println!("zero depth  {:.2} % of depth pixels", 100.0 * zero as f64 / pixels.max(1) as f64);
    println!("size        {:.2} of the raw depth+colour bytes", file_len as f64 / raw.max(1.0));
    println!("ending      {:?}", reader.ending());
    if errors > 0 {
        anyhow::bail!("{} has {errors} damaged frame record(s)", path.display());
    }
    Ok(())
}
