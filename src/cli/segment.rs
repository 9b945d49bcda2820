//! `brickseg segment`: the daemon's segmentation (src/segment.rs: preprocess, the bundle's
//! classifiers through the lookup table, per-mask cleaning, fusion, rectangle completion) on a
//! capture, one photo, or a folder of photos, written as PNGs.
//!
//! Files written into `--out`, per frame (`frame-000003` is the capture's fourth frame, the
//! daemon's sequence number 3 on a replay from the start; a photo keeps its file stem):
//! - `<frame>.fused.png`: the fused mask the daemon sends, brick 255, mortar 0;
//! - `<frame>.confidence.png`: the fused brick confidence, 0..255 grey;
//! - `<frame>.<model>.png`: each model's mask from the classify stage (its own decision);
//! - with `--cleaned`, `<frame>.<model>.clean.png`: the same after closing and component
//!   cleaning, the masks that were fused;
//! - for a capture's frames (they have depth), `<frame>.joints.json`: the joint geometry
//!   (`brickseg::geometry`: faces, joints, samples, corridors in the colour camera's frame, mm;
//!   none for a frame sent as the fail-safe or without depth), and `<frame>.joints.png`: it
//!   drawn on the colour frame (faces blue, centre lines yellow, corridors green).
//!
//! Photos have no depth: the preprocess stage is skipped and the bundle must be colour-only.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

use brickseg::capture::images::{
    is_photo, list_photos, read_photo, write_grey_png, write_mask_png, write_rgb_png,
};
use brickseg::capture::{CaptureReader, IndexedReader};
use brickseg::classify::bundle::Bundle;
use brickseg::config::Config;
use brickseg::frame::{Frame, PixelFormat};
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, WallGeometry, draw};
use brickseg::pixel::yuyv_to_rgb;
use brickseg::segment::{Segmented, Segmenter};
use brickseg::stages::StageSettings;

use super::classify::progress_bar;

/// `brickseg segment`.
#[derive(Debug, Clone, Args)]
pub struct SegmentArgs {
    /// The model bundle (default: the config's `models`).
    #[arg(long, value_name = "FILE")]
    pub models: Option<PathBuf>,
    /// A capture file, a photo (PNG/JPG), or a folder of photos.
    #[arg(long = "in", value_name = "PATH")]
    pub input: PathBuf,
    /// Output folder (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The daemon's config: preprocess, postprocess and fusion settings, and the bundle.
    #[arg(long, default_value = "config/brickseg.toml")]
    pub config: PathBuf,
    /// Also write each model's mask after the fuse stage's cleaning.
    #[arg(long)]
    pub cleaned: bool,
    /// At most this many frames of a capture.
    #[arg(long)]
    pub frames: Option<u64>,
}

fn write_outputs(
    out: &Path,
    stem: &str,
    names: &[String],
    (w, h): (usize, usize),
    r: &Segmented<'_>,
    cleaned: bool,
) -> anyhow::Result<()> {
    let (w, h) = (w as u32, h as u32);
    write_mask_png(&out.join(format!("{stem}.fused.png")), r.fused, w, h)?;
    write_grey_png(&out.join(format!("{stem}.confidence.png")), r.confidence, w, h)?;
    for (k, name) in names.iter().enumerate() {
        write_mask_png(&out.join(format!("{stem}.{name}.png")), &r.model_masks[k], w, h)?;
        if cleaned {
            write_mask_png(&out.join(format!("{stem}.{name}.clean.png")), &r.cleaned_masks[k], w, h)?;
        }
    }
    Ok(())
}

pub fn run(args: &SegmentArgs) -> anyhow::Result<()> {
    let config = Config::load(&args.config)?;
    let settings = config.stage_settings();
    let bundle_path = match (&args.models, &config.models) {
        (Some(p), _) | (None, Some(p)) => p.clone(),
        (None, None) => bail!("no model bundle: give --models or set `models` in {}", config.path.display()),
    };
    let bundle = Bundle::load(&bundle_path)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let input = &args.input;
    if input.is_dir() {
        let photos: Vec<PathBuf> = list_photos(input)?.into_iter().map(|p| p.photo).collect();
        if photos.is_empty() {
            bail!("{} holds no photos (.png, .jpg, .jpeg)", input.display());
        }
        segment_photos(args, &settings, &bundle, &bundle_path, &photos)
    } else if is_photo(input) {
        segment_photos(args, &settings, &bundle, &bundle_path, std::slice::from_ref(input))
    } else {
        segment_capture(args, &settings, &bundle, &bundle_path)
    }
}

