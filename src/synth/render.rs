//! The colour stream and its ground-truth mask.
//!
//! Per pixel: the colour camera's ray (through the distorted intrinsics) meets the coarse
//! height field ([`Wall::cast`]); the material there is the mask value; the fine relief gives
//! the normal. Radiance = albedo x (ambient x occlusion + direct x max(0, n.l) x visibility),
//! normalised so a flat unshadowed face shows its albedo. Then, over the whole image, in the
//! order a camera applies them: lens vignetting, optical blur (separable Gaussian), exposure
//! and white-balance gains, signal-dependent noise (read + shot noise, in linear light), and
//! the sRGB transfer curve with 8-bit quantisation.
//!
//! The occlusion term `1 / (1 + 0.06 * depth_mm)` darkens the recess the way a groove loses
//! sky: at 6 mm depth the ambient light falls to about 74 %. Visibility of the direct light in
//! the joints comes from a shadow ray towards the light (the bed joint under a brick lit from
//! above is half in shadow, as in the photos).

use super::camera::apply;
use super::detmath::{cos, exp, pow, rad, sin};
use super::noise::{derive, gauss, hash3, smoothstep, value1};
use super::texture::Texture;
use super::wall::Wall;
use super::{HEIGHT, RigPose, Scenario, WIDTH, par_rows};
use crate::frame::{Extrinsics, MASK_BRICK, MASK_MORTAR};

/// Everything a colour frame depends on.
pub(crate) struct ColorContext<'a> {
    pub scenario: &'a Scenario,
    pub wall: &'a Wall,
    pub texture: &'a Texture,
    pub rays: &'a [[f64; 2]],
    pub pose: RigPose,
    pub extrinsics: &'a Extrinsics,
    pub seed: u64,
    pub index: u32,
    pub threads: usize,
}

/// Reused buffers (linear RGB), so steady-state rendering does not allocate.
#[derive(Default)]
pub(crate) struct ColorScratch {
    lin: Vec<([f32; 3], u8)>,
    tmp: Vec<[f32; 3]>,
}

/// Linear light to 8-bit sRGB (IEC 61966-2-1), tabulated at 1/4095 steps.
fn srgb_lut() -> &'static [u8; 4096] {
    use std::sync::OnceLock;
    static LUT: OnceLock<[u8; 4096]> = OnceLock::new();
    LUT.get_or_init(|| {
        let mut t = [0u8; 4096];
        for (i, v) in t.iter_mut().enumerate() {
            let x = i as f64 / 4095.0;
            let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * pow(x, 1.0 / 2.4) - 0.055 };
            *v = (s * 255.0 + 0.5).clamp(0.0, 255.0) as u8;
        }
        t
    })
}

/// The D435 colour stream travels as YUYV 4:2:2 (d435-protocol.md; librealsense converts it
/// to RGB8): each pair of pixels shares one chroma sample. This encodes a pixel pair the way
/// the camera does (BT.601 limited range: Y 16..235, Cb/Cr 16..240, chroma averaged over the
/// pair) and decodes it back to RGB8, so colour edges get the camera's chroma softness.
pub(crate) fn yuyv_round_trip(a: [u8; 3], b: [u8; 3]) -> [u8; 6] {
    let ycc = |p: [u8; 3]| {
        let (r, g, b) = (p[0] as f32 / 255.0, p[1] as f32 / 255.0, p[2] as f32 / 255.0);
        (
            16.0 + 65.481 * r + 128.553 * g + 24.966 * b,
            128.0 - 37.797 * r - 74.203 * g + 112.0 * b,
            128.0 + 112.0 * r - 93.786 * g - 18.214 * b,
        )
    };
    let q = |v: f32| (v + 0.5).clamp(0.0, 255.0).floor();
    let (ya, cba, cra) = ycc(a);
    let (yb, cbb, crb) = ycc(b);
    let cb = q(0.5 * (cba + cbb)) - 128.0;
    let cr = q(0.5 * (cra + crb)) - 128.0;
    let rgb = |y: f32| {
        let c = 1.164_383 * (q(y) - 16.0);
        [
            q(c + 1.596_027 * cr) as u8,
            q(c - 0.391_762 * cb - 0.812_968 * cr) as u8,
            q(c + 2.017_232 * cb) as u8,
        ]
    };
    let (pa, pb) = (rgb(ya), rgb(yb));
    [pa[0], pa[1], pa[2], pb[0], pb[1], pb[2]]
}

