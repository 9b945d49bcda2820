//! Threshold filter (librealsense `src/proc/threshold.cpp`).
//!
//! Keeps a Z16 value when `min <= units * z <= max` (all `f32`, the product evaluated as
//! librealsense does: `du * depth_data[i]`), zeroes it otherwise. Options: min and max distance in
//! metres, each in 0..=16 (librealsense's option range), with min <= max.
//!
//! Fast path: because `units * z` is monotone in `z` for positive `units`, the kept values form one
//! contiguous range `[lo, hi]` of Z16 steps, found once at construction by evaluating the float
//! test on all 65 536 values; per pixel the filter is then two integer compares. The plain
//! per-pixel float test is [`ThresholdFilter::apply_reference`]; a property test checks both agree.

use crate::preprocess::{Result, check_range};

/// librealsense's threshold option range in metres (`threshold.cpp`: 0..16 m).
pub const THRESHOLD_RANGE_M: (f32, f32) = (0.0, 16.0);

/// The threshold filter, with its range precomputed in Z16 steps.
#[derive(Debug, Clone, PartialEq)]
pub struct ThresholdFilter {
    min_m: f32,
    max_m: f32,
    units_m: f32,
    /// Smallest and largest kept Z16 value, or `None` if none is kept.
    kept: Option<(u16, u16)>,
}

impl ThresholdFilter {
    /// A threshold of `min_m..=max_m` metres for depth in `units_m` metres per step.
    pub fn new(min_m: f32, max_m: f32, units_m: f32) -> Result<Self> {
        let (lo, hi) = THRESHOLD_RANGE_M;
        check_range("threshold min_m", f64::from(min_m), f64::from(lo), f64::from(hi))?;
        check_range("threshold max_m", f64::from(max_m), f64::from(min_m), f64::from(hi))?;
        check_range("depth units (m)", f64::from(units_m), 1e-7, 1.0)?;
        let keep = |z: u16| {
            let d = units_m * f32::from(z);
            d >= min_m && d <= max_m
        };
        let first = (0..=u16::MAX).find(|&z| keep(z));
        let kept = first.map(|a| {
            let b = (a..=u16::MAX).rev().find(|&z| keep(z)).unwrap_or(a);
            (a, b)
        });
        Ok(ThresholdFilter { min_m, max_m, units_m, kept })
    }

    /// The kept range in Z16 steps (inclusive), or `None` when nothing passes.
    pub fn kept_range(&self) -> Option<(u16, u16)> {
        self.kept
    }

    /// Zeroes every value outside the range, in place.
    pub fn apply(&self, depth: &mut [u16]) {
        match self.kept {
            None => depth.fill(0),
            Some((lo, hi)) => {
                // A select rather than a conditional store, so the loop vectorises.
                for v in depth.iter_mut() {
                    *v = if (*v < lo) | (*v > hi) { 0 } else { *v };
                }
            }
        }
    }

    /// The plain per-pixel float test, exactly as librealsense writes it.
    pub fn apply_reference(&self, depth: &mut [u16]) {
        for v in depth.iter_mut() {
            let d = self.units_m * f32::from(*v);
            if !(d >= self.min_m && d <= self.max_m) {
                *v = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn author_range_in_100um_steps() {
        let t = ThresholdFilter::new(0.100, 0.246, 0.0001).unwrap();
        let (lo, hi) = t.kept_range().unwrap();
        // 0.1 m and 0.246 m are 1000 and 2460 steps of 100 um, give or take float rounding.
        assert!((999..=1001).contains(&lo), "lo {lo}");
        assert!((2459..=2461).contains(&hi), "hi {hi}");
    }

    #[test]
    fn rejects_out_of_range() {
        assert!(ThresholdFilter::new(-0.1, 1.0, 0.001).is_err());
        assert!(ThresholdFilter::new(0.5, 0.4, 0.001).is_err());
        assert!(ThresholdFilter::new(0.1, 17.0, 0.001).is_err());
        assert!(ThresholdFilter::new(0.1, f32::NAN, 0.001).is_err());
    }

    proptest! {
        #[test]
        fn fast_equals_reference(min in 0.0f32..2.0, span in 0.0f32..3.0, units_um in 1u32..2000,
                                 data in proptest::collection::vec(any::<u16>(), 0..200)) {
            let units = units_um as f32 * 1e-6;
            let t = ThresholdFilter::new(min, min + span, units).unwrap();
            let mut a = data.clone();
            let mut b = data;
            t.apply(&mut a);
            t.apply_reference(&mut b);
            prop_assert_eq!(a, b);
        }
    }
}
