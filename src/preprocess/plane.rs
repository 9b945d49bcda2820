//! Height relative to the wall plane: a depth feature that exposes recessed mortar.
//!
//! The paper notes that raw depth carries little weight in its models because it varies with the
//! camera's distance and tilt; what separates mortar from brick is that mortar joints are recessed
//! 4-10 mm behind the brick faces. So brickseg fits the wall plane robustly and gives, per pixel,
//! the signed distance to it in millimetres:
//!
//! - **Sign: positive = in front of the plane (towards the camera), negative = behind it.** Brick
//!   faces sit near 0, recessed mortar is **negative**.
//! - Invalid depth (0) gives `NaN`.
//!
//! Fit: valid pixels on a grid of `step` pixels are deprojected (rsutil's model, the given
//! intrinsics, millimetres). RANSAC ([`PlaneFitter::iterations`] random triples from a SplitMix64
//! generator with a fixed seed, so the fit is deterministic) picks the plane with the most points
//! within `inlier_mm` (counted on an even subset of at most 2048 points); since brick faces cover most of a wall, that is the face plane, not the
//! mortar. It is refined twice by least squares of `Z = a X + b Y + c` on its inliers (3x3 normal
//! equations, solved by Cramer's rule in `f64`; adequate because the camera faces the wall, so
//! the plane is never parallel to the optical axis).

use super::align::deproject_pixel_to_point;
use super::{PreprocessError, Result, check_len, check_range};
use crate::frame::Intrinsics;

/// A plane `n . p + d = 0` in the camera frame (millimetres), `|n| = 1`, `n` towards the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub normal: [f64; 3],
    pub d: f64,
}

impl Plane {
    /// Signed distance of `p` (mm): positive in front of the plane (towards the camera).
    pub fn height(&self, p: [f64; 3]) -> f64 {
        self.normal[0] * p[0] + self.normal[1] * p[1] + self.normal[2] * p[2] + self.d
    }

    /// From three points, oriented towards the camera; `None` if they are (nearly) collinear.
    fn through(a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> Option<Plane> {
        let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
        let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        Plane::from_normal(n, a)
    }

    fn from_normal(n: [f64; 3], on: [f64; 3]) -> Option<Plane> {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if len.is_nan() || len <= 1e-12 {
            return None;
        }
        // Towards the camera: the camera looks along +Z, so the normal points along -Z.
        let s = if n[2] > 0.0 { -1.0 / len } else { 1.0 / len };
        let normal = [n[0] * s, n[1] * s, n[2] * s];
        let d = -(normal[0] * on[0] + normal[1] * on[1] + normal[2] * on[2]);
        Some(Plane { normal, d })
    }
}

/// Points used to score each RANSAC candidate (2048: the inlier share is then known to about
/// +-1 %, plenty to rank planes whose shares differ by the joints' 10-30 %).
const SCORE_POINTS: usize = 2048;

/// SplitMix64 (Steele, Lea & Flood 2014): tiny, deterministic, good enough to pick samples.
#[derive(Debug, Clone)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// The robust plane fitter and per-pixel height, with reusable scratch.
#[derive(Debug, Clone)]
pub struct PlaneFitter {
    intrinsics: Intrinsics,
    units_mm: f64,
    /// RANSAC inlier distance in mm.
    pub inlier_mm: f64,
    /// RANSAC iterations (64 by default: with 60 % inliers the chance of never drawing three is
    /// 0.784^64, about 1e-7).
    pub iterations: usize,
    /// Grid step of the pixels used for the fit (4: about 25 000 points at 848x480).
    pub step: usize,
    seed: u64,
    /// Per-pixel normalised rays (x, y at z = 1), so heights need no division per pixel; empty
    /// when the rays are separable (no distortion: x depends on the column alone, y on the row
    /// alone, checked value by value when built), and then `col_x` and `row_y` hold them.
    rays: Vec<[f32; 2]>,
    col_x: Vec<f32>,
    row_y: Vec<f32>,
    points: Vec<[f64; 3]>,
    inliers: Vec<bool>,
}

impl PlaneFitter {
    /// A fitter for depth frames of `intrinsics`, `depth_units_m` metres per step.
    pub fn new(intrinsics: &Intrinsics, depth_units_m: f32, inlier_mm: f32, seed: u64) -> Result<Self> {
        check_range("plane inlier_mm", f64::from(inlier_mm), 0.1, 20.0)?;
        let i = intrinsics;
        if i.width == 0
            || i.height == 0
            || !(i.fx > 0.0 && i.fy > 0.0 && i.fx.is_finite() && i.fy.is_finite())
        {
            return Err(PreprocessError::BadCalibration {
                what: "plane intrinsics",
                reason: format!("{}x{} fx {} fy {}", i.width, i.height, i.fx, i.fy),
            });
        }
        if !(depth_units_m > 0.0 && depth_units_m.is_finite()) {
            return Err(PreprocessError::BadCalibration {
                what: "depth units",
                reason: format!("{depth_units_m}"),
            });
        }
        let mut rays = Vec::with_capacity(i.width as usize * i.height as usize);
        for y in 0..i.height {
            for x in 0..i.width {
                let p = deproject_pixel_to_point(i, [x as f32, y as f32], 1.0);
                rays.push([p[0], p[1]]);
            }
        }
        let w = i.width as usize;
        let col_x: Vec<f32> = rays[..w].iter().map(|r| r[0]).collect();
        let row_y: Vec<f32> = rays.iter().step_by(w).map(|r| r[1]).collect();
        let separable = rays.iter().enumerate().all(|(k, r)| {
            r[0].to_bits() == col_x[k % w].to_bits() && r[1].to_bits() == row_y[k / w].to_bits()
        });
        if separable {
            rays = Vec::new();
        }
        Ok(PlaneFitter {
            intrinsics: *i,
            units_mm: f64::from(depth_units_m) * 1000.0,
            inlier_mm: f64::from(inlier_mm),
            iterations: 64,
            step: 4,
            seed,
            rays,
            col_x,
            row_y,
            points: Vec::new(),
            inliers: Vec::new(),
        })
    }

