//! Frames to and from ordinary image files: PNG/JPEG folders, single 16-bit PNG or `.npy` depth.
//!
//! Every later stage works on captures; these functions are how a user looks at any step
//! (`capture export`), brings in frames from elsewhere (`capture import`), and checks one depth
//! frame against another tool (numpy, OpenCV, librealsense's Python wrapper).
//!
//! # Files written by [`export_frame`] (and read back by [`import_folder`])
//! | file | content |
//! |---|---|
//! | `<stem>_color.png` | RGB8; YUYV streams are converted with [`yuyv_to_rgb`] |
//! | `<stem>_depth.png` | 16-bit grey, the raw Z16 values (0 = invalid), not rescaled |
//! | `<stem>_depth_view.png` | RGB8 false colour, for eyes only (see [`ViewRange`]); never imported |
//! | `<stem>_mask.png` | 8-bit grey, only when the frame has a mask: see [`mask_to_png_value`] |
//!
//! # Mask mapping
//! brickseg's mask values (1 brick, 0 mortar, 255 ignore; see [`crate::frame`]) are nearly
//! invisible in an image viewer, so the PNG uses brick = 255 (white), mortar = 0 (black),
//! ignore = 128 (grey). [`png_value_to_mask`] inverts it; any other grey level is an error
//! rather than a guess (an anti-aliased edge in a hand-edited mask must not turn into "brick").
//!
//! # Depth view
//! Jet colour map (the classic piecewise-linear MATLAB "jet", also librealsense's default
//! colouriser map): near = dark blue, through cyan, yellow, to far = dark red; invalid (0) =
//! black, which jet never produces. The range defaults to the 2nd..98th percentile of the
//! frame's valid depth ([`ViewRange::Percentile`]); [`ViewRange::Millimetres`] pins it, e.g. to
//! brickseg's 100..246 mm working range, so several frames share one scale.
//!
//! # Folder import
//! A folder holds, per frame, `<stem>_color.png` (or `.jpg` / `.jpeg`), `<stem>_depth.png` and
//! optionally `<stem>_mask.png`, plus one TOML description (`capture.toml`, or the folder's only
//! `*.toml`), schema in [`FolderDescription`]. Frames are ordered by stem, byte-wise (so number
//! your stems with leading zeros, as [`frame_stem`] does). Frame `i` gets `counter = i` and
//! `device_timestamp_us = round(i * 1e6 / fps)`; `host_timestamp_us` is 0; the description's
//! provenance gets `imported_from = "image folder <dir>"` appended. Other files
//! (`*_depth_view.png`, notes) are ignored. [`write_folder_description`] writes the TOML for a
//! description, so export followed by import gives the frames back bit for bit.
//!
//! # Photos
//! [`list_photos`] reads a folder of plain pictures for `train`/`eval --images` and `segment`:
//! `<stem>.png|.jpg|.jpeg`, labelled by `<stem>.mask.png` ([`read_photo_mask`]: 0/1 or 0/255,
//! with an ignore value), with optional `<stem>.depth.png` (16-bit Z16 aligned to the photo).
//!
//! # Single depth images
//! [`read_depth_image`] / [`write_depth_image`] take a 16-bit grey PNG or a `.npy` array of
//! `uint16`, shape `(height, width)`, C order (the files in `../shared/reference/` are of that
//! kind); [`read_npy_f32`] reads float32 arrays such as librealsense's disparity outputs.

mod depth_image;
mod export;
mod folder;
mod photos;

pub use depth_image::*;
pub use export::*;
pub use folder::*;
pub use photos::*;

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::{Path, PathBuf};

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ColorType, DynamicImage, ImageEncoder, ImageReader, Limits};
use serde::{Deserialize, Serialize};

use crate::frame::{
    CameraSettings, DepthTable, DeviceInfo, DistortionModel, Extrinsics, Frame, Intrinsics, MASK_BRICK,
    MASK_IGNORE, MASK_MORTAR, MAX_DIMENSION, PixelFormat, StreamDescription, StreamInfo, UsbSpeed,
};
use crate::pixel::{mask_to_png_value, png_value_to_mask, yuyv_to_rgb};

