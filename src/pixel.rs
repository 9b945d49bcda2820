//! Pixel conversions every layer shares, each in one place: YUYV (YUY2) 4:2:2 to RGB8 with
//! librealsense's integer formula, and the grey levels of the viewable mask PNG.

use thiserror::Error;

use crate::frame::{MASK_BRICK, MASK_IGNORE, MASK_MORTAR};

/// A buffer that does not fit the image it is said to hold.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum PixelError {
    #[error("{what}: width {width} is odd (4:2:2 pixels come in pairs)")]
    OddWidth { what: &'static str, width: usize },
    #[error("{what}: {actual} bytes, {width}x{height} needs {expected}")]
    BufferSize { what: &'static str, width: usize, height: usize, expected: usize, actual: usize },
}

fn check_len(
    what: &'static str,
    actual: usize,
    width: usize,
    height: usize,
    channels: usize,
) -> Result<(), PixelError> {
    let expected = width.saturating_mul(height).saturating_mul(channels);
    if actual != expected {
        return Err(PixelError::BufferSize { what, width, height, expected, actual });
    }
    Ok(())
}

fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// YUYV (YUY2) 4:2:2 to RGB8 with librealsense's integer BT.601 limited-range formula
/// (src/proc/color-formats-converter.cpp; d435-protocol.md section 8.8):
/// `c = Y-16, d = U-128, e = V-128`, `R = (298c + 409e + 128) >> 8`,
/// `G = (298c - 100d - 208e + 128) >> 8`, `B = (298c + 516d + 128) >> 8`, each clamped to 0..255.
/// `yuyv` is `width * height * 2` bytes, `rgb` `width * height * 3`; `width` must be even.
pub fn yuyv_to_rgb(yuyv: &[u8], width: usize, height: usize, rgb: &mut [u8]) -> Result<(), PixelError> {
    if !width.is_multiple_of(2) {
        return Err(PixelError::OddWidth { what: "YUYV image", width });
    }
    check_len("YUYV input", yuyv.len(), width, height, 2)?;
    check_len("RGB output", rgb.len(), width, height, 3)?;
    for (src, dst) in yuyv.chunks_exact(4).zip(rgb.chunks_exact_mut(6)) {
        let d = i32::from(src[1]) - 128;
        let e = i32::from(src[3]) - 128;
        for (k, y) in [src[0], src[2]].into_iter().enumerate() {
            let c = 298 * (i32::from(y) - 16);
            dst[3 * k] = clamp_u8((c + 409 * e + 128) >> 8);
            dst[3 * k + 1] = clamp_u8((c - 100 * d - 208 * e + 128) >> 8);
            dst[3 * k + 2] = clamp_u8((c + 516 * d + 128) >> 8);
        }
    }
    Ok(())
}

/// Mask value to its grey level in a viewable mask PNG (`NAME.mask.png`, `<stem>_mask.png`, the
/// one mask-PNG convention of brickseg): brick 255, mortar 0, ignore 128. `None` for a value
/// that is not a brickseg mask value.
pub fn mask_to_png_value(m: u8) -> Option<u8> {
    match m {
        MASK_BRICK => Some(255),
        MASK_MORTAR => Some(0),
        MASK_IGNORE => Some(128),
        _ => None,
    }
}

/// Inverse of [`mask_to_png_value`]: grey 255 brick, 0 mortar, 128 ignore; `None` otherwise.
pub fn png_value_to_mask(g: u8) -> Option<u8> {
    match g {
        255 => Some(MASK_BRICK),
        0 => Some(MASK_MORTAR),
        128 => Some(MASK_IGNORE),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The formula written out in i64 with explicit clamping, the way d435-protocol.md 8.8
    /// states it, as the reference for the loop in `yuyv_to_rgb`.
    fn reference_pixel(y: u8, u: u8, v: u8) -> [u8; 3] {
        let (c, d, e) = (y as i64 - 16, u as i64 - 128, v as i64 - 128);
        let cl = |x: i64| x.clamp(0, 255) as u8;
        [
            cl((298 * c + 409 * e + 128) >> 8),
            cl((298 * c - 100 * d - 208 * e + 128) >> 8),
            cl((298 * c + 516 * d + 128) >> 8),
        ]
    }

    #[test]
    fn yuyv_matches_formula_exhaustively_over_y_and_on_a_grid_of_u_v() {
        for y in 0..=255u8 {
            for u in (0..=255u8).step_by(5) {
                for v in (0..=255u8).step_by(3) {
                    let mut out = [0u8; 6];
                    yuyv_to_rgb(&[y, u, 255 - y, v], 2, 1, &mut out).unwrap();
                    assert_eq!(out[..3], reference_pixel(y, u, v));
                    assert_eq!(out[3..], reference_pixel(255 - y, u, v));
                }
            }
        }
        // Known points: black, white and grey in limited range.
        let mut out = [0u8; 6];
        yuyv_to_rgb(&[16, 128, 235, 128], 2, 1, &mut out).unwrap();
        assert_eq!(out, [0, 0, 0, 255, 255, 255]);
        // (81, 90, 240) is BT.601 pure red.
        yuyv_to_rgb(&[81, 90, 81, 240], 2, 1, &mut out).unwrap();
        assert!(out[0] >= 250 && out[1] <= 3 && out[2] <= 3, "{out:?}");
    }

    #[test]
    fn yuyv_refuses_odd_widths_and_wrong_buffers() {
        let mut rgb = [0u8; 12];
        assert!(yuyv_to_rgb(&[0; 8], 4, 1, &mut rgb).is_ok());
        assert_eq!(
            yuyv_to_rgb(&[0; 6], 3, 1, &mut rgb[..9]),
            Err(PixelError::OddWidth { what: "YUYV image", width: 3 })
        );
        assert!(matches!(
            yuyv_to_rgb(&[0; 6], 4, 1, &mut rgb),
            Err(PixelError::BufferSize { what: "YUYV input", .. })
        ));
        assert!(matches!(
            yuyv_to_rgb(&[0; 8], 4, 1, &mut rgb[..9]),
            Err(PixelError::BufferSize { what: "RGB output", .. })
        ));
    }

    #[test]
    fn mask_mapping_inverts() {
        for m in [MASK_BRICK, MASK_MORTAR, MASK_IGNORE] {
            assert_eq!(png_value_to_mask(mask_to_png_value(m).unwrap()), Some(m));
        }
        assert_eq!(mask_to_png_value(7), None);
        assert_eq!(png_value_to_mask(200), None);
    }
}
