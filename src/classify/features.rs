//! Per-pixel feature vectors for the classifiers.
//!
//! A [`FeatureDomain`] names the feature vector of one pixel (paper-method.md, "colour spaces",
//! and the domains of Table 1):
//!
//! | domain | columns | scale |
//! |---|---|---|
//! | `Rgb` | R, G, B | each `value / 255`, in [0, 1] |
//! | `Hsv` | H, S, V | H = hue in degrees / 360, in [0, 1); S = (max - min) / max (0 for black); V = max / 255 |
//! | `RgbD(d)` | R, G, B, depth | colour as `Rgb`; depth in **mm** (see [`DepthFeature`]) |
//! | `HsvD(d)` | H, S, V, depth | colour as `Hsv`; depth in mm |
//! | `ColorTexture` | H, S, V, texture | texture = standard deviation of V over a 5x5 window |
//!
//! HSV follows the usual hexcone definition (the one OpenCV's `cvtColor(RGB2HSV)` computes for
//! float images, there with H in degrees): H is 0 when max == min. All three are in [0, 1] here,
//! unlike OpenCV's 8-bit H in 0..180; the models standardise every column ([`Standardiser`]), so
//! the scale only matters for the documented meaning.
//!
//! **To unify:** another branch (`pre`, src/preprocess/) is writing the project's HSV and texture
//! features. This module's [`rgb_to_hsv`] and 5x5 texture are a minimal stand-in; when `pre`
//! merges, this file must call preprocess's conversion (and its colour + texture set after Wang,
//! Wang & Bu 2011) and keep the scale table above true, or bump the bundle format version.
//!
//! Every feature row is a function of the pixel's colour and one scalar "extra" (the depth
//! feature, or the texture value), computed per frame by [`extra_plane`]. [`pixel_features`] maps
//! (colour, extra) to the row; frame extraction and the LUT compiler both go through it, so the
//! LUT sees exactly the features the exact model sees.
//!
//! Pixels whose feature is undefined (depth 0 = invalid, frame.rs convention) are marked invalid
//! in [`FeatureMatrix::valid`]; their row holds zeros so no model ever sees a non-finite value
//! (linfa-nn's kd-tree panics on one, rust-crates.md 1.3).

use serde::{Deserialize, Serialize};

use super::{ClassifyError, Result};

/// How depth enters a `-D` domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthFeature {
    /// Depth along the optical axis in mm, as measured (varies with camera distance: the paper
    /// notes raw depth carries little weight for that reason).
    Raw,
    /// Depth minus a plane fitted to the wall's brick faces, in mm; positive = behind the brick
    /// face (recessed mortar). See [`fit_wall_plane`].
    PlaneRelative,
}

/// The feature vector of one pixel. See the module table for columns and scales.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(tag = "domain", content = "depth", rename_all = "snake_case")]
pub enum FeatureDomain {
    Rgb,
    Hsv,
    RgbD(DepthFeature),
    HsvD(DepthFeature),
    ColorTexture,
}

/// What the one non-colour column of a domain is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ExtraKind {
    /// No extra column (RGB, HSV).
    None,
    /// Raw depth in mm.
    DepthRaw,
    /// Plane-relative depth in mm.
    DepthPlane,
    /// 5x5 standard deviation of V.
    Texture,
}

impl FeatureDomain {
    /// Number of columns.
    pub fn dim(self) -> usize {
        match self {
            FeatureDomain::Rgb | FeatureDomain::Hsv => 3,
            _ => 4,
        }
    }

    /// The extra column this domain uses.
    pub fn extra(self) -> ExtraKind {
        match self {
            FeatureDomain::Rgb | FeatureDomain::Hsv => ExtraKind::None,
            FeatureDomain::RgbD(DepthFeature::Raw) | FeatureDomain::HsvD(DepthFeature::Raw) => {
                ExtraKind::DepthRaw
            }
            FeatureDomain::RgbD(DepthFeature::PlaneRelative)
            | FeatureDomain::HsvD(DepthFeature::PlaneRelative) => ExtraKind::DepthPlane,
            FeatureDomain::ColorTexture => ExtraKind::Texture,
        }
    }

