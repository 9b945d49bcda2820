//! Colour conversions: YUYV -> RGB8 as librealsense, and RGB8 -> HSV on OpenCV's 8-bit scale.
//!
//! **YUYV -> RGB** (`src/proc/color-formats-converter.cpp`, scalar `unpack_yuy2` path): integer
//! BT.601 limited range per pixel pair `Y0 U Y1 V`: `c = Y - 16`, `d = U - 128`, `e = V - 128`,
//! `R = clamp((298c + 409e + 128) >> 8)`, `G = clamp((298c - 100d - 208e + 128) >> 8)`,
//! `B = clamp((298c + 516d + 128) >> 8)`. (librealsense's SSSE3 path evaluates the same formula
//! with 16-bit `mulhi` products, which may round differently; not compared here, there being no
//! reference file. brickseg follows the scalar formula, as `d435-protocol.md` 8.8 gives it.)
//!
//! **HSV scale: OpenCV's 8-bit `COLOR_RGB2HSV`**, the one the paper's Python code used:
//! H in **0..=179** (degrees / 2), S and V in 0..=255. [`HSV_HUE_MAX`] is the one place that
//! names the scale; every model fed HSV must use it. [`rgb_to_hsv`] is OpenCV's own fixed-point
//! algorithm (`RGB2HSV_b` in `imgproc/src/color_hsv.simd.hpp`, `hsv_shift = 12`, division tables
//! `sdiv[v] = round(255 * 4096 / v)`, `hdiv[d] = round(180 * 4096 / (6 d))`), so it gives
//! OpenCV's numbers; [`rgb_to_hsv_reference`] is the textbook float formula (`V = max`,
//! `S = 255 (V - min) / V`, hue by sector, halved), rounded half up. The fixed-point tables make
//! the two differ by at most 1 in H (circularly) and in S; a property test checks that bound.
//! (Not compared with OpenCV output here: the reference set has no HSV file.)

use super::{PreprocessError, Result, check_len};

/// Largest hue value on brickseg's scale (OpenCV 8-bit: degrees / 2, 0..=179).
pub const HSV_HUE_MAX: u8 = 179;

/// OpenCV's division tables (`saturate_cast<int>` of a double = round half to even).
fn hsv_tables() -> &'static ([i32; 256], [i32; 256]) {
    static TABLES: std::sync::OnceLock<([i32; 256], [i32; 256])> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut sdiv = [0i32; 256];
        let mut hdiv = [0i32; 256];
        for i in 1..256 {
            sdiv[i] = (f64::from(255 << HSV_SHIFT) / i as f64).round_ties_even() as i32;
            hdiv[i] = (f64::from(180 << HSV_SHIFT) / (6.0 * i as f64)).round_ties_even() as i32;
        }
        (sdiv, hdiv)
    })
}

/// OpenCV's fixed-point shift for HSV (`hsv_shift`).
const HSV_SHIFT: i32 = 12;

/// One RGB pixel -> (H 0..=179, S, V), OpenCV's fixed-point arithmetic.
#[inline]
pub fn rgb_to_hsv_pixel(r: u8, g: u8, b: u8) -> [u8; 3] {
    hsv_pixel_with(hsv_tables(), r, g, b)
}

#[inline(always)]
fn hsv_pixel_with(t: &([i32; 256], [i32; 256]), r: u8, g: u8, b: u8) -> [u8; 3] {
    let (ri, gi, bi) = (i32::from(r), i32::from(g), i32::from(b));
    // The table indices as bytes, so the lookups need no bounds check.
    let (v8, d8) = (r.max(g).max(b), r.max(g).max(b) - r.min(g).min(b));
    let (v, diff) = (i32::from(v8), i32::from(d8));
    let half = 1 << (HSV_SHIFT - 1);
    let s = (diff * t.0[usize::from(v8)] + half) >> HSV_SHIFT;
    let h = if v == ri {
        gi - bi
    } else if v == gi {
        bi - ri + 2 * diff
    } else {
        ri - gi + 4 * diff
    };
    let mut h = (h * t.1[usize::from(d8)] + half) >> HSV_SHIFT;
    if h < 0 {
        h += 180;
    }
    [h as u8, s as u8, v as u8]
}

/// The plain float version of [`rgb_to_hsv_pixel`] (degrees, then halved), for the property test:
/// OpenCV's documented conversion (`cvtColor` docs, "RGB <-> HSV": `V = max`, `S = (V - min) / V`,
/// hue by sector, `H += 360` if negative, then `255 V`, `255 S`, `H / 2` for 8-bit images),
/// rounded half up. `tests/preprocess_props.rs` checks the fast version against it on all 2^24
/// colours.
pub fn rgb_to_hsv_pixel_reference(r: u8, g: u8, b: u8) -> [u8; 3] {
    let (rf, gf, bf) = (f64::from(r), f64::from(g), f64::from(b));
    let v = rf.max(gf).max(bf);
    let mn = rf.min(gf).min(bf);
    let delta = v - mn;
    let s = if v == 0.0 { 0.0 } else { 255.0 * delta / v };
    let mut h = if delta == 0.0 {
        0.0
    } else if v == rf {
        60.0 * (gf - bf) / delta
    } else if v == gf {
        120.0 + 60.0 * (bf - rf) / delta
    } else {
        240.0 + 60.0 * (rf - gf) / delta
    };
    if h < 0.0 {
        h += 360.0;
    }
    let mut h2 = (h / 2.0 + 0.5).floor();
    if h2 >= 180.0 {
        h2 -= 180.0;
    }
    [h2 as u8, (s + 0.5).floor() as u8, v as u8]
}