    /// The normalised ray of pixel `(x, y)`.
    #[inline(always)]
    fn ray(&self, x: usize, y: usize) -> [f32; 2] {
        if self.rays.is_empty() {
            [self.col_x[x], self.row_y[y]]
        } else {
            self.rays[y * self.col_x.len() + x]
        }
    }

    fn point(&self, x: usize, y: usize, z: u16) -> [f64; 3] {
        let zm = f64::from(z) * self.units_mm;
        let r = self.ray(x, y);
        [f64::from(r[0]) * zm, f64::from(r[1]) * zm, zm]
    }

    /// Fits the wall plane to a Z16 frame of the fitter's size.
    pub fn fit(&mut self, depth: &[u16]) -> Result<Plane> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        check_len("plane depth input", depth.len(), w, h, 1)?;
        let step = self.step.max(1);
        let mut points = std::mem::take(&mut self.points);
        points.clear();
        for y in (0..h).step_by(step) {
            for x in (0..w).step_by(step) {
                let i = y * w + x;
                if depth[i] != 0 {
                    points.push(self.point(x, y, depth[i]));
                }
            }
        }
        let result = self.fit_points(&points);
        self.points = points;
        result
    }

    fn fit_points(&mut self, points: &[[f64; 3]]) -> Result<Plane> {
        let n = points.len();
        if n < 3 {
            return Err(PreprocessError::TooFewPoints { what: "wall plane fit", found: n, needed: 3 });
        }
        let mut rng = SplitMix64(self.seed);
        let mut best: Option<(usize, Plane)> = None;
        // Candidates are scored on an evenly spread subset of at most SCORE_POINTS points; the
        // refinement below uses all of them.
        let stride = n.div_ceil(SCORE_POINTS).max(1);
        for _ in 0..self.iterations {
            let (a, b, c) = (rng.below(n), rng.below(n), rng.below(n));
            let Some(p) = Plane::through(points[a], points[b], points[c]) else { continue };
            let count =
                points.iter().step_by(stride).filter(|&&q| p.height(q).abs() < self.inlier_mm).count();
            if best.is_none_or(|(bc, _)| count > bc) {
                best = Some((count, p));
            }
        }
        let (_, mut plane) = best.ok_or(PreprocessError::TooFewPoints {
            what: "wall plane fit (no non-degenerate triple)",
            found: n,
            needed: 3,
        })?;
        for _ in 0..2 {
            self.inliers.clear();
            self.inliers.extend(points.iter().map(|&q| plane.height(q).abs() < self.inlier_mm));
            if let Some(p) = least_squares(points, &self.inliers) {
                plane = p;
            }
        }
        Ok(plane)
    }

