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

fn read_mask(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    let img = decode(path)?;
    let (w, h) = (img.width(), img.height());
    let DynamicImage::ImageLuma8(buf) = img else {
        return Err(ImageIoError::WrongFormat {
            path: path.to_path_buf(),
            found: color_name(img.color()),
            expected: "8-bit grey mask (255 brick, 0 mortar, 128 ignore)",
        });
    };
    let mut raw = buf.into_raw();
    for (i, g) in raw.iter_mut().enumerate() {
        *g = png_value_to_mask(*g).ok_or_else(|| ImageIoError::MaskValue {
            source_name: path.display().to_string(),
            x: (i % w as usize) as u32,
            y: (i / w as usize) as u32,
            value: *g,
            allowed: "a mask PNG holds only 255 (brick), 0 (mortar) and 128 (ignore)",
        })?;
    }
    Ok((w, h, raw))
}

// ---------------------------------------------------------------------------------------------
// Export.
// ---------------------------------------------------------------------------------------------

/// The stem [`export_frame`] callers should use for frame `index`: `frame_000042`, zero-padded so
/// byte order is frame order on import.
pub fn frame_stem(index: u64) -> String {
    format!("frame_{index:06}")
}

/// Checks a frame's buffers against the description.
fn check_frame(desc: &StreamDescription, frame: &Frame) -> Result<()> {
    let need = [
        ("depth", frame.depth.len(), desc.depth.pixels()),
        ("colour", frame.color.len(), desc.color.frame_bytes()),
    ];
    for (what, len, expected) in need {
        if len != expected {
            return Err(ImageIoError::BufferSize { what, len, expected });
        }
    }
    if let Some(m) = &frame.mask
        && m.len() != desc.color.pixels()
    {
        return Err(ImageIoError::BufferSize { what: "mask", len: m.len(), expected: desc.color.pixels() });
    }
    Ok(())
}

/// The frame's colour as tightly packed RGB8 (converting YUYV).
pub fn color_as_rgb(desc: &StreamDescription, frame: &Frame) -> Result<Vec<u8>> {
    match desc.color.format {
        PixelFormat::Rgb8 => Ok(frame.color.clone()),
        PixelFormat::Yuyv => {
            if !desc.color.width.is_multiple_of(2) {
                return Err(ImageIoError::BadArgument(format!("YUYV width {} is odd", desc.color.width)));
            }
            let mut rgb = vec![0u8; desc.color.pixels() * 3];
            yuyv_to_rgb(&frame.color, desc.color.width as usize, desc.color.height as usize, &mut rgb)
                .map_err(|e| ImageIoError::BadArgument(e.to_string()))?;
            Ok(rgb)
        }
        PixelFormat::Z16 => Err(ImageIoError::BadArgument("the colour stream is Z16".to_string())),
    }
}

/// Writes `<stem>_preview.jpg` into `dir`: colour, false-colour depth view and mask (brick
/// white, mortar black, ignore grey; all grey without a mask) side by side, each scaled down
/// by `shrink` (1 = full size), JPEG quality 85. For documentation and quick looks: the PNG
/// files of [`export_frame`] are the lossless record.
pub fn write_preview(
    desc: &StreamDescription,
    frame: &Frame,
    dir: &Path,
    stem: &str,
    view: ViewRange,
    shrink: u32,
) -> Result<PathBuf> {
    check_frame(desc, frame)?;
    if shrink == 0 || shrink > 16 {
        return Err(ImageIoError::BadArgument(format!("preview shrink {shrink} is not in 1..=16")));
    }
    let (cw, ch) = (desc.color.width, desc.color.height);
    let (dw, dh) = (desc.depth.width, desc.depth.height);
    let to_image = |w: u32, h: u32, rgb: Vec<u8>| {
        image::RgbImage::from_raw(w, h, rgb).ok_or(ImageIoError::BufferSize {
            what: "preview",
            len: 0,
            expected: (w * h * 3) as usize,
        })
    };
    let color = to_image(cw, ch, color_as_rgb(desc, frame)?)?;
    let depth = to_image(dw, dh, depth_view_rgb(&frame.depth, desc.depth_units_um, view))?;
    let mask_rgb: Vec<u8> = match &frame.mask {
        Some(m) => m
            .iter()
            .flat_map(|&v| {
                let g = match v {
                    MASK_BRICK => 255,
                    MASK_MORTAR => 0,
                    _ => 128,
                };
                [g, g, g]
            })
            .collect(),
        None => vec![128; desc.color.pixels() * 3],
    };
    let mask = to_image(cw, ch, mask_rgb)?;
    let (tw, th) = (cw.div_ceil(shrink), ch.div_ceil(shrink));
    let mut strip = image::RgbImage::new(3 * tw, th);
    for (k, img) in [color, depth, mask].into_iter().enumerate() {
        let small = image::imageops::resize(&img, tw, th, image::imageops::FilterType::Triangle);
        image::imageops::replace(&mut strip, &small, i64::from(k as u32 * tw), 0);
    }
    let path = dir.join(format!("{stem}_preview.jpg"));
    let file = File::create(&path).map_err(|source| ImageIoError::Io { path: path.clone(), source })?;
    let mut out = BufWriter::new(file);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 85)
        .encode_image(&strip)
        .map_err(|source| ImageIoError::Image { path: path.clone(), source })?;
    Ok(path)
}