    /// Whether a depth plane is required.
    pub fn needs_depth(self) -> bool {
        matches!(self.extra(), ExtraKind::DepthRaw | ExtraKind::DepthPlane)
    }

    /// A short stable name, e.g. `hsv-d-plane`.
    pub fn name(self) -> &'static str {
        match self {
            FeatureDomain::Rgb => "rgb",
            FeatureDomain::Hsv => "hsv",
            FeatureDomain::RgbD(DepthFeature::Raw) => "rgb-d",
            FeatureDomain::RgbD(DepthFeature::PlaneRelative) => "rgb-d-plane",
            FeatureDomain::HsvD(DepthFeature::Raw) => "hsv-d",
            FeatureDomain::HsvD(DepthFeature::PlaneRelative) => "hsv-d-plane",
            FeatureDomain::ColorTexture => "color-texture",
        }
    }

    /// Every domain, for parsing and tests.
    pub const ALL: [FeatureDomain; 7] = [
        FeatureDomain::Rgb,
        FeatureDomain::Hsv,
        FeatureDomain::RgbD(DepthFeature::Raw),
        FeatureDomain::RgbD(DepthFeature::PlaneRelative),
        FeatureDomain::HsvD(DepthFeature::Raw),
        FeatureDomain::HsvD(DepthFeature::PlaneRelative),
        FeatureDomain::ColorTexture,
    ];

    /// Parses [`FeatureDomain::name`].
    pub fn from_name(name: &str) -> Option<FeatureDomain> {
        FeatureDomain::ALL.into_iter().find(|d| d.name() == name)
    }

    fn uses_hsv(self) -> bool {
        matches!(self, FeatureDomain::Hsv | FeatureDomain::HsvD(_) | FeatureDomain::ColorTexture)
    }
}

impl std::fmt::Display for FeatureDomain {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A Z16 depth plane **already aligned to the colour frame** (same width and height; aligning
/// is preprocess's job), with its unit.
#[derive(Debug, Clone, Copy)]
pub struct DepthInput<'a> {
    /// Z16 values, 0 = invalid.
    pub depth: &'a [u16],
    /// Micrometres per step (StreamDescription::depth_units_um).
    pub units_um: f32,
}

/// An `n x dim` row-major feature matrix with a validity flag per row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FeatureMatrix {
    pub dim: usize,
    pub data: Vec<f32>,
    /// `false` where the pixel's feature is undefined (no depth); its row is all zeros.
    pub valid: Vec<bool>,
}

impl FeatureMatrix {
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.valid.len()
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }
}

/// RGB (0..=255 each, as f32 so LUT cell centres can be fractional) to (H, S, V) in [0, 1]:
/// H = hue degrees / 360, S = (max - min) / max, V = max / 255. Grey (max == min) has H = 0;
/// black has S = 0.
pub fn rgb_to_hsv(rgb: [f32; 3]) -> [f32; 3] {
    let [r, g, b] = rgb;
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    let v = max / 255.0;
    let s = if max > 0.0 { delta / max } else { 0.0 };
    let h_deg = if delta <= 0.0 {
        0.0
    } else if max == r {
        let h = 60.0 * (g - b) / delta;
        if h < 0.0 { h + 360.0 } else { h }
    } else if max == g {
        60.0 * (b - r) / delta + 120.0
    } else {
        60.0 * (r - g) / delta + 240.0
    };
    // 359.99.. / 360 can round to 1.0 in f32; keep H in [0, 1).
    let h = (h_deg / 360.0).min(1.0 - f32::EPSILON);
    [h, s, v]
}