/// Gaussian taps for sigma (radius 2, normalised). sigma 0 gives the identity.
fn gaussian_taps(sigma: f64) -> [f32; 5] {
    if sigma < 1e-3 {
        return [0.0, 0.0, 1.0, 0.0, 0.0];
    }
    let mut k = [0.0f64; 5];
    for (i, v) in k.iter_mut().enumerate() {
        let x = i as f64 - 2.0;
        *v = exp(-x * x / (2.0 * sigma * sigma));
    }
    let s: f64 = k.iter().sum();
    k.map(|v| (v / s) as f32)
}

/// Separable 5-tap blur with clamped borders: horizontal into `tmp`, vertical back.
pub(crate) fn blur_separable(img: &mut [([f32; 3], u8)], tmp: &mut Vec<[f32; 3]>, w: usize, taps: [f32; 5]) {
    let h = img.len() / w;
    tmp.resize(img.len(), [0.0; 3]);
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (k, t) in taps.iter().enumerate() {
                let xx = (x as isize + k as isize - 2).clamp(0, w as isize - 1) as usize;
                let p = img[y * w + xx].0;
                acc[0] += t * p[0];
                acc[1] += t * p[1];
                acc[2] += t * p[2];
            }
            tmp[y * w + x] = acc;
        }
    }
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (k, t) in taps.iter().enumerate() {
                let yy = (y as isize + k as isize - 2).clamp(0, h as isize - 1) as usize;
                let p = tmp[yy * w + x];
                acc[0] += t * p[0];
                acc[1] += t * p[1];
                acc[2] += t * p[2];
            }
            img[y * w + x].0 = acc;
        }
    }
}

/// Plain 2-D reference of [`blur_separable`] (the outer product of the taps).
#[cfg(test)]
pub(crate) fn blur_reference(img: &[[f32; 3]], w: usize, taps: [f32; 5]) -> Vec<[f32; 3]> {
    let h = img.len() / w;
    let mut out = vec![[0.0f32; 3]; img.len()];
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 3];
            for (j, ty) in taps.iter().enumerate() {
                for (i, tx) in taps.iter().enumerate() {
                    let xx = (x as isize + i as isize - 2).clamp(0, w as isize - 1) as usize;
                    let yy = (y as isize + j as isize - 2).clamp(0, h as isize - 1) as usize;
                    let p = img[yy * w + xx];
                    for c in 0..3 {
                        acc[c] += tx * ty * p[c];
                    }
                }
            }
            out[y * w + x] = acc;
        }
    }
    out
}

