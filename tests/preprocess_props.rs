//! Properties of the pre-processing blocks where the reference vectors say nothing:
//!
//! - decimation magnitudes 4..=8 (the reference set has only 2 and 3): output and padding
//!   sizes, the integer mean of the non-zero samples of each block (librealsense's
//!   `decimation-filter.cpp` for scales other than 2 and 3: `sum / counter` over the non-zero
//!   samples), zeros where a block has none and in the padding, scaled intrinsics;
//! - colour -> depth against depth -> colour: on a constant-depth frame, a depth pixel read
//!   through the colour pixel it sees and sent back to the depth image lands within a pixel;
//! - RGB -> HSV against OpenCV's documented conversion (`cvtColor`, "RGB <-> HSV" in the
//!   imgproc colour-conversion docs, docs.opencv.org/2.4/modules/imgproc/doc/
//!   miscellaneous_transformations.html#cvtcolor): `V = max(R, G, B)`,
//!   `S = (V - min(R, G, B)) / V` (0 if `V = 0`), `H = 60 (G - B) / (V - min)` if `V = R`,
//!   `120 + 60 (B - R) / (V - min)` if `V = G`, `240 + 60 (R - G) / (V - min)` if `V = B`,
//!   `H += 360` if negative; for 8-bit images `V * 255`, `S * 255`, `H / 2`. brickseg's fast
//!   conversion is OpenCV's fixed-point code, which approximates that formula; over every one of
//!   the 2^24 colours it is within 1 of it in H (circularly) and S, and equal in V;
//! - the fixed-size bilinear resizer (the UNet's fast path) against `resize_bilinear`: equal to
//!   the bit, for any sizes up or down, 1..=3 channels, u8 and f32, reused across images;
//! - the frame normaliser's histogram path (`FrameNormaliser`) against the sorting reference
//!   (`normalise_reference`): the same medians, MADs and output bytes, for frames of any size and
//!   spread (flat, narrow, full range), one normaliser reused across frames.

use brickseg::frame::{Extrinsics, Intrinsics};
use brickseg::preprocess::align::{AlignMode, Aligner};
use brickseg::preprocess::color::{rgb_to_hsv_pixel, rgb_to_hsv_pixel_reference};
use brickseg::preprocess::filters::DecimationFilter;
use brickseg::preprocess::normalise::{FrameNormaliser, normalise_reference};
use brickseg::preprocess::tiles::{BilinearResizer, resize_bilinear};
use proptest::prelude::*;

fn decimation_case() -> impl Strategy<Value = (u8, usize, usize, Vec<u16>)> {
    (4u8..=8).prop_flat_map(|s| {
        let s_us = usize::from(s);
        (s_us..s_us * 5 + 4, s_us..s_us * 4 + 4).prop_flat_map(move |(w, h)| {
            let px = prop_oneof![3 => Just(0u16), 5 => 1000u16..2600, 2 => any::<u16>()];
            (Just(s), Just(w), Just(h), proptest::collection::vec(px, w * h))
        })
    })
}