/// The feature row of one pixel: colour (0..=255 per channel) and the domain's extra value
/// (ignored by RGB and HSV). `out.len()` must be `domain.dim()`.
pub fn pixel_features(domain: FeatureDomain, rgb: [f32; 3], extra: f32, out: &mut [f32]) {
    let c =
        if domain.uses_hsv() { rgb_to_hsv(rgb) } else { [rgb[0] / 255.0, rgb[1] / 255.0, rgb[2] / 255.0] };
    out[..3].copy_from_slice(&c);
    if domain.dim() == 4 {
        out[3] = extra;
    }
}

/// Half-width of the texture window: 5x5 (a minimal local-contrast measure; the Wang et al. set
/// arrives with src/preprocess/).
pub const TEXTURE_RADIUS: usize = 2;

/// Fewest valid depth pixels for a plane fit (3 determine a plane; 64 keeps the fit from
/// resting on a few noisy pixels).
pub const MIN_PLANE_PIXELS: usize = 64;

/// Plane-fit subsampling: every 4th pixel of every 4th row (25 k samples of an 848x480 frame,
/// plenty for 3 parameters).
const PLANE_STRIDE: usize = 4;

/// A plane `z = a x + b y + c` in mm over pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub a: f64,
    pub b: f64,
    pub c: f64,
}

impl Plane {
    pub fn at(&self, x: usize, y: usize) -> f64 {
        self.a * x as f64 + self.b * y as f64 + self.c
    }
}

fn lsq_plane(points: &[(f64, f64, f64)]) -> Option<Plane> {
    // Normal equations of z = a x + b y + c, centred for conditioning.
    let n = points.len() as f64;
    let (mx, my, mz) = points.iter().fold((0.0, 0.0, 0.0), |s, p| (s.0 + p.0, s.1 + p.1, s.2 + p.2));
    let (mx, my, mz) = (mx / n, my / n, mz / n);
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, z) in points {
        let (dx, dy, dz) = (x - mx, y - my, z - mz);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxz += dx * dz;
        syz += dy * dz;
    }
    let det = sxx * syy - sxy * sxy;
    if det.abs() < 1e-9 {
        return None;
    }
    let a = (sxz * syy - syz * sxy) / det;
    let b = (syz * sxx - sxz * sxy) / det;
    Some(Plane { a, b, c: mz - a * mx - b * my })
}

/// Fits the plane of the brick faces to a depth plane (mm over pixel coordinates): a
/// least-squares plane through all valid (subsampled) pixels, then a second fit through the
/// pixels at or in front of it (residual <= median). The brick faces are the front of the wall
/// and cover most of it (about 3x more brick than mortar, paper: UNet loss weights), so the
/// second fit leaves the recessed mortar out.
pub fn fit_wall_plane(width: usize, height: usize, depth: DepthInput<'_>) -> Result<Plane> {
    let mm = depth.units_um as f64 * 1e-3;
    let mut pts = Vec::new();
    for y in (0..height).step_by(PLANE_STRIDE) {
        for x in (0..width).step_by(PLANE_STRIDE) {
            let d = depth.depth[y * width + x];
            if d != 0 {
                pts.push((x as f64, y as f64, d as f64 * mm));
            }
        }
    }
    if pts.len() < MIN_PLANE_PIXELS {
        return Err(ClassifyError::TooLittleDepth { valid: pts.len(), needed: MIN_PLANE_PIXELS });
    }
    let first = lsq_plane(&pts)
        .ok_or(ClassifyError::TooLittleDepth { valid: pts.len(), needed: MIN_PLANE_PIXELS })?;
    let mut res: Vec<f64> = pts.iter().map(|&(x, y, z)| z - first.at(x as usize, y as usize)).collect();
    let mut sorted = res.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let front: Vec<_> =
        pts.iter().zip(res.iter_mut()).filter(|(_, r)| **r <= median).map(|(p, _)| *p).collect();
    Ok(lsq_plane(&front).unwrap_or(first))
}

