//! The wall: brick layout (bonds), per-brick geometry and the height field the cameras look at.
//!
//! Wall coordinates are millimetres: x to the right along the wall, y down, z *into* the wall
//! (away from the camera), so that with no tilt they coincide with a camera's axes
//! (librealsense point coordinates: x right, y down, z forward). The nominal brick face plane
//! is z = 0; a brick standing proud has a negative face z, recessed mortar a positive one.
//!
//! The surface is `min(brick surfaces, mortar surface)` in z, i.e. whatever is nearest the
//! camera. Each brick is a rounded box: its face (a slightly tilted, undulating plane), a
//! quarter-circle edge of radius `r` and vertical sides (z = +inf outside its footprint, so a
//! ray that passes the edge meets the side). The mortar is a field recessed 2-10 mm, raked
//! (flat) or concave (tooled: shallower where it meets the brick). The ground truth is which of
//! the two is nearer at the point where a ray meets the surface: brick sides and chips count
//! as brick, as they are brick material the milling tool must not touch.
//!
//! Brick sizes: a UK/EU stretcher face is 215 x 65 mm; the face named for this project (paper,
//! "Brick visible face 54 x 228 mm") is 228 x 54 mm, and a header is 102.5 mm wide (the brief).
//! Every brick's edges are jittered independently so joints vary around their nominal width.

use super::noise::{byte, floor_i, hash2, mix, sbyte, value2, value2_d};
use super::{Bond, JointProfile, Scenario};

/// Stretcher face length, from the paper (228 x 54 mm visible face).
pub const STRETCHER_MM: f64 = 228.0;
/// Header face length (the brief: headers are 102.5 mm wide).
pub const HEADER_MM: f64 = 102.5;
/// Brick face height, from the paper.
pub const BRICK_HEIGHT_MM: f64 = 54.0;
/// Width of the band along a brick edge where chips can occur (mm): chips on real walls are a
/// few millimetres deep into the face.
const CHIP_BAND_MM: f64 = 5.0;
/// Up to this distance from a brick, [`Surf::e_out`] is exact: the raked fillet (1.2 mm) and
/// the texture's corner grime (1.5 mm) read no farther.
pub const E_OUT_EXACT_MM: f64 = 1.5;

/// One brick's geometry and identity, all derived from a hash of (wall seed, course, index).
#[derive(Debug, Clone, Copy)]
pub struct Brick {
    /// Hash identity; colour and texture draw from it.
    pub key: u64,
    /// Centre of the footprint.
    pub cx: f64,
    pub cy: f64,
    /// Half width and half height of the footprint.
    pub hx: f64,
    pub hy: f64,
    /// Sine and cosine of the in-plane skew angle.
    pub sin: f64,
    pub cos: f64,
    /// Face z at the centre (negative: proud of the wall plane).
    pub face_z: f64,
    /// Face slope in z per mm along the brick's local x and y.
    pub tilt_x: f64,
    pub tilt_y: f64,
    /// Edge rounding radius.
    pub radius: f64,
    /// Chip threshold on the chip noise (1 = never chipped).
    pub chip_thr: f64,
    /// Depth of a full chip at the edge.
    pub chip_depth: f64,
    /// Bow (mm at the ends relative to the middle) and twist (mm at the corners) of the face.
    pub bow: f64,
    pub twist: f64,
    /// True for a header (102.5 mm) brick.
    pub header: bool,
}

impl Brick {
    /// Local coordinates of a wall point (rotated into the brick's frame).
    #[inline]
    pub fn local(&self, x: f64, y: f64) -> (f64, f64) {
        let dx = x - self.cx;
        let dy = y - self.cy;
        (self.cos * dx + self.sin * dy, -self.sin * dx + self.cos * dy)
    }

    /// Distance from a wall point to the footprint (0 inside).
    #[inline]
    pub fn outside_distance(&self, x: f64, y: f64) -> f64 {
        let (lx, ly) = self.local(x, y);
        let ox = (lx.abs() - self.hx).max(0.0);
        let oy = (ly.abs() - self.hy).max(0.0);
        (ox * ox + oy * oy).sqrt()
    }
}

/// Which joints [`Wall::joint_truth`] looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TruthKind {
    /// Between courses.
    Bed,
    /// Between the bricks of a course.
    Head,
}

/// The true joint nearest a wall point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTruth {
    /// Distance of the point from the joint's centre line, across the joint, mm (the centre line
    /// is midway between the two bricks' footprint edges).
    pub offset_mm: f64,
    /// Footprint edge to footprint edge across the joint, mm.
    pub width_mm: f64,
    /// Mortar surface behind the mean of the two bricks' face planes (face z and tilt, without
    /// bow and twist), at the centre line, mm; `None` where a brick covers the centre line.
    pub recess_mm: Option<f64>,
    /// The centre-line point the recess was taken at (wall x, y), mm.
    pub centre: [f64; 2],
}

/// The face plane of brick `b` at wall point (x, y): its face z and tilt, extended.
pub fn face_plane_z(b: &Brick, x: f64, y: f64) -> f64 {
    let (lx, ly) = b.local(x, y);
    b.face_z + b.tilt_x * lx + b.tilt_y * ly
}

