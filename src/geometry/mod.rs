//! Joints as geometry (issue 14): from the fused mask, the depth aligned to it and the colour
//! intrinsics, the brick faces as planes and polygons and the joints between them as 3-D
//! polylines with their width, their recess behind the faces and a safe corridor, in the colour
//! camera's frame in millimetres (librealsense's axes: x right, y down, z forward).
//!
//! **Faces.** Each 4-connected brick component of at least [`GeometryConfig::min_face_px`]
//! pixels is a face (runs of brick along each row, joined by union-find). Its plane is a
//! least-squares fit (the normal is the covariance's smallest eigenvector) to its deprojected
//! pixels on a [`FIT_STRIDE`]-pixel grid, leaving out those within [`GeometryConfig::inset_px`]
//! of its outline (a brick's arrises are rounded, so its rim lies behind the face) and then, in a
//! second fit, those more than 2.5 residual RMS + 0.3 mm off the first plane (pores, chips).
//! A sliver (points spread under [`MIN_FACE_SPREAD_MM`] across) or a plane turned more than
//! acos([`MIN_FACE_COS`]) from the camera is no plane. Its corners are the pixels extreme along
//! the image diagonals, deprojected onto the plane. A face without a plane has no joints.
//!
//! **Joints.** Every [`GeometryConfig::step_px`]-th column is walked down and every
//! `step_px`-th row across. A run of mortar between two different faces is one sample of the
//! joint between them, a bed joint (faces above and below each other) from a column, a head
//! joint (side by side) from a row. The brick edges either side, where the mask changes, are
//! taken onto their own faces' planes along their pixels' rays ([`pixel_ray`]); where the
//! camera sees a brick's side (the ray drifts towards it with depth), the mask's edge is the foot
//! of that side, so that edge is moved across the joint to where its ray reaches the mortar's
//! depth. The sample's centre is the edges' midpoint, and a sample wider than
//! [`GeometryConfig::max_joint_mm`] is not a joint (a scan along a head joint, a gap beside a
//! missing brick). The samples of one pair of faces, in order along the joint, are its polyline
//! (split where more than [`MAX_GAP_STEPS`] steps lie between two samples). Its direction is the
//! principal axis of the centres, and each sample's width is the part of the edge-to-edge vector
//! across that direction (a scan crosses a sloping joint obliquely).
//!
//! **Recess.** The mortar pixels of the run's middle half, deprojected with their depth: the
//! upper quartile of their distance behind the mean of the two faces' planes (the quartile keeps
//! clear of depth smoothed towards the faces). No valid depth there, no recess (`None`), never a
//! guessed one.
//!
//! **Corridor.** Each edge as the mask shows it moved inwards across the joint by
//! [`GeometryConfig::safety_margin_mm`], and, where the brick's side is hidden, also by the part
//! of a rounded arris the ray passes over ([`arris_overhang`]); then narrowed to the innermost
//! edges of the samples within [`CORRIDOR_WINDOW`] of it. Where nothing is left there is no
//! corridor.
//!
//! A frame the fuse stage sent as the fail-safe, or one without depth, gets no geometry at all:
//! the caller clears the result ([`WallGeometry::clear`]) instead of calling
//! [`GeometryWorkspace::extract`]; a frame whose depth is missing on a face gets no joints
//! beside that face.

pub mod draw;
pub mod score;

use std::ops::Range;

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;
use thiserror::Error;

use crate::frame::{DistortionModel, Intrinsics};
use crate::preprocess::align::deproject_pixel_to_point;

/// No face: a mortar pixel (in the label image), or a face without a plane (in the output index).
const NONE: u32 = u32::MAX;
/// Samples of one joint lie at most this many steps apart (a few mortar pixels read as brick
/// across the joint break it for a step or two).
const MAX_GAP_STEPS: u32 = 4;
/// The plane fits take every third pixel of every third row (a face has thousands of pixels;
/// a ninth of them fit its plane to well under the depth noise).
const FIT_STRIDE: usize = 3;
/// A face's fitted points spread at least this much (standard deviation, mm) along both axes of
/// its plane.
const MIN_FACE_SPREAD_MM: f64 = 1.5;
/// A face's plane is turned at most acos(0.8) = 37 degrees from the camera's axis (the rig holds
/// the camera square to the wall to within ~10 degrees).
const MIN_FACE_COS: f64 = 0.8;
/// A brick pixel of a component too small to be a face.
const SMALL: u32 = u32::MAX - 1;

#[derive(Debug, Error, PartialEq)]
pub enum GeometryError {
    #[error("geometry: {what} has {got} values, a {width}x{height} frame needs {expected}")]
    Size { what: &'static str, got: usize, width: u32, height: u32, expected: usize },
    #[error("geometry: the mask holds {value} at ({x}, {y}); it takes 0 (mortar) and 1 (brick)")]
    NonBinary { x: usize, y: usize, value: u8 },
    #[error("geometry: {what} is {value}, {why}")]
    Config { what: &'static str, value: f64, why: &'static str },
}

/// Which way a joint runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum JointKind {
    /// Between two courses (faces above and below each other).
    Bed,
    /// Between two bricks of one course (side by side).
    Head,
}

impl JointKind {
    pub fn name(self) -> &'static str {
        match self {
            JointKind::Bed => "bed",
            JointKind::Head => "head",
        }
    }
}

/// The sizes the geometry works with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometryConfig {
    /// Widest mortar run that is still a joint, mm. Joints are 3-25 mm; a scan along a head
    /// joint crosses a whole course (54 mm and two bed joints).
    pub max_joint_mm: f32,
    /// One sample every this many pixels along a joint (columns for bed joints, rows for head
    /// joints).
    pub step_px: u32,
    /// Pixels this close to a face's outline are left out of its plane fit.
    pub inset_px: u32,
    /// Smallest brick component that is a face, pixels.
    pub min_face_px: u32,
    /// Fewest samples of a joint between two faces that make it a joint.
    pub min_samples: u32,
    /// The corridor's distance from either brick edge, mm.
    pub safety_margin_mm: f32,
    /// The largest radius of a brick's rounded arris, mm: a corridor edge beside a brick whose
    /// side the camera cannot see keeps clear of the part of the arris the mask shows as mortar
    /// ([`arris_overhang`]).
    pub arris_radius_mm: f32,
}

