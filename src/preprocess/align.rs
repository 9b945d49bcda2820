//! Depth <-> colour alignment and librealsense's projection models.
//!
//! Two behaviours, because librealsense itself has two and they disagree:
//!
//! - [`AlignMode::Library`]: what the pyrealsense2 2.59.1 x86-64 binary does (its SSE path,
//!   `src/proc/sse/sse-align.cpp`), bit for bit (checked against
//!   `shared/reference/librealsense_align`). For each depth pixel with `z != 0`, the normalised
//!   corner rays `((x +- 0.5 - ppx) / fx, (y +- 0.5 - ppy) / fy)` are precomputed (with the
//!   depth stream's inverse Brown-Conrady applied if, and only if, that is its model); then
//!   `Z = z * units`, `P = (Z * xn, Z * yn, Z)`, `X = r0 * Px + (r3 * Py + (r6 * Z + t0))` (rs2's
//!   column-major `r`, same for Y and Z), `u = X / Z' * fx + ppx`, and `u + 0.5` is **truncated**
//!   toward zero (`cvttps2dq`; the source says `_mm_cvtps_epi32` but the binary truncates). Only a
//!   **modified** Brown-Conrady colour model is distorted; the D435 colour stream's inverse
//!   Brown-Conrady coefficients are ignored. Both corners are used when the depth stream has fewer
//!   pixels per degree than the target (`rs2_fov`), else only the top-left. The depth value goes
//!   into every target pixel of the rectangle, clipped per pixel, keeping the minimum on overlap.
//! - [`AlignMode::Scalar`]: the generic `align_images` of `src/proc/align.cpp` with rsutil's
//!   `rs2_deproject_pixel_to_point` / `rs2_transform_point_to_point` / `rs2_project_point_to_pixel`:
//!   full distortion models, both corners always, `int(p + 0.5)`, and a rectangle that leaves the
//!   image is dropped whole.
//!
//! Colour -> depth ([`Aligner::color_to_depth`]) fills each depth pixel with `z != 0` from the
//! colour pixel its rectangle lands on (the last one written wins). In library mode the SSE code
//! distorts with the modified model for both modified and inverse colour models here, and uses one
//! corner: the top-left, or, when the colour frame is smaller in both dimensions, the bottom-right
//! (a reference-assignment quirk copies that map over the top-left one). Outputs are zero first.
//!
//! Extrinsics come as brickseg's row-major [`Extrinsics`]; they are converted to rs2's
//! column-major order once, so the arithmetic reads the same elements as librealsense.

use serde::{Deserialize, Serialize};

use super::{PreprocessError, Result, check_len, has_avx2};
use crate::frame::{DistortionModel, Extrinsics, Intrinsics};

/// Which librealsense behaviour to reproduce.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlignMode {
    /// The 2.59.1 SSE binary (what the author's pipeline produced on x86-64).
    Library,
    /// The generic scalar `align_images` with full distortion models.
    Scalar,
}

/// rs2's `FLT_EPSILON` test of `is_intrinsics_distortion_zero`.
fn distortion_is_zero(i: &Intrinsics) -> bool {
    i.coeffs.iter().all(|c| c.abs() < f32::EPSILON)
}

/// `rs2_deproject_pixel_to_point`: pixel + depth (metres) -> point in the stream's frame.
pub fn deproject_pixel_to_point(i: &Intrinsics, pixel: [f32; 2], depth: f32) -> [f32; 3] {
    let c = &i.coeffs;
    let mut x = (pixel[0] - i.ppx) / i.fx;
    let mut y = (pixel[1] - i.ppy) / i.fy;
    let (xo, yo) = (x, y);
    if !distortion_is_zero(i) {
        match i.model {
            DistortionModel::InverseBrownConrady => {
                // 10 iterations, "determined empirically" (rs.cpp).
                for _ in 0..10 {
                    let r2 = x * x + y * y;
                    let icdist = 1.0f32 / (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2);
                    let xq = x / icdist;
                    let yq = y / icdist;
                    let dx = 2.0 * c[2] * xq * yq + c[3] * (r2 + 2.0 * xq * xq);
                    let dy = 2.0 * c[3] * xq * yq + c[2] * (r2 + 2.0 * yq * yq);
                    x = (xo - dx) * icdist;
                    y = (yo - dy) * icdist;
                }
            }
            DistortionModel::BrownConrady => {
                for _ in 0..10 {
                    let r2 = x * x + y * y;
                    let icdist = 1.0f32 / (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2);
                    let dx = 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
                    let dy = 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
                    x = (xo - dx) * icdist;
                    y = (yo - dy) * icdist;
                }
            }
            DistortionModel::None | DistortionModel::ModifiedBrownConrady => {}
        }
    }
    [depth * x, depth * y, depth]
}