fn check_image(width: usize, height: usize, color: &[u8]) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(ClassifyError::ImageSize { what: "colour frame".into(), width, height });
    }
    if color.len() != width * height * 3 {
        return Err(ClassifyError::Length {
            what: format!("RGB8 colour frame {width}x{height}"),
            expected: width * height * 3,
            got: color.len(),
        });
    }
    Ok(())
}

/// The extra column of `domain` for every pixel, with validity; `None` for RGB and HSV.
pub fn extra_plane(
    domain: FeatureDomain,
    width: usize,
    height: usize,
    color: &[u8],
    depth: Option<DepthInput<'_>>,
) -> Result<Option<(Vec<f32>, Vec<bool>)>> {
    check_image(width, height, color)?;
    let n = width * height;
    match domain.extra() {
        ExtraKind::None => Ok(None),
        ExtraKind::Texture => Ok(Some((texture_plane(width, height, color), vec![true; n]))),
        kind @ (ExtraKind::DepthRaw | ExtraKind::DepthPlane) => {
            let depth = depth.ok_or_else(|| ClassifyError::DepthRequired { domain: domain.name().into() })?;
            if depth.depth.len() != n {
                return Err(ClassifyError::Length {
                    what: "depth plane (must be aligned to the colour frame)".into(),
                    expected: n,
                    got: depth.depth.len(),
                });
            }
            if !(depth.units_um.is_finite() && depth.units_um > 0.0) {
                return Err(ClassifyError::InvalidParameter {
                    what: "depth units".into(),
                    message: format!("{} um per step is not positive", depth.units_um),
                });
            }
            let mm = depth.units_um as f64 * 1e-3;
            let plane = if kind == ExtraKind::DepthPlane {
                Some(fit_wall_plane(width, height, depth)?)
            } else {
                None
            };
            let mut values = vec![0.0f32; n];
            let mut valid = vec![false; n];
            for y in 0..height {
                for x in 0..width {
                    let i = y * width + x;
                    let d = depth.depth[i];
                    if d == 0 {
                        continue;
                    }
                    let z = d as f64 * mm;
                    values[i] = match plane {
                        Some(p) => (z - p.at(x, y)) as f32,
                        None => z as f32,
                    };
                    valid[i] = true;
                }
            }
            Ok(Some((values, valid)))
        }
    }
}

/// Standard deviation of V (max channel / 255) over a (2r+1)^2 window clipped to the image,
/// through integral images of V and V^2 (f64, so no cancellation at 848x480).
pub fn texture_plane(width: usize, height: usize, color: &[u8]) -> Vec<f32> {
    let r = TEXTURE_RADIUS;
    let w1 = width + 1;
    let mut s = vec![0.0f64; w1 * (height + 1)];
    let mut s2 = vec![0.0f64; w1 * (height + 1)];
    for y in 0..height {
        let (mut row, mut row2) = (0.0, 0.0);
        for x in 0..width {
            let p = &color[(y * width + x) * 3..][..3];
            let v = p[0].max(p[1]).max(p[2]) as f64 / 255.0;
            row += v;
            row2 += v * v;
            s[(y + 1) * w1 + x + 1] = s[y * w1 + x + 1] + row;
            s2[(y + 1) * w1 + x + 1] = s2[y * w1 + x + 1] + row2;
        }
    }
    let mut out = vec![0.0f32; width * height];
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(height));
        for x in 0..width {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(width));
            let area = ((y1 - y0) * (x1 - x0)) as f64;
            let sum = s[y1 * w1 + x1] - s[y0 * w1 + x1] - s[y1 * w1 + x0] + s[y0 * w1 + x0];
            let sum2 = s2[y1 * w1 + x1] - s2[y0 * w1 + x1] - s2[y1 * w1 + x0] + s2[y0 * w1 + x0];
            let mean = sum / area;
            out[y * width + x] = (sum2 / area - mean * mean).max(0.0).sqrt() as f32;
        }
    }
    out
}