fn segment_capture(
    args: &SegmentArgs,
    settings: &StageSettings,
    bundle: &Bundle,
    bundle_path: &Path,
) -> anyhow::Result<()> {
    let path = &args.input;
    let mut reader = CaptureReader::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut seg = Segmenter::new(settings, Some((bundle, bundle_path)), reader.description())
        .with_context(|| format!("{} on {}", bundle_path.display(), path.display()))?;
    let names = seg.model_names().to_vec();
    let desc = reader.description().clone();
    let mut joints = Joints::new(settings);
    let total = IndexedReader::open(path).map(|r| r.len()).ok();
    let bar = progress_bar(args.frames.or(total).unwrap_or(0), "segment");
    let mut frame = Frame::default();
    let mut n = 0u64;
    let mut skipped = Vec::new();
    while args.frames.is_none_or(|max| n < max) {
        match reader.next_frame(&mut frame) {
            Ok(true) => {}
            Ok(false) => break,
            // A damaged record the reader steps over: the frames after it are intact.
            Err(err) if err.is_skippable() => {
                bar.suspend(|| tracing::warn!(file = %path.display(), %err, "frame skipped"));
                skipped.push(reader.frames_read() - 1);
                continue;
            }
            Err(err) => return Err(err).with_context(|| format!("reading {}", path.display())),
        }
        // Named by its place in the file, so a skipped frame leaves a gap, not a shift.
        let stem = format!("frame-{:06}", reader.frames_read() - 1);
        let size = seg.size();
        let r = seg.process(&frame).with_context(|| format!("{}", path.display()))?;
        if let Some(v) = r.implausible {
            bar.suspend(|| println!("{stem}: sent as the fail-safe (all brick): {v}"));
        }
        write_outputs(&args.out, &stem, &names, size, &r, args.cleaned)?;
        joints.write(&args.out, &stem, &frame, &desc, &r)?;
        n += 1;
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!(
        "{}: {n} frames segmented by {} models into {}",
        path.display(),
        names.len(),
        args.out.display()
    );
    if !skipped.is_empty() {
        println!("skipped {} damaged frames: {skipped:?}", skipped.len());
    }
    Ok(())
}

/// The joint geometry of a capture's frames and where it is written.
struct Joints {
    cfg: GeometryConfig,
    ws: GeometryWorkspace,
    geo: WallGeometry,
    rgb: Vec<u8>,
}

impl Joints {
    fn new(settings: &StageSettings) -> Joints {
        Joints {
            cfg: GeometryConfig { safety_margin_mm: settings.safety_margin_mm, ..GeometryConfig::default() },
            ws: GeometryWorkspace::new(),
            geo: WallGeometry::default(),
            rgb: Vec::new(),
        }
    }

    /// `<stem>.joints.json` and `<stem>.joints.png`; a frame sent as the fail-safe or without
    /// depth gets an empty geometry, never a guessed one.
    fn write(
        &mut self,
        out: &Path,
        stem: &str,
        frame: &Frame,
        desc: &brickseg::frame::StreamDescription,
        r: &Segmented<'_>,
    ) -> anyhow::Result<()> {
        let intr = &desc.color_intrinsics;
        let degraded = r.implausible.is_some() || r.aligned_depth.is_empty();
        if degraded {
            self.geo.clear();
        } else {
            self.ws
                .extract(
                    &self.cfg,
                    r.before_margin,
                    r.aligned_depth,
                    desc.depth_units_um,
                    intr,
                    &mut self.geo,
                )
                .with_context(|| format!("the joints of {stem}"))?;
        }
        let json = serde_json::json!({ "frame": stem, "degraded": degraded, "geometry": &self.geo });
        let path = out.join(format!("{stem}.joints.json"));
        std::fs::write(&path, json.to_string()).with_context(|| format!("writing {}", path.display()))?;
        let (w, h) = (intr.width as usize, intr.height as usize);
        let rgb: &[u8] = match desc.color.format {
            PixelFormat::Yuyv => {
                self.rgb.resize(w * h * 3, 0);
                yuyv_to_rgb(&frame.color, w, h, &mut self.rgb)
                    .with_context(|| format!("the colour of {stem}"))?;
                &self.rgb
            }
            _ => &frame.color,
        };
        let path = out.join(format!("{stem}.joints.png"));
        write_rgb_png(&path, &draw::draw(rgb, intr, &self.geo), w as u32, h as u32)?;
        Ok(())
    }
}

fn segment_photos(
    args: &SegmentArgs,
    settings: &StageSettings,
    bundle: &Bundle,
    bundle_path: &Path,
    photos: &[PathBuf],
) -> anyhow::Result<()> {
    // One segmenter per photo size (each compiles or takes the bundle's table once).
    let mut segmenters: HashMap<(u32, u32), Segmenter> = HashMap::new();
    let bar = progress_bar(photos.len() as u64, "segment");
    for photo in photos {
        let (w, h, rgb) = read_photo(photo)?;
        let seg = match segmenters.entry((w, h)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(Segmenter::for_photo(
                settings,
                (bundle, bundle_path),
                w,
                h,
                &format!("photo {}", photo.display()),
            )?),
        };
        let names = seg.model_names().to_vec();
        let frame = Frame { color: rgb, ..Frame::default() };
        let stem = photo_stem(photo);
        let size = seg.size();
        let r = seg.process(&frame).with_context(|| format!("{}", photo.display()))?;
        if let Some(v) = r.implausible {
            bar.suspend(|| println!("{stem}: sent as the fail-safe (all brick): {v}"));
        }
        write_outputs(&args.out, &stem, &names, size, &r, args.cleaned)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    println!("{} photos segmented into {}", photos.len(), args.out.display());
    Ok(())
}

/// The stem of a photo's file name (`wall.jpg` -> `wall`).
fn photo_stem(photo: &Path) -> String {
    photo.file_stem().map_or_else(|| "photo".to_string(), |s| s.to_string_lossy().into_owned())
}
