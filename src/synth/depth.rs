//! The depth stream: what a D435 with brickseg's settings would report for the scene.
//!
//! Model, step by step (sources in brackets):
//! 1. Each depth pixel's ray from the left IR imager (the depth origin; rectified, so plain
//!    pinhole) meets the coarse height field. z is the distance along the optical axis.
//! 2. The right imager sits `b` = 50.27 mm to the right (paper). A point is matched only if the
//!    right imager sees it: its right-image column `u - f b / z` must lie inside the image
//!    (this is the left invalid band, paper eq. 3: width fraction b / (2 z tan(HFOV/2)) =
//!    d / W), and the line of sight from the right imager must not be blocked (occlusion on
//!    one wall of each vertical joint).
//! 3. True disparity `d = f b / z` (paper eq. 4) is averaged over the valid pixels of a 5x5
//!    window, because the ASIC matches windows: depth edges come out rounded over ~2 px.
//! 4. Where the disparity inside that window spans more than 2.5 px (a steep depth edge, e.g.
//!    a joint wall), matching often fails: holes appear there in blobs (probability ramps from
//!    0 at 2.5 px to 0.85 at 6 px of span).
//! 5. Dark surfaces (dark-fired bricks, soot) return too little projector pattern: blobby holes
//!    where the IR reflectance is below 0.05 (ramping to certain below 0.02).
//! 6. Sub-pixel noise: sigma = `depth_noise_px` (0.06 px by default), 81 % of the variance
//!    per pixel and 19 % spatially correlated over ~4 px. Depth noise is then sigma_z = z^2 sigma / (f b): 0.11 mm
//!    at 200 mm, 0.03 mm at 100 mm, 0.17 mm at 246 mm - the z^2 law of stereo. (Intel quotes
//!    a sub-pixel RMS of about 0.08 px for the D4 ASIC in good texture, e.g. the "Tuning depth
//!    cameras for best performance" white paper; 0.06 is that for the textured faces here.)
//! 7. Disparity is quantised to 1/32 px (the D4's sub-pixel resolution; librealsense's
//!    DISPARITY32 format), pixels whose disparity leaves the search window
//!    [shift, shift + 126] = [86, 212] are invalid (MinZ = f b / 212 = 100.6 mm and
//!    MaxZ = f b / 86 = 248.0 mm with f = 424.2 px, b = 50.27 mm), depth is quantised to
//!    100 um units, and values outside the depth clamp 1000..=2460 (100..246 mm) become 0.

use super::camera::{apply, transpose};
use super::noise::{derive, gauss, hash3, smoothstep, unit, value2};
use super::texture::Texture;
use super::wall::Wall;
use super::{BASELINE_MM, DEPTH_CLAMP, DEPTH_UNITS_UM, DISPARITY_SEARCH, DISPARITY_SHIFT, HEIGHT, RigPose};
use super::{Scenario, WIDTH, par_rows};
use crate::frame::Intrinsics;

/// Everything a depth frame depends on.
pub(crate) struct DepthContext<'a> {
    pub scenario: &'a Scenario,
    pub wall: &'a Wall,
    pub texture: &'a Texture,
    pub intr: &'a Intrinsics,
    pub pose: RigPose,
    pub seed: u64,
    pub index: u32,
    pub threads: usize,
}

/// Reused buffers.
#[derive(Default)]
pub(crate) struct DepthScratch {
    /// True disparity (px), 0 where the right imager cannot match.
    disp: Vec<f32>,
}

/// Half size of the matching window (5x5).
const WIN: isize = 2;
/// Disparity span (px) in the window above which holes start.
const EDGE_SPAN_PX: f32 = 2.5;