/// What a point of the surface is.
#[derive(Debug, Clone, Copy)]
pub struct Surf {
    /// Surface z (mm, into the wall).
    pub z: f64,
    /// True when the nearest surface is brick.
    pub is_brick: bool,
    /// The brick whose slot holds the point (the brick hit when `is_brick`).
    pub brick: Brick,
    /// Local coordinates in that brick.
    pub lx: f64,
    pub ly: f64,
    /// Distance inside the brick's footprint from its nearest edge (negative: outside).
    pub d_in: f64,
    /// Distance from the point to the nearest brick footprint (0 on a brick). Exact up to
    /// [`E_OUT_EXACT_MM`]; beyond it, in raked joints, it may be the distance to the slot's own
    /// brick when a neighbour is nearer (both are then farther than that).
    pub e_out: f64,
    /// How chipped the point is (0..1), for texture.
    pub chip: f64,
    /// Radius (mm, in the wall plane) of a disc around the point on which the surface has no
    /// jump (no brick side): inside a footprint the distance to its outline, in a joint the
    /// distance to the nearest outline that could lie there. The ray caster may step that far
    /// sideways.
    pub room: f64,
}

/// The procedural wall of one scenario and seed.
#[derive(Debug, Clone)]
pub struct Wall {
    bond: Bond,
    profile: JointProfile,
    joint: f64,
    jitter: f64,
    pitch: f64,
    inv_pitch: f64,
    /// Course periods (stretchers, headers, stretcher + header) and their reciprocals.
    period_s: (f64, f64),
    period_h: (f64, f64),
    period_sh: (f64, f64),
    recess: (f64, f64),
    proud: f64,
    skew: f64,
    radius: (f64, f64),
    chipping: f64,
    s_brick: u64,
    s_chip: u64,
    s_recess: u64,
    s_und: u64,
    s_rough: u64,
    s_pit: u64,
    s_sand: u64,
    /// Largest possible height above the wall plane (most negative z), with margin.
    pub z_top: f64,
    /// Deepest possible surface, with margin.
    pub z_bottom: f64,
    /// Bricks of the area a frame looks at, precomputed by [`Wall::prepare`] (a cache: the
    /// values are exactly what [`Wall::brick`] computes).
    table: BrickTable,
}

/// Bricks of a block of courses, indexed by (course - c0, index - first index of the course).
#[derive(Debug, Clone, Default)]
struct BrickTable {
    c0: i64,
    courses: Vec<(i64, Vec<Brick>)>,
}

impl Wall {
    pub fn new(sc: &Scenario, seed: u64) -> Wall {
        use super::noise::derive;
        let joint = sc.joint_mm;
        Wall {
            bond: sc.bond,
            profile: sc.joint_profile,
            joint,
            jitter: sc.joint_jitter_mm,
            pitch: BRICK_HEIGHT_MM + joint,
            inv_pitch: 1.0 / (BRICK_HEIGHT_MM + joint),
            period_s: (STRETCHER_MM + joint, 1.0 / (STRETCHER_MM + joint)),
            period_h: (HEADER_MM + joint, 1.0 / (HEADER_MM + joint)),
            period_sh: (
                STRETCHER_MM + HEADER_MM + 2.0 * joint,
                1.0 / (STRETCHER_MM + HEADER_MM + 2.0 * joint),
            ),
            recess: sc.recess_mm,
            proud: sc.proud_mm,
            skew: super::detmath::rad(sc.skew_deg),
            radius: sc.edge_radius_mm,
            chipping: sc.chipping,
            s_brick: derive(seed, "brick"),
            s_chip: derive(seed, "chip"),
            s_recess: derive(seed, "recess"),
            s_und: derive(seed, "undulation"),
            s_rough: derive(seed, "roughness"),
            s_pit: derive(seed, "pits"),
            s_sand: derive(seed, "sand"),
            // Face: proud + 0.3 mm jitter + tilt (0.0025 * 114 + 0.006 * 27 mm) + bow 0.2 +
            // twist 0.2, plus 1 mm of margin.
            z_top: -(sc.proud_mm + 0.3 + 0.45 + 0.2 + 0.2 + 1.0),
            // Mortar: recess max + sand relief 0.13, plus margin.
            z_bottom: sc.recess_mm.1 + 1.5,
            table: BrickTable::default(),
        }
    }

    /// Precomputes the bricks of the wall rectangle [x0, x1] x [y0, y1] (mm), so that lookups
    /// inside it cost an index instead of a hash. Lookups outside still work, uncached.
    pub fn prepare(&mut self, x0: f64, x1: f64, y0: f64, y1: f64) {
        let mut table = BrickTable { c0: self.course_of(y0) - 1, courses: Vec::new() };
        for course in table.c0..=self.course_of(y1) + 1 {
            let (i0, _, _, _) = self.slot(course, x0 - STRETCHER_MM);
            let (i1, _, _, _) = self.slot(course, x1 + STRETCHER_MM);
            let mut row = Vec::with_capacity((i1 - i0 + 1).max(0) as usize);
            let mut x = x0 - STRETCHER_MM;
            let mut next = i0;
            // Walk the slots left to right; each slot is at least a header wide.
            while next <= i1 {
                let (idx, start, len, header) = self.slot(course, x);
                if idx == next {
                    row.push(self.brick(course, idx, start, len, header));
                    next += 1;
                }
                x = start + len + self.joint / 2.0 + 1e-6;
            }
            table.courses.push((i0, row));
        }
        self.table = table;
    }