/// Writes `<stem>_color.png`, `<stem>_depth.png`, `<stem>_depth_view.png` (default
/// [`ViewRange`]) and, if the frame has a mask, `<stem>_mask.png` into `dir` (which must exist);
/// returns the paths written, in that order. See the module docs for the content of each.
pub fn export_frame(desc: &StreamDescription, frame: &Frame, dir: &Path, stem: &str) -> Result<Vec<PathBuf>> {
    export_frame_with_view(desc, frame, dir, stem, ViewRange::default())
}

/// [`export_frame`] with a chosen depth-view range.
pub fn export_frame_with_view(
    desc: &StreamDescription,
    frame: &Frame,
    dir: &Path,
    stem: &str,
    view: ViewRange,
) -> Result<Vec<PathBuf>> {
    check_frame(desc, frame)?;
    if stem.is_empty() || stem.contains(['/', '\\']) {
        return Err(ImageIoError::BadArgument(format!("stem {stem:?} must be a plain, non-empty file name")));
    }
    let (cw, ch) = (desc.color.width, desc.color.height);
    let (dw, dh) = (desc.depth.width, desc.depth.height);
    let mut written = Vec::with_capacity(4);

    let path = dir.join(format!("{stem}_color.png"));
    write_png(&path, &color_as_rgb(desc, frame)?, cw, ch, image::ExtendedColorType::Rgb8)?;
    written.push(path);

    let path = dir.join(format!("{stem}_depth.png"));
    write_png_u16(&path, &frame.depth, dw, dh)?;
    written.push(path);

    let path = dir.join(format!("{stem}_depth_view.png"));
    let view_rgb = depth_view_rgb(&frame.depth, desc.depth_units_um, view);
    write_png(&path, &view_rgb, dw, dh, image::ExtendedColorType::Rgb8)?;
    written.push(path);

    if let Some(mask) = &frame.mask {
        let mut grey = Vec::with_capacity(mask.len());
        for (i, &m) in mask.iter().enumerate() {
            grey.push(mask_to_png_value(m).ok_or_else(|| ImageIoError::MaskValue {
                source_name: format!("frame {} mask", frame.counter),
                x: (i % cw as usize) as u32,
                y: (i / cw as usize) as u32,
                value: m,
                allowed: "masks hold only 1 (brick), 0 (mortar) and 255 (ignore)",
            })?);
        }
        let path = dir.join(format!("{stem}_mask.png"));
        write_png(&path, &grey, cw, ch, image::ExtendedColorType::L8)?;
        written.push(path);
    }
    Ok(written)
}

// ---------------------------------------------------------------------------------------------
// The folder description (TOML).
// ---------------------------------------------------------------------------------------------

/// The TOML description of an image folder. Unknown keys are errors.
///
/// ```toml
/// fps = 30                  # nominal frame rate (1..=1000); sets the frames' timestamps
/// depth_units_um = 100.0    # micrometres per Z16 step
/// baseline_mm = 50.0        # stereo baseline
///
/// [depth_intrinsics]        # also [color_intrinsics]; width/height are the image sizes
/// width = 848
/// height = 480
/// fx = 424.2
/// fy = 424.2
/// ppx = 422.8
/// ppy = 234.5
/// model = "brown_conrady"   # optional: none (default) | brown_conrady |
///                           #   modified_brown_conrady | inverse_brown_conrady
/// coeffs = [0.0, 0.0, 0.0, 0.0, 0.0]   # optional, k1 k2 p1 p2 k3, default zeros
///
/// [depth_to_color]          # p_colour = R p_depth + t
/// rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]   # row-major 3x3
/// translation = [0.015, 0.0, 0.0]                             # metres
///
/// [device]                  # optional; defaults "unknown", "", "", "unknown"
/// model = "Intel RealSense D435"
/// serial = "728612070259"
/// firmware = "05.09.14.00"
/// usb_speed = "super"       # unknown | high | super | super_plus
///
/// [settings]                # optional; defaults "unknown", 0, 65536, 0, none
/// preset = "High Accuracy"
/// depth_clamp_min = 0
/// depth_clamp_max = 65536
/// disparity_shift = 86
/// laser_power_mw = 150.0
///
/// [provenance]              # optional free-form string pairs
/// generator = "..."
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FolderDescription {
    pub fps: u32,
    pub depth_units_um: f64,
    pub baseline_mm: f64,
    pub depth_intrinsics: TomlIntrinsics,
    pub color_intrinsics: TomlIntrinsics,
    pub depth_to_color: TomlExtrinsics,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<TomlDevice>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<TomlSettings>,
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub provenance: BTreeMap<String, String>,
}