impl Default for GeometryConfig {
    fn default() -> Self {
        GeometryConfig {
            max_joint_mm: 30.0,
            step_px: 4,
            inset_px: 4,
            min_face_px: 400,
            min_samples: 3,
            safety_margin_mm: 0.5,
            arris_radius_mm: 2.5,
        }
    }
}

impl GeometryConfig {
    pub fn validate(&self) -> Result<(), GeometryError> {
        let bad = |what, value: f64, why| Err(GeometryError::Config { what, value, why });
        if !(self.max_joint_mm.is_finite() && self.max_joint_mm > 0.0) {
            return bad("max_joint_mm", self.max_joint_mm as f64, "it must be a positive number of mm");
        }
        if !(self.safety_margin_mm.is_finite() && self.safety_margin_mm >= 0.0) {
            return bad("safety_margin_mm", self.safety_margin_mm as f64, "it must be 0 mm or more");
        }
        if !(self.arris_radius_mm.is_finite() && self.arris_radius_mm >= 0.0) {
            return bad("arris_radius_mm", self.arris_radius_mm as f64, "it must be 0 mm or more");
        }
        if self.step_px == 0 {
            return bad("step_px", 0.0, "it must be at least 1");
        }
        if self.min_samples < 2 {
            return bad("min_samples", self.min_samples as f64, "a polyline needs at least 2");
        }
        Ok(())
    }
}

/// A plane `normal . p + offset = 0` (mm), its unit normal towards the camera (negative z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Plane {
    pub normal: [f32; 3],
    pub offset: f32,
}

impl Plane {
    /// Signed distance of `p` from the plane, positive on the camera's side.
    pub fn distance(&self, p: [f32; 3]) -> f32 {
        dot(self.normal, p) + self.offset
    }

    /// Where the ray through the origin with direction `ray` meets the plane (`None` when it
    /// runs along it or meets it behind the camera).
    pub fn meet(&self, ray: [f32; 3]) -> Option<[f32; 3]> {
        let den = dot(self.normal, ray);
        if den.abs() < 1e-6 {
            return None;
        }
        let t = -self.offset / den;
        (t > 0.0).then(|| scale(ray, t))
    }
}

/// One brick face in view.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BrickFace {
    /// Pixels of its component in the mask.
    pub pixels: u32,
    /// Its plane, from the depth of its inner pixels.
    pub plane: Plane,
    /// RMS distance of the fitted points from the plane, mm.
    pub rms_mm: f32,
    /// Points the plane was fitted to.
    pub fit_points: u32,
    /// Its corners (top left, top right, bottom right, bottom left: the pixels extreme along
    /// the image diagonals, at their outer corners) deprojected onto the plane, mm. A face cut
    /// by the image border has the border's corners.
    pub corners: [[f32; 3]; 4],
    /// The same corners in colour pixels.
    pub corners_px: [[f32; 2]; 4],
    /// True when the component touches the image border (a face only partly in view).
    pub clipped: bool,
}

/// One point of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointSample {
    /// The centre in colour pixels.
    pub pixel: [f32; 2],
    /// The centre line: midway between the brick edges, on the faces' planes, mm.
    pub centre: [f32; 3],
    /// The brick edges either side (above then below, or left then right), mm.
    pub edges: [[f32; 3]; 2],
    /// Width across the joint, mm.
    pub width_mm: f32,
    /// How far the mortar lies behind the faces' planes, mm; `None` without depth there.
    pub recess_mm: Option<f32>,
    /// The corridor's two edges (the brick edges moved inwards by the margin), mm; `None` where
    /// the joint is no wider than twice the margin.
    pub corridor: Option<[[f32; 3]; 2]>,
}

/// One joint: the samples between two faces, in order along it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Joint {
    pub kind: JointKind,
    /// Indices into [`WallGeometry::faces`]: above then below, or left then right.
    pub faces: [u32; 2],
    /// Its samples in [`WallGeometry::samples`].
    pub samples: Range<usize>,
    /// Unit direction along the joint (principal axis of the centres), mm.
    pub direction: [f32; 3],
}

/// One frame's geometry. Its vectors keep their capacity from frame to frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct WallGeometry {
    pub faces: Vec<BrickFace>,
    pub joints: Vec<Joint>,
    pub samples: Vec<JointSample>,
}

impl WallGeometry {
    /// No geometry (a degraded frame, or one without depth).
    pub fn clear(&mut self) {
        self.faces.clear();
        self.joints.clear();
        self.samples.clear();
    }

    /// The samples of `joint`.
    pub fn samples_of(&self, joint: &Joint) -> &[JointSample] {
        &self.samples[joint.samples.clone()]
    }

    /// Joints of `kind`.
    pub fn count(&self, kind: JointKind) -> usize {
        self.joints.iter().filter(|j| j.kind == kind).count()
    }

    /// Median recess over every sample that has one, mm.
    pub fn median_recess_mm(&self) -> Option<f32> {
        let mut r: Vec<f32> = self.samples.iter().filter_map(|s| s.recess_mm).collect();
        median(&mut r)
    }
}

/// A sample before it is grouped into joints.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    kind: JointKind,
    faces: [u32; 2],
    /// Position along the joint (column or row).
    along: u32,
    pixel: [f32; 2],
    /// Where the rays of the two edge pixels meet their faces' planes.
    edges: [[f32; 3]; 2],
    /// Those rays (normalised, z = 1).
    rays: [[f32; 3]; 2],
    recess: Option<f32>,
}

/// A run of brick pixels along a row: `u0..u1` of row `v`.
#[derive(Debug, Clone, Copy)]
struct Run {
    v: u32,
    u0: u32,
    u1: u32,
    label: u32,
}