/// `rs2_project_point_to_pixel`: point -> pixel, with the stream's forward model.
pub fn project_point_to_pixel(i: &Intrinsics, p: [f32; 3]) -> [f32; 2] {
    let c = &i.coeffs;
    let mut x = p[0] / p[2];
    let mut y = p[1] / p[2];
    match i.model {
        DistortionModel::ModifiedBrownConrady | DistortionModel::InverseBrownConrady => {
            let r2 = x * x + y * y;
            let f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2;
            x *= f;
            y *= f;
            let dx = x + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
            let dy = y + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
            x = dx;
            y = dy;
        }
        DistortionModel::BrownConrady => {
            let r2 = x * x + y * y;
            let f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2;
            let dx = x * f + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
            let dy = y * f + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
            x = dx;
            y = dy;
        }
        DistortionModel::None => {}
    }
    [x * i.fx + i.ppx, y * i.fy + i.ppy]
}

/// `rs2_transform_point_to_point` with rs2's column-major rotation `r`.
#[inline]
fn transform_cm(r: &[f32; 9], t: &[f32; 3], p: [f32; 3]) -> [f32; 3] {
    [
        r[0] * p[0] + r[3] * p[1] + r[6] * p[2] + t[0],
        r[1] * p[0] + r[4] * p[1] + r[7] * p[2] + t[1],
        r[2] * p[0] + r[5] * p[1] + r[8] * p[2] + t[2],
    ]
}

/// `rs2_fov` in degrees.
pub fn fov_deg(i: &Intrinsics) -> [f32; 2] {
    // 57.2957795f: librealsense's radians-to-degrees constant (rs.cpp).
    let rad_to_deg = 57.295_78_f32;
    [
        ((i.ppx + 0.5).atan2(i.fx) + (i.width as f32 - (i.ppx + 0.5)).atan2(i.fx)) * rad_to_deg,
        ((i.ppy + 0.5).atan2(i.fy) + (i.height as f32 - (i.ppy + 0.5)).atan2(i.fy)) * rad_to_deg,
    ]
}

/// `cvttps2dq`: truncation toward zero; NaN and out-of-range give `i32::MIN` (0x80000000).
#[inline(always)]
fn cvtt(f: f32) -> i32 {
    if (-2_147_483_648.0..2_147_483_648.0).contains(&f) { f as i32 } else { i32::MIN }
}

/// The modified Brown-Conrady distortion of the SSE path (`distorte_x_y`), including its slip:
/// the y tangential term reuses the x one (`r4`), as the binary does.
#[inline(always)]
fn sse_distort_modified(c: &[f32; 5], x: f32, y: f32) -> (f32, f32) {
    let r2 = x * x + y * y;
    let r3 = c[1] * (r2 * r2) + c[4] * (r2 * (r2 * r2));
    let f = 1.0 + (c[0] * r2 + r3);
    let xf = x * f;
    let yf = y * f;
    let r4 = c[3] * (r2 + 2.0 * (xf * xf));
    let dx = xf + (2.0 * (c[2] * (xf * yf)) + r4);
    let dy = yf + (2.0 * (c[3] * (xf * yf)) + r4);
    (dx, dy)
}

fn check_intrinsics(what: &'static str, i: &Intrinsics) -> Result<()> {
    let ok = i.width > 0
        && i.height > 0
        && i.fx.is_finite()
        && i.fy.is_finite()
        && i.fx > 0.0
        && i.fy > 0.0
        && i.ppx.is_finite()
        && i.ppy.is_finite()
        && i.coeffs.iter().all(|c| c.is_finite());
    if ok {
        Ok(())
    } else {
        Err(PreprocessError::BadCalibration {
            what,
            reason: format!(
                "{}x{} fx {} fy {} ppx {} ppy {} coeffs {:?}: need a non-empty size, finite values and fx, fy > 0",
                i.width, i.height, i.fx, i.fy, i.ppx, i.ppy, i.coeffs
            ),
        })
    }
}

/// Depth <-> colour alignment with cached per-pixel maps and no allocation per frame.
#[derive(Debug, Clone)]
pub struct Aligner {
    depth: Intrinsics,
    color: Intrinsics,
    rot_cm: [f32; 9],
    trans: [f32; 3],
    units: f32,
    mode: AlignMode,
    both_corners: bool,
    /// The top-left and bottom-right pixel corners: rays and target pixels.
    tl: Corner,
    br: Corner,
    /// One depth row of target pixels, for the fast path.
    rows: RowMaps,
    /// Whether this CPU runs the AVX2 build of the fast path's map loop.
    avx2: bool,
}

