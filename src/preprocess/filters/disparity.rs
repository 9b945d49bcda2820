//! Depth <-> disparity transform (librealsense `src/proc/disparity-transform.h/.cpp`).
//!
//! librealsense's DISPARITY32 is `f32` in 1/32 pixel (5 fractional bits). The factor is
//! `factor = (baseline_m * fx * 32) / depth_units_m`, evaluated in `f32` in that order, with
//! `baseline_m = baseline_mm * 0.001f` and `fx` from the frame's own intrinsics (after any
//! decimation). Depth -> disparity: `d = factor / z` for `z != 0`, else 0, no rounding.
//! Disparity -> depth: `z = u16(factor / d + 0.5)` when `d` is a normal float, else 0.
//! (A negative `d` is UB in the C++ cast; here it saturates to 0.)

use crate::preprocess::{PreprocessError, Result, check_len};

/// Sub-pixel bits of DISPARITY32 (`fractional_bits = 5` in disparity-transform.h).
pub const DISPARITY_FRACTIONAL_BITS: u32 = 5;

/// The transform, holding librealsense's conversion factor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisparityTransform {
    factor: f32,
}

impl DisparityTransform {
    /// From the stereo baseline in millimetres, the depth stream's fx in pixels and the depth
    /// units in metres per Z16 step.
    pub fn new(baseline_mm: f32, fx: f32, depth_units_m: f32) -> Result<Self> {
        for (what, v) in
            [("stereo baseline (mm)", baseline_mm), ("depth fx", fx), ("depth units (m)", depth_units_m)]
        {
            if !(v.is_finite() && v > 0.0) {
                return Err(PreprocessError::BadCalibration {
                    what,
                    reason: format!("{v} is not a positive finite number"),
                });
            }
        }
        let baseline_m = baseline_mm * 0.001f32;
        let fractions = (1u32 << DISPARITY_FRACTIONAL_BITS) as f32;
        let factor = (baseline_m * fx * fractions) / depth_units_m;
        if !factor.is_normal() {
            return Err(PreprocessError::BadCalibration {
                what: "disparity factor",
                reason: format!("baseline {baseline_mm} mm x fx {fx} / units {depth_units_m} gives {factor}"),
            });
        }
        Ok(DisparityTransform { factor })
    }

    /// The conversion factor (e.g. 6787200.5 for 50 mm, fx 424.2, 100 um units).
    pub fn factor(&self) -> f32 {
        self.factor
    }

    /// Z16 depth -> DISPARITY32, into `out` (same length).
    pub fn depth_to_disparity(&self, depth: &[u16], out: &mut [f32]) -> Result<()> {
        check_len("disparity output", out.len(), depth.len(), 1, 1)?;
        for (o, &z) in out.iter_mut().zip(depth) {
            *o = if z != 0 { self.factor / f32::from(z) } else { 0.0 };
        }
        Ok(())
    }

    /// DISPARITY32 -> Z16 depth, into `out` (same length). Fast path: the saturating cast as a
    /// clamp and a truncation (the same value for every input), so the loop vectorises; AVX2
    /// where the CPU has it.
    pub fn disparity_to_depth(&self, disparity: &[f32], out: &mut [u16]) -> Result<()> {
        check_len("depth output", out.len(), disparity.len(), 1, 1)?;
        #[cfg(target_arch = "x86_64")]
        if crate::preprocess::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { to_depth_avx2(self.factor, disparity, out) };
            return Ok(());
        }
        to_depth_body(self.factor, disparity, out);
        Ok(())
    }

    /// The plain version of [`Self::disparity_to_depth`].
    pub fn disparity_to_depth_reference(&self, disparity: &[f32], out: &mut [u16]) -> Result<()> {
        check_len("depth output", out.len(), disparity.len(), 1, 1)?;
        for (o, &d) in out.iter_mut().zip(disparity) {
            *o = if d.is_normal() { (self.factor / d + 0.5f32) as u16 } else { 0 };
        }
        Ok(())
    }
}

#[inline(always)]
fn to_depth_body(factor: f32, disparity: &[f32], out: &mut [u16]) {
    for (o, &d) in out.iter_mut().zip(disparity) {
        let f = factor / d + 0.5f32;
        #[allow(clippy::manual_clamp)] // `clamp` keeps NaN, which the conversion must not see
        // `f as u16` saturates (NaN and negatives to 0, 65536 and above to 65535); clamping
        // first (`max` ignores NaN) and truncating gives the same, and vectorises.
        // SAFETY: after the clamp the value is in i32's range.
        let z = unsafe { f.max(0.0).min(65535.0).to_int_unchecked::<i32>() } as u16;
        *o = if d.is_normal() { z } else { 0 };
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn to_depth_avx2(factor: f32, disparity: &[f32], out: &mut [u16]) {
    to_depth_body(factor, disparity, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn fast_to_depth_equals_reference(factor in 1.0f32..1e8, bits in proptest::collection::vec(any::<u32>(), 0..64),
                                          near in proptest::collection::vec(1.0f32..70000.0, 0..64)) {
            let t = DisparityTransform { factor };
            // Every kind of float (NaN, infinities, subnormals, negatives) and values near the
            // ends of the Z16 range.
            let d: Vec<f32> = bits.iter().map(|&b| f32::from_bits(b)).chain(near.iter().map(|&z| factor / z)).collect();
            let (mut a, mut b) = (vec![1u16; d.len()], vec![2u16; d.len()]);
            t.disparity_to_depth(&d, &mut a).unwrap();
            t.disparity_to_depth_reference(&d, &mut b).unwrap();
            prop_assert_eq!(&a, &b);
            to_depth_body(factor, &d, &mut a);
            prop_assert_eq!(a, b);
        }
    }

    #[test]
    fn factors_match_the_manifest() {
        // manifest.json: disparity_factor_float32 for 50 mm, fx 424.2 at 100 um and 1 mm units.
        let a =
            DisparityTransform::new(50.0, 424.2, crate::preprocess::depth_units_m_from_um(100.0)).unwrap();
        assert_eq!(a.factor(), 6787200.5);
        let b =
            DisparityTransform::new(50.0, 424.2, crate::preprocess::depth_units_m_from_um(1000.0)).unwrap();
        assert_eq!(b.factor(), 678720.0);
    }

    #[test]
    fn round_trip_and_invalid() {
        let t = DisparityTransform::new(50.0, 424.2, 0.0001).unwrap();
        let depth = [0u16, 1800, 2460, 1];
        let mut d = [0f32; 4];
        t.depth_to_disparity(&depth, &mut d).unwrap();
        assert_eq!(d[0], 0.0);
        let mut back = [9u16; 4];
        t.disparity_to_depth(&d, &mut back).unwrap();
        assert_eq!(back, depth);
        let mut out = [0u16; 3];
        t.disparity_to_depth(&[f32::NAN, -0.0, f32::MIN_POSITIVE / 2.0], &mut out).unwrap();
        assert_eq!(out, [0, 0, 0]);
        assert!(t.depth_to_disparity(&depth, &mut [0f32; 3]).is_err());
        assert!(DisparityTransform::new(0.0, 424.2, 0.0001).is_err());
        assert!(DisparityTransform::new(50.0, f32::NAN, 0.0001).is_err());
    }
}