    /// The brick in slot (course, index), from the table when it is there.
    #[inline]
    fn brick_cached(&self, course: i64, idx: i64, start: f64, len: f64, header: bool) -> Brick {
        let c = course - self.table.c0;
        if c >= 0 && (c as usize) < self.table.courses.len() {
            let (i0, row) = &self.table.courses[c as usize];
            let k = idx - i0;
            if k >= 0 && (k as usize) < row.len() {
                return row[k as usize];
            }
        }
        self.brick(course, idx, start, len, header)
    }

    /// The unit lengths of one course and its horizontal shift (mm).
    fn course_layout(&self, course: i64) -> (&'static [f64], f64) {
        const S: &[f64] = &[STRETCHER_MM];
        const H: &[f64] = &[HEADER_MM];
        const SH: &[f64] = &[STRETCHER_MM, HEADER_MM];
        let j = self.joint;
        let odd = course.rem_euclid(2) == 1;
        match self.bond {
            Bond::Running => (S, if odd { (STRETCHER_MM + j) / 2.0 } else { 0.0 }),
            Bond::Stack => (S, 0.0),
            // Flemish: stretcher and header alternate in every course; each header sits centred
            // on the stretcher below, i.e. the course is shifted by half the S+H module.
            Bond::Flemish => (SH, if odd { (STRETCHER_MM + HEADER_MM + 2.0 * j) / 2.0 } else { 0.0 }),
            // English: stretcher courses and header courses alternate; headers are centred on
            // stretcher centres and joints.
            Bond::English => {
                if odd {
                    (H, (STRETCHER_MM - HEADER_MM) / 2.0)
                } else {
                    (S, 0.0)
                }
            }
        }
    }

    /// Course index of a y coordinate (slots include half of each bed joint).
    #[inline]
    fn course_of(&self, y: f64) -> i64 {
        floor_i((y + self.joint / 2.0) * self.inv_pitch)
    }

    /// The slot of `x` in `course`: (brick index in the course, nominal start x, length).
    #[inline]
    fn slot(&self, course: i64, x: f64) -> (i64, f64, f64, bool) {
        let (units, shift) = self.course_layout(course);
        let j = self.joint;
        let (period, inv_period) = if units.len() == 1 {
            if units[0] == STRETCHER_MM { self.period_s } else { self.period_h }
        } else {
            self.period_sh
        };
        let xs = x - shift + j / 2.0;
        let m = floor_i(xs * inv_period) as f64;
        let mut r = xs - m * period;
        let mut c = 0.0;
        let n = units.len();
        for (k, &u) in units.iter().enumerate() {
            if r < u + j || k == n - 1 {
                let idx = m as i64 * n as i64 + k as i64;
                return (idx, shift + m * period + c, u, u < STRETCHER_MM);
            }
            r -= u + j;
            c += u + j;
        }
        unreachable!("a course has at least one unit")
    }

    /// The brick in slot (course, index).
    fn brick(&self, course: i64, idx: i64, start: f64, len: f64, header: bool) -> Brick {
        let h1 = hash2(self.s_brick, course, idx);
        let h2 = mix(h1 ^ 0x5bd1_e995_5bd1_e995);
        let jx = self.jitter;
        let x0 = start + jx * sbyte(h1, 0);
        let x1 = start + len + jx * sbyte(h1, 1);
        let y0 = course as f64 * self.pitch + 0.6 * jx * sbyte(h1, 2);
        let y1 = course as f64 * self.pitch + BRICK_HEIGHT_MM + 0.6 * jx * sbyte(h1, 3);
        // Small angles: sin(a) = a to 1e-6 relative at under a degree.
        let s = self.skew * sbyte(h1, 4);
        let proud = byte(h1, 5);
        Brick {
            key: h2,
            cx: 0.5 * (x0 + x1),
            cy: 0.5 * (y0 + y1),
            hx: 0.5 * (x1 - x0),
            hy: 0.5 * (y1 - y0),
            sin: s,
            cos: (1.0 - s * s).sqrt(),
            face_z: -self.proud * proud * proud + 0.3 * sbyte(h1, 6),
            tilt_x: 0.0025 * sbyte(h1, 7),
            tilt_y: 0.006 * sbyte(h2, 0),
            radius: self.radius.0 + (self.radius.1 - self.radius.0) * byte(h2, 1),
            chip_thr: 1.0 - self.chipping * (0.3 + 0.4 * byte(h2, 2)),
            chip_depth: 1.2 + 3.0 * byte(h2, 3),
            bow: 0.3 * sbyte(h2, 4),
            twist: 0.2 * sbyte(h2, 5),
            header,
        }
    }