impl Aligner {
    /// An aligner from the depth stream to the colour stream.
    pub fn new(
        depth: &Intrinsics,
        color: &Intrinsics,
        depth_to_color: &Extrinsics,
        depth_units_m: f32,
        mode: AlignMode,
    ) -> Result<Self> {
        check_intrinsics("depth intrinsics", depth)?;
        check_intrinsics("colour intrinsics", color)?;
        let e = depth_to_color;
        if e.rotation.iter().chain(&e.translation).any(|v| !v.is_finite()) {
            return Err(PreprocessError::BadCalibration {
                what: "depth-to-colour extrinsics",
                reason: format!("non-finite value in {e:?}"),
            });
        }
        if !(depth_units_m.is_finite() && depth_units_m > 0.0) {
            return Err(PreprocessError::BadCalibration {
                what: "depth units",
                reason: format!("{depth_units_m} m is not positive"),
            });
        }
        let fd = fov_deg(depth);
        let fc = fov_deg(color);
        let ppa_d = [depth.width as f32 / fd[0], depth.height as f32 / fd[1]];
        let ppa_c = [color.width as f32 / fc[0], color.height as f32 / fc[1]];
        // sse-align.cpp `is_special_resolution`.
        let special = (depth.width, depth.height, color.width, color.height) == (640, 240, 320, 180)
            || (depth.width, depth.height, color.width, color.height) == (640, 480, 640, 360);
        let both_corners = ppa_d[0] < ppa_c[0] || ppa_d[1] < ppa_c[1] || special;
        let n = depth.width as usize * depth.height as usize;
        let mut a = Aligner {
            depth: *depth,
            color: *color,
            rot_cm: e.rotation_column_major(),
            trans: e.translation,
            units: depth_units_m,
            mode,
            both_corners,
            tl: Corner::new(n),
            br: Corner::new(n),
            rows: RowMaps::new(depth.width as usize),
            avx2: has_avx2(),
        };
        if mode == AlignMode::Library {
            a.tl.set_rays(depth, -0.5);
            a.br.set_rays(depth, 0.5);
        }
        Ok(a)
    }

    /// Whether depth -> colour uses both pixel corners (library mode's `rs2_fov` test).
    pub fn uses_both_corners(&self) -> bool {
        self.both_corners
    }

    /// `get_texture_map_sse`: the target pixel of one corner for every depth pixel.
    fn fill_texture_map(c: &mut Corner, depth: &[u16], ctx: &MapCtx) {
        // Computed for every pixel, as the SSE code does (z = 0 pixels are skipped when moving),
        // so the loops have no branch on the data and vectorise (structure of arrays).
        if c.separable {
            let w = c.col_x.len();
            let rows = c.px.chunks_exact_mut(w).zip(c.py.chunks_exact_mut(w)).zip(depth.chunks_exact(w));
            for (((ox, oy), zs), &ry) in rows.zip(&c.row_y) {
                for (((ox, oy), &z), &rx) in ox.iter_mut().zip(oy.iter_mut()).zip(zs).zip(&c.col_x) {
                    (*ox, *oy) = ctx.map(z, rx, ry);
                }
            }
        } else {
            let it = c.px.iter_mut().zip(c.py.iter_mut()).zip(c.rx.iter().zip(&c.ry)).zip(depth);
            for (((ox, oy), (&rx, &ry)), &z) in it {
                (*ox, *oy) = ctx.map(z, rx, ry);
            }
        }
    }

    fn library_maps(&mut self, depth: &[u16], distort: bool, want_tl: bool, want_br: bool) {
        let ctx = MapCtx { r: self.rot_cm, t: self.trans, to: self.color, scale: self.units, distort };
        if want_tl {
            Self::fill_texture_map(&mut self.tl, depth, &ctx);
        }
        if want_br {
            Self::fill_texture_map(&mut self.br, depth, &ctx);
        }
    }