/// What went wrong reading or writing image files.
#[derive(Debug, thiserror::Error)]
pub enum ImageIoError {
    #[error("cannot access {path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Image { path: PathBuf, source: image::ImageError },
    #[error("{path} is {width}x{height}: brickseg takes images up to {max}x{max} pixels{why}")]
    TooLarge { path: PathBuf, width: u32, height: u32, max: u32, why: String },
    #[error("{path}: {reason}")]
    Npy { path: PathBuf, reason: String },
    #[error("{path} holds {found}, expected {expected}")]
    WrongFormat { path: PathBuf, found: String, expected: &'static str },
    #[error("{path} is {width}x{height}, expected {expected_width}x{expected_height} ({what})")]
    SizeMismatch {
        path: PathBuf,
        what: &'static str,
        width: u32,
        height: u32,
        expected_width: u32,
        expected_height: u32,
    },
    #[error("frame {what} buffer has {len} elements, the stream description needs {expected}")]
    BufferSize { what: &'static str, len: usize, expected: usize },
    #[error("{source_name}: pixel ({x}, {y}) has mask value {value}, {allowed}")]
    MaskValue { source_name: String, x: u32, y: u32, value: u8, allowed: &'static str },
    #[error("{path}: {source}")]
    Toml { path: PathBuf, source: toml::de::Error },
    #[error("cannot write the description TOML: {0}")]
    TomlWrite(#[from] toml::ser::Error),
    #[error("{path}: the description is not usable: {reason}")]
    Description { path: PathBuf, reason: String },
    #[error("{dir}: frame {stem:?} has no {what} file")]
    MissingFile { dir: PathBuf, stem: String, what: &'static str },
    #[error("{dir}: frame {stem:?} has more than one colour file ({first} and {second})")]
    DuplicateFile { dir: PathBuf, stem: String, first: String, second: String },
    #[error("{dir} holds no frames (no <stem>_color.png/.jpg with a <stem>_depth.png)")]
    NoFrames { dir: PathBuf },
    #[error("{dir}: {reason}")]
    NoDescription { dir: PathBuf, reason: String },
    #[error("{path}: unsupported file type (use .png or .npy)")]
    UnsupportedExtension { path: PathBuf },
    #[error("{0}")]
    BadArgument(String),
}

type Result<T> = std::result::Result<T, ImageIoError>;

// ---------------------------------------------------------------------------------------------
// Depth views.
// ---------------------------------------------------------------------------------------------

/// Which depth values span the false-colour map of the depth view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ViewRange {
    /// From the `low`-th to the `high`-th percentile (nearest rank over the valid pixels) of the
    /// frame's own valid depth; the default is 2..98, which ignores flying pixels at both ends.
    Percentile { low: f32, high: f32 },
    /// A fixed range in millimetres, e.g. brickseg's working range 100..246 mm (the D435 with
    /// disparity shift 86, paper-method.md).
    Millimetres { near: f32, far: f32 },
}

impl Default for ViewRange {
    fn default() -> Self {
        ViewRange::Percentile { low: 2.0, high: 98.0 }
    }
}

/// The Z16 range `(lo, hi)` a [`ViewRange`] selects in `depth`; `None` when no pixel is valid.
pub fn view_range_z16(depth: &[u16], depth_units_um: f32, range: ViewRange) -> Option<(u16, u16)> {
    match range {
        ViewRange::Percentile { low, high } => {
            let mut valid: Vec<u16> = depth.iter().copied().filter(|&z| z != 0).collect();
            if valid.is_empty() {
                return None;
            }
            let n = valid.len();
            let rank = |p: f32| ((p.clamp(0.0, 100.0) / 100.0 * (n - 1) as f32).round() as usize).min(n - 1);
            let (lo_i, hi_i) = (rank(low.min(high)), rank(high.max(low)));
            let lo = *valid.select_nth_unstable(lo_i).1;
            let hi = *valid.select_nth_unstable(hi_i).1;
            Some((lo, hi))
        }
        ViewRange::Millimetres { near, far } => {
            if depth_units_um.is_nan() || depth_units_um <= 0.0 {
                return None;
            }
            let to_z = |mm: f32| (mm * 1000.0 / depth_units_um).round().clamp(1.0, 65535.0) as u16;
            Some((to_z(near.min(far)), to_z(near.max(far))))
        }
    }
}

/// The jet colour map at `t` in `0..=1`: r, g, b each `clamp(1.5 - |4t - k|)` with k = 3, 2, 1.
pub fn jet(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0);
    let ch = |k: f32| ((1.5 - (4.0 * t - k).abs()).clamp(0.0, 1.0) * 255.0).round() as u8;
    [ch(3.0), ch(2.0), ch(1.0)]
}

/// False-colour RGB8 view of a depth frame (see the module docs); invalid pixels are black.
pub fn depth_view_rgb(depth: &[u16], depth_units_um: f32, range: ViewRange) -> Vec<u8> {
    let mut out = vec![0u8; depth.len() * 3];
    let Some((lo, hi)) = view_range_z16(depth, depth_units_um, range) else { return out };
    let span = (hi as f32 - lo as f32).max(1.0);
    for (&z, px) in depth.iter().zip(out.chunks_exact_mut(3)) {
        if z != 0 {
            px.copy_from_slice(&jet((z as f32 - lo as f32) / span));
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// PNG helpers.
// ---------------------------------------------------------------------------------------------

fn create(path: &Path) -> Result<BufWriter<File>> {
    File::create(path)
        .map(BufWriter::new)
        .map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })
}

/// Writes a PNG with fast deflate: exports are for looking at, and the default level costs
/// several times the time for a few percent of size.
fn write_png(
    path: &Path,
    bytes: &[u8],
    width: u32,
    height: u32,
    color: image::ExtendedColorType,
) -> Result<()> {
    let w = create(path)?;
    PngEncoder::new_with_quality(w, CompressionType::Fast, FilterType::Adaptive)
        .write_image(bytes, width, height, color)
        .map_err(|source| ImageIoError::Image { path: path.to_path_buf(), source })
}

fn write_png_u16(path: &Path, data: &[u16], width: u32, height: u32) -> Result<()> {
    // PNG stores 16-bit samples big-endian; the encoder takes native-endian bytes and swaps.
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    write_png(path, &bytes, width, height, image::ExtendedColorType::L16)
}

fn decode(path: &Path) -> Result<DynamicImage> {
    let mut reader = ImageReader::open(path)
        .map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })?
        .with_guessed_format()
        .map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })?;
    // The header first: an image too large is refused saying how large, before any decoding
    // (the decoder's own "Image size exceeds limit" names neither).
    let (width, height) = ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })?
        .into_dimensions()
        .map_err(|source| ImageIoError::Image { path: path.to_path_buf(), source })?;
    let too_large = |why: String| ImageIoError::TooLarge {
        path: path.to_path_buf(),
        width,
        height,
        max: MAX_DIMENSION,
        why,
    };
    if width > MAX_DIMENSION || height > MAX_DIMENSION {
        return Err(too_large(String::new()));
    }
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_DIMENSION);
    limits.max_image_height = Some(MAX_DIMENSION);
    let alloc = limits.max_alloc;
    reader.limits(limits);
    reader.decode().map_err(|source| match source {
        image::ImageError::Limits(e) => too_large(format!(
            " and {} MiB decoded ({e})",
            alloc.map_or_else(|| "unlimited".to_string(), |a| (a >> 20).to_string())
        )),
        source => ImageIoError::Image { path: path.to_path_buf(), source },
    })
}