    /// Brick surface z at (x, y) (+inf off the footprint), with local coordinates, the inside
    /// distance and the chip amount. Coarse relief only; [`Wall::fine_relief`] adds the rest.
    #[inline]
    fn brick_height(&self, b: &Brick, x: f64, y: f64) -> (f64, f64, f64, f64, f64) {
        let (lx, ly) = b.local(x, y);
        let ex = b.hx - lx.abs();
        let ey = b.hy - ly.abs();
        if ex < -1.0 || ey < -1.0 {
            return (f64::INFINITY, lx, ly, ex.min(ey), 0.0);
        }
        // Arrises are not ruled lines: the outline wanders by +-0.6 mm over ~6 mm.
        let wander = if ex < 4.0 || ey < 4.0 {
            1.2 * (value2(self.s_und ^ 0x55, x * (1.0 / 6.0), y * (1.0 / 6.0)) - 0.5)
        } else {
            0.0
        };
        let (ex, ey) = (ex + wander, ey + wander);
        let r = b.radius;
        // Distance to the rounded outline: inside the corner squares it is measured to the
        // corner arc, so corners are rounded in plan as well as in section.
        let d = if ex < r && ey < r {
            r - ((r - ex) * (r - ex) + (r - ey) * (r - ey)).sqrt()
        } else {
            ex.min(ey)
        };
        if d < 0.0 {
            return (f64::INFINITY, lx, ly, d, 0.0);
        }
        // Face: tilt plus bow and twist (fired bricks are not flat to better than ~0.3 mm).
        let (u, v) = (lx / b.hx, ly / b.hy);
        let mut z = b.face_z + b.tilt_x * lx + b.tilt_y * ly + b.bow * (u * u - 0.33) + b.twist * u * v;
        if d < r {
            let t = r - d;
            z += r - (r * r - t * t).max(0.0).sqrt();
        }
        let mut chip = 0.0;
        if d < CHIP_BAND_MM && b.chip_thr < 1.0 {
            let c = value2(self.s_chip, x * (1.0 / 2.6), y * (1.0 / 2.6));
            // A gentle ramp (full chip 0.4 above the threshold, i.e. over about a millimetre):
            // steeper ramps leave sub-millimetre slivers of rim between chips.
            chip = ((c - b.chip_thr) * 2.5).clamp(0.0, 1.0);
            if chip > 0.0 {
                let w = 1.0 - d / CHIP_BAND_MM;
                z += chip * b.chip_depth * w * w.sqrt();
            }
        }
        (z, lx, ly, d, chip)
    }

    /// Shallowest z any mortar can have (concave profile at its shallowest, minus relief).
    #[inline]
    fn mortar_floor(&self) -> f64 {
        let r = self.recess.0;
        r - (0.45 * r).min(2.5) - 0.8 - 0.15
    }

    /// Mortar surface z at (x, y), `e` mm from the nearest brick footprint (coarse relief).
    #[inline]
    fn mortar_height(&self, x: f64, y: f64, e: f64) -> f64 {
        let (rmin, rmax) = self.recess;
        let depth = rmin + (rmax - rmin) * value2(self.s_recess, x * (1.0 / 60.0), y * (1.0 / 60.0));
        let z = match self.profile {
            // Raked: flat at the raked depth, with a small fillet where mortar clings to the brick.
            JointProfile::Raked => depth - 0.8 * (1.0 - e / 1.2).max(0.0),
            // Concave (tooled): deepest mid-joint, up to 2.5 mm shallower at the brick.
            JointProfile::Concave => {
                let t = (e / (0.5 * self.joint)).min(1.0);
                depth - (0.45 * depth).min(2.5) * (1.0 - t) * (1.0 - t)
            }
        };
        // Coarse sand relief (mortar is rough at the 1 mm scale). Voids are fine relief: their
        // walls are steep, and the coarse field must stay free of jumps off the brick sides.
        z + 0.25 * (value2(self.s_sand, x * (1.0 / 1.6), y * (1.0 / 1.6)) - 0.5)
    }

    /// Sub-millimetre relief on top of the coarse surface `s` at (x, y) and its gradient
    /// (dz/dx, dz/dy): brick roughness, pores and broken clay in chips, or fine sand grains.
    /// Used only for shading.
    #[inline]
    pub fn fine_relief(&self, x: f64, y: f64, s: &Surf) -> (f64, f64, f64) {
        // Each term: amplitude x (noise at scale 1/k - 0.5), gradient amplitude x k x dnoise.
        let term = |seed: u64, amp: f64, k: f64| {
            let (v, dx, dy) = value2_d(seed, x * k, y * k);
            (amp * (v - 0.5), amp * k * dx, amp * k * dy)
        };
        if s.is_brick {
            let (a, ax, ay) = term(self.s_rough, 0.25, 1.0 / 0.9);
            let (b, bx, by) = term(self.s_rough ^ 2, 0.12, 1.0 / 0.4);
            let (mut z, mut gx, mut gy) = (a + b, ax + bx, ay + by);
            // Pits: 0.25 mm deep where the pit noise is in its top tail (smoothstep 0.86..0.97).
            let k = 1.0 / 0.45;
            let (p, px, py) = value2_d(self.s_pit, x * k, y * k);
            let t = ((p - 0.86) / 0.11).clamp(0.0, 1.0);
            z += 0.25 * t * t * (3.0 - 2.0 * t);
            let dt = if t > 0.0 && t < 1.0 { 0.25 * 6.0 * t * (1.0 - t) / 0.11 * k } else { 0.0 };
            gx += dt * px;
            gy += dt * py;
            if s.chip > 0.0 {
                let (c, cx, cy) = term(self.s_rough ^ 1, 0.5 * s.chip, 1.5);
                z += c;
                gx += cx;
                gy += cy;
            }
            (z, gx, gy)
        } else {
            let (z, gx, gy) = term(self.s_sand ^ 7, 0.2, 1.0 / 0.45);
            // Voids: air pockets and washed-out sand, 1-2 mm across, up to 1 mm deep.
            let (v, vx, vy) = super::noise::spots_d(self.s_pit ^ 9, x, y, 3.0, 0.25, 0.3);
            (z + 1.0 * v, gx + vx, gy + vy)
        }
    }