/// What is summed over one face's pixels.
#[derive(Debug, Clone, Copy, Default)]
struct FaceSums {
    n: u64,
    clipped: bool,
    /// The pixels extreme along u + v and u - v (min and max of each), whose rays are finite:
    /// the corners of a face whose edges run near the image axes.
    corner: [(f32, [u32; 2]); 4],
    /// Point sums for the plane fit.
    pts: PointSums,
    plane: Option<Plane>,
    rms: f32,
    fit_points: u32,
}

#[derive(Debug, Clone, Copy, Default)]
struct PointSums {
    n: f64,
    s: [f64; 3],
    ss: [[f64; 3]; 3],
}

impl PointSums {
    fn add(&mut self, p: [f32; 3]) {
        self.n += 1.0;
        for i in 0..3 {
            self.s[i] += p[i] as f64;
            for j in i..3 {
                self.ss[i][j] += p[i] as f64 * p[j] as f64;
            }
        }
    }

    /// The covariance of the points about their mean.
    fn covariance(&self) -> Matrix3<f64> {
        let m = self.s.map(|v| v / self.n);
        let mut c = Matrix3::<f64>::zeros();
        for i in 0..3 {
            for j in i..3 {
                let v = self.ss[i][j] / self.n - m[i] * m[j];
                c[(i, j)] = v;
                c[(j, i)] = v;
            }
        }
        c
    }

    /// The unit principal axis of the points (the line they lie along).
    fn axis(&self) -> Option<[f32; 3]> {
        if self.n < 2.0 {
            return None;
        }
        let e = SymmetricEigen::new(self.covariance());
        let k = (0..3).max_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]))?;
        let a = e.eigenvectors.column(k);
        let a = [a[0] as f32, a[1] as f32, a[2] as f32];
        (a.iter().all(|v| v.is_finite()) && norm(a) > 0.5).then_some(a)
    }

    /// The least-squares plane and the RMS distance of the points from it.
    fn plane(&self) -> Option<(Plane, f32)> {
        if self.n < 3.0 {
            return None;
        }
        let m = self.s.map(|v| v / self.n);
        let e = SymmetricEigen::new(self.covariance());
        let k = (0..3).min_by(|&a, &b| e.eigenvalues[a].total_cmp(&e.eigenvalues[b]))?;
        let mut n: Vector3<f64> = e.eigenvectors.column(k).into();
        if n.z > 0.0 {
            n = -n;
        }
        if !n.iter().all(|v| v.is_finite()) || n.norm() < 0.5 {
            return None;
        }
        // A sliver (a face cut by the border, a strip of brick between joints) fits no plane
        // across its narrow side; a plane turned away from the camera is no wall's face.
        let mid =
            e.eigenvalues.iter().copied().filter(|&v| v > e.eigenvalues[k]).fold(f64::INFINITY, f64::min);
        if mid < MIN_FACE_SPREAD_MM * MIN_FACE_SPREAD_MM || n.z > -MIN_FACE_COS {
            return None;
        }
        let offset = -(n.x * m[0] + n.y * m[1] + n.z * m[2]);
        let rms = e.eigenvalues[k].max(0.0).sqrt() as f32;
        Some((Plane { normal: [n.x as f32, n.y as f32, n.z as f32], offset: offset as f32 }, rms))
    }
}

/// Buffers and the ray table, kept from frame to frame.
#[derive(Debug, Default)]
pub struct GeometryWorkspace {
    intrinsics: Option<Intrinsics>,
    /// [`pixel_ray`] of every pixel centre (NaN where it is not finite).
    rays: Vec<[f32; 2]>,
    /// Face index of every pixel, [`NONE`] for mortar, [`SMALL`] for brick of no face.
    labels: Vec<u32>,
    runs: Vec<Run>,
    parent: Vec<u32>,
    /// Root label -> face index (or [`NONE`]).
    face_of: Vec<u32>,
    sums: Vec<FaceSums>,
    candidates: Vec<Candidate>,
    scratch: Vec<f32>,
    /// Face index in `sums` -> index in the output's faces (or [`NONE`]: no plane).
    out_index: Vec<u32>,
}

impl GeometryWorkspace {
    pub fn new() -> GeometryWorkspace {
        GeometryWorkspace::default()
    }

    /// The geometry of one frame into `out` (cleared first). `mask` is the fused mask (1 brick,
    /// 0 mortar) and `depth` the Z16 depth aligned to it (0 = none), both `intr`'s size.
    pub fn extract(
        &mut self,
        cfg: &GeometryConfig,
        mask: &[u8],
        depth: &[u16],
        depth_units_um: f32,
        intr: &Intrinsics,
        out: &mut WallGeometry,
    ) -> Result<(), GeometryError> {
        cfg.validate()?;
        let (w, h) = (intr.width as usize, intr.height as usize);
        let n = w * h;
        let size = |what, got: usize| {
            if got != n {
                return Err(GeometryError::Size {
                    what,
                    got,
                    width: intr.width,
                    height: intr.height,
                    expected: n,
                });
            }
            Ok(())
        };
        size("the mask", mask.len())?;
        size("the depth", depth.len())?;
        if let Some(i) = mask.iter().position(|&v| v > 1) {
            return Err(GeometryError::NonBinary { x: i % w, y: i / w, value: mask[i] });
        }
        out.clear();
        self.prepare_rays(intr);
        self.label_faces(cfg, mask, w, h);
        let mm = depth_units_um / 1000.0;
        self.fit_planes(cfg, depth, mm, w, h);
        self.face_outlines(intr, out);
        self.scan(cfg, depth, mm, intr, w, h);
        self.group(cfg, out);
        Ok(())
    }

    fn prepare_rays(&mut self, intr: &Intrinsics) {
        if self.intrinsics.as_ref() == Some(intr) {
            return;
        }
        let (w, h) = (intr.width as usize, intr.height as usize);
        self.rays.clear();
        self.rays.reserve(w * h);
        for v in 0..h {
            for u in 0..w {
                self.rays.push(pixel_ray(intr, [u as f32, v as f32]));
            }
        }
        self.intrinsics = Some(*intr);
    }

