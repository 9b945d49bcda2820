//! A per-pixel colour + texture feature set, after Wang, Wang & Bu (Pattern Recognition 44(4),
//! 2011, pixel-wise SVM colour image segmentation), who feed an SVM per-pixel colour features
//! together with texture features of the pixel's neighbourhood.
//!
//! brickseg's definition (not the paper's exact filter bank, which is far too slow for 30 fps;
//! this is a cheap, exactly specified stand-in that captures the same two cues: local colour and
//! local texture). For a window of `(2r + 1) x (2r + 1)` pixels centred on each pixel (default
//! `r = 2`, 5x5), **clipped to the image** (the statistics are over the in-image part, `n` pixels):
//!
//! | plane | definition |
//! |---|---|
//! | [`MEAN_V`] | mean of V (HSV value = max(R, G, B), 0..255) |
//! | [`STD_V`] | population standard deviation of V: `sqrt(n * sum(V^2) - sum(V)^2) / n` |
//! | [`MEAN_S`] | mean of S (HSV saturation, OpenCV 8-bit, see [`super::color`]) |
//! | [`STD_S`] | population standard deviation of S |
//! | [`GRAD_ENERGY`] | mean of `gx^2 + gy^2` of V, with central differences `gx = V(x+1) - V(x-1)`, `gy = V(y+1) - V(y-1)` (the border pixel replicated) |
//!
//! Mortar is grey, low-saturation and rough; brick faces are saturated red and smoother at this
//! scale, so S statistics and gradient energy separate them where hue alone fails (shadows).
//!
//! Fast path: one integral image of the five sums (wrapping `u32`, exact for every window), so
//! the cost per pixel does not depend on `r`. Every statistic is formed in `f32` from the exact
//! integer window sums by one shared function, so the plain version
//! ([`TextureFeatures::compute_reference`], direct summation over each window) gives bit-identical
//! output, which a property test checks.

use super::{PreprocessError, Result, check_len, check_range};

/// Plane index: local mean of V.
pub const MEAN_V: usize = 0;
/// Plane index: local standard deviation of V.
pub const STD_V: usize = 1;
/// Plane index: local mean of S.
pub const MEAN_S: usize = 2;
/// Plane index: local standard deviation of S.
pub const STD_S: usize = 3;
/// Plane index: local mean gradient energy of V.
pub const GRAD_ENERGY: usize = 4;
/// Number of planes.
pub const N_PLANES: usize = 5;

/// Feature extractor with its integral-image scratch (no allocation per frame once sized).
#[derive(Debug, Clone, Default)]
pub struct TextureFeatures {
    radius: usize,
    /// Integral image, `(w + 1) * (h + 1)` cells of the five running sums (V, V^2, S, S^2,
    /// gradient energy). Kept in wrapping `u32`: the four-corner difference of a window is exact
    /// modulo 2^32, and every window sum is below 2^32 (at most 225 * 130050 for the gradient).
    integral: Vec<[u32; 5]>,
    grad: Vec<u32>,
}

/// Per-pixel inputs: V and S of an HSV image (interleaved `H S V`).
#[inline(always)]
fn vs(hsv: &[u8], i: usize) -> (u32, u32) {
    (u32::from(hsv[3 * i + 2]), u32::from(hsv[3 * i + 1]))
}

fn gradient_energy(hsv: &[u8], width: usize, height: usize, out: &mut [u32]) {
    for y in 0..height {
        let (ym, yp) = (y.saturating_sub(1), (y + 1).min(height - 1));
        for x in 0..width {
            let (xm, xp) = (x.saturating_sub(1), (x + 1).min(width - 1));
            let v = |xx: usize, yy: usize| i32::from(hsv[3 * (yy * width + xx) + 2]);
            let gx = v(xp, y) - v(xm, y);
            let gy = v(x, yp) - v(x, ym);
            out[y * width + x] = (gx * gx + gy * gy) as u32;
        }
    }
}

/// The five statistics from exact window sums over `n` pixels (`f32`, shared by both paths).
#[inline(always)]
fn stats(n: u32, s: [u32; 5]) -> [f32; 5] {
    let nf = n as f32;
    let (n64, s0, s2) = (u64::from(n), u64::from(s[0]), u64::from(s[2]));
    let var_v = (n64 * u64::from(s[1]) - s0 * s0) as f32;
    let var_s = (n64 * u64::from(s[3]) - s2 * s2) as f32;
    [s[0] as f32 / nf, var_v.sqrt() / nf, s[2] as f32 / nf, var_s.sqrt() / nf, s[4] as f32 / nf]
}

impl TextureFeatures {
    /// An extractor with window half-width `radius` (1..=7).
    pub fn new(radius: u8) -> Result<Self> {
        check_range("texture radius", f64::from(radius), 1.0, 7.0)?;
        Ok(TextureFeatures { radius: usize::from(radius), ..Default::default() })
    }

    fn check(&self, hsv: &[u8], width: usize, height: usize, out: &[f32]) -> Result<()> {
        if width == 0 || height == 0 {
            return Err(PreprocessError::Dimensions {
                what: "texture input",
                width,
                height,
                reason: "empty",
            });
        }
        check_len("texture HSV input", hsv.len(), width, height, 3)?;
        check_len("texture feature planes", out.len(), width, height, N_PLANES)
    }

