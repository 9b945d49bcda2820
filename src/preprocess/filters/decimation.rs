//! Decimation filter for Z16 (librealsense `src/proc/decimation-filter.cpp`, `decimate_depth`).
//!
//! Scale `s` = FILTER_MAGNITUDE in 1..=8 (librealsense's range; default 2). The real output is
//! `floor(w / s) x floor(h / s)`, placed top-left in a frame padded with zeros up to the next
//! multiple of 4 in each dimension (so `s = 1` still pads). Per `s x s` block:
//! - `s` = 2 or 3: the median of the **non-zero** samples, the lower middle one for an even count
//!   (librealsense's `opt_med*` networks; 0 samples give 0, 2 give the smaller);
//! - `s` >= 4 (and 1): the integer mean of the non-zero samples (0 if none).
//!
//! Intrinsics: fx, fy, ppx, ppy each divided by `s` in `f32` (no half-pixel correction), width and
//! height the padded size, distortion unchanged.

use crate::frame::Intrinsics;
use crate::preprocess::{PreprocessError, Result, check_len, check_range};

/// The decimation filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecimationFilter {
    scale: usize,
}

impl DecimationFilter {
    /// A filter of magnitude `scale` (1..=8).
    pub fn new(scale: u8) -> Result<Self> {
        check_range("decimation magnitude", f64::from(scale), 1.0, 8.0)?;
        Ok(DecimationFilter { scale: usize::from(scale) })
    }

    /// Its magnitude.
    pub fn scale(&self) -> usize {
        self.scale
    }

    /// `(real_w, real_h, padded_w, padded_h)` for an input of `width x height`.
    pub fn output_size(&self, width: usize, height: usize) -> (usize, usize, usize, usize) {
        let (rw, rh) = (width / self.scale, height / self.scale);
        (rw, rh, rw.div_ceil(4) * 4, rh.div_ceil(4) * 4)
    }

    /// The intrinsics of the output stream.
    pub fn output_intrinsics(&self, input: &Intrinsics) -> Intrinsics {
        let (_, _, pw, ph) = self.output_size(input.width as usize, input.height as usize);
        let s = self.scale as f32;
        Intrinsics {
            width: pw as u32,
            height: ph as u32,
            fx: input.fx / s,
            fy: input.fy / s,
            ppx: input.ppx / s,
            ppy: input.ppy / s,
            model: input.model,
            coeffs: input.coeffs,
        }
    }

    /// Decimates `input` (`width x height`) into `out`, which must hold the padded size.
    pub fn process(&self, input: &[u16], width: usize, height: usize, out: &mut [u16]) -> Result<()> {
        check_len("decimation input", input.len(), width, height, 1)?;
        let (rw, rh, pw, ph) = self.output_size(width, height);
        if rw == 0 || rh == 0 {
            return Err(PreprocessError::Dimensions {
                what: "decimation input",
                width,
                height,
                reason: "smaller than one block",
            });
        }
        check_len("decimation output", out.len(), pw, ph, 1)?;
        out.fill(0);
        let s = self.scale;
        let mut kernel = [0u16; 9];
        for j in 0..rh {
            let orow = &mut out[j * pw..j * pw + rw];
            for (i, o) in orow.iter_mut().enumerate() {
                if s == 2 || s == 3 {
                    let mut n = 0;
                    for r in 0..s {
                        let start = (j * s + r) * width + i * s;
                        for &v in &input[start..start + s] {
                            if v != 0 {
                                kernel[n] = v;
                                n += 1;
                            }
                        }
                    }
                    *o = if n == 0 { 0 } else { lower_median(&mut kernel[..n]) };
                } else {
                    let (mut sum, mut count) = (0u32, 0u32);
                    for r in 0..s {
                        let start = (j * s + r) * width + i * s;
                        for &v in &input[start..start + s] {
                            if v != 0 {
                                sum += u32::from(v);
                                count += 1;
                            }
                        }
                    }
                    *o = sum.checked_div(count).unwrap_or(0) as u16;
                }
            }
        }
        Ok(())
    }
}

/// The lower median (`sorted[(n - 1) / 2]`) of up to 9 values, by insertion sort.
fn lower_median(v: &mut [u16]) -> u16 {
    for i in 1..v.len() {
        let mut j = i;
        while j > 0 && v[j - 1] > v[j] {
            v.swap(j - 1, j);
            j -= 1;
        }
    }
    v[(v.len() - 1) / 2]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_intrinsics() {
        let d = DecimationFilter::new(3).unwrap();
        assert_eq!(d.output_size(424, 240), (141, 80, 144, 80));
        assert_eq!(d.output_size(848, 480), (282, 160, 284, 160));
        assert_eq!(DecimationFilter::new(1).unwrap().output_size(850, 3), (850, 3, 852, 4));
        let i = Intrinsics::pinhole(424, 240, 424.2, 424.2, 422.8, 114.5);
        let o = d.output_intrinsics(&i);
        // manifest.json options_readback of u100um_frame0_decimation_mag3.
        assert_eq!((o.width, o.height), (144, 80));
        // The float32 values, written as the exact f64 the manifest prints.
        assert_eq!(f64::from(o.fx), 141.40000915527344);
        assert_eq!(f64::from(o.ppx), 140.93333435058594);
        assert_eq!(f64::from(o.ppy), 38.16666793823242);
        assert!(DecimationFilter::new(0).is_err());
        assert!(DecimationFilter::new(9).is_err());
    }

    #[test]
    fn medians_and_means() {
        let d2 = DecimationFilter::new(2).unwrap();
        let input = [4u16, 0, 1, 2, 0, 0, 3, 9];
        let mut out = vec![9u16; 4 * 4];
        d2.process(&input, 4, 2, &mut out).unwrap();
        // Blocks {4,0,0,0} -> 4 and {1,2,3,9} -> lower median 2; the rest is padding.
        assert_eq!(&out[..2], &[4, 2]);
        assert!(out[2..].iter().all(|&v| v == 0));
        let d4 = DecimationFilter::new(4).unwrap();
        let mut input = vec![0u16; 16];
        input[0] = 10;
        input[5] = 13;
        let mut out = vec![0u16; 4];
        assert!(d4.process(&input, 4, 4, &mut out).is_err());
        let mut out = vec![0u16; 16];
        d4.process(&input, 4, 4, &mut out).unwrap();
        assert_eq!(out[0], 11);
    }
}