    /// 4-connected brick components: runs of brick along each row, joined by union-find to
    /// the runs they overlap on the row above; components of at least `min_face_px` pixels are
    /// faces, each with its pixel count, its corners and whether it touches the border.
    fn label_faces(&mut self, cfg: &GeometryConfig, mask: &[u8], w: usize, h: usize) {
        self.runs.clear();
        self.parent.clear();
        let mut above = 0..0;
        for v in 0..h {
            let row = &mask[v * w..(v + 1) * w];
            let start = self.runs.len();
            let mut u = 0;
            while u < w {
                if row[u] != 1 {
                    u += 1;
                    continue;
                }
                let u0 = u;
                while u < w && row[u] == 1 {
                    u += 1;
                }
                let label = self.parent.len() as u32;
                self.parent.push(label);
                self.runs.push(Run { v: v as u32, u0: u0 as u32, u1: u as u32, label });
            }
            // Two pointers over this row's runs and the row above's.
            let (mut i, mut j) = (above.start, start);
            while i < above.end && j < self.runs.len() {
                let (a, b) = (self.runs[i], self.runs[j]);
                if a.u1 > b.u0 && b.u1 > a.u0 {
                    let (ra, rb) = (find(&mut self.parent, a.label), find(&mut self.parent, b.label));
                    if ra != rb {
                        self.parent[ra.max(rb) as usize] = ra.min(rb);
                    }
                }
                if a.u1 < b.u1 { i += 1 } else { j += 1 }
            }
            above = start..self.runs.len();
        }
        // Pixels per root, then the faces.
        let mut counts = std::mem::take(&mut self.scratch);
        counts.clear();
        counts.resize(self.parent.len(), 0.0);
        for k in 0..self.runs.len() {
            let r = find(&mut self.parent, self.runs[k].label);
            self.runs[k].label = r;
            counts[r as usize] += (self.runs[k].u1 - self.runs[k].u0) as f32;
        }
        self.face_of.clear();
        self.face_of.resize(self.parent.len(), NONE);
        self.sums.clear();
        for (r, &c) in counts.iter().enumerate() {
            if c >= cfg.min_face_px as f32 {
                self.face_of[r] = self.sums.len() as u32;
                self.sums.push(FaceSums { corner: [(f32::INFINITY, [0, 0]); 4], ..FaceSums::default() });
            }
        }
        self.scratch = counts;
        self.labels.clear();
        self.labels.resize(w * h, NONE);
        for run in &self.runs {
            let f = self.face_of[run.label as usize];
            let (v, u0, u1) = (run.v as usize, run.u0 as usize, run.u1 as usize);
            self.labels[v * w + u0..v * w + u1].fill(if f == NONE { SMALL } else { f });
            if f == NONE {
                continue;
            }
            let s = &mut self.sums[f as usize];
            s.n += (u1 - u0) as u64;
            s.clipped |= u0 == 0 || u1 == w || v == 0 || v == h - 1;
            // The run's first and last pixels with a finite ray are its candidates for the
            // corners: top left and bottom left minimise u + v and u - v at its start, top right
            // and bottom right at its end.
            let finite = |u: &usize| self.rays[v * w + u].iter().all(|c| c.is_finite());
            let (Some(first), Some(last)) = ((u0..u1).find(finite), (u0..u1).rev().find(finite)) else {
                continue;
            };
            let (vf, uf, ul) = (v as f32, first as f32, last as f32);
            // Top left, top right, bottom right, bottom left: minimise each key.
            let keys = [(uf + vf, first), (vf - ul, last), (-ul - vf, last), (uf - vf, first)];
            for (c, (key, u)) in s.corner.iter_mut().zip(keys) {
                if key < c.0 {
                    *c = (key, [u as u32, v as u32]);
                }
            }
        }
    }

    /// Whether pixel (u, v) of face `f` has face `f` `inset` pixels away in all four directions.
    fn inner(&self, f: u32, u: usize, v: usize, inset: usize, w: usize, h: usize) -> bool {
        u >= inset
            && v >= inset
            && u + inset < w
            && v + inset < h
            && self.labels[v * w + u - inset] == f
            && self.labels[v * w + u + inset] == f
            && self.labels[(v - inset) * w + u] == f
            && self.labels[(v + inset) * w + u] == f
    }

    fn point(&self, i: usize, z_mm: f32) -> [f32; 3] {
        let [x, y] = self.rays[i];
        [x * z_mm, y * z_mm, z_mm]
    }

    /// Plane fits on every [`FIT_STRIDE`]-th pixel of every `FIT_STRIDE`-th row, then again
    /// without the outliers.
    fn fit_planes(&mut self, cfg: &GeometryConfig, depth: &[u16], mm: f32, w: usize, h: usize) {
        let inset = cfg.inset_px as usize;
        for pass in 0..2 {
            for s in self.sums.iter_mut() {
                s.pts = PointSums::default();
            }
            for v in (0..h).step_by(FIT_STRIDE) {
                for u in (0..w).step_by(FIT_STRIDE) {
                    let i = v * w + u;
                    let f = self.labels[i];
                    if f >= SMALL || depth[i] == 0 || !self.inner(f, u, v, inset, w, h) {
                        continue;
                    }
                    let p = self.point(i, depth[i] as f32 * mm);
                    if !p[0].is_finite() || !p[1].is_finite() {
                        continue;
                    }
                    let s = &self.sums[f as usize];
                    if pass == 1 {
                        let Some(plane) = s.plane else { continue };
                        if plane.distance(p).abs() > 2.5 * s.rms + 0.3 {
                            continue;
                        }
                    }
                    self.sums[f as usize].pts.add(p);
                }
            }
            for s in self.sums.iter_mut() {
                // Too few points: no plane (fewer than 30 of the fit's grid, 270 pixels).
                let fit = if s.pts.n >= 30.0 { s.pts.plane() } else { None };
                match fit {
                    Some((plane, rms)) => {
                        s.plane = Some(plane);
                        s.rms = rms;
                        s.fit_points = s.pts.n as u32;
                    }
                    None => s.plane = None,
                }
            }
        }
    }