/// `[depth_intrinsics]` / `[color_intrinsics]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlIntrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub ppx: f64,
    pub ppy: f64,
    #[serde(default = "no_distortion")]
    pub model: DistortionModel,
    #[serde(default)]
    pub coeffs: [f64; 5],
}

fn no_distortion() -> DistortionModel {
    DistortionModel::None
}

/// `[depth_to_color]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlExtrinsics {
    /// Row-major 3x3.
    pub rotation: [f64; 9],
    /// Metres.
    pub translation: [f64; 3],
}

/// `[device]` of [`FolderDescription`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlDevice {
    #[serde(default = "unknown")]
    pub model: String,
    #[serde(default)]
    pub serial: String,
    #[serde(default)]
    pub firmware: String,
    #[serde(default = "unknown_speed")]
    pub usb_speed: UsbSpeed,
}

fn unknown() -> String {
    "unknown".to_string()
}

fn unknown_speed() -> UsbSpeed {
    UsbSpeed::Unknown
}

/// `[settings]` of [`FolderDescription`]; defaults are the D435's depth-table defaults
/// (d435-protocol.md section 5.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TomlSettings {
    #[serde(default = "unknown")]
    pub preset: String,
    #[serde(default)]
    pub depth_clamp_min: i32,
    #[serde(default = "default_clamp_max")]
    pub depth_clamp_max: i32,
    #[serde(default)]
    pub disparity_shift: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub laser_power_mw: Option<f64>,
}

fn default_clamp_max() -> i32 {
    65536
}

/// f32 -> f64 through the shortest decimal that names the f32, so the TOML reads `0.1`, not
/// `0.10000000149011612`; converting back with `as f32` gives the same f32.
fn f32_for_toml(v: f32) -> f64 {
    v.to_string().parse::<f64>().unwrap_or(v as f64)
}

impl TomlIntrinsics {
    fn from_intrinsics(i: &Intrinsics) -> Self {
        TomlIntrinsics {
            width: i.width,
            height: i.height,
            fx: f32_for_toml(i.fx),
            fy: f32_for_toml(i.fy),
            ppx: f32_for_toml(i.ppx),
            ppy: f32_for_toml(i.ppy),
            model: i.model,
            coeffs: i.coeffs.map(f32_for_toml),
        }
    }

    fn to_intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: self.width,
            height: self.height,
            fx: self.fx as f32,
            fy: self.fy as f32,
            ppx: self.ppx as f32,
            ppy: self.ppy as f32,
            model: self.model,
            coeffs: self.coeffs.map(|c| c as f32),
        }
    }
}

impl FolderDescription {
    /// The TOML form of a stream description (colour is described as RGB8, the form exported).
    pub fn from_description(desc: &StreamDescription) -> Self {
        let s = &desc.settings;
        FolderDescription {
            fps: desc.depth.fps,
            depth_units_um: f32_for_toml(desc.depth_units_um),
            baseline_mm: f32_for_toml(desc.baseline_mm),
            depth_intrinsics: TomlIntrinsics::from_intrinsics(&desc.depth_intrinsics),
            color_intrinsics: TomlIntrinsics::from_intrinsics(&desc.color_intrinsics),
            depth_to_color: TomlExtrinsics {
                rotation: desc.depth_to_color.rotation.map(f32_for_toml),
                translation: desc.depth_to_color.translation.map(f32_for_toml),
            },
            device: Some(TomlDevice {
                model: desc.device.model.clone(),
                serial: desc.device.serial.clone(),
                firmware: desc.device.firmware.clone(),
                usb_speed: desc.device.usb_speed,
            }),
            settings: Some(TomlSettings {
                preset: s.preset.clone(),
                depth_clamp_min: s.depth_table.depth_clamp_min,
                depth_clamp_max: s.depth_table.depth_clamp_max,
                disparity_shift: s.depth_table.disparity_shift,
                laser_power_mw: s.laser_power_mw.map(f32_for_toml),
            }),
            provenance: desc.provenance.iter().cloned().collect(),
        }
    }