/// Renders one Z16 depth frame.
pub(crate) fn render_depth(ctx: &DepthContext, scratch: &mut DepthScratch, out: &mut [u16]) {
    let w = WIDTH as usize;
    let h = HEIGHT as usize;
    let n = w * h;
    let intr = ctx.intr;
    let (fx, fy, ppx, ppy) = (intr.fx as f64, intr.fy as f64, intr.ppx as f64, intr.ppy as f64);
    let fb = fx * BASELINE_MM;
    let r_wd = ctx.pose.r_wd;
    let r_dw = transpose(&r_wd);
    let o_d = ctx.pose.o_d;
    let rb = apply(&r_wd, [BASELINE_MM, 0.0, 0.0]);
    let o_r = [o_d[0] + rb[0], o_d[1] + rb[1], o_d[2] + rb[2]];
    let wall = ctx.wall;
    let tex = ctx.texture;
    let k = ctx.index as i64;
    let s_dark = derive(ctx.seed, "depth-dark") ^ (k as u64).wrapping_mul(0x9e37_79b9);
    let s_band = derive(ctx.seed, "depth-band");

    scratch.disp.resize(n, 0.0);
    par_rows(&mut scratch.disp, w, ctx.threads, |v, row| {
        // The band edge is ragged by a few pixels from row to row, as in real frames.
        let rag = 3.0 * unit(hash3(s_band, k, v as i64, 0));
        for (u, d_out) in row.iter_mut().enumerate() {
            let ray = [(u as f64 - ppx) / fx, (v as f64 - ppy) / fy, 1.0];
            let d = apply(&r_wd, ray);
            let (p, s) = wall.cast(o_d, d);
            let rel = [p[0] - o_d[0], p[1] - o_d[1], p[2] - o_d[2]];
            let z = apply(&r_dw, rel)[2];
            *d_out = 0.0;
            if z <= 0.0 {
                continue;
            }
            // Right imager: column of the point in its image.
            let pr = apply(&r_dw, [p[0] - o_r[0], p[1] - o_r[1], p[2] - o_r[2]]);
            let ur = fx * pr[0] / pr[2] + ppx;
            if ur < rag {
                continue;
            }
            // Occlusion: only recessed points can be hidden from the right imager.
            if p[2] > 0.5 {
                let tr = [o_r[0] - p[0], o_r[1] - p[1], o_r[2] - p[2]];
                let len = (tr[0] * tr[0] + tr[1] * tr[1] + tr[2] * tr[2]).sqrt();
                let dir = [tr[0] / len, tr[1] / len, tr[2] / len];
                if wall.blocked(p, dir, 6) > 0.3 {
                    continue;
                }
            }
            // Dark spots: weak IR texture.
            let ir = tex.ir_reflectance(p[0], p[1], &s);
            if ir < 0.05 {
                let p_hole = smoothstep(0.05, 0.02, ir as f64);
                let blob = value2(s_dark, u as f64 / 3.0, v as f64 / 3.0);
                if blob < p_hole {
                    continue;
                }
            }
            *d_out = (fb / z) as f32;
        }
    });

    // Matching window: average of valid disparities, and their span.
    let disp = &scratch.disp;
    let s_edge = derive(ctx.seed, "depth-edge") ^ (k as u64).wrapping_mul(0x85eb_ca6b);
    let s_noise = derive(ctx.seed, "depth-noise");
    let sigma = ctx.scenario.depth_noise_px;
    let shift = DISPARITY_SHIFT as f64;
    let max_disp = (DISPARITY_SHIFT + DISPARITY_SEARCH) as f64;
    let units_per_mm = 1000.0 / DEPTH_UNITS_UM as f64;
    par_rows(out, w, ctx.threads, |v, row| {
        for (u, o) in row.iter_mut().enumerate() {
            *o = 0;
            let centre = disp[v * w + u];
            if centre <= 0.0 {
                continue;
            }
            let (mut sum, mut cnt) = (0.0f32, 0u32);
            let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
            for dy in -WIN..=WIN {
                let yy = v as isize + dy;
                if yy < 0 || yy >= h as isize {
                    continue;
                }
                for dx in -WIN..=WIN {
                    let xx = u as isize + dx;
                    if xx < 0 || xx >= w as isize {
                        continue;
                    }
                    let dv = disp[yy as usize * w + xx as usize];
                    if dv > 0.0 {
                        sum += dv;
                        cnt += 1;
                        lo = lo.min(dv);
                        hi = hi.max(dv);
                    }
                }
            }
            let span = hi - lo;
            if span > EDGE_SPAN_PX {
                let p_hole = 0.85 * smoothstep(EDGE_SPAN_PX as f64, 6.0, span as f64);
                if value2(s_edge, u as f64 / 2.5, v as f64 / 2.5) < p_hole {
                    continue;
                }
            }
            let mean = (sum / cnt as f32) as f64;
            // Unit-variance noise: 81 % of the variance per pixel, 19 % correlated over ~4 px
            // (value noise - 0.5 has a standard deviation of 0.2144 with smoothstep blending).
            let corr = (value2(s_noise ^ (k as u64), u as f64 / 4.0, v as f64 / 4.0) - 0.5) / 0.2144;
            let noise = 0.9 * gauss(hash3(s_noise, k, u as i64, v as i64)) + 0.4359 * corr;
            let d = mean + sigma * noise;
            let d = (d * 32.0).round() / 32.0;
            if d < shift || d > max_disp {
                continue;
            }
            let units = (fb / d * units_per_mm).round();
            if units < DEPTH_CLAMP.0 as f64 || units > DEPTH_CLAMP.1 as f64 {
                continue;
            }
            *o = units as u16;
        }
    });
}