    /// Each face's corners (its extreme pixels, at their outer pixel corners) onto its plane.
    fn face_outlines(&mut self, intr: &Intrinsics, out: &mut WallGeometry) {
        self.out_index.clear();
        for s in &self.sums {
            let Some(plane) = s.plane.filter(|_| s.corner.iter().all(|c| c.0.is_finite())) else {
                self.out_index.push(NONE);
                continue;
            };
            const OUTER: [[f32; 2]; 4] = [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]];
            let corners_px: [[f32; 2]; 4] = std::array::from_fn(|k| {
                [s.corner[k].1[0] as f32 + OUTER[k][0], s.corner[k].1[1] as f32 + OUTER[k][1]]
            });
            let corners = corners_px.map(|px| on_plane(intr, &plane, px).unwrap_or([f32::NAN; 3]));
            if corners.iter().flatten().any(|c| !c.is_finite()) {
                self.out_index.push(NONE);
                continue;
            }
            self.out_index.push(out.faces.len() as u32);
            out.faces.push(BrickFace {
                pixels: s.n as u32,
                plane,
                rms_mm: s.rms,
                fit_points: s.fit_points,
                corners,
                corners_px,
                clipped: s.clipped,
            });
        }
    }

    /// Mortar runs between two faces down every `step`-th column and across every `step`-th row.
    fn scan(&mut self, cfg: &GeometryConfig, depth: &[u16], mm: f32, intr: &Intrinsics, w: usize, h: usize) {
        self.candidates.clear();
        let step = cfg.step_px as usize;
        for kind in [JointKind::Bed, JointKind::Head] {
            // Bed joints: columns, walked down; head joints: rows, walked across.
            let (lines, len) = match kind {
                JointKind::Bed => (w, h),
                JointKind::Head => (h, w),
            };
            let index = |line: usize, k: usize| match kind {
                JointKind::Bed => k * w + line,
                JointKind::Head => line * w + k,
            };
            for line in (step / 2..lines).step_by(step) {
                let mut last: Option<(u32, usize)> = None;
                for k in 0..len {
                    let f = self.labels[index(line, k)];
                    if f == NONE {
                        continue;
                    }
                    if f == SMALL {
                        // A run goes on only through mortar.
                        last = None;
                        continue;
                    }
                    if let Some((a, ka)) = last
                        && a != f
                        && k > ka + 1
                    {
                        self.candidate(kind, [a, f], line, (ka, k), depth, mm, intr, cfg, &index);
                    }
                    last = Some((f, k));
                }
            }
        }
    }

    /// One sample of the joint between faces `faces` (indices into `sums`): the mortar run
    /// between positions `ka` and `kb` of `line`.
    #[allow(clippy::too_many_arguments)]
    fn candidate(
        &mut self,
        kind: JointKind,
        faces: [u32; 2],
        line: usize,
        (ka, kb): (usize, usize),
        depth: &[u16],
        mm: f32,
        intr: &Intrinsics,
        cfg: &GeometryConfig,
        index: &impl Fn(usize, usize) -> usize,
    ) {
        let (Some(pa), Some(pb)) = (self.sums[faces[0] as usize].plane, self.sums[faces[1] as usize].plane)
        else {
            return;
        };
        if self.out_index[faces[0] as usize] == NONE || self.out_index[faces[1] as usize] == NONE {
            return;
        }
        let at = |k: f32| match kind {
            JointKind::Bed => [line as f32, k],
            JointKind::Head => [k, line as f32],
        };
        // The edges lie where the mask changes, half a pixel beyond the last brick pixel.
        let (px1, px2) = (at(ka as f32 + 0.5), at(kb as f32 - 0.5));
        let rays = [px1, px2].map(|px| {
            let [x, y] = pixel_ray(intr, px);
            [x, y, 1.0]
        });
        let (Some(e1), Some(e2)) = (pa.meet(rays[0]), pb.meet(rays[1])) else {
            return;
        };
        if norm(sub(e2, e1)) > cfg.max_joint_mm {
            return;
        }
        let run = kb - ka - 1;
        let (lo, hi) = (ka + 1 + run / 4, kb - 1 - run / 4);
        self.scratch.clear();
        for k in lo..=hi {
            let i = index(line, k);
            if depth[i] != 0 {
                let p = self.point(i, depth[i] as f32 * mm);
                let r = -0.5 * (pa.distance(p) + pb.distance(p));
                if r.is_finite() {
                    self.scratch.push(r);
                }
            }
        }
        let recess = quantile(&mut self.scratch, 0.75);
        let mid = at(0.5 * (ka + kb) as f32);
        self.candidates.push(Candidate {
            kind,
            faces: [self.out_index[faces[0] as usize], self.out_index[faces[1] as usize]],
            along: line as u32,
            pixel: mid,
            edges: [e1, e2],
            rays,
            recess,
        });
    }

    /// The candidates grouped by pair of faces into joints, in order along each.
    fn group(&mut self, cfg: &GeometryConfig, out: &mut WallGeometry) {
        self.candidates.sort_unstable_by_key(|c| (c.kind, c.faces, c.along));
        let m = cfg.safety_margin_mm;
        let mut start = 0;
        while start < self.candidates.len() {
            let key = (self.candidates[start].kind, self.candidates[start].faces);
            let mut end = start + 1;
            // A joint is one unbroken run of a pair's samples: two faces that meet twice (one of
            // them two bricks the mask joined) give two joints.
            while end < self.candidates.len()
                && (self.candidates[end].kind, self.candidates[end].faces) == key
                && self.candidates[end].along - self.candidates[end - 1].along <= MAX_GAP_STEPS * cfg.step_px
            {
                end += 1;
            }
            let group = &self.candidates[start..end];
            start = end;
            if group.len() < cfg.min_samples as usize {
                continue;
            }
            let centre = |c: &Candidate| scale(add(c.edges[0], c.edges[1]), 0.5);
            let mut sums = PointSums::default();
            for c in group {
                sums.add(centre(c));
            }
            let Some(dir) = sums.axis() else { continue };
            let span = sub(centre(&group[group.len() - 1]), centre(&group[0]));
            let dir = if dot(dir, span) < 0.0 { scale(dir, -1.0) } else { dir };
            let planes = key.1.map(|f| out.faces[f as usize].plane);
            let into = normalised(scale(add(planes[0].normal, planes[1].normal), -1.0));
            let first = out.samples.len();
            for c in group {
                let d = sub(c.edges[1], c.edges[0]);
                let across = sub(d, scale(dir, dot(d, dir)));
                if norm(across) < 1e-6 {
                    continue;
                }
                let a = normalised(across);
                // How far each edge ray drifts across the joint per mm of depth: the first
                // brick's side (facing +a) is in view when its ray drifts towards -a, the
                // second's (facing -a) when its ray drifts towards +a.
                let drift = c.rays.map(|r| dot(r, a) / dot(r, into));
                let side_in_view = [drift[0] < 0.0, drift[1] > 0.0];
                // Where a brick's side is in view, the mask's edge is the foot of that side, at
                // the mortar: the edge lies across the joint where that ray meets the mortar's
                // level (taken back onto the face, and only across: along the joint the ray's
                // drift is no error).
                let edges: [[f32; 3]; 2] = std::array::from_fn(|k| match c.recess {
                    Some(rho) if side_in_view[k] && rho > 0.0 => {
                        let p = planes[k];
                        Plane { normal: p.normal, offset: p.offset + rho }.meet(c.rays[k]).map_or(
                            c.edges[k],
                            |q| {
                                let foot = add(q, scale(p.normal, rho));
                                add(c.edges[k], scale(a, dot(sub(foot, c.edges[k]), a)))
                            },
                        )
                    }
                    _ => c.edges[k],
                });
                let d = sub(edges[1], edges[0]);
                let width = norm(sub(d, scale(dir, dot(d, dir))));
                // The corridor keeps the margin from the edges as the mask shows them (a side in
                // view only narrows the joint) and, where a side is hidden, also the part of
                // a rounded arris the ray passes over before it meets the mortar.
                let inset = [0, 1].map(|k| {
                    m + if side_in_view[k] { 0.0 } else { arris_overhang(cfg.arris_radius_mm, drift[k]) }
                });
                let lo = add(c.edges[0], scale(a, inset[0]));
                let hi = sub(c.edges[1], scale(a, inset[1]));
                let corridor = (dot(sub(hi, lo), a) > 0.0).then_some([lo, hi]);
                out.samples.push(JointSample {
                    pixel: c.pixel,
                    centre: scale(add(edges[0], edges[1]), 0.5),
                    edges,
                    width_mm: width,
                    recess_mm: c.recess,
                    corridor,
                });
            }
            if out.samples.len() - first < cfg.min_samples as usize {
                out.samples.truncate(first);
                continue;
            }
            narrow_corridor(&mut out.samples[first..], dir, &mut self.scratch);
            out.joints.push(Joint {
                kind: key.0,
                faces: key.1,
                samples: first..out.samples.len(),
                direction: dir,
            });
        }
    }
}