    /// The stream description: both streams at `fps`, depth Z16, colour RGB8. Checked with
    /// [`StreamDescription::validate`] plus `1..=1000` fps and a whole-micrometre-representable
    /// depth unit for the depth table.
    pub fn to_description(&self) -> std::result::Result<StreamDescription, String> {
        if !(1..=1000).contains(&self.fps) {
            return Err(format!("fps = {} is outside 1..=1000", self.fps));
        }
        if !(self.depth_units_um.is_finite() && self.depth_units_um > 0.0 && self.depth_units_um <= 1e6) {
            return Err(format!("depth_units_um = {} is outside (0, 1e6]", self.depth_units_um));
        }
        if !(self.baseline_mm.is_finite() && self.baseline_mm > 0.0) {
            return Err(format!("baseline_mm = {} is not positive", self.baseline_mm));
        }
        let d = self.depth_intrinsics.to_intrinsics();
        let c = self.color_intrinsics.to_intrinsics();
        let dev = self.device.clone().unwrap_or(TomlDevice {
            model: unknown(),
            serial: String::new(),
            firmware: String::new(),
            usb_speed: UsbSpeed::Unknown,
        });
        let set = self.settings.clone().unwrap_or(TomlSettings {
            preset: unknown(),
            depth_clamp_min: 0,
            depth_clamp_max: default_clamp_max(),
            disparity_shift: 0,
            laser_power_mw: None,
        });
        let desc = StreamDescription {
            device: DeviceInfo {
                model: dev.model,
                serial: dev.serial,
                firmware: dev.firmware,
                usb_speed: dev.usb_speed,
            },
            depth: StreamInfo { width: d.width, height: d.height, format: PixelFormat::Z16, fps: self.fps },
            color: StreamInfo { width: c.width, height: c.height, format: PixelFormat::Rgb8, fps: self.fps },
            depth_units_um: self.depth_units_um as f32,
            depth_intrinsics: d,
            color_intrinsics: c,
            depth_to_color: Extrinsics {
                rotation: self.depth_to_color.rotation.map(|v| v as f32),
                translation: self.depth_to_color.translation.map(|v| v as f32),
            },
            baseline_mm: self.baseline_mm as f32,
            settings: CameraSettings {
                preset: set.preset,
                depth_table: DepthTable {
                    depth_units_um: self.depth_units_um.round().max(1.0) as u32,
                    depth_clamp_min: set.depth_clamp_min,
                    depth_clamp_max: set.depth_clamp_max,
                    disparity_shift: set.disparity_shift,
                },
                laser_power_mw: set.laser_power_mw.map(|v| v as f32),
            },
            provenance: self.provenance.iter().map(|(k, v)| (k.clone(), v.clone())).collect(),
        };
        desc.validate()?;
        Ok(desc)
    }
}

/// Parses a folder description from TOML text (`path` only names the source in errors).
pub fn parse_folder_description(text: &str, path: &Path) -> Result<StreamDescription> {
    let raw: FolderDescription =
        toml::from_str(text).map_err(|source| ImageIoError::Toml { path: path.to_path_buf(), source })?;
    raw.to_description().map_err(|reason| ImageIoError::Description { path: path.to_path_buf(), reason })
}

/// Writes `dir/capture.toml` describing `desc` in the [`FolderDescription`] schema; returns its
/// path. With [`export_frame`] this makes a folder that [`import_folder`] reads back.
pub fn write_folder_description(desc: &StreamDescription, dir: &Path) -> Result<PathBuf> {
    let text = toml::to_string(&FolderDescription::from_description(desc))?;
    let path = dir.join(DESCRIPTION_FILE);
    std::fs::write(&path, text).map_err(|source| ImageIoError::Io { path: path.clone(), source })?;
    Ok(path)
}

/// The description file [`import_folder`] looks for first.
pub const DESCRIPTION_FILE: &str = "capture.toml";

// ---------------------------------------------------------------------------------------------
// Folder import.
// ---------------------------------------------------------------------------------------------

#[derive(Default)]
struct StemFiles {
    color: Option<PathBuf>,
    depth: Option<PathBuf>,
    mask: Option<PathBuf>,
}