    fn scalar_maps(&mut self, depth: &[u16]) {
        let (w, h) = (self.depth.width as usize, self.depth.height as usize);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let z = depth[i];
                if z == 0 {
                    continue;
                }
                let zm = self.units * f32::from(z);
                for (off, c) in [(-0.5f32, &mut self.tl), (0.5f32, &mut self.br)] {
                    let p = deproject_pixel_to_point(&self.depth, [x as f32 + off, y as f32 + off], zm);
                    let q = transform_cm(&self.rot_cm, &self.trans, p);
                    let px = project_point_to_pixel(&self.color, q);
                    (c.px[i], c.py[i]) = ((px[0] + 0.5f32) as i32, (px[1] + 0.5f32) as i32);
                }
            }
        }
    }

    fn check_depth(&self, depth: &[u16]) -> Result<()> {
        check_len(
            "aligner depth input",
            depth.len(),
            self.depth.width as usize,
            self.depth.height as usize,
            1,
        )
    }

    /// Depth -> colour: `out` (colour width x height, Z16 in the input's units) gets the depth
    /// seen by every colour pixel, 0 where none lands.
    ///
    /// Library mode runs the fast path: one depth row at a time, the corner maps of the row
    /// (vectorised, AVX2 where the CPU has it) and then the row's rectangles, most of which
    /// are at most 2x2 inside the image and are written without a loop or a data branch. The
    /// minimum is order-free, so the result is that of [`Self::depth_to_color_reference`]
    /// (checked by a property test). Scalar mode runs the reference.
    pub fn depth_to_color(&mut self, depth: &[u16], out: &mut [u16]) -> Result<()> {
        if self.mode == AlignMode::Scalar {
            return self.depth_to_color_reference(depth, out);
        }
        self.check_depth(depth)?;
        let (cw, ch) = (self.color.width as usize, self.color.height as usize);
        check_len("aligned depth output", out.len(), cw, ch, 1)?;
        out.fill(0);
        let distort = self.color.model == DistortionModel::ModifiedBrownConrady;
        let ctx = MapCtx { r: self.rot_cm, t: self.trans, to: self.color, scale: self.units, distort };
        let w = self.depth.width as usize;
        let rows = &mut self.rows;
        for (y, zs) in depth.chunks_exact(w).enumerate() {
            map_row(&ctx, &self.tl, y, zs, &mut rows.tl_x, &mut rows.tl_y, self.avx2);
            if self.both_corners {
                map_row(&ctx, &self.br, y, zs, &mut rows.br_x, &mut rows.br_y, self.avx2);
                scatter_row_min(out, cw, ch, zs, &rows.tl_x, &rows.tl_y, &rows.br_x, &rows.br_y, self.avx2);
            } else {
                scatter_row_min(out, cw, ch, zs, &rows.tl_x, &rows.tl_y, &rows.tl_x, &rows.tl_y, self.avx2);
            }
        }
        Ok(())
    }

    /// The plain version of [`Self::depth_to_color`]: both corner maps of the whole frame
    /// first, then every depth pixel's rectangle, one pixel at a time.
    pub fn depth_to_color_reference(&mut self, depth: &[u16], out: &mut [u16]) -> Result<()> {
        self.check_depth(depth)?;
        let (cw, ch) = (self.color.width as usize, self.color.height as usize);
        check_len("aligned depth output", out.len(), cw, ch, 1)?;
        out.fill(0);
        let scalar = self.mode == AlignMode::Scalar;
        if scalar {
            self.scalar_maps(depth);
        } else {
            let distort = self.color.model == DistortionModel::ModifiedBrownConrady;
            self.library_maps(depth, distort, true, self.both_corners);
        }
        let br = if scalar || self.both_corners { &self.br } else { &self.tl };
        for (i, &z) in depth.iter().enumerate() {
            if z == 0 {
                continue;
            }
            let (x0, y0) = (self.tl.px[i], self.tl.py[i]);
            let (x1, y1) = (br.px[i], br.py[i]);
            if scalar && (x0 < 0 || y0 < 0 || x1 >= cw as i32 || y1 >= ch as i32) {
                continue;
            }
            // Per-pixel clipping, done on the bounds (same pixels, no huge empty loops).
            let (xa, ya) = (x0.max(0), y0.max(0));
            let (xb, yb) = (x1.min(cw as i32 - 1), y1.min(ch as i32 - 1));
            if xb < xa || yb < ya {
                continue;
            }
            let zm1 = z - 1;
            for yy in ya as usize..=yb as usize {
                for px in &mut out[yy * cw + xa as usize..=yy * cw + xb as usize] {
                    // min with "0 = unset": 0 - 1 wraps to 65535, above any z - 1.
                    *px = px.wrapping_sub(1).min(zm1) + 1;
                }
            }
        }
        Ok(())
    }

    /// Colour -> depth: `out` (depth width x height x `bpp`) gets, for each depth pixel with
    /// `z != 0`, the colour pixel it sees; 0 elsewhere. `color` is colour width x height x `bpp`.
    pub fn color_to_depth(&mut self, depth: &[u16], color: &[u8], bpp: usize, out: &mut [u8]) -> Result<()> {
        self.check_depth(depth)?;
        if !(1..=4).contains(&bpp) {
            return Err(PreprocessError::OutOfRange {
                what: "colour bytes per pixel",
                value: bpp as f64,
                min: 1.0,
                max: 4.0,
            });
        }
        let (cw, ch) = (self.color.width as usize, self.color.height as usize);
        let (dw, dh) = (self.depth.width as usize, self.depth.height as usize);
        check_len("colour input", color.len(), cw, ch, bpp)?;
        check_len("colour-to-depth output", out.len(), dw, dh, bpp)?;
        out.fill(0);
        let scalar = self.mode == AlignMode::Scalar;
        // Library: which single corner (see the module docs).
        let use_br_only = !scalar && ch < dh && cw < dw;
        if scalar {
            self.scalar_maps(depth);
        } else {
            let distort = matches!(
                self.color.model,
                DistortionModel::ModifiedBrownConrady | DistortionModel::InverseBrownConrady
            );
            self.library_maps(depth, distort, !use_br_only, use_br_only);
        }
        for (i, &z) in depth.iter().enumerate() {
            if z == 0 {
                continue;
            }
            let ([x0, y0], [x1, y1]) = if scalar {
                (self.tl.at(i), self.br.at(i))
            } else if use_br_only {
                (self.br.at(i), self.br.at(i))
            } else {
                (self.tl.at(i), self.tl.at(i))
            };
            if scalar && (x0 < 0 || y0 < 0 || x1 >= cw as i32 || y1 >= ch as i32) {
                continue;
            }
            // The last pixel written wins: the bottom-right-most in-image pixel of the rectangle.
            let (xb, yb) = (x1.min(cw as i32 - 1), y1.min(ch as i32 - 1));
            if xb < x0.max(0) || yb < y0.max(0) {
                continue;
            }
            let src = (yb as usize * cw + xb as usize) * bpp;
            out[i * bpp..(i + 1) * bpp].copy_from_slice(&color[src..src + bpp]);
        }
        Ok(())
    }
}