/// Samples either side whose corridor edges a sample's corridor keeps within.
const CORRIDOR_WINDOW: usize = 2;

/// Each sample's corridor narrowed to the innermost edges of the samples within
/// [`CORRIDOR_WINDOW`] of it, measured across the joint's mean across direction: a bulge of the
/// mask over a step or two (a rounded corner at a crossing joint, a chip, mortar read where
/// brick is) does not widen the corridor. A sample without a corridor leaves none to the
/// samples within the window either.
fn narrow_corridor(samples: &mut [JointSample], dir: [f32; 3], scratch: &mut Vec<f32>) {
    let mut mean_across = [0.0f32; 3];
    let mut origin = [0.0f32; 3];
    for s in samples.iter() {
        mean_across = add(mean_across, sub(s.edges[1], s.edges[0]));
        origin = add(origin, s.centre);
    }
    let origin = scale(origin, 1.0 / samples.len() as f32);
    let across = sub(mean_across, scale(dir, dot(mean_across, dir)));
    if norm(across) < 1e-6 {
        return;
    }
    let a = normalised(across);
    // Offsets of each corridor's edges across the joint; none: an empty interval.
    scratch.clear();
    for s in samples.iter() {
        match s.corridor {
            Some([lo, hi]) => scratch.extend([dot(sub(lo, origin), a), dot(sub(hi, origin), a)]),
            None => scratch.extend([f32::INFINITY, f32::NEG_INFINITY]),
        }
    }
    let n = samples.len();
    for (k, s) in samples.iter_mut().enumerate() {
        let Some([lo, hi]) = s.corridor else { continue };
        let window = k.saturating_sub(CORRIDOR_WINDOW)..(k + CORRIDOR_WINDOW + 1).min(n);
        let lo_in = window.clone().map(|j| scratch[2 * j]).fold(f32::NEG_INFINITY, f32::max);
        let hi_in = window.map(|j| scratch[2 * j + 1]).fold(f32::INFINITY, f32::min);
        s.corridor = (hi_in > lo_in).then(|| {
            [add(lo, scale(a, lo_in - scratch[2 * k])), add(hi, scale(a, hi_in - scratch[2 * k + 1]))]
        });
    }
}

