//! librealsense's depth post-processing blocks (`src/proc/*-filter.cpp`), re-implemented.
//!
//! librealsense copies every input frame into a new frame and filters the copy in place. Here
//! the caller owns the buffer: each filter works in place on a `&mut [u16]` (Z16) or `&mut [f32]`
//! (DISPARITY32) of `width * height` values, or writes into a caller's output buffer, and keeps
//! whatever state it needs (the temporal filter's history, scratch rows) in its own struct, so
//! the steady state allocates nothing. Parameters are validated against librealsense's option
//! ranges when a filter is built.
//!
//! Bit-exactness rules followed everywhere: the same operation order as the C++ source, `f32`
//! arithmetic without fused multiply-add (Rust never contracts), and the same truncating casts.

pub mod decimation;
pub mod disparity;
pub mod hole_filling;
pub mod spatial;
pub mod temporal;
pub mod threshold;

pub use decimation::DecimationFilter;
pub use disparity::DisparityTransform;
pub use hole_filling::{HoleFillMode, HoleFillingFilter};
pub use spatial::{SpatialFilter, SpatialParams};
pub use temporal::{TemporalFilter, TemporalParams};
pub use threshold::ThresholdFilter;

/// A value type the generic filters (temporal, hole filling) run on: Z16 `u16` or DISPARITY32 `f32`.
pub trait DepthSample: Copy + PartialOrd + Default + std::fmt::Debug + 'static {
    /// librealsense's "empty" test of the hole-filling filters: `!*ptr` for integers, the bit
    /// pattern read as an integer being zero for floats (so `-0.0` is not empty).
    fn is_empty_bits(self) -> bool;
    /// The C++ truthiness test `if (v)` of the temporal filter: non-zero (NaN is true, `-0.0` false).
    fn is_nonzero(self) -> bool;
    /// Temporal filter: `T(fabs(cur - prev)) < T(delta)`.
    fn diff_below(self, prev: Self, delta: u8) -> bool;
    /// Temporal filter: `T(alpha * cur + one_minus_alpha * prev)` (truncation for `u16`).
    fn temporal_blend(self, prev: Self, alpha: f32, one_minus_alpha: f32) -> Self;
}

impl DepthSample for u16 {
    #[inline]
    fn is_empty_bits(self) -> bool {
        self == 0
    }
    #[inline]
    fn is_nonzero(self) -> bool {
        self != 0
    }
    #[inline]
    fn diff_below(self, prev: Self, delta: u8) -> bool {
        self.abs_diff(prev) < u16::from(delta)
    }
    #[inline]
    fn temporal_blend(self, prev: Self, alpha: f32, one_minus_alpha: f32) -> Self {
        (alpha * f32::from(self) + one_minus_alpha * f32::from(prev)) as u16
    }
}

impl DepthSample for f32 {
    #[inline]
    fn is_empty_bits(self) -> bool {
        self.to_bits() == 0
    }
    #[inline]
    fn is_nonzero(self) -> bool {
        self != 0.0
    }
    #[inline]
    fn diff_below(self, prev: Self, delta: u8) -> bool {
        (self - prev).abs() < f32::from(delta)
    }
    #[inline]
    fn temporal_blend(self, prev: Self, alpha: f32, one_minus_alpha: f32) -> Self {
        alpha * self + one_minus_alpha * prev
    }
}
