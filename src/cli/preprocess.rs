//! `brickseg preprocess`: runs the configured depth chain, alignment and feature planes.
//!
//! - Capture in, capture out: every frame goes through [`Preprocessor`]; the output capture holds
//!   the filtered depth (aligned to colour when `[align]` is on: then its depth stream has the
//!   colour stream's size and intrinsics and an identity depth-to-colour transform), the colour as
//!   RGB8, and the input's masks and metadata. Feature planes do not fit the capture format; with
//!   `--features DIR` each frame's planes are written as `.npy` files named by frame counter.
//! - One depth image in and out (`.npy` u16 2-D, or 16-bit grey `.png`): the depth chain only (no
//!   colour, so no alignment), with `--fx`, `--units-um`, `--baseline-mm` for the disparity steps;
//!   so a single frame can be checked against another tool, e.g. pyrealsense2.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use brickseg::capture::images::{DepthImage, read_depth_image, write_depth_image};
use brickseg::capture::{CaptureReader, CaptureWriter, WriterOptions};
use brickseg::frame::{Extrinsics, Frame, Intrinsics, PixelFormat};
use brickseg::preprocess::chain::DepthChain;
use brickseg::preprocess::config::PreprocessConfig;
use brickseg::preprocess::depth_units_m_from_um;
use brickseg::preprocess::features::N_PLANES;
use brickseg::preprocess::pipeline::{PreprocessOutput, Preprocessor};
use clap::Args;
use npyz::WriterBuilder;

#[derive(Debug, Args)]
pub struct PreprocessArgs {
    /// Chain configuration (TOML, see config/preprocess.toml); the paper author's when omitted.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Input: a capture file, or one depth image (.npy or 16-bit .png).
    #[arg(long = "in")]
    pub input: PathBuf,
    /// Output: a capture file, or one depth image (.npy or .png) for an image input.
    #[arg(long = "out")]
    pub output: PathBuf,
    /// Also write each frame's feature planes (.npy) into this folder (capture input only).
    #[arg(long)]
    pub features: Option<PathBuf>,
    /// Single-image input: fx of the depth stream in pixels (default: the reference set's 424.2).
    #[arg(long, default_value_t = 424.2)]
    pub fx: f32,
    /// Single-image input: micrometres per Z16 step (default 100, the author's setting).
    #[arg(long, default_value_t = 100.0)]
    pub units_um: f32,
    /// Single-image input: stereo baseline in millimetres (default: the reference set's 50).
    #[arg(long, default_value_t = 50.0)]
    pub baseline_mm: f32,
}

/// Runs the command.
pub fn run(args: &PreprocessArgs) -> anyhow::Result<()> {
    let config = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            PreprocessConfig::from_toml_str(&text).with_context(|| format!("config {}", p.display()))?
        }
        None => PreprocessConfig::author_default(),
    };
    match is_depth_image(&args.input) {
        true => {
            if !is_depth_image(&args.output) {
                bail!("an image input needs an image output (.npy or .png), got {}", args.output.display());
            }
            preprocess_image(&config, args)
        }
        false => {
            let n = preprocess_capture(&config, &args.input, &args.output, args.features.as_deref())?;
            tracing::info!(frames = n, out = %args.output.display(), "preprocessed capture");
            Ok(())
        }
    }
}

/// Whether `p` names one depth image (by extension, as `capture::images::read_depth_image`
/// reads them) rather than a capture.
fn is_depth_image(p: &Path) -> bool {
    matches!(
        p.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref(),
        Some("npy" | "png")
    )
}

fn write_npy<T: npyz::AutoSerialize + Copy>(p: &Path, shape: &[u64], data: &[T]) -> anyhow::Result<()> {
    let file = std::io::BufWriter::new(
        std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
    );
    let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(file).begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(())
}

fn preprocess_image(config: &PreprocessConfig, args: &PreprocessArgs) -> anyhow::Result<()> {
    let DepthImage { width, height, data: depth } =
        read_depth_image(&args.input).with_context(|| format!("--in {}", args.input.display()))?;
    let (w, h) = (width as usize, height as usize);
    let intr = Intrinsics::pinhole(w as u32, h as u32, args.fx, args.fx, w as f32 / 2.0, h as f32 / 2.0);
    let units = depth_units_m_from_um(args.units_um);
    let mut chain =
        DepthChain::new(&config.chain, &intr, units, args.baseline_mm).context("building the depth chain")?;
    let out = chain.process(&depth)?;
    let img = DepthImage { width: out.width as u32, height: out.height as u32, data: out.depth.to_vec() };
    write_depth_image(&args.output, &img).with_context(|| format!("--out {}", args.output.display()))
}