/// How far inside a brick's footprint the mask's edge lies when the brick's side is hidden: a
/// ray drifting `drift` mm across per mm of depth (the tangent of its angle from the wall's
/// normal) grazes a quarter-round arris of radius `r` at `r (1 - sin t)` below the face and
/// `r (1 - cos t)` inside the footprint, and meets the face plane a further `r (1 - sin t) tan t`
/// inside: `r (1 - cos t + (1 - sin t) tan t)`, 0 looking straight on.
pub fn arris_overhang(r: f32, drift: f32) -> f32 {
    let t = drift.abs().atan();
    r * (1.0 - t.cos() + (1.0 - t.sin()) * t.tan())
}

fn normalised(a: [f32; 3]) -> [f32; 3] {
    scale(a, 1.0 / norm(a))
}

/// The root of `x`, halving the path on the way.
fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[parent[x as usize] as usize];
        parent[x as usize] = p;
        x = p;
    }
    x
}

/// The normalised ray `(x/z, y/z)` through pixel `px` (centres at integer coordinates).
///
/// Inverse Brown-Conrady coefficients (what a D435 colour stream reports) *undistort*: the
/// polynomial is applied from pixel to ray, as librealsense's `doc/projection.md` defines the
/// model and its `rs2_deproject_pixel_to_point` did until 2.5x (2.59 inverts the polynomial
/// instead, by 10 fixed-point iterations, the opposite convention; `synth` renders the
/// documented one). The other models go through `rs2_deproject_pixel_to_point` as 2.59 has it.
/// A D435 reports all-zero colour coefficients in practice (`../shared/d435-protocol.md` 8.7),
/// and then every convention is the pinhole model.
pub fn pixel_ray(intr: &Intrinsics, px: [f32; 2]) -> [f32; 2] {
    match intr.model {
        DistortionModel::InverseBrownConrady => {
            crate::synth::camera::deproject(intr, [px[0] as f64, px[1] as f64]).map(|v| v as f32)
        }
        _ => {
            let p = deproject_pixel_to_point(intr, px, 1.0);
            [p[0], p[1]]
        }
    }
}