    /// Height of every pixel above `plane` in mm (positive towards the camera), `NaN` where depth is 0.
    pub fn heights(&self, plane: &Plane, depth: &[u16], out: &mut [f32]) -> Result<()> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        check_len("plane depth input", depth.len(), w, h, 1)?;
        check_len("plane height output", out.len(), w, h, 1)?;
        let k = HeightKernel {
            n: plane.normal.map(|v| v as f32),
            d: plane.d as f32,
            units: self.units_mm as f32,
        };
        #[cfg(target_arch = "x86_64")]
        if crate::preprocess::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { heights_avx2(self, &k, depth, out) };
            return Ok(());
        }
        heights_body(self, &k, depth, out);
        Ok(())
    }

    /// The plain version of [`Self::heights`]: every pixel's ray deprojected afresh.
    pub fn heights_reference(&self, plane: &Plane, depth: &[u16], out: &mut [f32]) -> Result<()> {
        let (w, h) = (self.intrinsics.width as usize, self.intrinsics.height as usize);
        check_len("plane depth input", depth.len(), w, h, 1)?;
        check_len("plane height output", out.len(), w, h, 1)?;
        let [n0, n1, n2] = plane.normal.map(|v| v as f32);
        let d = plane.d as f32;
        let units = self.units_mm as f32;
        for (i, (o, &z)) in out.iter_mut().zip(depth).enumerate() {
            let r = deproject_pixel_to_point(&self.intrinsics, [(i % w) as f32, (i / w) as f32], 1.0);
            *o = if z == 0 { f32::NAN } else { f32::from(z) * units * (n0 * r[0] + n1 * r[1] + n2) + d };
        }
        Ok(())
    }
}

/// The plane in `f32`, as the heights pass uses it.
struct HeightKernel {
    n: [f32; 3],
    d: f32,
    units: f32,
}

impl HeightKernel {
    #[inline(always)]
    fn height(&self, z: u16, r0: f32, r1: f32) -> f32 {
        let [n0, n1, n2] = self.n;
        let hgt = f32::from(z) * self.units * (n0 * r0 + n1 * r1 + n2) + self.d;
        if z == 0 { f32::NAN } else { hgt }
    }
}