proptest! {
    #[test]
    fn decimation_4_to_8_sizes_padding_and_means((s, w, h, depth) in decimation_case()) {
        let d = DecimationFilter::new(s).unwrap();
        let su = usize::from(s);
        let (rw, rh, pw, ph) = d.output_size(w, h);
        // Real size floor(w / s); padded to the next multiple of 4 (at least one more column
        // or row of zeros only when the real size is not already a multiple of 4).
        prop_assert_eq!((rw, rh), (w / su, h / su));
        prop_assert!(pw % 4 == 0 && ph % 4 == 0 && pw >= rw && pw < rw + 4 && ph >= rh && ph < rh + 4);
        let mut out = vec![0xAAAAu16; pw * ph];
        d.process(&depth, w, h, &mut out).unwrap();
        for y in 0..ph {
            for x in 0..pw {
                let o = out[y * pw + x];
                if x >= rw || y >= rh {
                    prop_assert_eq!(o, 0, "padding at {},{}", x, y);
                    continue;
                }
                let block: Vec<u32> = (0..su * su)
                    .map(|k| u32::from(depth[(y * su + k / su) * w + x * su + k % su]))
                    .filter(|&v| v != 0)
                    .collect();
                if block.is_empty() {
                    prop_assert_eq!(o, 0);
                } else {
                    // The integer (truncated) mean: o * n <= sum < (o + 1) * n.
                    let (sum, n) = (block.iter().sum::<u32>(), block.len() as u32);
                    let o32 = u32::from(o);
                    prop_assert!(o32 * n <= sum && sum < (o32 + 1) * n, "block {:?} gave {}", block, o);
                }
            }
        }
        // Samples beyond the last whole block do not matter.
        let mut changed = depth.clone();
        for y in 0..h {
            for x in 0..w {
                if x >= rw * su || y >= rh * su {
                    changed[y * w + x] = changed[y * w + x].wrapping_add(7);
                }
            }
        }
        let mut out2 = vec![0u16; pw * ph];
        d.process(&changed, w, h, &mut out2).unwrap();
        prop_assert_eq!(&out, &out2);
        // Intrinsics: the padded size, focal lengths and principal point divided by s.
        let i = Intrinsics::pinhole(w as u32, h as u32, 424.2, 424.5, w as f32 / 2.0, h as f32 / 2.0);
        let o = d.output_intrinsics(&i);
        prop_assert_eq!((o.width as usize, o.height as usize), (pw, ph));
        let sf = f32::from(s);
        prop_assert_eq!((o.fx, o.fy, o.ppx, o.ppy), (i.fx / sf, i.fy / sf, i.ppx / sf, i.ppy / sf));
    }
}

/// A colour stream finer than the depth one (`ratio` colour pixels per depth pixel, 1.2..2),
/// both pinhole, and a small rigid transform between them.
fn round_trip_case() -> impl Strategy<Value = (Intrinsics, Intrinsics, Extrinsics, u16)> {
    (
        (16u32..40, 12u32..30, 20.0f32..60.0, 1.2f32..2.0),
        (-0.05f32..0.05, -0.05f32..0.05, -0.01f32..0.01, -0.01f32..0.01, -0.002f32..0.002),
        1500u16..4000,
    )
        .prop_map(|((dw, dh, fx, ratio), (ay, ax, tx, ty, tz), z)| {
            let d = Intrinsics::pinhole(dw, dh, fx, fx * 1.01, dw as f32 / 2.0 - 0.3, dh as f32 / 2.0 + 0.2);
            let (cw, ch) = ((dw as f32 * ratio) as u32, (dh as f32 * ratio) as u32);
            let c = Intrinsics::pinhole(cw, ch, fx * ratio, fx * ratio, cw as f32 / 2.0, ch as f32 / 2.0);
            let (sy, cy, sx, cx) = (ay.sin(), ay.cos(), ax.sin(), ax.cos());
            // R = Ry * Rx, in rs2's column-major order.
            let r = [cy, 0.0, -sy, sy * sx, cx, cy * sx, sy * cx, -sx, cy * cx];
            (d, c, Extrinsics::from_rs2_column_major(r, [tx, ty, tz]), z)
        })
}