/// RGB8 -> HSV8 planes interleaved (`H S V` per pixel, same layout as the input).
pub fn rgb_to_hsv(rgb: &[u8], hsv: &mut [u8]) -> Result<()> {
    check_len("HSV output", hsv.len(), rgb.len(), 1, 1)?;
    if !rgb.len().is_multiple_of(3) {
        return Err(PreprocessError::BufferSize {
            what: "RGB input",
            expected: rgb.len() / 3 * 3,
            actual: rgb.len(),
        });
    }
    let t = hsv_tables();
    #[cfg(target_arch = "x86_64")]
    if super::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked just above).
        unsafe { hsv_avx2(t, rgb, hsv) };
        return Ok(());
    }
    hsv_body(t, rgb, hsv);
    Ok(())
}

#[inline(always)]
fn hsv_body(t: &([i32; 256], [i32; 256]), rgb: &[u8], hsv: &mut [u8]) {
    let (src, _) = rgb.as_chunks::<3>();
    let (dst, _) = hsv.as_chunks_mut::<3>();
    for (s, d) in src.iter().zip(dst.iter_mut()) {
        *d = hsv_pixel_with(t, s[0], s[1], s[2]);
    }
}

/// The same loop built for AVX2 (identical integer arithmetic).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn hsv_avx2(t: &([i32; 256], [i32; 256]), rgb: &[u8], hsv: &mut [u8]) {
    hsv_body(t, rgb, hsv);
}

/// The plain version of [`rgb_to_hsv`].
pub fn rgb_to_hsv_reference(rgb: &[u8], hsv: &mut [u8]) -> Result<()> {
    check_len("HSV output", hsv.len(), rgb.len(), 1, 1)?;
    for (s, d) in rgb.chunks_exact(3).zip(hsv.chunks_exact_mut(3)) {
        d.copy_from_slice(&rgb_to_hsv_pixel_reference(s[0], s[1], s[2]));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn hsv_known_values() {
        assert_eq!(rgb_to_hsv_pixel(255, 0, 0), [0, 255, 255]);
        assert_eq!(rgb_to_hsv_pixel(0, 255, 0), [60, 255, 255]);
        assert_eq!(rgb_to_hsv_pixel(0, 0, 255), [120, 255, 255]);
        assert_eq!(rgb_to_hsv_pixel(255, 0, 128), [165, 255, 255]);
        assert_eq!(rgb_to_hsv_pixel(128, 128, 128), [0, 0, 128]);
        assert_eq!(rgb_to_hsv_pixel(0, 0, 0), [0, 0, 0]);
    }

    fn close(a: [u8; 3], b: [u8; 3]) -> bool {
        let dh = (i32::from(a[0]) - i32::from(b[0])).rem_euclid(180);
        let ds = (i32::from(a[1]) - i32::from(b[1])).abs();
        (dh <= 1 || dh == 179) && ds <= 1 && a[2] == b[2]
    }

    #[test]
    fn fixed_point_within_one_of_float_on_a_colour_grid() {
        // Every 3rd level of each channel: 86^3 colours.
        for r in (0..=255u8).step_by(3) {
            for g in (0..=255u8).step_by(3) {
                for b in (0..=255u8).step_by(3) {
                    let (a, f) = (rgb_to_hsv_pixel(r, g, b), rgb_to_hsv_pixel_reference(r, g, b));
                    assert!(close(a, f), "{r} {g} {b}: {a:?} vs {f:?}");
                }
            }
        }
    }

    proptest! {
        #[test]
        fn hsv_frame_equals_per_pixel(px in proptest::collection::vec(any::<u8>(), 0..300)) {
            let n = px.len() / 3 * 3;
            let mut a = vec![0u8; n];
            rgb_to_hsv(&px[..n], &mut a).unwrap();
            let b: Vec<u8> = px[..n].chunks_exact(3).flat_map(|c| rgb_to_hsv_pixel(c[0], c[1], c[2])).collect();
            prop_assert_eq!(&a, &b);
            hsv_body(hsv_tables(), &px[..n], &mut a);
            prop_assert_eq!(a, b);
        }

        #[test]
        fn hsv_fast_within_one_of_reference(px in proptest::collection::vec(any::<u8>(), 0..300)) {
            let n = px.len() / 3 * 3;
            let rgb = &px[..n];
            let mut a = vec![0u8; n];
            let mut b = vec![0u8; n];
            rgb_to_hsv(rgb, &mut a).unwrap();
            rgb_to_hsv_reference(rgb, &mut b).unwrap();
            for (x, y) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
                prop_assert!(close([x[0], x[1], x[2]], [y[0], y[1], y[2]]), "{:?} vs {:?}", x, y);
            }
        }
    }
}
