//! Photographic training walls: views of real photo-scanned brick textures (the CC0 scans in
//! `../shared/textures/`, each with a brick/mortar mask derived from its height map) as the
//! robot's colour camera might see them (issue 12, item 1, the colour half).
//!
//! The procedural walls of this module's parent learned four palettes; a person reads a wall
//! from texture, dirt and the joint network, which only real surfaces show. A view here is:
//! - **geometry**: a window 10-45 % of the scan's width (a scan covers 1-3 m of wall, so 1-8
//!   bricks across, the range between the D435 at 100 mm and the photos people take), rotated by
//!   up to 4°, resampled bilinearly to the output size (upsampling blurs as a close camera's
//!   optics do); the mask is sampled at the same points (nearest);
//! - **light**: exposure 0.55-1.35, white balance (per-channel gain 0.85-1.15), a linear
//!   illumination gradient of up to +-35 % across the view, vignetting, a display gamma
//!   0.85-1.2;
//! - **sensor**: Gaussian noise of 1-5 levels per pixel and channel.
//!
//! Everything is a pure function of (scan, seed, index), drawn from [`super::noise`]'s hashes and
//! computed with [`super::detmath`] as the procedural walls are. This module works on pixels in memory; the `synth-photos` command
//! reads the scans and writes the views as a photo folder (`NAME.png` + `NAME.mask.png`) that
//! `train --images` and `eval --images` take.

use super::SynthError;
use super::detmath;
use super::noise::{derive, gauss, hash2, hash3, unit};
use crate::frame::{MASK_BRICK, MASK_MORTAR};

/// A photo-scanned wall: RGB8 colour and its 0/1 brick mask (1 brick, 0 mortar), same size.
#[derive(Debug, Clone)]
pub struct TextureWall {
    pub name: String,
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub mask: Vec<u8>,
}

impl TextureWall {
    /// Checks the buffers against the size and the mask's values.
    pub fn new(
        name: &str,
        width: usize,
        height: usize,
        rgb: Vec<u8>,
        mask: Vec<u8>,
    ) -> Result<Self, SynthError> {
        let bad = |parameter: &'static str, value: f64, range: &'static str| SynthError::OutOfRange {
            scenario: name.to_string(),
            parameter,
            value,
            range,
        };
        if width < 16 || height < 16 {
            return Err(bad("texture size", width.min(height) as f64, "16.. px a side"));
        }
        if rgb.len() != width * height * 3 {
            return Err(bad("colour bytes", rgb.len() as f64, "3 x width x height"));
        }
        if mask.len() != width * height {
            return Err(bad("mask bytes", mask.len() as f64, "width x height"));
        }
        if let Some(&v) = mask.iter().find(|&&v| v != MASK_BRICK && v != MASK_MORTAR) {
            return Err(bad("mask value", f64::from(v), "0 (mortar) or 1 (brick)"));
        }
        Ok(TextureWall { name: name.to_string(), width, height, rgb, mask })
    }
}

/// One rendered view: RGB8 and its mask (1 brick, 0 mortar).
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoView {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub mask: Vec<u8>,
}

/// The drawn parameters of one view (for tests and the command's log).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewParams {
    /// Window width as a share of the scan's width.
    pub window: f64,
    pub rotation_deg: f64,
    pub centre: (f64, f64),
    pub exposure: f64,
    pub gains: [f64; 3],
    pub gradient: (f64, f64),
    pub vignette: f64,
    pub gamma: f64,
    pub noise_levels: f64,
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// The parameters of view `index` of `wall` with `seed`, for an output of `width` x `height`.
pub fn view_params(wall: &TextureWall, seed: u64, index: u32, width: usize, height: usize) -> ViewParams {
    let s = derive(seed, &wall.name);
    let u = |k: i64| unit(hash2(s, i64::from(index), k));
    let window = lerp(0.10, 0.45, u(0));
    let rotation_deg = lerp(-4.0, 4.0, u(1));
    // The window, rotated, must stay inside the scan: keep its half-diagonal from the edges.
    let vw = window * wall.width as f64;
    let vh = vw * height as f64 / width as f64;
    let half_diag = 0.5 * (vw * vw + vh * vh).sqrt();
    let (w, h) = (wall.width as f64, wall.height as f64);
    let span_x = (w - 2.0 * half_diag).max(0.0);
    let span_y = (h - 2.0 * half_diag).max(0.0);
    let centre = (w / 2.0 - span_x / 2.0 + span_x * u(2), h / 2.0 - span_y / 2.0 + span_y * u(3));
    ViewParams {
        window,
        rotation_deg,
        centre,
        exposure: lerp(0.55, 1.35, u(4)),
        gains: [lerp(0.85, 1.15, u(5)), lerp(0.85, 1.15, u(6)), lerp(0.85, 1.15, u(7))],
        gradient: (lerp(-0.35, 0.35, u(8)), lerp(-0.35, 0.35, u(9))),
        vignette: lerp(0.0, 0.3, u(10)),
        gamma: lerp(0.85, 1.2, u(11)),
        noise_levels: lerp(1.0, 5.0, u(12)),
    }
}