proptest! {
    /// Constant depth `z`: colour -> depth tells each depth pixel which colour pixel it sees
    /// (the colour image holds each pixel's own coordinates); depth -> colour has put depth `z`
    /// there; that colour pixel's centre, cast back onto the wall plane `Z = z` and projected
    /// into the depth image, lands within one depth pixel of where it started. (The library
    /// reads the colour pixel of the depth pixel's top-left corner, rounded: half a depth pixel
    /// for the corner plus half a colour pixel, under 1/1.2 of a depth pixel, for the rounding.)
    #[test]
    fn colour_to_depth_round_trips_within_a_pixel((d, c, e, z) in round_trip_case()) {
        let units = 0.0001f32;
        let mut a = Aligner::new(&d, &c, &e, units, AlignMode::Library).unwrap();
        let (dw, dh, cw, ch) = (d.width as usize, d.height as usize, c.width as usize, c.height as usize);
        let depth = vec![z; dw * dh];
        let mut aligned = vec![0u16; cw * ch];
        a.depth_to_color(&depth, &mut aligned).unwrap();
        let coords: Vec<u8> = (0..cw * ch)
            .flat_map(|k| {
                let (x, y) = ((k % cw) as u16, (k / cw) as u16);
                let [x0, x1] = x.to_le_bytes();
                let [y0, y1] = y.to_le_bytes();
                [x0, x1, y0, y1]
            })
            .collect();
        let mut seen = vec![0u8; dw * dh * 4];
        a.color_to_depth(&depth, &coords, 4, &mut seen).unwrap();
        // The colour camera's centre and axes in the depth frame: p_d = R^T (p_c - t).
        let rr = e.rotation; // row-major depth -> colour
        let t = e.translation;
        let to_depth = |p: [f64; 3]| -> [f64; 3] {
            let q = [p[0] - f64::from(t[0]), p[1] - f64::from(t[1]), p[2] - f64::from(t[2])];
            std::array::from_fn(|i| (0..3).map(|j| f64::from(rr[3 * j + i]) * q[j]).sum())
        };
        let zm = f64::from(z) * f64::from(units);
        let mut checked = 0usize;
        for (k, px) in seen.chunks_exact(4).enumerate() {
            let (x, y) = (k % dw, k / dw);
            let (u, v) = (u16::from_le_bytes([px[0], px[1]]), u16::from_le_bytes([px[2], px[3]]));
            if (u, v) == (0, 0) {
                continue; // outside the colour image (or its pixel (0, 0): skipped as ambiguous)
            }
            prop_assert_eq!(aligned[usize::from(v) * cw + usize::from(u)], z, "colour pixel {},{} has the depth", u, v);
            // The ray through the colour pixel's centre, in the depth frame, meets Z = zm.
            let dir_c = [
                (f64::from(u) - f64::from(c.ppx)) / f64::from(c.fx),
                (f64::from(v) - f64::from(c.ppy)) / f64::from(c.fy),
                1.0,
            ];
            let o = to_depth([0.0; 3]);
            let p1 = to_depth(dir_c);
            let dir = [p1[0] - o[0], p1[1] - o[1], p1[2] - o[2]];
            let s = (zm - o[2]) / dir[2];
            let p = [o[0] + s * dir[0], o[1] + s * dir[1], zm];
            let back_x = p[0] / zm * f64::from(d.fx) + f64::from(d.ppx);
            let back_y = p[1] / zm * f64::from(d.fy) + f64::from(d.ppy);
            prop_assert!(
                (back_x - x as f64).abs() <= 1.0 && (back_y - y as f64).abs() <= 1.0,
                "depth pixel {},{} -> colour {},{} -> back at {:.3},{:.3}", x, y, u, v, back_x, back_y
            );
            checked += 1;
        }
        prop_assert!(checked > 0, "no depth pixel sees the colour image");
    }
}

/// Every colour: the fast (OpenCV fixed-point) conversion against OpenCV's documented float
/// formula (module docs): V equal, H (circularly, on 0..180) and S within 1.
#[test]
fn hsv_within_one_of_opencv_documented_formula_on_every_colour() {
    let (mut exact, mut total) = (0u64, 0u64);
    for r in 0..=255u8 {
        for g in 0..=255u8 {
            for b in 0..=255u8 {
                let (a, f) = (rgb_to_hsv_pixel(r, g, b), rgb_to_hsv_pixel_reference(r, g, b));
                let dh = (i32::from(a[0]) - i32::from(f[0])).rem_euclid(180);
                let ds = (i32::from(a[1]) - i32::from(f[1])).abs();
                assert!((dh <= 1 || dh == 179) && ds <= 1 && a[2] == f[2], "{r} {g} {b}: {a:?} vs {f:?}");
                exact += u64::from(a == f);
                total += 1;
            }
        }
    }
    println!("HSV: {exact} of {total} colours equal to the documented formula rounded half up");
    assert_eq!(total, 1 << 24);
}

