//! Mask post-processing, fusion of several models' masks, scoring, and a safety margin.
//!
//! This is step 4 and 5 of the paper's pipeline (Kajatin & Nalpantidis 2020, Fig. 2; see
//! `shared/paper-method.md`): every classifier's binary mask is cleaned by a morphological
//! closing, removal of small 8-connected brick islands and filling of small 8-connected holes
//! ([`step`]), the cleaned masks are fused by a softmax-weighted vote ([`fusion`], eq. 5). Beyond
//! the paper, near-rectangular brick components of the fused mask can be completed
//! ([`regularise`], the paper's own future work), and the bricks grown by a safety margin in
//! millimetres ([`margin`]) so the mill stays off their edges. [`crate::score`] scores a mask against
//! ground truth (Table 1's six metrics).
//!
//! Order in a frame: `Postprocessor` per model mask -> `Fuser::fuse` -> `fill_rectangles`
//! (optional, on by default in [`RectangleFill`]) -> [`plausible`] (a result that is no brick wall
//! goes out as the fail-safe) -> `MarginWorkspace::grow_bricks` (optional).
//!
//! Conventions (from `crate::frame`): masks are row-major `u8`, tightly packed, 1 = brick,
//! 0 = mortar; 255 (ignore) is only accepted where a function says so. Every function takes the
//! image size explicitly and checks each buffer against it, so a wrong-sized buffer is a typed
//! [`PostprocessError`], never a panic.
//!
//! Every fast path has a plain reference next to it, compared by property tests:
//! - [`morphology`]: bit-packed `u64` rows vs. the per-pixel definition;
//! - [`components`]: 2x2-block two-pass union-find labelling vs. a breadth-first flood fill;
//! - [`runs`]: run-based labelling on packed rows (the step's area filters) vs. the same;
//! - [`fusion`]: a subset look-up table vs. the per-pixel weighted sum;
//! - [`margin`]: painting from boundary pixels vs. a per-pixel search;
//! - [`regularise`]: rectangle completion with the block labeller vs. the flood fill;
//! - [`plausible`]: the joint-network share by run-based labelling vs. the block labeller.
//!
//! Bit-exactness with OpenCV 5.1.0 (`morphologyEx`, `connectedComponentsWithStats`) is checked on
//! `shared/reference/opencv_mask` by `tests/postprocess_reference.rs`.

pub mod components;
pub mod fusion;
pub mod margin;
pub mod morphology;
pub mod plausible;
pub mod regularise;
pub mod runs;
pub mod stage;
pub mod step;

pub use components::{
    ComponentStats, Components, ComponentsWorkspace, FilterReport, Target, label_components_reference,
    remove_small_components_reference,
};
pub use fusion::{DEFAULT_THRESHOLD, Fuser, FusionOutcome, fuse_reference, softmax_weights};
pub use margin::{
    MarginDepth, MarginReport, MarginWorkspace, grow_bricks, grow_bricks_reference, margin_radius_px,
};
pub use morphology::{KernelShape, MorphWorkspace, StructuringElement, close_reference};
pub use plausible::{Implausible, PlausibilityCheck, PlausibilityConfig};
pub use regularise::{RectangleFill, RectangleReport, fill_rectangles, fill_rectangles_reference};
pub use runs::RunWorkspace;
pub use step::{PostprocessConfig, PostprocessReport, Postprocessor};

use thiserror::Error;

/// Errors of the post-processing stage. Each names the buffer or parameter and, for pixels, the
/// position.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum PostprocessError {
    /// Width or height is zero, or their product overflows.
    #[error("image size {width}x{height} is invalid: each side must be at least 1")]
    InvalidSize { width: usize, height: usize },
    /// A buffer's length does not match the image size.
    #[error("{what} holds {len} values but a {width}x{height} image needs {expected}")]
    BufferSize { what: String, len: usize, width: usize, height: usize, expected: usize },
    /// A mask holds a value it may not hold.
    #[error("{what} has value {value} at (x {x}, y {y}); allowed values are {allowed}")]
    NonBinary { what: String, x: usize, y: usize, value: u8, allowed: &'static str },
    /// A kernel size is even or zero.
    #[error("{what} kernel size {size} must be odd and at least 1")]
    KernelSize { what: &'static str, size: usize },
    /// A configuration value is out of range.
    #[error("{what}: {reason}")]
    Config { what: String, reason: String },
    /// Fusion was given no models, or none of them is available.
    #[error("fusion: {0}")]
    NoModels(String),
    /// Fusion inputs do not line up (weights vs masks).
    #[error("fusion: {0}")]
    ModelCount(String),
}

impl PostprocessError {
    /// The same error with the buffer name replaced (for names only worth building on failure).
    pub(crate) fn renamed(self, name: String) -> Self {
        match self {
            PostprocessError::BufferSize { len, width, height, expected, .. } => {
                PostprocessError::BufferSize { what: name, len, width, height, expected }
            }
            PostprocessError::NonBinary { x, y, value, allowed, .. } => {
                PostprocessError::NonBinary { what: name, x, y, value, allowed }
            }
            other => other,
        }
    }
}

/// Checks `width`/`height` and returns the pixel count.
pub(crate) fn pixel_count(width: usize, height: usize) -> Result<usize, PostprocessError> {
    if width == 0 || height == 0 {
        return Err(PostprocessError::InvalidSize { width, height });
    }
    width.checked_mul(height).ok_or(PostprocessError::InvalidSize { width, height })
}

/// Checks that a buffer named `what` holds exactly `width * height` values.
pub(crate) fn check_len(
    what: &str,
    len: usize,
    width: usize,
    height: usize,
) -> Result<usize, PostprocessError> {
    let expected = pixel_count(width, height)?;
    if len != expected {
        return Err(PostprocessError::BufferSize { what: what.to_string(), len, width, height, expected });
    }
    Ok(expected)
}

/// Checks that a mask holds only 0 and 1 (and its size).
pub fn check_binary(what: &str, width: usize, height: usize, mask: &[u8]) -> Result<(), PostprocessError> {
    check_len(what, mask.len(), width, height)?;
    // Fast test first: `v > 1` for any byte; locate the culprit only on failure.
    if mask.iter().fold(0u8, |acc, &v| acc | (v & !1)) != 0 {
        let i = mask.iter().position(|&v| v > 1).unwrap_or(0);
        return Err(PostprocessError::NonBinary {
            what: what.to_string(),
            x: i % width,
            y: i / width,
            value: mask[i],
            allowed: "0 (mortar) and 1 (brick)",
        });
    }
    Ok(())
}
