//! Per-pixel feature vectors for the classifiers.
//!
//! A [`FeatureDomain`] names the feature vector of one pixel (paper-method.md, "colour spaces",
//! and the domains of Table 1). Every column is in the units of src/preprocess/, which owns the
//! conversions; this module only arranges them into rows:
//!
//! | domain | columns | scale |
//! |---|---|---|
//! | `Rgb` | R, G, B | 0..=255 as in the frame |
//! | `Hsv` | H, S, V | OpenCV 8-bit (`preprocess::color`): H 0..=179 (degrees / 2), S and V 0..=255 |
//! | `RgbD(d)` | R, G, B, depth | colour as `Rgb`; depth in **mm** (see [`DepthFeature`]) |
//! | `HsvD(d)` | H, S, V, depth | colour as `Hsv`; depth in mm |
//! | `ColorTexture` | H, S, V, texture | texture = local standard deviation of V over 5x5 (`preprocess::features::STD_V`, 0..=255 units) |
//!
//! OpenCV's 8-bit HSV is the scale the paper's Python code fed its models
//! (`preprocess::color`, `HSV_HUE_MAX`). The models standardise every column
//! ([`Standardiser`]), so the scale fixes meaning, not results.
//!
//! Colour + texture: preprocess computes five statistics after Wang, Wang & Bu (2011); this
//! domain takes only the standard deviation of V, so that a row stays a function of (colour,
//! one extra value) and the LUT applies. A domain with all five is future work (it needs an
//! exact-only path or a second table axis).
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
use crate::frame::Intrinsics;
use crate::preprocess::PreprocessError;
use crate::preprocess::color::{rgb_to_hsv, rgb_to_hsv_pixel};
use crate::preprocess::features::{N_PLANES, STD_V, TextureFeatures};
use crate::preprocess::plane::PlaneFitter;

/// How depth enters a `-D` domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthFeature {
    /// Depth along the optical axis in mm, as measured (varies with camera distance: the paper
    /// notes raw depth carries little weight for that reason).
    Raw,
    /// Height above the wall plane fitted to the brick faces (`preprocess::plane`, RANSAC), in
    /// mm: **positive towards the camera**, so brick faces are near 0 and recessed mortar is
    /// negative (preprocess's sign).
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
    /// 5x5 standard deviation of V (preprocess's `STD_V`).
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
/// is `preprocess::align`'s job), with its unit and the intrinsics of that grid (the colour
/// stream's, once aligned), which the wall-plane fit deprojects through.
#[derive(Debug, Clone, Copy)]
pub struct DepthInput<'a> {
    /// Z16 values, 0 = invalid.
    pub depth: &'a [u16],
    /// Micrometres per step (StreamDescription::depth_units_um).
    pub units_um: f32,
    pub intrinsics: &'a Intrinsics,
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

/// The feature row of one pixel: its colour and the domain's extra value (ignored by RGB and
/// HSV). `out.len()` must be `domain.dim()`.
#[inline]
pub fn pixel_features(domain: FeatureDomain, rgb: [u8; 3], extra: f32, out: &mut [f32]) {
    let c = if domain.uses_hsv() { rgb_to_hsv_pixel(rgb[0], rgb[1], rgb[2]) } else { rgb };
    for (o, v) in out.iter_mut().zip(c) {
        *o = f32::from(v);
    }
    if domain.dim() == 4 {
        out[3] = extra;
    }
}

/// Texture window half-width: 2 gives 5x5 (preprocess's default, `author_default`).
pub const TEXTURE_RADIUS: u8 = 2;
/// RANSAC inlier distance of the wall-plane fit in mm (preprocess's default, `author_default`).
pub const PLANE_INLIER_MM: f32 = 1.5;
/// RANSAC seed of the wall-plane fit (preprocess's default, `author_default`), so the same
/// frame always gives the same features.
pub const PLANE_SEED: u64 = 0x6272_6963_6b73_6567;