fn find_description(dir: &Path, names: &[String]) -> Result<PathBuf> {
    if names.iter().any(|n| n == DESCRIPTION_FILE) {
        return Ok(dir.join(DESCRIPTION_FILE));
    }
    let tomls: Vec<&String> = names.iter().filter(|n| n.ends_with(".toml")).collect();
    match tomls.as_slice() {
        [one] => Ok(dir.join(one)),
        [] => Err(ImageIoError::NoDescription {
            dir: dir.to_path_buf(),
            reason: format!("no {DESCRIPTION_FILE} (or other single .toml) describing the frames"),
        }),
        many => Err(ImageIoError::NoDescription {
            dir: dir.to_path_buf(),
            reason: format!(
                "no {DESCRIPTION_FILE}, and {} .toml files to choose from: {}",
                many.len(),
                many.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
            ),
        }),
    }
}

/// The names of the plain files of `dir` (UTF-8 names only), sorted.
fn file_names(dir: &Path) -> Result<Vec<String>> {
    let io = |source| ImageIoError::Io { path: dir.to_path_buf(), source };
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let kind = entry.file_type().map_err(io)?;
        // A symbolic link counts as what it points at (people link a dataset's photos into a
        // folder); a link that points nowhere is an error naming it, not a file that vanished.
        let is_file = if kind.is_symlink() {
            let path = entry.path();
            std::fs::metadata(&path).map_err(|source| ImageIoError::Io { path, source })?.is_file()
        } else {
            kind.is_file()
        };
        if is_file && let Some(n) = entry.file_name().to_str() {
            names.push(n.to_string());
        }
    }
    names.sort();
    Ok(names)
}

/// Reads a folder of frames (naming rule and TOML schema in the module docs and
/// [`FolderDescription`]) into a description and frames in stem order. Each image must have its
/// stream's size from the TOML; depth must be a 16-bit grey PNG; colour 8-bit RGB/RGBA PNG or
/// JPEG; masks 8-bit grey with only 0/128/255.
pub fn import_folder(dir: &Path) -> Result<(StreamDescription, Vec<Frame>)> {
    let names = file_names(dir)?;
    let toml_path = find_description(dir, &names)?;
    let text = std::fs::read_to_string(&toml_path)
        .map_err(|source| ImageIoError::Io { path: toml_path.clone(), source })?;
    let mut desc = parse_folder_description(&text, &toml_path)?;

    let mut stems: BTreeMap<String, StemFiles> = BTreeMap::new();
    for n in &names {
        let lower = n.to_ascii_lowercase();
        let (stem, slot) = if let Some(i) = [("_color.png", 10), ("_color.jpg", 10), ("_color.jpeg", 11)]
            .iter()
            .find_map(|(suffix, len)| lower.ends_with(suffix).then_some(n.len() - len))
        {
            (&n[..i], 0)
        } else if lower.ends_with("_depth.png") {
            (&n[..n.len() - 10], 1)
        } else if lower.ends_with("_mask.png") {
            (&n[..n.len() - 9], 2)
        } else {
            continue;
        };
        let files = stems.entry(stem.to_string()).or_default();
        let path = dir.join(n);
        let target = match slot {
            0 => &mut files.color,
            1 => &mut files.depth,
            _ => &mut files.mask,
        };
        if let Some(first) = target {
            return Err(ImageIoError::DuplicateFile {
                dir: dir.to_path_buf(),
                stem: stem.to_string(),
                first: first.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default(),
                second: n.clone(),
            });
        }
        *target = Some(path);
    }
    if stems.is_empty() {
        return Err(ImageIoError::NoFrames { dir: dir.to_path_buf() });
    }

    let check = |path: &Path, what, w: u32, h: u32, s: &StreamInfo| {
        if (w, h) != (s.width, s.height) {
            Err(ImageIoError::SizeMismatch {
                path: path.to_path_buf(),
                what,
                width: w,
                height: h,
                expected_width: s.width,
                expected_height: s.height,
            })
        } else {
            Ok(())
        }
    };
    let mut frames = Vec::with_capacity(stems.len());
    for (i, (stem, files)) in stems.into_iter().enumerate() {
        let missing = |what| ImageIoError::MissingFile { dir: dir.to_path_buf(), stem: stem.clone(), what };
        let color_path = files.color.ok_or_else(|| missing("colour (<stem>_color.png/.jpg)"))?;
        let depth_path = files.depth.ok_or_else(|| missing("depth (<stem>_depth.png)"))?;
        let (w, h, color) = read_rgb(&color_path)?;
        check(&color_path, "the colour size in the TOML", w, h, &desc.color)?;
        let (w, h, depth) = read_png_u16(&depth_path)?;
        check(&depth_path, "the depth size in the TOML", w, h, &desc.depth)?;
        let mask = match files.mask {
            Some(p) => {
                let (w, h, m) = read_mask(&p)?;
                check(&p, "masks are in the colour frame", w, h, &desc.color)?;
                Some(m)
            }
            None => None,
        };
        frames.push(Frame {
            counter: i as u64,
            device_timestamp_us: ((i as f64) * 1e6 / desc.depth.fps as f64).round() as u64,
            host_timestamp_us: 0,
            depth,
            color,
            mask,
            metadata: None,
        });
    }
    desc.provenance.push(("imported_from".to_string(), format!("image folder {}", dir.display())));
    Ok((desc, frames))
}