/// The target pixels of one depth row, one corner per pair of vectors.
#[derive(Debug, Clone, Default)]
struct RowMaps {
    tl_x: Vec<i32>,
    tl_y: Vec<i32>,
    br_x: Vec<i32>,
    br_y: Vec<i32>,
}

impl RowMaps {
    fn new(w: usize) -> Self {
        RowMaps { tl_x: vec![0; w], tl_y: vec![0; w], br_x: vec![0; w], br_y: vec![0; w] }
    }
}

/// The target pixels of corner `c` for depth row `y` (`zs`), into `ox`, `oy`: the same
/// arithmetic as [`MapCtx::map`], in a loop the compiler vectorises.
#[inline]
fn map_row(ctx: &MapCtx, c: &Corner, y: usize, zs: &[u16], ox: &mut [i32], oy: &mut [i32], avx2: bool) {
    let w = zs.len();
    let (rx, ry): (&[f32], RowY) = if c.separable {
        (&c.col_x, RowY::One(c.row_y[y]))
    } else {
        (&c.rx[y * w..(y + 1) * w], RowY::Each(&c.ry[y * w..(y + 1) * w]))
    };
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is true only where `is_x86_feature_detected!("avx2")` said so.
        unsafe { map_row_avx2(ctx, zs, rx, ry, ox, oy) };
        return;
    }
    let _ = avx2;
    map_row_body(ctx, zs, rx, ry, ox, oy);
}