/// Features of every pixel of a frame (row-major pixel order).
pub fn extract(
    domain: FeatureDomain,
    width: usize,
    height: usize,
    color: &[u8],
    depth: Option<DepthInput<'_>>,
) -> Result<FeatureMatrix> {
    let extra = extra_plane(domain, width, height, color, depth)?;
    let n = width * height;
    let dim = domain.dim();
    let mut data = vec![0.0f32; n * dim];
    let mut valid = vec![true; n];
    for i in 0..n {
        let p = &color[i * 3..i * 3 + 3];
        let rgb = [p[0] as f32, p[1] as f32, p[2] as f32];
        let e = match &extra {
            Some((v, ok)) => {
                if !ok[i] {
                    valid[i] = false;
                    continue;
                }
                v[i]
            }
            None => 0.0,
        };
        pixel_features(domain, rgb, e, &mut data[i * dim..(i + 1) * dim]);
    }
    Ok(FeatureMatrix { dim, data, valid })
}

/// Per-column standardisation `(x - mean) / scale`, fitted on the training rows and stored in
/// the bundle. kNN and the RBF SVM depend on it (Euclidean distances); the other models are
/// invariant to it up to rounding. A column with zero spread gets scale 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    pub mean: Vec<f32>,
    pub scale: Vec<f32>,
}