    /// Coarse height near a surface point of the same material: for a brick its own rounded
    /// box (no lookup), for mortar the full surface.
    #[inline]
    pub fn coarse_near(&self, s: &Surf, x: f64, y: f64) -> f64 {
        if s.is_brick {
            let h = self.brick_height(&s.brick, x, y).0;
            if h.is_finite() {
                return h;
            }
        }
        self.height(x, y)
    }

    /// The true joint of `kind` nearest the wall point (x, y): where its centre line runs, how
    /// wide it is and how deep its mortar lies behind its bricks' faces (see [`JointTruth`]).
    pub fn joint_truth(&self, kind: TruthKind, x: f64, y: f64) -> JointTruth {
        let course = self.course_of(y);
        let brick_at = |course: i64, x: f64| {
            let (idx, start, len, header) = self.slot(course, x);
            (self.brick_cached(course, idx, start, len, header), start, len)
        };
        // Each candidate: (signed offset of the point from the centre line, the width, the
        // bricks either side, the centre point).
        let mut best: Option<(f64, f64, Brick, Brick, [f64; 2])> = None;
        let mut consider = |offset: f64, width: f64, a: Brick, b: Brick, c: [f64; 2]| {
            if best.is_none_or(|(o, ..)| offset.abs() < o.abs()) {
                best = Some((offset, width, a, b, c));
            }
        };
        match kind {
            TruthKind::Bed => {
                for c in [course - 1, course] {
                    let (a, _, _) = brick_at(c, x);
                    let (b, _, _) = brick_at(c + 1, x);
                    // Edge lines of a brick rotated by asin(sin): local y = +-hy.
                    let bottom_a = a.cy + (a.hy + a.sin * (x - a.cx)) / a.cos;
                    let top_b = b.cy + (-b.hy + b.sin * (x - b.cx)) / b.cos;
                    let centre = 0.5 * (bottom_a + top_b);
                    let slope = 0.5 * (a.sin / a.cos + b.sin / b.cos);
                    let cos = 1.0 / (1.0 + slope * slope).sqrt();
                    consider((y - centre) * cos, (top_b - bottom_a) * cos, a, b, [x, centre]);
                }
            }
            TruthKind::Head => {
                let (s, start, len) = brick_at(course, x);
                let (l, _, _) = brick_at(course, start - 0.5 * self.joint - 1e-6);
                let (r, _, _) = brick_at(course, start + len + 0.5 * self.joint + 1e-6);
                // Edge lines: local x = +-hx.
                let right = |b: &Brick| b.cx + (b.hx - b.sin * (y - b.cy)) / b.cos;
                let left = |b: &Brick| b.cx + (-b.hx - b.sin * (y - b.cy)) / b.cos;
                for (a, b) in [(l, s), (s, r)] {
                    let (ea, eb) = (right(&a), left(&b));
                    let centre = 0.5 * (ea + eb);
                    let slope = 0.5 * (a.sin / a.cos + b.sin / b.cos);
                    let cos = 1.0 / (1.0 + slope * slope).sqrt();
                    consider((x - centre) * cos, (eb - ea) * cos, a, b, [centre, y]);
                }
            }
        }
        let (offset_mm, width_mm, a, b, [cx, cy]) = best.expect("two candidates were considered");
        let surf = self.surface(cx, cy);
        let face = 0.5 * (face_plane_z(&a, cx, cy) + face_plane_z(&b, cx, cy));
        JointTruth {
            offset_mm,
            width_mm,
            recess_mm: if surf.is_brick { None } else { Some(surf.z - face) },
            centre: [cx, cy],
        }
    }

    /// The coarse surface at (x, y): what the ray caster and the ground truth use.
    #[inline]
    pub fn surface(&self, x: f64, y: f64) -> Surf {
        self.surface_impl(x, y, false)
    }