    /// Computes the planes (plane-major: `out[plane * w * h + i]`) from an interleaved HSV image.
    pub fn compute(&mut self, hsv: &[u8], width: usize, height: usize, out: &mut [f32]) -> Result<()> {
        self.check(hsv, width, height, out)?;
        let n_px = width * height;
        self.grad.resize(n_px, 0);
        gradient_energy(hsv, width, height, &mut self.grad);
        let iw = width + 1;
        self.integral.resize(iw * (height + 1), [0; 5]);
        self.integral[..iw].fill([0; 5]);
        for y in 0..height {
            let mut run = [0u32; 5];
            let (above, below) = self.integral[y * iw..(y + 2) * iw].split_at_mut(iw);
            below[0] = [0; 5];
            let pix = &hsv[3 * y * width..3 * (y + 1) * width];
            let grad = &self.grad[y * width..(y + 1) * width];
            for x in 0..width {
                let (v, s) = (u32::from(pix[3 * x + 2]), u32::from(pix[3 * x + 1]));
                let vals = [v, v * v, s, s * s, grad[x]];
                let up = above[x + 1];
                let cell = &mut below[x + 1];
                for k in 0..5 {
                    run[k] = run[k].wrapping_add(vals[k]);
                    cell[k] = up[k].wrapping_add(run[k]);
                }
            }
        }
        let r = self.radius;
        let (p0, rest) = out.split_at_mut(n_px);
        let (p1, rest) = rest.split_at_mut(n_px);
        let (p2, rest) = rest.split_at_mut(n_px);
        let (p3, p4) = rest.split_at_mut(n_px);
        for y in 0..height {
            let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(height));
            let top = &self.integral[y0 * iw..(y0 + 1) * iw];
            let bot = &self.integral[y1 * iw..(y1 + 1) * iw];
            let ny = (y1 - y0) as u32;
            for x in 0..width {
                let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(width));
                let n = ny * (x1 - x0) as u32;
                let (a, b, c, d) = (bot[x1], top[x0], top[x1], bot[x0]);
                let mut s = [0u32; 5];
                for k in 0..5 {
                    s[k] = a[k].wrapping_add(b[k]).wrapping_sub(c[k]).wrapping_sub(d[k]);
                }
                let f = stats(n, s);
                let i = y * width + x;
                (p0[i], p1[i], p2[i], p3[i], p4[i]) = (f[0], f[1], f[2], f[3], f[4]);
            }
        }
        Ok(())
    }

    /// The plain version: direct summation over every window.
    pub fn compute_reference(&self, hsv: &[u8], width: usize, height: usize, out: &mut [f32]) -> Result<()> {
        self.check(hsv, width, height, out)?;
        let n_px = width * height;
        let mut grad = vec![0u32; n_px];
        gradient_energy(hsv, width, height, &mut grad);
        let r = self.radius;
        for y in 0..height {
            for x in 0..width {
                let mut s = [0u32; 5];
                let mut n = 0u32;
                for yy in y.saturating_sub(r)..(y + r + 1).min(height) {
                    for xx in x.saturating_sub(r)..(x + r + 1).min(width) {
                        let j = yy * width + xx;
                        let (v, sat) = vs(hsv, j);
                        for (k, val) in [v, v * v, sat, sat * sat, grad[j]].into_iter().enumerate() {
                            s[k] += val;
                        }
                        n += 1;
                    }
                }
                for (k, v) in stats(n, s).into_iter().enumerate() {
                    out[k * n_px + y * width + x] = v;
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn flat_image_has_zero_texture() {
        let (w, h) = (7, 5);
        let hsv: Vec<u8> = (0..w * h).flat_map(|_| [10u8, 200, 90]).collect();
        let mut out = vec![0f32; N_PLANES * w * h];
        TextureFeatures::new(2).unwrap().compute(&hsv, w, h, &mut out).unwrap();
        let p = |k: usize| &out[k * w * h..(k + 1) * w * h];
        assert!(p(MEAN_V).iter().all(|&v| v == 90.0));
        assert!(p(STD_V).iter().all(|&v| v == 0.0));
        assert!(p(MEAN_S).iter().all(|&v| v == 200.0));
        assert!(p(GRAD_ENERGY).iter().all(|&v| v == 0.0));
        assert!(TextureFeatures::new(0).is_err());
        assert!(TextureFeatures::new(2).unwrap().compute(&hsv, w, h, &mut out[1..]).is_err());
    }

    #[test]
    fn checkerboard_std_is_half_the_contrast() {
        let (w, h) = (6, 6);
        let hsv: Vec<u8> =
            (0..w * h).flat_map(|i| [0u8, 0, if (i % w + i / w) % 2 == 0 { 0 } else { 100 }]).collect();
        let mut out = vec![0f32; N_PLANES * w * h];
        TextureFeatures::new(1).unwrap().compute(&hsv, w, h, &mut out).unwrap();
        // Interior 3x3 window: 5 of one value, 4 of the other: std = 100 * sqrt(20) / 9.
        let i = 2 * w + 2;
        assert!((out[STD_V * w * h + i] - 100.0 * 20f32.sqrt() / 9.0).abs() < 1e-3);
    }

    proptest! {
        #[test]
        fn integral_equals_direct(w in 1usize..20, h in 1usize..15, r in 1u8..=7, seed in any::<u64>()) {
            let mut state = seed;
            let hsv: Vec<u8> = (0..w * h * 3).map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 56) as u8
            }).collect();
            let mut f = TextureFeatures::new(r).unwrap();
            let mut a = vec![0f32; N_PLANES * w * h];
            let mut b = vec![1f32; N_PLANES * w * h];
            f.compute(&hsv, w, h, &mut a).unwrap();
            f.compute_reference(&hsv, w, h, &mut b).unwrap();
            prop_assert_eq!(a, b);
        }
    }
}
