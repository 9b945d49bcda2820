//! Depth and colour pre-processing, reproducing librealsense's host-side blocks bit for bit.
//!
//! The paper's author (Kajatin & Nalpantidis 2020, `shared/paper-method.md`) filtered depth with
//! librealsense 2.x before training, so every number brickseg feeds the classifiers must be the
//! one librealsense would have produced. Each filter here is a re-implementation from the
//! semantics of librealsense's `src/proc/*.cpp` (as summarised in `shared/d435-protocol.md`
//! section 8), checked against the outputs of pyrealsense2 2.59.1 in
//! `shared/reference/librealsense_filters` and `librealsense_align` by
//! `tests/preprocess_reference.rs`.
//!
//! Layout:
//! - [`filters`]: threshold, depth<->disparity, spatial, temporal, hole filling, decimation;
//!   each works in place (or into a caller's buffer) and allocates nothing per frame once sized.
//! - [`config`] + [`chain`]: which filters, in which order, with which parameters (TOML).
//! - [`align`]: depth -> colour and colour -> depth alignment, and the rsutil projection models.
//! - [`color`]: YUYV -> RGB (librealsense's integer BT.601) and RGB -> HSV (OpenCV 8-bit scale).
//! - [`normalise`]: frame-relative colour (each channel by the frame's median and spread), what
//!   frame-normalised bundles see instead of the camera's colour.
//! - [`features`]: local colour + texture statistics per pixel (integral images).
//! - [`plane`]: robust wall-plane fit and per-pixel height relative to it.
//! - [`tiles`]: resize, crop, overlapping tiles and stitching.
//! - [`pipeline`]: one frame through all of the above, as configured; [`stage`] wraps it as a
//!   stage of the real-time pipeline (`crate::pipeline::Stage`).
//!
//! Conventions: images are row-major and tightly packed; depth is Z16 with 0 = invalid; the
//! disparity domain is librealsense's DISPARITY32 (`f32`, 1/32 pixel).

pub mod align;
pub mod chain;
pub mod color;
pub mod config;
pub mod features;
pub mod filters;
pub mod normalise;
pub mod pipeline;
pub mod plane;
pub mod stage;
pub mod tiles;

use thiserror::Error;

/// Everything that can go wrong in pre-processing. Every variant names the value and where.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PreprocessError {
    /// A buffer does not hold the number of elements its stated size implies.
    #[error("{what}: buffer holds {actual} elements, expected {expected}")]
    BufferSize { what: &'static str, expected: usize, actual: usize },
    /// A frame's width or height is unusable for this operation.
    #[error("{what}: frame size {width}x{height} is not allowed ({reason})")]
    Dimensions { what: &'static str, width: usize, height: usize, reason: &'static str },
    /// A parameter lies outside librealsense's (or brickseg's) allowed range.
    #[error("{what}: {value} is outside the allowed range {min}..={max}")]
    OutOfRange { what: &'static str, value: f64, min: f64, max: f64 },
    /// Camera intrinsics or extrinsics that no projection can use.
    #[error("{what}: {reason}")]
    BadCalibration { what: &'static str, reason: String },
    /// A chain configuration that parses but cannot run (e.g. a filter in the wrong domain).
    #[error("preprocess config: {0}")]
    Config(String),
    /// Too few valid points for a fit.
    #[error("{what}: {found} valid points, at least {needed} needed")]
    TooFewPoints { what: &'static str, found: usize, needed: usize },
    /// A colour image that does not fit its size.
    #[error(transparent)]
    Pixel(#[from] crate::pixel::PixelError),
}

/// Result alias of this module.
pub type Result<T> = std::result::Result<T, PreprocessError>;

/// Checks that `buf` holds exactly `width * height * channels` elements.
pub(crate) fn check_len(
    what: &'static str,
    actual: usize,
    width: usize,
    height: usize,
    channels: usize,
) -> Result<()> {
    let expected = width
        .checked_mul(height)
        .and_then(|p| p.checked_mul(channels))
        .ok_or(PreprocessError::Dimensions { what, width, height, reason: "size overflows" })?;
    if actual != expected {
        return Err(PreprocessError::BufferSize { what, expected, actual });
    }
    Ok(())
}

/// Checks a range inclusive of both ends (NaN fails).
pub(crate) fn check_range(what: &'static str, value: f64, min: f64, max: f64) -> Result<()> {
    if value >= min && value <= max {
        Ok(())
    } else {
        Err(PreprocessError::OutOfRange { what, value, min, max })
    }
}

/// Metres per Z16 step as librealsense holds it: the `f32` nearest to `um * 1e-6`
/// (pyrealsense2 passes `0.0001` as a double that becomes this float).
pub fn depth_units_m_from_um(um: f32) -> f32 {
    (f64::from(um) * 1e-6) as f32
}

/// Whether this CPU runs the AVX2 builds of the fast paths (`#[target_feature(enable = "avx2")]`
/// copies of the same loops: wider vectors, identical arithmetic; no FMA is enabled, so every
/// result is the same as the portable build's).
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