/// Renders colour (RGB8) and mask for one frame.
pub(crate) fn render_color(ctx: &ColorContext, scratch: &mut ColorScratch, rgb: &mut [u8], mask: &mut [u8]) {
    let sc = ctx.scenario;
    let w = WIDTH as usize;
    let n = (WIDTH * HEIGHT) as usize;

    let (r_wc, o_c) = super::colour_pose(&ctx.pose, ctx.extrinsics);

    // Light: direction towards the light, in wall coordinates.
    let el = rad(sc.sun_elevation_deg);
    let az = rad(sc.sun_azimuth_deg);
    let l = [cos(el) * cos(az), cos(el) * sin(az), -sin(el)];
    let norm = 1.0 / (sc.ambient + sc.sun * sin(el));
    // Daylight: warm direct light, cool ambient (sky); relative channel weights by eye from
    // outdoor photos.
    let sun_rgb = [1.0, 0.96, 0.9].map(|v| (v * sc.sun * norm) as f32);
    let amb_rgb = [0.92, 0.97, 1.06].map(|v| (v * sc.ambient * norm) as f32);
    // Cast shadow edge in rig-relative wall coordinates: edge_frac of the colour image width at
    // the wall distance.
    let half_w = sc.distance_mm * (WIDTH as f64 / 2.0) / 600.13;
    let shadow = sc.cast_shadow.map(|cs| (cs, (cs.edge_frac - 0.5) * 2.0 * half_w));
    let s_shadow = derive(ctx.seed, "shadow-edge");
    let wall = ctx.wall;
    let tex = ctx.texture;

    scratch.lin.resize(n, ([0.0; 3], 0));
    par_rows(&mut scratch.lin, w, ctx.threads, |v, row| {
        for (u, px) in row.iter_mut().enumerate() {
            let [xn, yn] = ctx.rays[v * w + u];
            let d = apply(&r_wc, [xn, yn, 1.0]);
            let (p, coarse) = wall.cast(o_c, d);
            let (fine_dz, fgx, fgy) = wall.fine_relief(p[0], p[1], &coarse);
            let fine_z = coarse.z + fine_dz;
            // A hit well below the brick's top surface is on its side wall.
            let side = coarse.is_brick && p[2] > coarse.z + 0.3;
            let n = if side {
                let b = &coarse.brick;
                let (lx, ly) = (coarse.lx, coarse.ly);
                let (nlx, nly) =
                    if b.hx - lx.abs() < b.hy - ly.abs() { (lx.signum(), 0.0) } else { (0.0, ly.signum()) };
                // Back to wall axes (inverse of Brick::local).
                [b.cos * nlx - b.sin * nly, b.sin * nlx + b.cos * nly, -0.15]
            } else {
                // Coarse slope by forward differences over 0.15 mm (half a pixel at 180 mm), fine
                // relief slope analytic.
                let eps = 0.15;
                let h0 = wall.coarse_near(&coarse, p[0], p[1]);
                let cgx = (wall.coarse_near(&coarse, p[0] + eps, p[1]) - h0) / eps;
                let cgy = (wall.coarse_near(&coarse, p[0], p[1] + eps) - h0) / eps;
                [(cgx + fgx).clamp(-4.0, 4.0), (cgy + fgy).clamp(-4.0, 4.0), -1.0]
            };
            let inv = 1.0 / (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            let ndl = ((n[0] * l[0] + n[1] * l[1] + n[2] * l[2]) * inv).max(0.0);
            let below = (p[2] - 0.0).max(0.0);
            let mut vis = 1.0;
            if ndl > 0.0 && (below > 0.6 || side) {
                let blocked = wall.blocked(p, l, 6);
                vis = 1.0 - smoothstep(0.0, 0.6, blocked);
            }
            if let Some((cs, edge)) = shadow {
                let rx = p[0] - ctx.pose.o_d[0];
                let ry = p[1] - ctx.pose.o_d[1];
                let wobble = 8.0 * (value1(s_shadow, ry / 40.0) - 0.5);
                let s = smoothstep(
                    -0.5 * cs.penumbra_mm,
                    0.5 * cs.penumbra_mm,
                    rx - edge + cs.slope * ry + wobble,
                );
                vis *= 1.0 - cs.darkness * s;
            }
            let ao = (1.0 / (1.0 + 0.06 * below)) as f32;
            let a = tex.albedo(p[0], p[1], &super::wall::Surf { z: fine_z, ..coarse });
            let direct = (ndl * vis) as f32;
            px.0 = [
                a[0] * (amb_rgb[0] * ao + sun_rgb[0] * direct),
                a[1] * (amb_rgb[1] * ao + sun_rgb[1] * direct),
                a[2] * (amb_rgb[2] * ao + sun_rgb[2] * direct),
            ];
            px.1 = if coarse.is_brick { MASK_BRICK } else { MASK_MORTAR };
        }
    });

    // Optics: vignetting (cos^4-like falloff, 15 % in the corners, typical of small M12 lenses)
    // then blur.
    let (cx, cy) = (WIDTH as f32 / 2.0, HEIGHT as f32 / 2.0);
    let r2max = cx * cx + cy * cy;
    for (i, px) in scratch.lin.iter_mut().enumerate() {
        let dx = (i % w) as f32 - cx;
        let dy = (i / w) as f32 - cy;
        let f = 1.0 - 0.15 * (dx * dx + dy * dy) / r2max;
        px.0 = px.0.map(|c| c * f);
    }
    blur_separable(&mut scratch.lin, &mut scratch.tmp, w, gaussian_taps(sc.blur_px));

    // Per-frame exposure and white balance (slow drift, about 1.5 s), then noise and sRGB.
    let k = ctx.index as f64;
    let se = derive(ctx.seed, "exposure");
    let drift = |lane: u64, amp: f64, period: f64| 1.0 + amp * (2.0 * value1(se ^ lane, k / period) - 1.0);
    let gain = sc.exposure * drift(0, sc.exposure_drift, 45.0);
    let wb = [drift(1, sc.white_balance_drift, 60.0), 1.0, drift(2, sc.white_balance_drift, 60.0)];
    let g = [(gain * wb[0]) as f32, (gain * wb[1]) as f32, (gain * wb[2]) as f32];
    // Noise in linear light: read noise sigma 0.003 and shot noise variance 0.0006 * signal
    // (sigma about 1.1 % of full scale at mid-grey: 3 levels of 255 after the sRGB curve,
    // what the D435 colour imager shows on a flat wall in daylight).
    let read2 = (0.003 * sc.sensor_noise * 0.003 * sc.sensor_noise) as f32;
    let shot = (0.0006 * sc.sensor_noise * sc.sensor_noise) as f32;
    let sn = derive(ctx.seed, "sensor-noise");
    let lut = srgb_lut();
    let lin = &scratch.lin;
    let out_rows = rgb;
    par_rows(out_rows, w * 3, ctx.threads, |v, row| {
        let mut srgb = [[0u8; 3]; 2];
        for u in 0..w {
            let i = v * w + u;
            let px = lin[i].0;
            for c in 0..3 {
                let s = (px[c] * g[c]).max(0.0);
                let sigma = (read2 + shot * s).sqrt();
                let noisy = s + sigma * gauss(hash3(sn, ctx.index as i64, i as i64, c as i64)) as f32;
                let q = (noisy.clamp(0.0, 1.0) * 4095.0 + 0.5) as usize;
                srgb[u % 2][c] = lut[q.min(4095)];
            }
            if u % 2 == 1 {
                let out = yuyv_round_trip(srgb[0], srgb[1]);
                row[3 * (u - 1)..3 * (u + 1)].copy_from_slice(&out);
            } else if u == w - 1 {
                row[3 * u..3 * u + 3].copy_from_slice(&srgb[0]);
            }
        }
    });
    for (m, px) in mask.iter_mut().zip(scratch.lin.iter()) {
        *m = px.1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn separable_blur_matches_2d_reference(
            w in 1usize..9, h in 1usize..9, sigma in 0.0f64..2.0, seed in 0u64..1000,
        ) {
            let img: Vec<[f32; 3]> = (0..w * h)
                .map(|i| {
                    let r = super::super::noise::hash2(seed, i as i64, 0);
                    [super::super::noise::byte(r, 0) as f32, super::super::noise::byte(r, 1) as f32,
                     super::super::noise::byte(r, 2) as f32]
                })
                .collect();
            let taps = gaussian_taps(sigma);
            let want = blur_reference(&img, w, taps);
            let mut buf: Vec<([f32; 3], u8)> = img.iter().map(|&p| (p, 0)).collect();
            let mut tmp = Vec::new();
            blur_separable(&mut buf, &mut tmp, w, taps);
            for (a, b) in buf.iter().zip(want.iter()) {
                for (x, y) in a.0.iter().zip(b.iter()) {
                    prop_assert!((x - y).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn yuyv_keeps_greys_and_shares_chroma() {
        // Greys survive within a level; a red/green pair comes back with the same chroma
        // (so the same hue difference is gone) but its own brightness order.
        for v in [0u8, 17, 128, 200, 255] {
            let o = yuyv_round_trip([v; 3], [v; 3]);
            for x in o {
                assert!((x as i32 - v as i32).abs() <= 1, "{v} -> {x}");
            }
        }
        let o = yuyv_round_trip([200, 40, 40], [40, 200, 40]);
        let (a, b) = ([o[0] as i32, o[1] as i32, o[2] as i32], [o[3] as i32, o[4] as i32, o[5] as i32]);
        assert!(((a[0] - a[1]) - (b[0] - b[1])).abs() < 60, "chroma not shared: {o:?}");
        assert!(b[1] > a[1], "luma order lost: {o:?}");
    }

    #[test]
    fn srgb_lut_endpoints() {
        let lut = srgb_lut();
        assert_eq!(lut[0], 0);
        assert_eq!(lut[4095], 255);
        // Linear 0.214 is sRGB 0.5 (128).
        assert!((lut[(0.214 * 4095.0) as usize] as i32 - 128).abs() <= 1);
    }
}