impl Standardiser {
    /// Fits on `x` (`n x dim`, n > 0).
    pub fn fit(x: &[f32], dim: usize) -> Standardiser {
        let n = (x.len() / dim).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        for row in x.chunks_exact(dim) {
            for (m, &v) in mean.iter_mut().zip(row) {
                *m += v as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut var = vec![0.0f64; dim];
        for row in x.chunks_exact(dim) {
            for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
                *s += (v as f64 - m).powi(2);
            }
        }
        Standardiser {
            mean: mean.iter().map(|&m| m as f32).collect(),
            scale: var
                .iter()
                .map(|&s| {
                    let sd = (s / n).sqrt() as f32;
                    if sd > 1e-12 { sd } else { 1.0 }
                })
                .collect(),
        }
    }

    /// The identity for `dim` columns.
    pub fn identity(dim: usize) -> Standardiser {
        Standardiser { mean: vec![0.0; dim], scale: vec![1.0; dim] }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Standardises `x` in place.
    pub fn apply(&self, x: &mut [f32]) {
        let d = self.dim();
        for row in x.chunks_exact_mut(d) {
            for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.scale) {
                *v = (*v - m) / s;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_of_primaries_and_greys() {
        assert_eq!(rgb_to_hsv([255.0, 0.0, 0.0]), [0.0, 1.0, 1.0]);
        let g = rgb_to_hsv([0.0, 255.0, 0.0]);
        assert!((g[0] - 1.0 / 3.0).abs() < 1e-6 && g[1] == 1.0 && g[2] == 1.0);
        let b = rgb_to_hsv([0.0, 0.0, 255.0]);
        assert!((b[0] - 2.0 / 3.0).abs() < 1e-6);
        assert_eq!(rgb_to_hsv([0.0, 0.0, 0.0]), [0.0, 0.0, 0.0]);
        assert_eq!(rgb_to_hsv([128.0, 128.0, 128.0]), [0.0, 0.0, 128.0 / 255.0]);
        // A brick red: (180, 80, 60): max 180, min 60, delta 120; H = 60 * (80-60)/120 = 10 deg.
        let h = rgb_to_hsv([180.0, 80.0, 60.0]);
        assert!((h[0] - 10.0 / 360.0).abs() < 1e-6);
        assert!((h[1] - 120.0 / 180.0).abs() < 1e-6);
        assert!((h[2] - 180.0 / 255.0).abs() < 1e-6);
        // Magenta-ish red (255, 0, 1): hue just below 360 deg stays below 1.
        assert!(rgb_to_hsv([255.0, 0.0, 1.0])[0] < 1.0);
    }

    #[test]
    fn extraction_layouts_and_invalid_depth() {
        let color = [255u8, 0, 0, 0, 0, 255, 10, 20, 30, 40, 50, 60];
        let depth = [1000u16, 0, 1200, 1300];
        let d = DepthInput { depth: &depth, units_um: 100.0 };
        let m = extract(FeatureDomain::RgbD(DepthFeature::Raw), 2, 2, &color, Some(d)).unwrap();
        assert_eq!(m.dim, 4);
        assert_eq!(m.row(0), &[1.0, 0.0, 0.0, 100.0]);
        assert!(!m.valid[1]);
        assert_eq!(m.row(1), &[0.0; 4]);
        assert!((m.row(2)[3] - 120.0).abs() < 1e-4);
        let e = extract(FeatureDomain::HsvD(DepthFeature::Raw), 2, 2, &color, None).unwrap_err();
        assert!(matches!(e, ClassifyError::DepthRequired { .. }));
        let e = extract(FeatureDomain::Rgb, 2, 2, &color[..9], None).unwrap_err();
        assert!(matches!(e, ClassifyError::Length { .. }));
    }

    #[test]
    fn plane_relative_depth_sees_recessed_joints() {
        // A tilted wall 150 mm away, rising 0.05 mm per column, with a joint 5 mm deep on every
        // 6th row (1/6 of the pixels; 1/3 of the rows the plane fit samples).
        let (w, h) = (64, 48);
        let mut depth = vec![0u16; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut z = 150.0 + 0.05 * x as f64;
                if y % 6 == 0 {
                    z += 5.0;
                }
                depth[y * w + x] = (z * 10.0).round() as u16;
            }
        }
        let color = vec![100u8; w * h * 3];
        let d = DepthInput { depth: &depth, units_um: 100.0 };
        let (v, ok) = extra_plane(FeatureDomain::HsvD(DepthFeature::PlaneRelative), w, h, &color, Some(d))
            .unwrap()
            .unwrap();
        assert!(ok.iter().all(|&b| b));
        for y in 0..h {
            for x in 0..w {
                let want = if y % 6 == 0 { 5.0 } else { 0.0 };
                assert!((v[y * w + x] - want).abs() < 0.06, "({x},{y}): {}", v[y * w + x]);
            }
        }
    }

    #[test]
    fn texture_is_zero_on_flat_and_known_on_a_step() {
        let (w, h) = (10, 10);
        let flat = vec![77u8; w * h * 3];
        assert!(texture_plane(w, h, &flat).iter().all(|&t| t.abs() < 1e-6));
        // Left half black, right half white: at (4,5) the 5x5 window holds 3 black and 2 white
        // columns: p = 0.4, sd = sqrt(p (1 - p)) = 0.4899.
        let mut step = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 5..w {
                step[(y * w + x) * 3..][..3].fill(255);
            }
        }
        let t = texture_plane(w, h, &step);
        assert!((t[5 * w + 4] - (0.24f32).sqrt()).abs() < 1e-5);
    }

    #[test]
    fn standardiser_centres_and_scales() {
        let x = [1.0, 10.0, 3.0, 10.0];
        let s = Standardiser::fit(&x, 2);
        assert_eq!(s.mean, vec![2.0, 10.0]);
        assert_eq!(s.scale, vec![1.0, 1.0]);
        let mut y = x;
        s.apply(&mut y);
        assert_eq!(y, [-1.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn domain_names_round_trip() {
        for d in FeatureDomain::ALL {
            assert_eq!(FeatureDomain::from_name(d.name()), Some(d));
            let j = serde_json::to_string(&d).unwrap();
            assert_eq!(serde_json::from_str::<FeatureDomain>(&j).unwrap(), d);
        }
    }
}