/// Renders view `index` of `wall` at `width` x `height`.
pub fn render_view(wall: &TextureWall, seed: u64, index: u32, width: usize, height: usize) -> PhotoView {
    let p = view_params(wall, seed, index, width, height);
    let noise_seed = derive(seed, "photo-noise") ^ u64::from(index);
    let vw = p.window * wall.width as f64;
    let vh = vw * height as f64 / width as f64;
    let (sin, cos) = (detmath::sin(detmath::rad(p.rotation_deg)), detmath::cos(detmath::rad(p.rotation_deg)));
    let (tw, th) = (wall.width, wall.height);
    let mut rgb = vec![0u8; width * height * 3];
    let mut mask = vec![0u8; width * height];
    for y in 0..height {
        let ny = (y as f64 + 0.5) / height as f64 - 0.5;
        for x in 0..width {
            let nx = (x as f64 + 0.5) / width as f64 - 0.5;
            // Window coordinates to scan coordinates (pixel centres at +0.5).
            let (dx, dy) = (nx * vw, ny * vh);
            let sx = (p.centre.0 + dx * cos - dy * sin - 0.5).clamp(0.0, (tw - 1) as f64);
            let sy = (p.centre.1 + dx * sin + dy * cos - 0.5).clamp(0.0, (th - 1) as f64);
            let (x0, y0) = (sx as usize, sy as usize);
            let (x1, y1) = ((x0 + 1).min(tw - 1), (y0 + 1).min(th - 1));
            let (fx, fy) = (sx - x0 as f64, sy - y0 as f64);
            let (mx, my) = (if fx < 0.5 { x0 } else { x1 }, if fy < 0.5 { y0 } else { y1 });
            mask[y * width + x] = wall.mask[my * tw + mx];
            let light = p.exposure
                * (1.0 + p.gradient.0 * nx * 2.0 + p.gradient.1 * ny * 2.0).max(0.1)
                * (1.0 - p.vignette * 2.0 * (nx * nx + ny * ny));
            for c in 0..3 {
                let at = |xx: usize, yy: usize| f64::from(wall.rgb[(yy * tw + xx) * 3 + c]);
                let top = lerp(at(x0, y0), at(x1, y0), fx);
                let bottom = lerp(at(x0, y1), at(x1, y1), fx);
                let v = lerp(top, bottom, fy) / 255.0;
                let lit = (v * light * p.gains[c]).clamp(0.0, 1.0);
                let lit = if lit > 0.0 { detmath::pow(lit, p.gamma) } else { 0.0 } * 255.0;
                let n = p.noise_levels * gauss(hash3(noise_seed, x as i64, y as i64, c as i64));
                rgb[(y * width + x) * 3 + c] = (lit + n).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    PhotoView { width, height, rgb, mask }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 200x120 scan: red bricks 40x20 with 4 px grey joints.
    fn scan() -> TextureWall {
        let (w, h) = (200, 120);
        let mut rgb = vec![0u8; w * h * 3];
        let mut mask = vec![MASK_BRICK; w * h];
        for y in 0..h {
            for x in 0..w {
                let joint = y % 24 >= 20 || (x + (y / 24) * 22) % 44 >= 40;
                let c = if joint { [150, 150, 145] } else { [170, 60, 40] };
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&c);
                if joint {
                    mask[y * w + x] = MASK_MORTAR;
                }
            }
        }
        TextureWall::new("test", w, h, rgb, mask).unwrap()
    }

    #[test]
    fn a_view_is_deterministic_and_views_differ() {
        let s = scan();
        let a = render_view(&s, 7, 0, 64, 48);
        assert_eq!(a, render_view(&s, 7, 0, 64, 48));
        assert_ne!(a.rgb, render_view(&s, 7, 1, 64, 48).rgb);
        assert_ne!(a.rgb, render_view(&s, 8, 0, 64, 48).rgb);
    }

    #[test]
    fn the_mask_follows_the_colour() {
        // The mask was sampled where the colour was: brick pixels of a view are red, mortar
        // pixels grey, whatever the light (only the blurred edges of joints mix the two).
        let s = scan();
        for i in 0..8 {
            let v = render_view(&s, 3, i, 96, 64);
            let (mut agree, mut n) = (0usize, 0usize);
            let mut redness = [(0i64, 0i64); 2];
            for (px, &m) in v.rgb.chunks_exact(3).zip(&v.mask) {
                let r = i64::from(px[0]) - i64::from(px[2]);
                let k = usize::from(m == MASK_BRICK);
                redness[k].0 += r;
                redness[k].1 += 1;
                n += 1;
                agree += usize::from((r > 40) == (m == MASK_BRICK));
            }
            let mean = |k: usize| redness[k].0 as f64 / redness[k].1.max(1) as f64;
            assert!(mean(1) > mean(0) + 40.0, "view {i}: brick redness {} mortar {}", mean(1), mean(0));
            assert!(agree as f64 / n as f64 > 0.8, "view {i}: {agree} of {n} pixels agree");
            assert!(v.mask.contains(&MASK_MORTAR) && v.mask.contains(&MASK_BRICK));
        }
    }

    #[test]
    fn parameters_stay_in_their_ranges_and_the_window_inside_the_scan() {
        let s = scan();
        for i in 0..200 {
            let p = view_params(&s, 11, i, 80, 60);
            assert!((0.10..=0.45).contains(&p.window) && p.rotation_deg.abs() <= 4.0);
            assert!((0.55..=1.35).contains(&p.exposure) && (1.0..=5.0).contains(&p.noise_levels));
            let vw = p.window * 200.0;
            let half = 0.5 * (vw * vw + (vw * 0.75) * (vw * 0.75)).sqrt();
            assert!(p.centre.0 >= half - 1e-9 && p.centre.0 <= 200.0 - half + 1e-9, "{p:?}");
        }
    }

    #[test]
    fn bad_scans_are_refused_naming_the_problem() {
        let e = TextureWall::new("t", 20, 20, vec![0; 20 * 20 * 3], vec![2; 400]).unwrap_err();
        assert!(e.to_string().contains("mask value"), "{e}");
        let e = TextureWall::new("t", 20, 20, vec![0; 10], vec![1; 400]).unwrap_err();
        assert!(e.to_string().contains("colour bytes"), "{e}");
    }
}