// ---------------------------------------------------------------------------------------------
// Single depth images.
// ---------------------------------------------------------------------------------------------

/// One depth frame: `width * height` Z16 values, row-major.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
}

/// An N-dimensional float32 array read from `.npy`, C order.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyF32 {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

enum Kind {
    Png,
    Npy,
}

fn kind_of(path: &Path) -> Result<Kind> {
    match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        Some("png") => Ok(Kind::Png),
        Some("npy") => Ok(Kind::Npy),
        _ => Err(ImageIoError::UnsupportedExtension { path: path.to_path_buf() }),
    }
}

/// Opens a `.npy`, checks the element type is `type_char` of `size` bytes, not pickled, C order,
/// with at most `MAX_DIMENSION^2 * 16` elements; returns the file and its shape.
fn open_npy(
    path: &Path,
    type_char: npyz::TypeChar,
    size: u64,
    expected: &'static str,
) -> Result<(npyz::NpyFile<BufReader<File>>, Vec<usize>)> {
    let npy_err = |reason: String| ImageIoError::Npy { path: path.to_path_buf(), reason };
    let f = File::open(path).map_err(|source| ImageIoError::Io { path: path.to_path_buf(), source })?;
    let npy =
        npyz::NpyFile::new(BufReader::new(f)).map_err(|e| npy_err(format!("not a readable .npy: {e}")))?;
    match npy.dtype() {
        npyz::DType::Plain(ts) if ts.type_char() == type_char && ts.size_field() == size => {}
        other => {
            return Err(ImageIoError::WrongFormat {
                path: path.to_path_buf(),
                found: format!("dtype {}", other.descr()),
                expected,
            });
        }
    }
    if npy.order() != npyz::Order::C {
        return Err(npy_err("the array is in Fortran order; save it C-contiguous".to_string()));
    }
    let limit = (MAX_DIMENSION as u64).pow(2) * 16;
    let mut total: u64 = 1;
    for &d in npy.shape() {
        total = total.saturating_mul(d);
    }
    if total > limit {
        return Err(npy_err(format!("shape {:?} holds more than {limit} elements", npy.shape())));
    }
    let shape = npy.shape().iter().map(|&d| d as usize).collect();
    Ok((npy, shape))
}

/// Reads a depth image: a 16-bit grey PNG, or a `.npy` of `uint16` (either byte order) with
/// shape `(height, width)` in C order. The extension decides (`.png` / `.npy`).
pub fn read_depth_image(path: &Path) -> Result<DepthImage> {
    match kind_of(path)? {
        Kind::Png => {
            let (width, height, data) = read_png_u16(path)?;
            Ok(DepthImage { width, height, data })
        }
        Kind::Npy => {
            let (npy, shape) = open_npy(path, npyz::TypeChar::Uint, 2, "uint16 depth")?;
            let [h, w] = shape[..] else {
                return Err(ImageIoError::Npy {
                    path: path.to_path_buf(),
                    reason: format!("shape {shape:?}: a depth image is 2-D (height, width)"),
                });
            };
            if w == 0 || h == 0 || w > MAX_DIMENSION as usize || h > MAX_DIMENSION as usize {
                return Err(ImageIoError::Npy {
                    path: path.to_path_buf(),
                    reason: format!("shape {shape:?}: each side must be 1..={MAX_DIMENSION}"),
                });
            }
            let data: Vec<u16> = npy
                .into_vec()
                .map_err(|e| ImageIoError::Npy { path: path.to_path_buf(), reason: format!("data: {e}") })?;
            Ok(DepthImage { width: w as u32, height: h as u32, data })
        }
    }
}