fn color_name(c: ColorType) -> String {
    format!("{c:?} pixels")
}

fn read_png_u16(path: &Path) -> Result<(u32, u32, Vec<u16>)> {
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    match img {
        DynamicImage::ImageLuma16(buf) => Ok((w, h, buf.into_raw())),
        other => Err(ImageIoError::WrongFormat {
            path: path.to_path_buf(),
            found: color_name(other.color()),
            expected: "16-bit grey depth (raw Z16 values); an 8-bit PNG has lost the depth",
        }),
    }
}

fn read_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    match img {
        DynamicImage::ImageRgb8(buf) => Ok((w, h, buf.into_raw())),
        // Alpha carries nothing for a camera frame; drop it.
        DynamicImage::ImageRgba8(buf) => {
            Ok((w, h, buf.into_raw().chunks_exact(4).flat_map(|p| [p[0], p[1], p[2]]).collect()))
        }
        other => Err(ImageIoError::WrongFormat {
            path: path.to_path_buf(),
            found: color_name(other.color()),
            expected: "8-bit RGB (or RGBA) colour",
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jet_ends_and_black() {
        assert_eq!(jet(0.0), [0, 0, 128]);
        assert_eq!(jet(1.0), [128, 0, 0]);
        assert_eq!(jet(0.5), [128, 255, 128]);
        for i in 0..=100 {
            assert_ne!(jet(i as f32 / 100.0), [0, 0, 0]);
        }
    }

    #[test]
    fn view_range() {
        let depth: Vec<u16> = (0..=100).collect(); // 0 is invalid: 100 valid values 1..=100
        assert_eq!(
            view_range_z16(&depth, 100.0, ViewRange::Percentile { low: 0.0, high: 100.0 }),
            Some((1, 100))
        );
        assert_eq!(view_range_z16(&depth, 100.0, ViewRange::default()), Some((3, 98)));
        assert_eq!(view_range_z16(&[0, 0], 100.0, ViewRange::default()), None);
        assert_eq!(
            view_range_z16(&depth, 100.0, ViewRange::Millimetres { near: 100.0, far: 246.0 }),
            Some((1000, 2460))
        );
        let v = depth_view_rgb(&[0, 5, 10], 100.0, ViewRange::Percentile { low: 0.0, high: 100.0 });
        assert_eq!(&v[..3], &[0, 0, 0]);
        assert_eq!(&v[3..6], &jet(0.0));
        assert_eq!(&v[6..], &jet(1.0));
    }

    #[test]
    fn toml_round_trip_of_float_values() {
        for v in [0.1f32, 424.2, 1e-7, 50.17, -0.00062, 613.42] {
            assert_eq!(f32_for_toml(v) as f32, v);
        }
    }
}