/// Preprocesses every frame of `input` into the capture `output`; returns the frame count.
pub fn preprocess_capture(
    config: &PreprocessConfig,
    input: &Path,
    output: &Path,
    features: Option<&Path>,
) -> anyhow::Result<u64> {
    let mut reader = CaptureReader::open(input).with_context(|| format!("opening {}", input.display()))?;
    let desc = reader.description().clone();
    let mut pre = Preprocessor::new(config, &desc).context("building the pre-processing stages")?;
    let mut out_desc = desc.clone();
    if config.align.enabled {
        out_desc.depth.width = desc.color.width;
        out_desc.depth.height = desc.color.height;
        out_desc.depth_intrinsics = desc.color_intrinsics;
        out_desc.depth_to_color = Extrinsics::IDENTITY;
        out_desc.color.format = PixelFormat::Rgb8;
    }
    let mut text = toml::to_string(config).context("serialising the config")?;
    text.truncate(4096);
    out_desc.provenance.push(("preprocess.tool".into(), format!("brickseg {}", env!("CARGO_PKG_VERSION"))));
    out_desc.provenance.push(("preprocess.source".into(), input.display().to_string()));
    out_desc.provenance.push(("preprocess.config".into(), text));
    if let Some(dir) = features {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut writer = None;
    let mut frame = Frame::default();
    let mut out_frame = Frame::default();
    let mut n = 0u64;
    while reader
        .next_frame(&mut frame)
        .with_context(|| format!("reading frame {n} of {}", input.display()))?
    {
        let out = pre
            .process(&frame.depth, &frame.color)
            .with_context(|| format!("frame {n} (counter {})", frame.counter))?;
        if writer.is_none() {
            // The chain's output size is known now (decimation without alignment changes it).
            if !config.align.enabled {
                out_desc.depth.width = out.width as u32;
                out_desc.depth.height = out.height as u32;
                let mut i = out_desc.depth_intrinsics;
                (i.width, i.height) = (out.width as u32, out.height as u32);
                out_desc.depth_intrinsics = i;
            }
            writer = Some(CaptureWriter::create(output, &out_desc, WriterOptions::default())?);
        }
        out_frame.counter = frame.counter;
        out_frame.device_timestamp_us = frame.device_timestamp_us;
        out_frame.host_timestamp_us = frame.host_timestamp_us;
        out_frame.depth.clear();
        out_frame.depth.extend_from_slice(&out.depth);
        out_frame.color.clear();
        if config.align.enabled {
            out_frame.color.extend_from_slice(&out.rgb);
        } else {
            out_frame.color.extend_from_slice(&frame.color);
        }
        out_frame.mask.clone_from(&frame.mask);
        out_frame.metadata.clone_from(&frame.metadata);
        if let Some(dir) = features {
            write_features(dir, frame.counter, out)?;
        }
        if let Some(w) = writer.as_mut() {
            w.write_frame(&out_frame).with_context(|| format!("writing frame {n}"))?;
        }
        n += 1;
    }
    match writer {
        Some(w) => {
            w.finish().with_context(|| format!("finishing {}", output.display()))?;
        }
        None => {
            CaptureWriter::create(output, &out_desc, WriterOptions::default())?.finish()?;
        }
    }
    Ok(n)
}

fn write_features(dir: &Path, counter: u64, out: &PreprocessOutput) -> anyhow::Result<()> {
    let (w, h) = (out.width as u64, out.height as u64);
    let name = |what: &str| dir.join(format!("{counter:08}_{what}.npy"));
    write_npy(&name("depth"), &[h, w], &out.depth)?;
    if !out.hsv.is_empty() {
        write_npy(&name("hsv"), &[h, w, 3], &out.hsv)?;
    }
    if !out.texture.is_empty() {
        write_npy(&name("texture"), &[N_PLANES as u64, h, w], &out.texture)?;
    }
    if !out.height_mm.is_empty() {
        write_npy(&name("height_mm"), &[h, w], &out.height_mm)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickseg::frame::*;

    const REF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference/librealsense_filters");

    fn description() -> StreamDescription {
        let di = Intrinsics {
            model: DistortionModel::BrownConrady,
            ..Intrinsics::pinhole(424, 240, 424.2, 424.2, 422.8, 114.5)
        };
        let ci = Intrinsics { model: DistortionModel::None, ..di };
        StreamDescription::bare(di, ci, PixelFormat::Rgb8, Extrinsics::IDENTITY, 100.0)
    }

    /// Capture in, capture out: with alignment off the output depth is the reference chain's.
    #[test]
    fn capture_round_trip_matches_the_reference_chain() {
        let (input, want) = (read_seq("u100um_input.npy"), read_seq("u100um_chain_author.npy"));
        let dir = tempfile::tempdir().unwrap();
        let (cin, cout, feats) =
            (dir.path().join("in.bsc"), dir.path().join("out.bsc"), dir.path().join("f"));
        let desc = description();
        let mut w = CaptureWriter::create(&cin, &desc, WriterOptions::default()).unwrap();
        for (k, d) in input.chunks_exact(424 * 240).enumerate() {
            let f = Frame {
                counter: k as u64,
                depth: d.to_vec(),
                color: vec![90; 424 * 240 * 3],
                ..Default::default()
            };
            w.write_frame(&f).unwrap();
        }
        w.finish().unwrap();
        let mut cfg = PreprocessConfig::author_default();
        cfg.align.enabled = false;
        cfg.features.hsv = false;
        cfg.features.texture = false;
        assert_eq!(preprocess_capture(&cfg, &cin, &cout, Some(&feats)).unwrap(), 6);
        let mut r = CaptureReader::open(&cout).unwrap();
        let mut f = Frame::default();
        for k in 0..6 {
            assert!(r.next_frame(&mut f).unwrap());
            assert_eq!(f.depth, &want[k * 424 * 240..(k + 1) * 424 * 240], "frame {k}");
        }
        assert!(!r.next_frame(&mut f).unwrap());
        assert!(feats.join("00000005_height_mm.npy").exists());
        // With alignment (identity, same size), HSV and texture planes are written too.
        let cfg = PreprocessConfig::author_default();
        assert_eq!(preprocess_capture(&cfg, &cin, &cout, Some(&feats)).unwrap(), 6);
        assert!(feats.join("00000000_texture.npy").exists());
    }

    fn read_seq(name: &str) -> Vec<u16> {
        let bytes = std::fs::read(format!("{REF}/{name}")).unwrap();
        npyz::NpyFile::new(&bytes[..]).unwrap().into_vec().unwrap()
    }
}