/// Source size, destination size, channels, and two images at the source size.
type ResizeCase = ((usize, usize), (usize, usize), usize, Vec<u8>, Vec<u8>);

fn resize_case() -> impl Strategy<Value = ResizeCase> {
    (1usize..40, 1usize..30, 1usize..90, 1usize..60, 1usize..=3).prop_flat_map(|(sw, sh, dw, dh, ch)| {
        let n = sw * sh * ch;
        (
            Just((sw, sh)),
            Just((dw, dh)),
            Just(ch),
            proptest::collection::vec(any::<u8>(), n),
            proptest::collection::vec(any::<u8>(), n),
        )
    })
}

proptest! {
    #[test]
    fn fixed_size_resizer_equals_resize_bilinear((src, dst, ch, a, b) in resize_case()) {
        let mut fast = BilinearResizer::new(src, dst, ch).unwrap();
        let n = dst.0 * dst.1 * ch;
        // Two images through one resizer: nothing cached from the first may leak into the second.
        for img in [&a, &b] {
            let (mut want, mut got) = (vec![0u8; n], vec![0u8; n]);
            resize_bilinear(img, src, &mut want, dst, ch).unwrap();
            fast.resize(img, &mut got).unwrap();
            prop_assert_eq!(&got, &want);
            let img_f: Vec<f32> = img.iter().map(|&v| f32::from(v) / 7.0).collect();
            let (mut want_f, mut got_f) = (vec![0f32; n], vec![0f32; n]);
            resize_bilinear(&img_f, src, &mut want_f, dst, ch).unwrap();
            fast.resize(&img_f, &mut got_f).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
            prop_assert_eq!(bits(&got_f), bits(&want_f));
        }
    }
}

#[test]
fn fixed_size_resizer_refuses_other_sizes() {
    let mut r = BilinearResizer::new((212, 120), (848, 480), 1).unwrap();
    let mut out = vec![0u8; 848 * 480];
    assert!(r.resize(&vec![0u8; 212 * 121], &mut out).is_err());
    assert!(r.resize(&vec![0u8; 212 * 120], &mut out[1..]).is_err());
    assert!(BilinearResizer::new((0, 120), (848, 480), 1).is_err());
    assert!(BilinearResizer::new((212, 120), (848, 480), 0).is_err());
}

fn normalise_case() -> impl Strategy<Value = Vec<Vec<u8>>> {
    // Pixel values from a full-range, a narrow (a real wall's few dozen levels) or a flat
    // distribution, so MADs of 0 (MIN_SPREAD) and large ones both occur.
    let frame = (1usize..400, 0u8..=255, prop_oneof![Just(0u8), 1u8..8, 8u8..=255]).prop_flat_map(
        |(n, centre, spread)| {
            let lo = centre.saturating_sub(spread / 2);
            let hi = centre.saturating_add(spread / 2);
            proptest::collection::vec(lo..=hi, n * 3)
        },
    );
    proptest::collection::vec(frame, 1..4)
}

proptest! {
    #[test]
    fn frame_normaliser_equals_the_sorting_reference(frames in normalise_case()) {
        let mut n = FrameNormaliser::new();
        for rgb in frames {
            let (mut fast, mut slow) = (vec![0u8; rgb.len()], vec![0u8; rgb.len()]);
            let a = n.normalise(&rgb, &mut fast).unwrap();
            let b = normalise_reference(&rgb, &mut slow).unwrap();
            prop_assert_eq!(a, b);
            prop_assert_eq!(fast, slow);
        }
    }
}