/// The y part of a row's rays: one value (separable rays) or one per pixel.
#[derive(Clone, Copy)]
enum RowY<'a> {
    One(f32),
    Each(&'a [f32]),
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn map_row_avx2(ctx: &MapCtx, zs: &[u16], rx: &[f32], ry: RowY<'_>, ox: &mut [i32], oy: &mut [i32]) {
    map_row_body(ctx, zs, rx, ry, ox, oy);
}

#[inline(always)]
fn map_row_body(ctx: &MapCtx, zs: &[u16], rx: &[f32], ry: RowY<'_>, ox: &mut [i32], oy: &mut [i32]) {
    let n = zs.len();
    let (rx, ox, oy) = (&rx[..n], &mut ox[..n], &mut oy[..n]);
    match (ry, ctx.distort) {
        (RowY::One(ry), false) => {
            for i in 0..n {
                (ox[i], oy[i]) = ctx.map_fast::<false>(zs[i], rx[i], ry);
            }
        }
        (RowY::One(ry), true) => {
            for i in 0..n {
                (ox[i], oy[i]) = ctx.map_fast::<true>(zs[i], rx[i], ry);
            }
        }
        (RowY::Each(ry), false) => {
            let ry = &ry[..n];
            for i in 0..n {
                (ox[i], oy[i]) = ctx.map_fast::<false>(zs[i], rx[i], ry[i]);
            }
        }
        (RowY::Each(ry), true) => {
            let ry = &ry[..n];
            for i in 0..n {
                (ox[i], oy[i]) = ctx.map_fast::<true>(zs[i], rx[i], ry[i]);
            }
        }
    }
}

/// `out[i] = min(out[i], m + 1)` where 0 in `out` is "unset" and `m = u16::MAX` leaves it as it
/// is: `(out - 1)` wraps 0 to 65535, above any `z - 1`.
#[inline(always)]
fn min_into(px: &mut u16, m: u16) {
    *px = px.wrapping_sub(1).min(m).wrapping_add(1);
}

/// One depth row's rectangles `[x0, x1] x [y0, y1]` into `out`, keeping the minimum depth.
///
/// A colour pixel of the D435 is about 1.4 depth pixels wide, so a rectangle spans 2 or 3
/// pixels each way. One of at most 3x3 pixels whose 4x3 block lies inside the image (nearly all
/// of them) is written as three 4-lane minimums, one per row, with `u16::MAX` (which leaves a
/// pixel as it is) in the lanes and rows outside the rectangle or for a depth of 0: no loop and
/// no branch on the data. The others take the clipped loops of the reference.
#[allow(clippy::too_many_arguments)]
fn scatter_row_min(
    out: &mut [u16],
    cw: usize,
    ch: usize,
    zs: &[u16],
    x0s: &[i32],
    y0s: &[i32],
    x1s: &[i32],
    y1s: &[i32],
    avx2: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if avx2 {
        // SAFETY: `avx2` is true only where `is_x86_feature_detected!("avx2")` said so.
        unsafe { scatter_row_min_avx2(out, cw, ch, zs, x0s, y0s, x1s, y1s) };
        return;
    }
    let _ = avx2;
    scatter_row_min_body(out, cw, ch, zs, x0s, y0s, x1s, y1s);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
fn scatter_row_min_avx2(
    out: &mut [u16],
    cw: usize,
    ch: usize,
    zs: &[u16],
    x0s: &[i32],
    y0s: &[i32],
    x1s: &[i32],
    y1s: &[i32],
) {
    scatter_row_min_body(out, cw, ch, zs, x0s, y0s, x1s, y1s);
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn scatter_row_min_body(
    out: &mut [u16],
    cw: usize,
    ch: usize,
    zs: &[u16],
    x0s: &[i32],
    y0s: &[i32],
    x1s: &[i32],
    y1s: &[i32],
) {
    let n = zs.len();
    let (x0s, y0s, x1s, y1s) = (&x0s[..n], &y0s[..n], &x1s[..n], &y1s[..n]);
    // Largest top-left corner of a 4x3 block inside the image (none if the image is smaller).
    let (bx, by) = (cw as i64 - 4, ch as i64 - 3);
    // Every third pixel in turn: neighbouring pixels' blocks overlap, and a load of a block
    // that a store still in flight partly covers waits for it; blocks three pixels apart
    // (about 4.2 colour pixels) do not overlap. The minimum does not depend on the order.
    let mut next = 0;
    for _ in 0..n {
        let i = next;
        next = if i + 3 < n { i + 3 } else { (i % 3) + 1 };
        let z = zs[i];
        let (x0, y0, x1, y1) = (x0s[i], y0s[i], x1s[i], y1s[i]);
        let (dx, dy) = (x1.wrapping_sub(x0) as u32, y1.wrapping_sub(y0) as u32);
        if (0..=bx).contains(&i64::from(x0)) && (0..=by).contains(&i64::from(y0)) && dx <= 2 && dy <= 2 {
            let zm = if z == 0 { u16::MAX } else { z - 1 };
            let lanes: [u16; 4] = std::array::from_fn(|k| if k as u32 <= dx { zm } else { u16::MAX });
            let base = y0 as usize * cw + x0 as usize;
            for r in 0..3u32 {
                let row: &mut [u16; 4] =
                    (&mut out[base + r as usize * cw..base + r as usize * cw + 4]).try_into().unwrap();
                let keep = r <= dy;
                for k in 0..4 {
                    min_into(&mut row[k], if keep { lanes[k] } else { u16::MAX });
                }
            }
            continue;
        }
        if z == 0 {
            continue;
        }
        let (xa, ya) = (x0.max(0), y0.max(0));
        let (xb, yb) = (x1.min(cw as i32 - 1), y1.min(ch as i32 - 1));
        if xb < xa || yb < ya {
            continue;
        }
        for yy in ya as usize..=yb as usize {
            for px in &mut out[yy * cw + xa as usize..=yy * cw + xb as usize] {
                min_into(px, z - 1);
            }
        }
    }
}

/// One pixel corner for every depth pixel: its normalised ray (library mode) and target pixel.
///
/// `pre_compute_x_y_map`: the ray of corner `(x + offset, y + offset)` is
/// `((x + offset - ppx) / fx, (y + offset - ppy) / fy)`, distorted only for an inverse
/// Brown-Conrady depth model. Without that distortion the x part depends on the column alone and
/// the y part on the row alone, so only `w + h` values are kept (`separable`), which saves most
/// of the memory traffic of the per-frame map; otherwise one ray per pixel.
#[derive(Debug, Clone, Default)]
struct Corner {
    separable: bool,
    col_x: Vec<f32>,
    row_y: Vec<f32>,
    rx: Vec<f32>,
    ry: Vec<f32>,
    px: Vec<i32>,
    py: Vec<i32>,
}

impl Corner {
    fn new(n: usize) -> Self {
        Corner { px: vec![0; n], py: vec![0; n], ..Default::default() }
    }

    fn set_rays(&mut self, d: &Intrinsics, offset: f32) {
        let c = &d.coeffs;
        let nx = |w: u32| (w as f32 + offset - d.ppx) / d.fx;
        let ny = |h: u32| (h as f32 + offset - d.ppy) / d.fy;
        self.separable = d.model != DistortionModel::InverseBrownConrady;
        if self.separable {
            self.col_x = (0..d.width).map(nx).collect();
            self.row_y = (0..d.height).map(ny).collect();
            return;
        }
        for h in 0..d.height {
            for w in 0..d.width {
                let (x, y) = (nx(w), ny(h));
                let r2 = x * x + y * y;
                let f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2;
                self.rx.push(x * f + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x));
                self.ry.push(y * f + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y));
            }
        }
    }

    fn at(&self, i: usize) -> [i32; 2] {
        [self.px[i], self.py[i]]
    }
}

struct MapCtx {
    r: [f32; 9],
    t: [f32; 3],
    to: Intrinsics,
    scale: f32,
    distort: bool,
}

impl MapCtx {
    /// `get_texture_map_sse` for one pixel corner: depth step `z`, normalised ray `(rx, ry)`.
    #[inline(always)]
    fn map(&self, z: u16, rx: f32, ry: f32) -> (i32, i32) {
        let (r, t, to) = (&self.r, &self.t, &self.to);
        let d = f32::from(z) * self.scale;
        let px = d * rx;
        let py = d * ry;
        let x = r[0] * px + (r[3] * py + (r[6] * d + t[0]));
        let y = r[1] * px + (r[4] * py + (r[7] * d + t[1]));
        let zc = r[2] * px + (r[5] * py + (r[8] * d + t[2]));
        let (mut x, mut y) = (x / zc, y / zc);
        if self.distort {
            (x, y) = sse_distort_modified(&to.coeffs, x, y);
        }
        let u = x * to.fx + to.ppx;
        let v = y * to.fy + to.ppy;
        (cvtt(u + 0.5), cvtt(v + 0.5))
    }

    /// [`Self::map`] with the distortion decided at compile time and a truncation the
    /// compiler vectorises ([`cvtt_vec`]); the same arithmetic in the same order.
    #[inline(always)]
    fn map_fast<const DISTORT: bool>(&self, z: u16, rx: f32, ry: f32) -> (i32, i32) {
        let (r, t, to) = (&self.r, &self.t, &self.to);
        let d = f32::from(z) * self.scale;
        let px = d * rx;
        let py = d * ry;
        let x = r[0] * px + (r[3] * py + (r[6] * d + t[0]));
        let y = r[1] * px + (r[4] * py + (r[7] * d + t[1]));
        let zc = r[2] * px + (r[5] * py + (r[8] * d + t[2]));
        let (mut x, mut y) = (x / zc, y / zc);
        if DISTORT {
            (x, y) = sse_distort_modified(&to.coeffs, x, y);
        }
        let u = x * to.fx + to.ppx;
        let v = y * to.fy + to.ppy;
        (cvtt_vec(u + 0.5), cvtt_vec(v + 0.5))
    }
}

/// [`cvtt`] written as a select around an unchecked conversion, which vectorises to
/// `cvttps2dq` and a blend (the saturating `as` does not).
#[inline(always)]
fn cvtt_vec(f: f32) -> i32 {
    let in_range = (-2_147_483_648.0..2_147_483_648.0).contains(&f);
    #[allow(clippy::manual_clamp)] // `clamp` keeps NaN, which the conversion must not see
    // SAFETY: the clamp puts every input, NaN included (`max` ignores NaN), inside i32's range,
    // where the unchecked conversion is defined; in range it leaves `f` as it is, so the
    // result is the exact truncation there (and is replaced by i32::MIN elsewhere).
    let t = unsafe { f.max(-2_147_483_648.0).min(2_147_483_520.0).to_int_unchecked::<i32>() };
    if in_range { t } else { i32::MIN }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn model(k: u8) -> DistortionModel {
        match k % 4 {
            0 => DistortionModel::None,
            1 => DistortionModel::BrownConrady,
            2 => DistortionModel::ModifiedBrownConrady,
            _ => DistortionModel::InverseBrownConrady,
        }
    }

    /// Two streams of random sizes, focal lengths, models and a random rigid transform, and a
    /// depth frame with holes, near points (large parallax, large rectangles) and far ones.
    #[allow(clippy::type_complexity)]
    fn streams() -> impl Strategy<Value = (Intrinsics, Intrinsics, Extrinsics, f32, Vec<u16>)> {
        let size = (2u32..20, 2u32..14, 1u32..26, 1u32..18);
        let optics = (3.0f32..30.0, 3.0f32..40.0, any::<u8>(), any::<u8>(), -0.2f32..0.2, -0.1f32..0.1);
        let pose = (-0.2f32..0.2, -0.2f32..0.2, -0.05f32..0.05, -0.05f32..0.05, -0.01f32..0.01);
        (size, optics, pose, prop_oneof![Just(0.0001f32), Just(0.001f32)]).prop_flat_map(
            |((dw, dh, cw, ch), (dfx, cfx, dm, cm, k1, p1), (ay, ax, tx, ty, tz), units)| {
                let mut d = Intrinsics::pinhole(dw, dh, dfx, dfx * 1.01, dw as f32 / 2.0, dh as f32 / 2.1);
                d.model = model(dm);
                d.coeffs = [k1, -k1 / 3.0, p1, -p1, k1 / 5.0];
                let mut c = Intrinsics::pinhole(cw, ch, cfx, cfx * 0.99, cw as f32 / 1.9, ch as f32 / 2.0);
                c.model = model(cm);
                c.coeffs = [-k1, k1 / 2.0, -p1, p1 / 2.0, 0.0];
                let (sy, cy, sx, cx) = (ay.sin(), ay.cos(), ax.sin(), ax.cos());
                // R = Ry * Rx, column-major for rs2.
                let r = [cy, 0.0, -sy, sy * sx, cx, cy * sx, sy * cx, -sx, cy * cx];
                let e = Extrinsics::from_rs2_column_major(r, [tx, ty, tz]);
                let px = prop_oneof![3 => Just(0u16), 6 => 1500u16..2500, 1 => 1u16..40, 2 => any::<u16>()];
                let n = (dw * dh) as usize;
                (Just(d), Just(c), Just(e), Just(units), proptest::collection::vec(px, n))
            },
        )
    }

    proptest! {
        #[test]
        fn fast_depth_to_color_equals_reference((d, c, e, units, depth) in streams()) {
            let mut a = Aligner::new(&d, &c, &e, units, AlignMode::Library).unwrap();
            let mut b = a.clone();
            let n = (c.width * c.height) as usize;
            let (mut fast, mut plain) = (vec![7u16; n], vec![9u16; n]);
            a.depth_to_color(&depth, &mut fast).unwrap();
            b.depth_to_color_reference(&depth, &mut plain).unwrap();
            prop_assert_eq!(&fast, &plain);
            // The portable loop (no AVX2) gives the same too.
            a.avx2 = false;
            a.depth_to_color(&depth, &mut fast).unwrap();
            prop_assert_eq!(fast, plain);
        }
    }

    fn depth_i() -> Intrinsics {
        Intrinsics::pinhole(8, 6, 6.0, 6.0, 3.5, 2.5)
    }

    #[test]
    fn identity_pinhole_maps_each_pixel_to_itself() {
        let d = depth_i();
        let mut a = Aligner::new(&d, &d, &Extrinsics::IDENTITY, 0.001, AlignMode::Library).unwrap();
        assert!(!a.uses_both_corners());
        let depth: Vec<u16> = (0..48).map(|i| if i % 7 == 0 { 0 } else { 200 + i as u16 }).collect();
        let mut out = vec![0u16; 48];
        a.depth_to_color(&depth, &mut out).unwrap();
        // Top-left corner (x - 0.5) + 0.5 truncated: the pixel itself.
        assert_eq!(out, depth);
        let colour: Vec<u8> = (0..48).map(|i| i as u8).collect();
        let mut back = vec![0u8; 48];
        a.color_to_depth(&depth, &colour, 1, &mut back).unwrap();
        for i in 0..48 {
            assert_eq!(back[i], if depth[i] == 0 { 0 } else { i as u8 });
        }
    }

    #[test]
    fn project_deproject_round_trip_inverse_model() {
        let i = Intrinsics {
            model: DistortionModel::BrownConrady,
            coeffs: [0.10588, -0.03982, -0.00062, 0.00163, -0.58355],
            ..Intrinsics::pinhole(848, 480, 600.13, 599.74, 421.09, 244.27)
        };
        // rs2's 10 fixed-point iterations converge well in the middle; near the corner, with the
        // strong k3 of these coefficients, they stop about 0.27 px short (librealsense's behaviour).
        for &(u, v, tol) in &[(100.0f32, 80.0f32, 0.05f32), (421.0, 244.0, 0.05), (800.0, 450.0, 0.5)] {
            let p = deproject_pixel_to_point(&i, [u, v], 0.2);
            let q = project_point_to_pixel(&i, p);
            assert!((q[0] - u).abs() < tol && (q[1] - v).abs() < tol, "{u},{v} -> {q:?}");
        }
    }

    #[test]
    fn bad_calibration_is_rejected() {
        let d = depth_i();
        let z = Intrinsics { fx: 0.0, ..d };
        assert!(Aligner::new(&z, &d, &Extrinsics::IDENTITY, 0.001, AlignMode::Library).is_err());
        let n = Intrinsics { ppy: f32::NAN, ..d };
        assert!(Aligner::new(&d, &n, &Extrinsics::IDENTITY, 0.001, AlignMode::Scalar).is_err());
        let mut e = Extrinsics::IDENTITY;
        e.translation[0] = f32::INFINITY;
        assert!(Aligner::new(&d, &d, &e, 0.001, AlignMode::Library).is_err());
        let mut a = Aligner::new(&d, &d, &Extrinsics::IDENTITY, 0.001, AlignMode::Library).unwrap();
        assert!(a.depth_to_color(&[0u16; 47], &mut [0u16; 48]).is_err());
        assert!(a.color_to_depth(&[0u16; 48], &[0u8; 48], 5, &mut [0u8; 240]).is_err());
        assert_eq!(cvtt(f32::NAN), i32::MIN);
        assert_eq!(cvtt(-1.5), -1);
        assert_eq!(cvtt(3e9), i32::MIN);
    }
}