fn pre(e: PreprocessError) -> ClassifyError {
    ClassifyError::Preprocess(e)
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
        ExtraKind::Texture => {
            let mut hsv = vec![0u8; n * 3];
            rgb_to_hsv(color, &mut hsv).map_err(pre)?;
            let mut planes = vec![0f32; n * N_PLANES];
            TextureFeatures::new(TEXTURE_RADIUS)
                .map_err(pre)?
                .compute(&hsv, width, height, &mut planes)
                .map_err(pre)?;
            planes.truncate((STD_V + 1) * n);
            let std_v = planes.split_off(STD_V * n);
            Ok(Some((std_v, vec![true; n])))
        }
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
            let mut values = vec![0.0f32; n];
            if kind == ExtraKind::DepthPlane {
                let i = depth.intrinsics;
                if i.width as usize != width || i.height as usize != height {
                    return Err(ClassifyError::ImageSize {
                        what: format!(
                            "intrinsics of the aligned depth ({}x{}) for a frame",
                            i.width, i.height
                        ),
                        width,
                        height,
                    });
                }
                let mut fitter =
                    PlaneFitter::new(i, depth.units_um * 1e-6, PLANE_INLIER_MM, PLANE_SEED).map_err(pre)?;
                let plane = fitter.fit(depth.depth).map_err(pre)?;
                fitter.heights(&plane, depth.depth, &mut values).map_err(pre)?;
            } else {
                let mm = depth.units_um * 1e-3;
                for (v, &d) in values.iter_mut().zip(depth.depth) {
                    *v = f32::from(d) * mm;
                }
            }
            let mut valid = vec![false; n];
            for ((ok, v), &d) in valid.iter_mut().zip(values.iter_mut()).zip(depth.depth) {
                if d != 0 && v.is_finite() {
                    *ok = true;
                } else {
                    *v = 0.0;
                }
            }
            Ok(Some((values, valid)))
        }
    }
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
        let rgb = [p[0], p[1], p[2]];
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
    fn hsv_columns_are_preprocess_opencv_scale() {
        let mut row = [0f32; 3];
        // A brick red (180, 80, 60): H = 10 deg -> 5, S = 255 * 120 / 180 = 170, V = 180.
        pixel_features(FeatureDomain::Hsv, [180, 80, 60], 0.0, &mut row);
        assert_eq!(row, [5.0, 170.0, 180.0]);
        pixel_features(FeatureDomain::Hsv, [0, 0, 255], 0.0, &mut row);
        assert_eq!(row, [120.0, 255.0, 255.0]);
        pixel_features(FeatureDomain::Rgb, [1, 2, 3], 0.0, &mut row);
        assert_eq!(row, [1.0, 2.0, 3.0]);
        let mut row4 = [0f32; 4];
        pixel_features(FeatureDomain::HsvD(DepthFeature::Raw), [128, 128, 128], 151.5, &mut row4);
        assert_eq!(row4, [0.0, 0.0, 128.0, 151.5]);
    }

    #[test]
    fn extraction_layouts_and_invalid_depth() {
        let color = [255u8, 0, 0, 0, 0, 255, 10, 20, 30, 40, 50, 60];
        let depth = [1000u16, 0, 1200, 1300];
        let intr = Intrinsics::pinhole(2, 2, 600.0, 600.0, 1.0, 1.0);
        let d = DepthInput { depth: &depth, units_um: 100.0, intrinsics: &intr };
        let m = extract(FeatureDomain::RgbD(DepthFeature::Raw), 2, 2, &color, Some(d)).unwrap();
        assert_eq!(m.dim, 4);
        assert_eq!(m.row(0), &[255.0, 0.0, 0.0, 100.0]);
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
        // A wall facing the camera 150 mm away with joints 5 mm deep on every 6th row (1/6 of
        // the pixels) and a hole of invalid depth.
        let (w, h) = (64, 48);
        let intr = Intrinsics::pinhole(w as u32, h as u32, 60.0, 60.0, 31.5, 23.5);
        let mut depth = vec![0u16; w * h];
        for y in 0..h {
            for x in 0..w {
                let z = if y % 6 == 0 { 155.0 } else { 150.0 };
                depth[y * w + x] = (z * 10.0f64).round() as u16;
            }
        }
        depth[10 * w + 10] = 0;
        let color = vec![100u8; w * h * 3];
        let d = DepthInput { depth: &depth, units_um: 100.0, intrinsics: &intr };
        let (v, ok) = extra_plane(FeatureDomain::HsvD(DepthFeature::PlaneRelative), w, h, &color, Some(d))
            .unwrap()
            .unwrap();
        assert!(!ok[10 * w + 10] && v[10 * w + 10] == 0.0);
        for y in 0..h {
            for x in 0..w {
                if (x, y) == (10, 10) {
                    continue;
                }
                let want = if y % 6 == 0 { -5.0 } else { 0.0 };
                assert!((v[y * w + x] - want).abs() < 0.05, "({x},{y}): {}", v[y * w + x]);
            }
        }
        let bad = Intrinsics::pinhole(10, 10, 60.0, 60.0, 5.0, 5.0);
        let d = DepthInput { depth: &depth, units_um: 100.0, intrinsics: &bad };
        assert!(extract(FeatureDomain::RgbD(DepthFeature::PlaneRelative), w, h, &color, Some(d)).is_err());
    }

    #[test]
    fn texture_is_preprocess_std_of_v() {
        let (w, h) = (10, 10);
        let flat = vec![77u8; w * h * 3];
        let (t, _) = extra_plane(FeatureDomain::ColorTexture, w, h, &flat, None).unwrap().unwrap();
        assert!(t.iter().all(|&t| t.abs() < 1e-6));
        // Left half black, right half white: at (4,5) the 5x5 window holds 3 black and 2 white
        // columns: p = 0.4, sd = 255 sqrt(p (1 - p)) = 124.92.
        let mut step = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 5..w {
                step[(y * w + x) * 3..][..3].fill(255);
            }
        }
        let (t, _) = extra_plane(FeatureDomain::ColorTexture, w, h, &step, None).unwrap().unwrap();
        assert!((t[5 * w + 4] - 255.0 * 0.24f32.sqrt()).abs() < 1e-3, "{}", t[5 * w + 4]);
        let m = extract(FeatureDomain::ColorTexture, w, h, &step, None).unwrap();
        assert_eq!(m.row(5 * w + 4)[3], t[5 * w + 4]);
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