/// The point of pixel `px` on `plane`.
fn on_plane(intr: &Intrinsics, plane: &Plane, px: [f32; 2]) -> Option<[f32; 3]> {
    let [x, y] = pixel_ray(intr, px);
    plane.meet([x, y, 1.0])
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn scale(a: [f32; 3], t: f32) -> [f32; 3] {
    [a[0] * t, a[1] * t, a[2] * t]
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn add(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn norm(a: [f32; 3]) -> f32 {
    dot(a, a).sqrt()
}

/// The `q`-quantile of `v` (reordered), `None` when empty.
fn quantile(v: &mut [f32], q: f32) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f32 * q).round() as usize;
    let (_, m, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    Some(*m)
}

/// The median of `v` (reordered), `None` when empty.
fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f32::total_cmp);
    Some(*m)
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: u32 = 320;
    const H: u32 = 240;
    const FACE_Z: f32 = 200.0;
    const RECESS: f32 = 5.0;

    fn intr() -> Intrinsics {
        Intrinsics::pinhole(W, H, 300.0, 300.0, 159.5, 119.5)
    }

    /// Brick footprints (x0, x1, y0, y1), mm on the face plane z = 200: two courses beyond the
    /// view with a 12 mm bed joint centred on y = 0 and a 12 mm head joint in each.
    const BRICKS: [[f32; 4]; 4] = [
        [-500.0, -10.0, -500.0, -6.0],
        [2.0, 500.0, -500.0, -6.0],
        [-500.0, 40.0, 6.0, 500.0],
        [52.0, 500.0, 6.0, 500.0],
    ];

    fn inside(b: &[f32; 4], x: f32, y: f32) -> bool {
        x >= b[0] && x <= b[1] && y >= b[2] && y <= b[3]
    }

    /// The scene ray-cast at every pixel centre: bricks are boxes standing 5 mm proud of flat
    /// mortar, so a ray can meet a brick's side; depth in 0.1 mm steps.
    fn scene() -> (Vec<u8>, Vec<u16>) {
        let i = intr();
        let (mut mask, mut depth) = (Vec::new(), Vec::new());
        for v in 0..H {
            for u in 0..W {
                let (x, y) = ((u as f32 - i.ppx) / i.fx, (v as f32 - i.ppy) / i.fy);
                let at = |z: f32| BRICKS.iter().any(|b| inside(b, x * z, y * z));
                let z = if at(FACE_Z) {
                    Some(FACE_Z)
                } else if at(FACE_Z + RECESS) {
                    // A side: where the ray crosses into the footprint, found by bisection.
                    let (mut lo, mut hi) = (FACE_Z, FACE_Z + RECESS);
                    for _ in 0..30 {
                        let mid = 0.5 * (lo + hi);
                        if at(mid) { hi = mid } else { lo = mid }
                    }
                    Some(hi)
                } else {
                    None
                };
                mask.push(z.is_some() as u8);
                depth.push((z.unwrap_or(FACE_Z + RECESS) * 10.0).round() as u16);
            }
        }
        (mask, depth)
    }

    fn extract(mask: &[u8], depth: &[u16], cfg: &GeometryConfig) -> WallGeometry {
        let mut geo = WallGeometry::default();
        GeometryWorkspace::new().extract(cfg, mask, depth, 100.0, &intr(), &mut geo).unwrap();
        geo
    }

    #[test]
    fn a_ray_cast_wall_gives_its_joints_to_a_fraction_of_a_millimetre() {
        let (mask, depth) = scene();
        let cfg = GeometryConfig::default();
        let geo = extract(&mask, &depth, &cfg);
        assert_eq!(geo.faces.len(), 4);
        for f in &geo.faces {
            assert!((f.plane.distance([0.0, 0.0, FACE_Z])).abs() < 0.05, "{f:?}");
            assert!(f.plane.normal[2] < -0.999 && f.rms_mm < 0.05, "{f:?}");
        }
        // Bed joints between (top left, bottom left), (top right, bottom left) and (top right,
        // bottom right); head joints in each course.
        assert_eq!((geo.count(JointKind::Bed), geo.count(JointKind::Head)), (3, 2), "{:?}", geo.joints);
        for j in &geo.joints {
            let (axis, centre) = match j.kind {
                JointKind::Bed => (1, 0.0),
                // Head joints: the top course's between x = -10 and 2, the bottom's 40 and 52.
                JointKind::Head => (0, if geo.samples_of(j)[0].centre[1] < 0.0 { -4.0 } else { 46.0 }),
            };
            let d = j.direction;
            assert!(d[axis].abs() < 0.01, "{:?} runs along {d:?}", j.kind);
            for s in geo.samples_of(j) {
                assert!((s.centre[axis] - centre).abs() < 0.25, "{:?} {s:?}", j.kind);
                assert!((s.width_mm - 12.0).abs() < 0.4, "{:?} {s:?}", j.kind);
                assert!((s.recess_mm.unwrap() - RECESS).abs() < 0.1, "{:?} {s:?}", j.kind);
                let [lo, hi] = s.corridor.unwrap();
                // The corridor keeps at least the margin from the true edges.
                assert!(lo[axis] >= centre - 6.0 + cfg.safety_margin_mm - 0.05, "{s:?}");
                assert!(hi[axis] <= centre + 6.0 - cfg.safety_margin_mm + 0.05, "{s:?}");
                assert!(lo[axis] < hi[axis]);
            }
        }
    }

    #[test]
    fn a_margin_wider_than_half_the_joint_leaves_no_corridor() {
        let (mask, depth) = scene();
        let geo =
            extract(&mask, &depth, &GeometryConfig { safety_margin_mm: 6.5, ..GeometryConfig::default() });
        assert!(!geo.samples.is_empty());
        assert!(geo.samples.iter().all(|s| s.corridor.is_none()));
    }

    #[test]
    fn no_depth_no_geometry_and_no_depth_in_the_joint_no_recess() {
        let (mask, depth) = scene();
        let geo = extract(&mask, &vec![0; depth.len()], &GeometryConfig::default());
        assert!(geo.faces.is_empty() && geo.joints.is_empty() && geo.samples.is_empty(), "{geo:?}");
        // Depth on the faces only: joints, but none of them with a recess.
        let faces_only: Vec<u16> =
            depth.iter().zip(&mask).map(|(&d, &m)| if m == 1 { d } else { 0 }).collect();
        let geo = extract(&mask, &faces_only, &GeometryConfig::default());
        assert!(!geo.samples.is_empty());
        assert!(geo.samples.iter().all(|s| s.recess_mm.is_none()));
        assert_eq!(geo.median_recess_mm(), None);
    }

    #[test]
    fn an_all_brick_or_all_mortar_frame_has_no_joints() {
        let depth = vec![2000u16; (W * H) as usize];
        for v in [0u8, 1] {
            let geo = extract(&vec![v; depth.len()], &depth, &GeometryConfig::default());
            assert!(geo.joints.is_empty() && geo.samples.is_empty());
            assert_eq!(geo.faces.len(), v as usize);
        }
    }

    #[test]
    fn bad_input_is_refused_naming_what() {
        let (mask, depth) = scene();
        let mut ws = GeometryWorkspace::new();
        let mut geo = WallGeometry::default();
        let cfg = GeometryConfig::default();
        let e = ws.extract(&cfg, &mask[1..], &depth, 100.0, &intr(), &mut geo).unwrap_err();
        assert!(e.to_string().contains("the mask has 76799 values"), "{e}");
        let e = ws.extract(&cfg, &mask, &depth[..10], 100.0, &intr(), &mut geo).unwrap_err();
        assert!(e.to_string().contains("the depth has 10 values"), "{e}");
        let mut bad = mask.clone();
        bad[3 * W as usize + 7] = 255;
        let e = ws.extract(&cfg, &bad, &depth, 100.0, &intr(), &mut geo).unwrap_err();
        assert_eq!(e, GeometryError::NonBinary { x: 7, y: 3, value: 255 });
        for bad in [
            GeometryConfig { safety_margin_mm: f32::NAN, ..cfg },
            GeometryConfig { max_joint_mm: 0.0, ..cfg },
            GeometryConfig { step_px: 0, ..cfg },
            GeometryConfig { min_samples: 1, ..cfg },
            GeometryConfig { arris_radius_mm: -1.0, ..cfg },
        ] {
            assert!(matches!(
                ws.extract(&bad, &mask, &depth, 100.0, &intr(), &mut geo),
                Err(GeometryError::Config { .. })
            ));
        }
    }

    #[test]
    fn the_arris_overhang_is_nothing_head_on_and_grows_with_the_angle() {
        assert_eq!(arris_overhang(2.5, 0.0), 0.0);
        let mut last = 0.0;
        for k in 1..10 {
            let o = arris_overhang(2.5, k as f32 * 0.07);
            assert!(o > last && o < 2.5, "{k}: {o}");
            last = o;
        }
        // 30 degrees: 1 - cos + (1 - sin) tan = 0.134 + 0.289.
        assert!((arris_overhang(1.0, 30f32.to_radians().tan()) - 0.4226).abs() < 1e-3);
    }

    #[test]
    fn brown_conrady_rays_are_librealsenses_and_agree_with_synths_camera() {
        // rs2's 10 fixed-point iterations against synth's Newton inverse of the same polynomial,
        // inside the middle of the frame: with the paper's k3 = -0.58 the fixed point does not
        // converge towards the corners (a Brown-Conrady reading of those coefficients is not
        // what the D435 reports).
        let mut bc = crate::synth::color_intrinsics();
        bc.model = DistortionModel::BrownConrady;
        for (u, v) in [(300.0, 200.0), (421.0, 244.0), (560.0, 320.0), (200.5, 150.25)] {
            let a = pixel_ray(&bc, [u as f32, v as f32]);
            let b = crate::synth::camera::deproject(&bc, [u, v]);
            assert!(
                (a[0] as f64 - b[0]).abs() < 1e-4 && (a[1] as f64 - b[1]).abs() < 1e-4,
                "({u}, {v}): {a:?} {b:?}"
            );
        }
    }
}