/// Writes a depth image as a 16-bit grey PNG or a little-endian `uint16` `.npy` of shape
/// `(height, width)`, by extension.
pub fn write_depth_image(path: &Path, img: &DepthImage) -> Result<()> {
    let expected = img.width as usize * img.height as usize;
    if img.data.len() != expected || img.width == 0 || img.height == 0 {
        return Err(ImageIoError::BufferSize { what: "depth image", len: img.data.len(), expected });
    }
    match kind_of(path)? {
        Kind::Png => write_png_u16(path, &img.data, img.width, img.height),
        Kind::Npy => {
            use npyz::WriterBuilder;
            let io = |source| ImageIoError::Io { path: path.to_path_buf(), source };
            let dtype = npyz::DType::Plain("<u2".parse().map_err(|e| ImageIoError::Npy {
                path: path.to_path_buf(),
                reason: format!("dtype: {e}"),
            })?);
            let mut w = npyz::WriteOptions::new()
                .dtype(dtype)
                .shape(&[img.height as u64, img.width as u64])
                .writer(create(path)?)
                .begin_nd()
                .map_err(io)?;
            w.extend(img.data.iter().copied()).map_err(io)?;
            w.finish().map_err(io)
        }
    }
}

/// Reads a `float32` `.npy` (either byte order, C order, any shape), e.g. librealsense's
/// DISPARITY32 reference outputs.
pub fn read_npy_f32(path: &Path) -> Result<NpyF32> {
    if !matches!(kind_of(path)?, Kind::Npy) {
        return Err(ImageIoError::UnsupportedExtension { path: path.to_path_buf() });
    }
    let (npy, shape) = open_npy(path, npyz::TypeChar::Float, 4, "float32")?;
    let data: Vec<f32> = npy
        .into_vec()
        .map_err(|e| ImageIoError::Npy { path: path.to_path_buf(), reason: format!("data: {e}") })?;
    Ok(NpyF32 { shape, data })
}

// ---------------------------------------------------------------------------------------------
// Photos: plain PNG/JPG pictures with optional mask and depth (train, eval and segment).
// ---------------------------------------------------------------------------------------------

/// Suffix of a photo's mask file: `wall.jpg` is labelled by `wall.mask.png`.
pub const PHOTO_MASK_SUFFIX: &str = ".mask.png";
/// Suffix of a photo's optional depth file: `wall.depth.png`, 16-bit Z16 aligned to the photo.
pub const PHOTO_DEPTH_SUFFIX: &str = ".depth.png";

/// One photo of a folder and the files that go with it (same stem).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PhotoFiles {
    /// The file name without its extension, e.g. `wall-03`.
    pub stem: String,
    pub photo: PathBuf,
    pub mask: Option<PathBuf>,
    pub depth: Option<PathBuf>,
}

fn is_photo_name(name: &str) -> bool {
    let lower = name.to_ascii_lowercase();
    !lower.ends_with(PHOTO_MASK_SUFFIX)
        && !lower.ends_with(PHOTO_DEPTH_SUFFIX)
        && [".png", ".jpg", ".jpeg"].iter().any(|e| lower.ends_with(e))
}

/// Whether `path` names a photo (`.png`, `.jpg`, `.jpeg`, any case, not a mask or depth file).
pub fn is_photo(path: &Path) -> bool {
    path.file_name().and_then(|n| n.to_str()).is_some_and(is_photo_name)
}

/// The photos of a folder in file-name order, each with its `<stem>.mask.png` and
/// `<stem>.depth.png` when present. Two photos of one stem (`a.png` and `a.jpg`) and a mask or
/// depth file without its photo are errors; other files are ignored.
pub fn list_photos(dir: &Path) -> Result<Vec<PhotoFiles>> {
    let names = file_names(dir)?;
    let mut photos: BTreeMap<String, PhotoFiles> = BTreeMap::new();
    for n in names.iter().filter(|n| is_photo_name(n)) {
        let stem = n.rsplit_once('.').map_or(n.as_str(), |(s, _)| s).to_string();
        if let Some(p) = photos.get(&stem) {
            return Err(ImageIoError::DuplicateFile {
                dir: dir.to_path_buf(),
                stem,
                first: p.photo.file_name().unwrap_or_default().to_string_lossy().into_owned(),
                second: n.clone(),
            });
        }
        photos.insert(stem.clone(), PhotoFiles { stem, photo: dir.join(n), mask: None, depth: None });
    }
    for n in &names {
        for (suffix, what) in
            [(PHOTO_MASK_SUFFIX, "photo for its mask"), (PHOTO_DEPTH_SUFFIX, "photo for its depth")]
        {
            let Some(stem) = n.strip_suffix(suffix) else { continue };
            let p = photos.get_mut(stem).ok_or_else(|| ImageIoError::MissingFile {
                dir: dir.to_path_buf(),
                stem: stem.to_string(),
                what,
            })?;
            if suffix == PHOTO_MASK_SUFFIX {
                p.mask = Some(dir.join(n));
            } else {
                p.depth = Some(dir.join(n));
            }
        }
    }
    Ok(photos.into_values().collect())
}