    /// [`Wall::surface`], optionally always measuring the distance to the neighbouring bricks
    /// (the plain reference of the skip below, for tests).
    fn surface_impl(&self, x: f64, y: f64, always_neighbours: bool) -> Surf {
        let course = self.course_of(y);
        let (idx, start, len, header) = self.slot(course, x);
        let b = self.brick_cached(course, idx, start, len, header);
        let (hb, lx, ly, d_in, chip) = self.brick_height(&b, x, y);
        let brick =
            Surf { z: hb, is_brick: true, brick: b, lx, ly, d_in, e_out: 0.0, chip, room: d_in.max(0.0) };
        if hb < self.mortar_floor() {
            // No mortar can be nearer than this brick point: skip the mortar field.
            return brick;
        }
        let mut e = b.outside_distance(x, y);
        // Room in a joint: other bricks lie in their own slots, this one outside its rectangle
        // (its outline wanders up to 0.6 mm past the rectangle; 0.7 keeps a margin).
        let j2 = self.joint / 2.0;
        let top = course as f64 * self.pitch;
        let d_slot = (x - (start - j2))
            .min(start + len + j2 - x)
            .min(y - (top - j2))
            .min(top + BRICK_HEIGHT_MM + j2 - y);
        let room = (e.min(d_slot) - 0.7).max(0.0);
        // Two neighbouring footprints are at least `sep` apart (joint minus both jitters minus
        // what skew can swing a corner), so a neighbour is at least `sep - e` away: when that cannot beat
        // `e`, or (raked joints) neither distance is below what anything reads of `e_out` (the
        // 1.2 mm fillet, the texture's 1.5 mm corner grime), skip the lookups.
        let reach = (0.5 * (STRETCHER_MM + BRICK_HEIGHT_MM) + 4.0) * self.skew;
        let sep = self.joint - 2.0 * self.jitter - 2.0 * reach - 0.1;
        let skip = match self.profile {
            JointProfile::Concave => sep - e >= e,
            JointProfile::Raked => sep - e >= e || (e >= E_OUT_EXACT_MM && sep - e >= E_OUT_EXACT_MM),
        };
        if e > 0.0 && (always_neighbours || !skip) {
            // In a joint: the nearest brick may be the neighbour across it. Bricks never leave
            // their slots (jitter + skew < half a joint), so only distances need the neighbours.
            let mid_x = start + 0.5 * len;
            let n_idx = if x < mid_x { idx - 1 } else { idx + 1 };
            let nx = if x < mid_x { start - j2 - 1e-6 } else { start + len + j2 + 1e-6 };
            let (i2, s2, l2, h2) = self.slot(course, nx);
            debug_assert_eq!(i2, n_idx);
            e = e.min(self.brick_cached(course, i2, s2, l2, h2).outside_distance(x, y));
            let mid_y = course as f64 * self.pitch + 0.5 * BRICK_HEIGHT_MM;
            let c2 = if y < mid_y { course - 1 } else { course + 1 };
            let (i3, s3, l3, h3) = self.slot(c2, x);
            e = e.min(self.brick_cached(c2, i3, s3, l3, h3).outside_distance(x, y));
        }
        let hm = self.mortar_height(x, y, e);
        if hb <= hm { brick } else { Surf { z: hm, is_brick: false, e_out: e, chip: 0.0, room, ..brick } }
    }