/// The heights pass, one row at a time (separable rays) or pixel by pixel; vectorised.
#[inline(always)]
fn heights_body(f: &PlaneFitter, k: &HeightKernel, depth: &[u16], out: &mut [f32]) {
    let w = f.intrinsics.width as usize;
    if f.rays.is_empty() {
        for ((o, zs), &r1) in out.chunks_exact_mut(w).zip(depth.chunks_exact(w)).zip(&f.row_y) {
            for ((o, &z), &r0) in o.iter_mut().zip(zs).zip(&f.col_x) {
                *o = k.height(z, r0, r1);
            }
        }
    } else {
        for ((o, &z), r) in out.iter_mut().zip(depth).zip(&f.rays) {
            *o = k.height(z, r[0], r[1]);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn heights_avx2(f: &PlaneFitter, k: &HeightKernel, depth: &[u16], out: &mut [f32]) {
    heights_body(f, k, depth, out);
}

/// Least squares `Z = a X + b Y + c` over the flagged points; `None` if singular.
fn least_squares(points: &[[f64; 3]], use_it: &[bool]) -> Option<Plane> {
    let mut m = [[0.0f64; 3]; 3];
    let mut v = [0.0f64; 3];
    let mut n = 0usize;
    for (p, _) in points.iter().zip(use_it).filter(|(_, u)| **u) {
        let row = [p[0], p[1], 1.0];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] += row[i] * row[j];
            }
            v[i] += row[i] * p[2];
        }
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let [a, b, c] = solve3(m, v)?;
    // a X + b Y - Z + c = 0.
    Plane::from_normal([a, b, -1.0], [0.0, 0.0, c])
}

fn det3(m: &[[f64; 3]; 3]) -> f64 {
    m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
}

/// Cramer's rule; `None` when the matrix is (nearly) singular.
fn solve3(m: [[f64; 3]; 3], v: [f64; 3]) -> Option<[f64; 3]> {
    let det = det3(&m);
    let scale = m.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
    if det.is_nan() || det.abs() <= 1e-12 * scale.powi(3) {
        return None;
    }
    let mut out = [0.0; 3];
    for (k, o) in out.iter_mut().enumerate() {
        let mut mk = m;
        for i in 0..3 {
            mk[i][k] = v[i];
        }
        *o = det3(&mk) / det;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted wall at 180 mm with 8 mm deep joints every 20 rows, 100 um units.
    fn scene(w: u32, h: u32) -> (Intrinsics, Vec<u16>) {
        let i = Intrinsics::pinhole(w, h, 424.2, 424.2, w as f32 / 2.0, h as f32 / 2.0);
        let mut d = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let (xn, yn) = ((x as f64 - f64::from(i.ppx)) / 424.2, (y as f64 - f64::from(i.ppy)) / 424.2);
                // Plane z = 180 + 0.05 X  -> along the ray z = 180 / (1 - 0.05 xn).
                let mut z = 180.0 / (1.0 - 0.05 * xn);
                if y % 20 < 3 {
                    z += 8.0;
                }
                let _ = yn;
                d.push(if (x + y) % 17 == 0 { 0 } else { (z * 10.0).round() as u16 });
            }
        }
        (i, d)
    }

    #[test]
    fn recovers_the_face_plane_and_mortar_is_negative() {
        let (i, d) = scene(160, 120);
        let mut f = PlaneFitter::new(&i, 0.0001, 1.5, 42).unwrap();
        let p = f.fit(&d).unwrap();
        assert!(p.normal[2] < 0.0);
        let mut hts = vec![0f32; d.len()];
        f.heights(&p, &d, &mut hts).unwrap();
        for (k, (&z, &ht)) in d.iter().zip(&hts).enumerate() {
            let y = k / 160;
            if z == 0 {
                assert!(ht.is_nan());
            } else if y % 20 < 3 {
                assert!((ht + 8.0).abs() < 0.3, "mortar at {k}: {ht}");
            } else {
                assert!(ht.abs() < 0.2, "face at {k}: {ht}");
            }
        }
        // Deterministic: the same seed gives the same plane.
        assert_eq!(f.fit(&d).unwrap(), p);
    }

    proptest::proptest! {
        /// The fast heights (separable or cached rays, AVX2 or not) equal the plain ones.
        #[test]
        fn fast_heights_equal_reference(w in 1u32..30, h in 1u32..20, fx in 2.0f32..500.0, k1 in -0.3f32..0.3,
                                        model in 0u8..3, n0 in -0.3f64..0.3, n1 in -0.3f64..0.3, d in 100.0f64..300.0,
                                        depth in proptest::collection::vec(proptest::prop_oneof![
                                            1 => proptest::strategy::Just(0u16), 4 => 1000u16..3000], 600)) {
            let mut i = Intrinsics::pinhole(w, h, fx, fx * 1.02, w as f32 / 2.2, h as f32 / 1.9);
            i.model = [crate::frame::DistortionModel::None, crate::frame::DistortionModel::BrownConrady,
                       crate::frame::DistortionModel::InverseBrownConrady][usize::from(model)];
            i.coeffs = [k1, k1 / 4.0, 0.001, -0.002, k1 / 8.0];
            let f = PlaneFitter::new(&i, 0.0001, 1.5, 3).unwrap();
            let plane = Plane::from_normal([n0, n1, -1.0], [0.0, 0.0, d]).unwrap();
            let n = (w * h) as usize;
            let depth = &depth[..n];
            let (mut a, mut b) = (vec![1.0f32; n], vec![2.0f32; n]);
            f.heights(&plane, depth, &mut a).unwrap();
            f.heights_reference(&plane, depth, &mut b).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
            proptest::prop_assert_eq!(bits(&a), bits(&b));
            let k = HeightKernel { n: plane.normal.map(|v| v as f32), d: plane.d as f32, units: f.units_mm as f32 };
            heights_body(&f, &k, depth, &mut a);
            proptest::prop_assert_eq!(bits(&a), bits(&b));
        }
    }

    #[test]
    fn too_few_points_and_bad_input() {
        let i = Intrinsics::pinhole(4, 4, 4.0, 4.0, 2.0, 2.0);
        let mut f = PlaneFitter::new(&i, 0.001, 1.5, 1).unwrap();
        assert!(matches!(f.fit(&[0u16; 16]), Err(PreprocessError::TooFewPoints { .. })));
        assert!(f.fit(&[0u16; 15]).is_err());
        assert!(PlaneFitter::new(&i, 0.001, 0.0, 1).is_err());
        assert!(PlaneFitter::new(&Intrinsics { fx: 0.0, ..i }, 0.001, 1.5, 1).is_err());
    }
}