/// Reads a photo as RGB8 (PNG or JPEG, RGB or RGBA): (width, height, pixels).
pub fn read_photo(path: &Path) -> Result<(u32, u32, Vec<u8>)> {
    read_rgb(path)
}

fn check_size(path: &Path, what: &'static str, (w, h): (u32, u32), (ew, eh): (u32, u32)) -> Result<()> {
    if (w, h) != (ew, eh) {
        return Err(ImageIoError::SizeMismatch {
            path: path.to_path_buf(),
            what,
            width: w,
            height: h,
            expected_width: ew,
            expected_height: eh,
        });
    }
    Ok(())
}

/// Reads a photo's mask, which must be `width` x `height` 8-bit grey, into brickseg's values
/// (1 brick, 0 mortar, 255 ignore). Two conventions are accepted, told apart by whether any
/// pixel is 1: with a 1 anywhere the file holds brickseg's own values (0 mortar, 1 brick, 255
/// ignore); otherwise it is the viewable form of [`png_value_to_mask`] (0 mortar, 255 brick,
/// 128 ignore). Any other value is an error naming the pixel.
pub fn read_photo_mask(path: &Path, width: u32, height: u32) -> Result<Vec<u8>> {
    let img = decode(path)?;
    check_size(path, "mask of the photo", (img.width(), img.height()), (width, height))?;
    let DynamicImage::ImageLuma8(buf) = img else {
        return Err(ImageIoError::WrongFormat {
            path: path.to_path_buf(),
            found: color_name(img.color()),
            expected: "8-bit grey mask (0 mortar, 1 or 255 brick)",
        });
    };
    let mut raw = buf.into_raw();
    let native = raw.contains(&MASK_BRICK);
    for (i, g) in raw.iter_mut().enumerate() {
        let v = if native {
            matches!(*g, MASK_BRICK | MASK_MORTAR | MASK_IGNORE).then_some(*g)
        } else {
            png_value_to_mask(*g)
        };
        *g = v.ok_or_else(|| ImageIoError::MaskValue {
            source_name: path.display().to_string(),
            x: (i % width as usize) as u32,
            y: (i / width as usize) as u32,
            value: *g,
            allowed: if native {
                "a mask with 1s holds only 0 (mortar), 1 (brick) and 255 (ignore)"
            } else {
                "a mask without 1s holds only 0 (mortar), 255 (brick) and 128 (ignore)"
            },
        })?;
    }
    Ok(raw)
}

/// Reads a photo's depth: a 16-bit grey PNG of raw Z16 values aligned to the photo.
pub fn read_photo_depth(path: &Path, width: u32, height: u32) -> Result<Vec<u16>> {
    let (w, h, d) = read_png_u16(path)?;
    check_size(path, "depth of the photo", (w, h), (width, height))?;
    Ok(d)
}

fn check_len(what: &'static str, len: usize, expected: usize) -> Result<()> {
    if len != expected {
        return Err(ImageIoError::BufferSize { what, len, expected });
    }
    Ok(())
}

/// Writes a mask (1 brick, 0 mortar, 255 ignore) as the viewable grey PNG of
/// [`mask_to_png_value`]: brick 255, mortar 0, ignore 128.
pub fn write_mask_png(path: &Path, mask: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("mask", mask.len(), width as usize * height as usize)?;
    let mut grey = Vec::with_capacity(mask.len());
    for (i, &m) in mask.iter().enumerate() {
        grey.push(mask_to_png_value(m).ok_or_else(|| ImageIoError::MaskValue {
            source_name: path.display().to_string(),
            x: (i % width as usize) as u32,
            y: (i / width as usize) as u32,
            value: m,
            allowed: "masks hold only 1 (brick), 0 (mortar) and 255 (ignore)",
        })?);
    }
    write_png(path, &grey, width, height, image::ExtendedColorType::L8)
}

/// Writes an 8-bit grey PNG (e.g. a confidence map).
pub fn write_grey_png(path: &Path, grey: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("grey image", grey.len(), width as usize * height as usize)?;
    write_png(path, grey, width, height, image::ExtendedColorType::L8)
}

/// Writes an RGB8 PNG.
pub fn write_rgb_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<()> {
    check_len("RGB image", rgb.len(), width as usize * height as usize * 3)?;
    write_png(path, rgb, width, height, image::ExtendedColorType::Rgb8)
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