    /// Coarse surface z only.
    #[inline]
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.surface(x, y).z
    }

    /// Casts a ray `o + t d` (wall mm, `d.z > 0`) at the coarse surface and returns the hit
    /// and the surface there.
    ///
    /// Marches in z from [`Wall::z_top`]. The step is 0.9 / (1 + 2.5 L) x the current gap
    /// to the surface below (`h(x, y) - z`; L = sideways mm per mm of z), at least 0.05 mm,
    /// at most 6 mm, and sideways at most the probe's [`Surf::room`] (0.5 mm at least).
    /// Where the surface rises towards the camera no faster than 2.5 mm per mm, such a step
    /// cannot pass through it; at a brick's side the ray lands inside the footprint, which
    /// counts as a hit (a brick is a column), so the bracket then holds the side wall; and no
    /// brick corner is clipped whole within one step. The bracket is bisected down to 0.06 mm
    /// and finished with a secant step on the gap (exact on a plane). A property test checks
    /// it against a uniform 0.01 mm march.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3]) -> ([f64; 3], Surf) {
        let inv = 1.0 / d[2];
        let sx = d[0] * inv;
        let sy = d[1] * inv;
        let at = |z: f64| [o[0] + sx * (z - o[2]), o[1] + sy * (z - o[2]), z];
        // Sideways, a step goes at most as far as the probe's `room` (no brick side within it),
        // and at least 0.5 mm: the smallest feature a ray could clip whole beyond that (the
        // rounded corner of a brick) is wider.
        let lateral = (sx * sx + sy * sy).sqrt();
        let inv_lateral = 1.0 / lateral.max(1e-9);
        // The surface rises towards the camera at most ~2.5 mm per mm sideways (chip walls,
        // the flanks of a rim between chips): a step of gap / (1 + 2.5 L) cannot pass it.
        let slope_guard = 0.9 / (1.0 + 2.5 * lateral);
        let probe = |z: f64| {
            let p = at(z);
            let s = self.surface(p[0], p[1]);
            (z - s.z, s)
        };
        let mut z0 = self.z_top;
        let (mut g0, mut s0) = probe(z0);
        debug_assert!(g0 < 0.0, "z_top must lie above all relief");
        if g0 >= 0.0 {
            return (at(z0), s0);
        }
        let mut z1;
        let (mut g1, mut s1);
        loop {
            let max_step = (s0.room.max(0.5) * inv_lateral).min(6.0);
            z1 = z0 + (-slope_guard * g0).clamp(0.05, max_step.max(0.05));
            if z1 >= self.z_bottom {
                let p = at(self.z_bottom);
                return (p, self.surface(p[0], p[1]));
            }
            (g1, s1) = probe(z1);
            if g1 >= 0.0 {
                break;
            }
            z0 = z1;
            g0 = g1;
            s0 = s1;
        }
        // Invariant: the gap is < 0 at z0 and >= 0 at z1.
        for _ in 0..8 {
            if z1 - z0 <= 0.06 {
                break;
            }
            let zm = 0.5 * (z0 + z1);
            let (g, s) = probe(zm);
            if g >= 0.0 {
                z1 = zm;
                g1 = g;
                s1 = s;
            } else {
                z0 = zm;
                g0 = g;
            }
        }
        // The surface description is the one at z1 (within 0.06 mm of the hit in z, and as
        // little sideways): what the hit point is made of.
        (at(z0 + (z1 - z0) * (-g0 / (g1 - g0)).clamp(0.0, 1.0)), s1)
    }

    /// Reference ray cast for tests: a uniform 0.01 mm march with no bisection.
    #[cfg(test)]
    pub fn cast_reference(&self, o: [f64; 3], d: [f64; 3]) -> [f64; 3] {
        let sx = d[0] / d[2];
        let sy = d[1] / d[2];
        let mut z = self.z_top;
        while z < self.z_bottom {
            let p = [o[0] + sx * (z - o[2]), o[1] + sy * (z - o[2]), z];
            if z >= self.height(p[0], p[1]) {
                return p;
            }
            z += 0.01;
        }
        [o[0] + sx * (z - o[2]), o[1] + sy * (z - o[2]), z]
    }

    /// Is the segment from a surface point `p` towards `eye` blocked by the surface?
    /// Used for the stereo occlusion of the right imager and for self-shadowing. Marches from
    /// `p` up to the top of the relief in `steps` steps; returns the largest amount (mm) by
    /// which the surface rises above the segment.
    pub fn blocked(&self, p: [f64; 3], towards: [f64; 3], steps: u32) -> f64 {
        // towards: a direction with negative z (back towards the camera side).
        if towards[2] >= 0.0 {
            return 0.0;
        }
        let t_end = (self.z_top - p[2]) / towards[2];
        let mut worst: f64 = 0.0;
        for k in 1..=steps {
            let t = t_end * k as f64 / steps as f64;
            let q = [p[0] + towards[0] * t, p[1] + towards[1] * t, p[2] + towards[2] * t];
            let h = self.height(q[0], q[1]);
            worst = worst.max(q[2] - h);
        }
        worst
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(name: &str) -> Wall {
        Wall::new(&Scenario::by_name(name).unwrap(), 42)
    }

    #[test]
    fn joint_truth_lies_between_the_bricks_the_surface_shows() {
        // Across each true joint: mortar on its centre line, brick just beyond its edges (but
        // where a crossing joint or a corner's rounding lies there: a head joint's points in
        // the bed joints' band, 27 % of a course with 20 mm joints); the recess within what the
        // scenario's mortar allows.
        for name in ["red-clean", "multicolor", "tilted", "thin-joints", "wide-joints"] {
            let w = wall(name);
            for kind in [TruthKind::Bed, TruthKind::Head] {
                let (mut beyond, mut brick) = (0, 0);
                for k in 0..200 {
                    let (x, y) = (37.0 + 13.7 * k as f64, 11.0 + 3.9 * k as f64);
                    let t = w.joint_truth(kind, x, y);
                    let [cx, cy] = t.centre;
                    assert!(w.joint_truth(kind, cx, cy).offset_mm.abs() < 1e-6, "{name} {kind:?} ({x}, {y})");
                    assert!(t.width_mm > 1.0, "{name} {kind:?} ({x}, {y}): {t:?}");
                    let at = |d: f64| match kind {
                        TruthKind::Bed => w.surface(cx, cy + d),
                        TruthKind::Head => w.surface(cx + d, cy),
                    };
                    assert!(!at(0.0).is_brick, "{name} {kind:?} ({cx}, {cy}): {t:?}");
                    // 0.8 mm beyond the edge: past the arrises' 0.6 mm wander.
                    for d in [-(0.5 * t.width_mm + 0.8), 0.5 * t.width_mm + 0.8] {
                        beyond += 1;
                        brick += at(d).is_brick as usize;
                    }
                    if let Some(r) = t.recess_mm {
                        let (lo, hi) = w.recess;
                        assert!(r > lo - 3.5 && r < hi + 2.5, "{name} {kind:?} ({cx}, {cy}): recess {r}");
                    }
                }
                assert!(
                    brick * 10 >= beyond * 6,
                    "{name} {kind:?}: {brick} of {beyond} points beyond the edges are brick"
                );
            }
        }
    }

    #[test]
    fn bricks_stay_in_their_slots() {
        // Jitter and skew must never push a brick across the joint centre, or the slot lookup
        // would miss parts of it.
        for name in super::super::SCENARIOS {
            let w = wall(name);
            for course in -5..5 {
                for k in 0..40 {
                    let x = -900.0 + k as f64 * 47.3;
                    let (idx, start, len, header) = w.slot(course, x);
                    let b = w.brick(course, idx, start, len, header);
                    let reach_x = b.hx + b.sin.abs() * b.hy;
                    let reach_y = b.hy + b.sin.abs() * b.hx;
                    assert!(b.cx - reach_x > start - w.joint / 2.0, "{name}");
                    assert!(b.cx + reach_x < start + len + w.joint / 2.0, "{name}");
                    let top = course as f64 * w.pitch;
                    assert!(b.cy - reach_y > top - w.joint / 2.0, "{name}");
                    assert!(b.cy + reach_y < top + BRICK_HEIGHT_MM + w.joint / 2.0, "{name}");
                    assert!(start - w.joint / 2.0 <= x && x < start + len + w.joint / 2.0 + 1e-9);
                }
            }
        }
    }

    #[test]
    fn mortar_is_recessed_and_bricks_are_near_the_plane() {
        let w = wall("red-clean");
        let (mut nb, mut nm) = (0, 0);
        for i in 0..200 {
            for j in 0..200 {
                let s = w.surface(i as f64 * 2.3, j as f64 * 1.7);
                assert!(s.z > w.z_top && s.z < w.z_bottom, "z {} outside the relief bounds", s.z);
                if s.is_brick {
                    nb += 1;
                    if s.d_in > 6.0 {
                        assert!(s.z < 1.0, "brick face at {}", s.z);
                    }
                } else {
                    nm += 1;
                    if s.e_out > 2.0 {
                        assert!(s.z > 1.5, "mortar only {} mm deep", s.z);
                    }
                }
            }
        }
        let share = nb as f64 / (nb + nm) as f64;
        assert!((0.72..0.9).contains(&share), "brick share {share}");
    }

    #[test]
    fn the_brick_table_is_only_a_cache() {
        for name in super::super::SCENARIOS {
            let plain = wall(name);
            let mut cached = wall(name);
            cached.prepare(-300.0, 400.0, -200.0, 250.0);
            for i in 0..300 {
                for j in 0..120 {
                    // Inside and outside the prepared rectangle.
                    let (x, y) = (-600.0 + i as f64 * 3.7, -400.0 + j as f64 * 7.1);
                    let a = plain.surface(x, y);
                    let b = cached.surface(x, y);
                    assert_eq!(a.z.to_bits(), b.z.to_bits(), "{name} at {x} {y}");
                    assert_eq!(a.is_brick, b.is_brick);
                    assert_eq!(a.brick.key, b.brick.key);
                }
            }
        }
    }

    #[test]
    fn skipping_neighbours_changes_nothing() {
        for name in super::super::SCENARIOS {
            let w = wall(name);
            for i in 0..400 {
                for j in 0..200 {
                    let (x, y) = (-300.0 + i as f64 * 1.37, -150.0 + j as f64 * 0.91);
                    let fast = w.surface_impl(x, y, false);
                    let full = w.surface_impl(x, y, true);
                    assert_eq!(fast.z.to_bits(), full.z.to_bits(), "{name} at {x} {y}");
                    let (ef, eu) = (fast.e_out.min(E_OUT_EXACT_MM), full.e_out.min(E_OUT_EXACT_MM));
                    assert_eq!(ef.to_bits(), eu.to_bits(), "{name} at {x} {y}");
                    assert!(
                        fast.e_out >= full.e_out,
                        "{name} at {x} {y}: the fast path's distance is too short"
                    );
                }
            }
        }
    }

    #[test]
    fn every_bond_repeats_correctly() {
        // Flemish: headers centred over the stretcher of the course below.
        let mut sc = Scenario::by_name("multicolor").unwrap();
        sc.bond = Bond::Flemish;
        sc.joint_jitter_mm = 0.0;
        sc.skew_deg = 0.0;
        let w = Wall::new(&sc, 1);
        let (_, s0, l0, h0) = w.slot(0, 100.0);
        assert!(!h0 && (l0 - STRETCHER_MM).abs() < 1e-9);
        let centre = s0 + l0 / 2.0;
        let (_, s1, l1, h1) = w.slot(1, centre);
        assert!(h1, "course 1 at the stretcher centre holds a header");
        assert!((s1 + l1 / 2.0 - centre).abs() < 1e-9);
    }

    /// The fast marcher (coarse steps + bisection) against a uniform 0.01 mm march: both land
    /// on the same spot, within 0.05 mm in z, or (a brick side, where z is steep) within 0.5 mm
    /// sideways. The one allowed miss: a grazing ray that cuts a sliver of brick rim under
    /// 0.5 mm long (the reference hit then lies within 0.5 mm of the outline), which the
    /// 0.5 mm minimum step may pass over.
    fn cast_agrees(which: usize, x: f64, y: f64, ax: f64, ay: f64) -> Result<(), String> {
        let w = wall(["tilted", "multicolor", "dirty-mortar"][which]);
        let o = [x, y, -180.0];
        let d = [ax, ay, 1.0];
        let (a, _) = w.cast(o, d);
        let b = w.cast_reference(o, d);
        let lateral = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let rb = w.surface(b[0], b[1]);
        let sliver = rb.is_brick && rb.d_in < 0.5;
        if lateral < 0.5 || (a[2] - b[2]).abs() < 0.05 || sliver {
            Ok(())
        } else {
            Err(format!("fast {a:?} reference {b:?}"))
        }
    }

    /// Rays the property test once caught clipping a brick corner (an oblique ray that the
    /// coarse step jumped over), kept as fixed cases.
    #[test]
    fn cast_regression_oblique_rays_at_brick_corners() {
        cast_agrees(0, 104.99335099682975, 107.34236876048853, 0.7291203332388592, -0.5871168110602204)
            .unwrap();
        cast_agrees(0, 381.96384599770255, -47.43954830226613, -0.7787498202341219, -0.1583645598412324)
            .unwrap();
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { failure_persistence: None, ..Default::default() })]
        #[test]
        fn cast_matches_reference(x in -500.0f64..500.0, y in -300.0f64..300.0,
                                  ax in -0.9f64..0.9, ay in -0.6f64..0.6, which in 0usize..3) {
            let r = cast_agrees(which, x, y, ax, ay);
            proptest::prop_assert!(r.is_ok(), "{}", r.unwrap_err());
        }
    }
}
