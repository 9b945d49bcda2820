//! The per-frame adaptive vote (issue 12, "structure"): a classifier that learns nothing in
//! advance and reads each frame on its own terms.
//!
//! The bundle's models and the UNet learned what brick and mortar look like on the walls they
//! were trained on; on a wall of other colours they can find no mortar at all. What every brick
//! wall in view has, whatever its colours, is two materials of which one forms a network of thin
//! lines between blobs of the other. So, per frame:
//!
//! 1. **Colours.** The frame is block-averaged to a working grid whose shorter side is at most
//!    [`AdaptiveConfig::working_side`] px, blurred 3x3 and converted to CIELAB (D65).
//! 2. **Clusters.** k-means (Lloyd) with [`AdaptiveConfig::clusters`] centres, started at the
//!    mean colours of equal-count lightness bands (deterministic: the same frame gives the same
//!    vote), on every second working pixel; then every working pixel goes to its nearest centre
//!    and a 3x3 majority filter takes out single-pixel speckle.
//! 3. **Candidates.** Every proper subset of the clusters is a candidate mortar. A candidate is a
//!    joint network when its share of the frame lies in
//!    [`AdaptiveConfig::min_mortar_share`]..[`AdaptiveConfig::max_mortar_share`], at least
//!    [`AdaptiveConfig::min_joint_share`] of it lies in components reaching across half the
//!    frame's width or height (the plausibility check's measure,
//!    [`crate::postprocess::plausible::JointRuns`]), and it is thin beside what it separates: the
//!    90th percentile of the mortar pixels' distance to the nearest brick pixel is at most
//!    [`AdaptiveConfig::max_thickness_ratio`] times the brick pixels' distance to the nearest
//!    mortar pixel.
//! 4. **The vote.** The candidate with the highest `joint_share * (1 - thickness ratio)` wins and
//!    is cast at frame size (each pixel takes its working cell's label). When no candidate is a
//!    joint network the vote **abstains**: it casts nothing and the fusion weighs the other
//!    models as if it were not configured. It never guesses.
//!
//! What it cannot do: tell two materials of one colour apart (painted walls, grey concrete
//! bricks in grey mortar), or find joints narrower than a working cell.

pub mod stage;

use serde::{Deserialize, Serialize};

use crate::frame::{MASK_BRICK, MASK_MORTAR};
use crate::postprocess::PostprocessError;
use crate::postprocess::plausible::JointRuns;

/// Most clusters: 2^4 - 2 = 14 candidates.
pub const MAX_CLUSTERS: usize = 4;

/// `[adaptive]` of the daemon's config.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptiveConfig {
    /// Colour clusters per frame, 2..=[`MAX_CLUSTERS`].
    #[serde(default = "default_clusters")]
    pub clusters: usize,
    /// Shorter side of the working grid, px (the frame is block-averaged down to it).
    #[serde(default = "default_working_side")]
    pub working_side: usize,
    /// Lloyd iterations at most (fewer when no centre moves).
    #[serde(default = "default_iterations")]
    pub iterations: usize,
    /// Fewest mortar pixels of a candidate, as a share of the frame.
    #[serde(default = "default_min_share")]
    pub min_mortar_share: f64,
    /// Most mortar pixels of a candidate, as a share of the frame.
    #[serde(default = "default_max_share")]
    pub max_mortar_share: f64,
    /// Least share of a candidate's mortar in components spanning half the view.
    #[serde(default = "default_joint_share")]
    pub min_joint_share: f64,
    /// Most the mortar's thickness may be, as a share of the brick's (both the 90th percentile
    /// of the distance to the other material).
    #[serde(default = "default_thickness_ratio")]
    pub max_thickness_ratio: f64,
    /// Least share of a candidate's mortar in bed joints ([`bed_joint_share`]).
    #[serde(default = "default_bed_share")]
    pub min_bed_share: f64,
    /// Tilts of the courses tried, -max..=max degrees in steps of one.
    #[serde(default = "default_tilt")]
    pub max_tilt_deg: u32,
    /// The vote's share of the fusion weight (the other models share the rest as they would
    /// without it); while it abstains they weigh as if it were not there.
    #[serde(default = "default_fusion_share")]
    pub fusion_share: f64,
}

fn default_clusters() -> usize {
    4
}
fn default_working_side() -> usize {
    240
}
fn default_iterations() -> usize {
    12
}
fn default_min_share() -> f64 {
    0.05
}
fn default_max_share() -> f64 {
    0.45
}
fn default_joint_share() -> f64 {
    0.6
}
fn default_thickness_ratio() -> f64 {
    0.5
}
fn default_bed_share() -> f64 {
    0.3
}
fn default_tilt() -> u32 {
    5
}
fn default_fusion_share() -> f64 {
    1.0 / 3.0
}

impl Default for AdaptiveConfig {
    fn default() -> Self {
        AdaptiveConfig {
            clusters: default_clusters(),
            working_side: default_working_side(),
            iterations: default_iterations(),
            min_mortar_share: default_min_share(),
            max_mortar_share: default_max_share(),
            min_joint_share: default_joint_share(),
            max_thickness_ratio: default_thickness_ratio(),
            min_bed_share: default_bed_share(),
            max_tilt_deg: default_tilt(),
            fusion_share: default_fusion_share(),
        }
    }
}

impl AdaptiveConfig {
    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<(), PostprocessError> {
        let bad = |what: &str, reason: String| PostprocessError::Config {
            what: format!("adaptive.{what}"),
            reason,
        };
        if !(2..=MAX_CLUSTERS).contains(&self.clusters) {
            return Err(bad("clusters", format!("{} is not in 2..={MAX_CLUSTERS}", self.clusters)));
        }
        if !(16..=2048).contains(&self.working_side) {
            return Err(bad("working_side", format!("{} px is not in 16..=2048", self.working_side)));
        }
        if self.iterations == 0 || self.iterations > 100 {
            return Err(bad("iterations", format!("{} is not in 1..=100", self.iterations)));
        }
        for (what, v) in [
            ("min_mortar_share", self.min_mortar_share),
            ("max_mortar_share", self.max_mortar_share),
            ("min_joint_share", self.min_joint_share),
            ("max_thickness_ratio", self.max_thickness_ratio),
            ("min_bed_share", self.min_bed_share),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(bad(what, format!("{v} is not a share in 0..=1")));
            }
        }
        if self.max_tilt_deg > 30 {
            return Err(bad("max_tilt_deg", format!("{} is not in 0..=30", self.max_tilt_deg)));
        }
        if self.min_mortar_share > self.max_mortar_share {
            return Err(bad(
                "min_mortar_share",
                format!("{} is above max_mortar_share {}", self.min_mortar_share, self.max_mortar_share),
            ));
        }
        if !(self.fusion_share.is_finite() && self.fusion_share > 0.0 && self.fusion_share < 1.0) {
            return Err(bad("fusion_share", format!("{} is not in 0 < share < 1", self.fusion_share)));
        }
        Ok(())
    }
}

/// What the vote made of a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// It voted: the clusters in `mortar` (bit i: cluster i) form the joint network.
    Voted { mortar: u32, share: f64, joint_share: f64, bed_share: f64, thickness_ratio: f64 },
    /// No candidate was a joint network: no vote.
    Abstained,
}

/// The vote with its reusable buffers.
#[derive(Debug, Clone)]
pub struct AdaptiveVote {
    config: AdaptiveConfig,
    lab: Vec<[f32; 3]>,
    blurred: Vec<[f32; 3]>,
    labels: Vec<u8>,
    smoothed: Vec<u8>,
    candidate: Vec<u8>,
    dist: Vec<u16>,
    rows: Vec<[u32; 2]>,
    runs: JointRuns,
}

/// sRGB value to linear light, 0..=1.
fn linear(v: u8) -> f32 {
    let c = f32::from(v) / 255.0;
    if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }
}

/// CIELAB's companding function.
fn lab_f(t: f32) -> f32 {
    const D: f32 = 6.0 / 29.0;
    if t > D * D * D { t.cbrt() } else { t / (3.0 * D * D) + 4.0 / 29.0 }
}

/// Linear RGB (0..=1) to CIELAB, D65 white.
fn lab_from_linear(r: f32, g: f32, b: f32) -> [f32; 3] {
    let x = (0.412_456_4 * r + 0.357_576_1 * g + 0.180_437_5 * b) / 0.950_47;
    let y = 0.212_672_9 * r + 0.715_152_2 * g + 0.072_175 * b;
    let z = (0.019_333_9 * r + 0.119_192 * g + 0.950_304_1 * b) / 1.088_83;
    let (fx, fy, fz) = (lab_f(x), lab_f(y), lab_f(z));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// The working grid for a `width` x `height` frame: block side and grid size.
pub fn working_grid(width: usize, height: usize, side: usize) -> (usize, usize, usize) {
    let step = width.min(height).div_ceil(side.max(1)).max(1);
    (step, width.div_ceil(step), height.div_ceil(step))
}

fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

fn nearest(p: &[f32; 3], centres: &[[f32; 3]]) -> u8 {
    let mut best = 0;
    let mut best_d = f32::INFINITY;
    for (i, c) in centres.iter().enumerate() {
        let d = dist2(p, c);
        if d < best_d {
            best_d = d;
            best = i;
        }
    }
    best as u8
}

impl AdaptiveVote {
    /// A vote with `config` (validated here).
    pub fn new(config: AdaptiveConfig) -> Result<AdaptiveVote, PostprocessError> {
        config.validate()?;
        Ok(AdaptiveVote {
            config,
            lab: Vec::new(),
            blurred: Vec::new(),
            labels: Vec::new(),
            smoothed: Vec::new(),
            candidate: Vec::new(),
            dist: Vec::new(),
            rows: Vec::new(),
            runs: JointRuns::default(),
        })
    }

    /// Its settings.
    pub fn config(&self) -> &AdaptiveConfig {
        &self.config
    }

    /// Reads the RGB8 frame `rgb` of `width` x `height` and writes its mask (1 brick, 0 mortar,
    /// frame size) into `out`: all brick when it abstains (it claims no mortar; the fusion
    /// leaves an abstaining vote out).
    pub fn run(&mut self, width: usize, height: usize, rgb: &[u8], out: &mut Vec<u8>) -> Verdict {
        assert_eq!(rgb.len(), width * height * 3, "adaptive vote: RGB size");
        let (step, gw, gh) = working_grid(width, height, self.config.working_side);
        self.fill_lab(width, height, rgb, step, gw, gh);
        self.blur(gw, gh);
        let centres = self.cluster();
        self.labels.clear();
        self.labels.extend(self.blurred.iter().map(|p| nearest(p, &centres)));
        majority_3x3(gw, gh, &self.labels, &mut self.smoothed);
        let verdict = self.judge(gw, gh, centres.len());
        out.clear();
        out.resize(width * height, MASK_BRICK);
        if let Verdict::Voted { mortar, .. } = verdict {
            for y in 0..height {
                let row = &self.smoothed[(y / step) * gw..(y / step + 1) * gw];
                for (x, o) in out[y * width..(y + 1) * width].iter_mut().enumerate() {
                    if mortar & (1 << row[x / step]) != 0 {
                        *o = MASK_MORTAR;
                    }
                }
            }
        }
        verdict
    }

    /// Block means of `rgb` on the working grid, in CIELAB (edge blocks average what they hold).
    fn fill_lab(&mut self, width: usize, height: usize, rgb: &[u8], step: usize, gw: usize, gh: usize) {
        let lin: [f32; 256] = std::array::from_fn(|v| linear(v as u8));
        let mut sums = vec![[0.0f32; 4]; gw * gh];
        for y in 0..height {
            let srow = &mut sums[(y / step) * gw..(y / step + 1) * gw];
            for x in 0..width {
                let i = (y * width + x) * 3;
                let s = &mut srow[x / step];
                s[0] += lin[rgb[i] as usize];
                s[1] += lin[rgb[i + 1] as usize];
                s[2] += lin[rgb[i + 2] as usize];
                s[3] += 1.0;
            }
        }
        self.lab.clear();
        self.lab.extend(sums.iter().map(|s| lab_from_linear(s[0] / s[3], s[1] / s[3], s[2] / s[3])));
    }

    /// 3x3 box mean of the working grid (the border averages the cells it has).
    fn blur(&mut self, gw: usize, gh: usize) {
        self.blurred.clear();
        self.blurred.resize(gw * gh, [0.0; 3]);
        for y in 0..gh {
            for x in 0..gw {
                let mut acc = [0.0f32; 3];
                let mut n = 0.0f32;
                for yy in y.saturating_sub(1)..(y + 2).min(gh) {
                    for xx in x.saturating_sub(1)..(x + 2).min(gw) {
                        let p = &self.lab[yy * gw + xx];
                        acc[0] += p[0];
                        acc[1] += p[1];
                        acc[2] += p[2];
                        n += 1.0;
                    }
                }
                self.blurred[y * gw + x] = [acc[0] / n, acc[1] / n, acc[2] / n];
            }
        }
    }

    /// k-means centres of every second working pixel, started at lightness bands' means.
    fn cluster(&self) -> Vec<[f32; 3]> {
        let k = self.config.clusters;
        let sample: Vec<[f32; 3]> = self.blurred.iter().step_by(2).copied().collect();
        let mut order: Vec<usize> = (0..sample.len()).collect();
        order.sort_by(|&a, &b| sample[a][0].total_cmp(&sample[b][0]).then(a.cmp(&b)));
        let mut centres: Vec<[f32; 3]> = (0..k)
            .map(|band| {
                let part = &order[band * order.len() / k..(band + 1) * order.len() / k];
                mean(part.iter().map(|&i| &sample[i]))
            })
            .collect();
        let mut assign = vec![u8::MAX; sample.len()];
        for _ in 0..self.config.iterations {
            let mut moved = false;
            for (a, p) in assign.iter_mut().zip(&sample) {
                let n = nearest(p, &centres);
                moved |= *a != n;
                *a = n;
            }
            if !moved {
                break;
            }
            for (c, centre) in centres.iter_mut().enumerate() {
                let members = sample.iter().zip(&assign).filter(|(_, a)| **a as usize == c).map(|(p, _)| p);
                let m = mean(members);
                // An empty cluster keeps its centre.
                if m.iter().all(|v| v.is_finite()) {
                    *centre = m;
                }
            }
        }
        centres
    }

    /// The best candidate that is a joint network, or abstention.
    fn judge(&mut self, gw: usize, gh: usize, k: usize) -> Verdict {
        let cells = (gw * gh) as f64;
        let mut best: Option<(f64, Verdict)> = None;
        for subset in 1u32..(1 << k) - 1 {
            self.candidate.clear();
            self.candidate.extend(
                self.smoothed.iter().map(|&l| if subset & (1 << l) != 0 { MASK_MORTAR } else { MASK_BRICK }),
            );
            let mortar = self.candidate.iter().filter(|&&m| m == MASK_MORTAR).count();
            let share = mortar as f64 / cells;
            if share < self.config.min_mortar_share || share > self.config.max_mortar_share {
                continue;
            }
            let joint_share = self.runs.joint_share(gw, gh, &self.candidate, 0.5);
            if joint_share < self.config.min_joint_share {
                continue;
            }
            let thick_mortar = p90_distance(gw, gh, &self.candidate, MASK_MORTAR, &mut self.dist);
            let thick_brick = p90_distance(gw, gh, &self.candidate, MASK_BRICK, &mut self.dist);
            let ratio = f64::from(thick_mortar) / f64::from(thick_brick.max(1));
            if ratio > self.config.max_thickness_ratio {
                continue;
            }
            let beds = bed_joint_share(gw, gh, &self.candidate, self.config.max_tilt_deg, &mut self.rows);
            if beds < self.config.min_bed_share {
                continue;
            }
            let score = joint_share * beds * (1.0 - ratio);
            if best.as_ref().is_none_or(|(s, _)| score > *s) {
                best = Some((
                    score,
                    Verdict::Voted {
                        mortar: subset,
                        share,
                        joint_share,
                        bed_share: beds,
                        thickness_ratio: ratio,
                    },
                ));
            }
        }
        best.map_or(Verdict::Abstained, |(_, v)| v)
    }
}

/// The share of `mask`'s mortar that lies in bed joints, at the best of the tilts
/// `-max_tilt_deg..=max_tilt_deg` (whole degrees): pixels binned into rows along the tilt, a
/// row at least 70 % mortar is a bed row, and the tilt counts only when the other rows are at
/// most a third mortar on average (the head joints between bed joints are short) and the runs of
/// bed rows are on average at most half as high as the runs between them. 0 without mortar.
pub fn bed_joint_share(
    width: usize,
    height: usize,
    mask: &[u8],
    max_tilt_deg: u32,
    rows: &mut Vec<[u32; 2]>,
) -> f64 {
    let total = mask.iter().filter(|&&m| m == MASK_MORTAR).count();
    if total == 0 {
        return 0.0;
    }
    let tilt = max_tilt_deg as i32;
    let mut best = 0.0f64;
    for deg in -tilt..=tilt {
        let slope = f64::from(deg).to_radians().tan();
        // Row of (x, y): y - x * slope, shifted so the smallest is 0.
        let reach = (width as f64 * slope.abs()).ceil() as usize;
        rows.clear();
        rows.resize(height + reach + 1, [0, 0]);
        for y in 0..height {
            for x in 0..width {
                let shift = x as f64 * slope;
                let r = (y as f64 - shift + if slope > 0.0 { reach as f64 } else { 0.0 }).round();
                let r = (r.max(0.0) as usize).min(rows.len() - 1);
                rows[r][0] += 1;
                rows[r][1] += u32::from(mask[y * width + x] == MASK_MORTAR);
            }
        }
        let (mut in_beds, mut other_pixels, mut other_mortar) = (0u64, 0u64, 0u64);
        // Runs of bed rows and of the rows between them (courses), in rows.
        let (mut bed_runs, mut bed_rows, mut course_runs, mut course_rows) = (0u32, 0u32, 0u32, 0u32);
        let mut previous = None;
        for &[n, m] in rows.iter().filter(|r| r[0] > 0) {
            let bed = 10 * m >= 7 * n;
            if bed {
                in_beds += u64::from(m);
                bed_rows += 1;
            } else {
                other_pixels += u64::from(n);
                other_mortar += u64::from(m);
                course_rows += 1;
            }
            if previous != Some(bed) {
                if bed { bed_runs += 1 } else { course_runs += 1 }
            }
            previous = Some(bed);
        }
        if bed_runs == 0 || 3 * other_mortar > other_pixels {
            continue;
        }
        // Bed joints are thin beside the courses they separate: a band of shade or a blob is
        // not (mean run heights).
        let bed_height = f64::from(bed_rows) / f64::from(bed_runs);
        let course_height = f64::from(course_rows) / f64::from(course_runs.max(1));
        if bed_height > 0.5 * course_height {
            continue;
        }
        best = best.max(in_beds as f64 / total as f64);
    }
    best
}

fn mean<'a>(points: impl Iterator<Item = &'a [f32; 3]>) -> [f32; 3] {
    let mut acc = [0.0f64; 3];
    let mut n = 0.0f64;
    for p in points {
        for c in 0..3 {
            acc[c] += f64::from(p[c]);
        }
        n += 1.0;
    }
    [(acc[0] / n) as f32, (acc[1] / n) as f32, (acc[2] / n) as f32]
}

/// Each cell takes the label most of its 3x3 neighbourhood has (ties: its own label, then the
/// lowest); the border counts the cells it has.
pub fn majority_3x3(width: usize, height: usize, labels: &[u8], out: &mut Vec<u8>) {
    out.clear();
    out.resize(width * height, 0);
    for y in 0..height {
        for x in 0..width {
            let mut counts = [0u8; MAX_CLUSTERS];
            for yy in y.saturating_sub(1)..(y + 2).min(height) {
                for xx in x.saturating_sub(1)..(x + 2).min(width) {
                    counts[labels[yy * width + xx] as usize] += 1;
                }
            }
            let own = labels[y * width + x];
            let mut best = own;
            for (l, &c) in counts.iter().enumerate() {
                if c > counts[best as usize] {
                    best = l as u8;
                }
            }
            out[y * width + x] = best;
        }
    }
}

/// The 90th percentile, over the pixels whose value is `of`, of the city-block distance to the
/// nearest pixel that is not (pixels beyond the frame's edge do not count as the other
/// material). 0 when no pixel is `of`; `u16::MAX` saturates when none is the other.
pub fn p90_distance(width: usize, height: usize, mask: &[u8], of: u8, dist: &mut Vec<u16>) -> u16 {
    const FAR: u16 = u16::MAX - 1;
    dist.clear();
    dist.extend(mask.iter().map(|&m| if m == of { FAR } else { 0 }));
    for y in 0..height {
        for x in 0..width {
            let i = y * width + x;
            let mut d = dist[i];
            if x > 0 {
                d = d.min(dist[i - 1].saturating_add(1));
            }
            if y > 0 {
                d = d.min(dist[i - width].saturating_add(1));
            }
            dist[i] = d;
        }
    }
    for y in (0..height).rev() {
        for x in (0..width).rev() {
            let i = y * width + x;
            let mut d = dist[i];
            if x + 1 < width {
                d = d.min(dist[i + 1].saturating_add(1));
            }
            if y + 1 < height {
                d = d.min(dist[i + width].saturating_add(1));
            }
            dist[i] = d;
        }
    }
    let mut of_pixels: Vec<u16> = dist.iter().zip(mask).filter(|(_, m)| **m == of).map(|(d, _)| *d).collect();
    if of_pixels.is_empty() {
        return 0;
    }
    let k = (of_pixels.len() * 9 / 10).min(of_pixels.len() - 1);
    *of_pixels.select_nth_unstable(k).1
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall of `brick` bricks 60x20 px in `mortar` joints `joint` px wide, with noise.
    fn wall(w: usize, h: usize, joint: usize, brick: [u8; 3], mortar: [u8; 3]) -> (Vec<u8>, Vec<u8>) {
        let mut rgb = vec![0u8; w * h * 3];
        let mut truth = vec![MASK_BRICK; w * h];
        let mut seed = 12345u32;
        for y in 0..h {
            let course = y / (20 + joint);
            let offset = if course.is_multiple_of(2) { 0 } else { 30 };
            for x in 0..w {
                let in_bed = y % (20 + joint) >= 20;
                let in_head = (x + offset) % (60 + joint) >= 60;
                let is_mortar = in_bed || in_head;
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let n = (seed >> 28) as i16 - 8;
                let c = if is_mortar { mortar } else { brick };
                for ch in 0..3 {
                    rgb[(y * w + x) * 3 + ch] = (i16::from(c[ch]) + n).clamp(0, 255) as u8;
                }
                if is_mortar {
                    truth[y * w + x] = MASK_MORTAR;
                }
            }
        }
        (rgb, truth)
    }

    fn agreement(a: &[u8], b: &[u8]) -> f64 {
        a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
    }

    #[test]
    fn a_purple_wall_in_grey_mortar_is_read_whatever_its_colours() {
        for (brick, mortar) in [
            ([96, 70, 84], [150, 150, 146]),
            ([180, 90, 60], [60, 58, 55]),
            ([200, 180, 120], [235, 230, 220]),
        ] {
            let (w, h) = (240, 160);
            let (rgb, truth) = wall(w, h, 6, brick, mortar);
            let mut vote = AdaptiveVote::new(AdaptiveConfig::default()).unwrap();
            let mut out = Vec::new();
            let v = vote.run(w, h, &rgb, &mut out);
            assert!(matches!(v, Verdict::Voted { .. }), "{brick:?} in {mortar:?}: {v:?}");
            let a = agreement(&out, &truth);
            assert!(a > 0.97, "{brick:?} in {mortar:?}: {a}");
        }
    }

    #[test]
    fn a_frame_of_one_material_gets_no_vote() {
        let (w, h) = (200, 120);
        let mut seed = 7u32;
        let rgb: Vec<u8> = (0..w * h * 3)
            .map(|_| {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                120 + (seed >> 27) as u8
            })
            .collect();
        let mut vote = AdaptiveVote::new(AdaptiveConfig::default()).unwrap();
        let mut out = vec![MASK_MORTAR; 3];
        assert_eq!(vote.run(w, h, &rgb, &mut out), Verdict::Abstained);
        assert!(
            out.len() == w * h && out.iter().all(|&m| m == MASK_BRICK),
            "an abstaining vote claims no mortar"
        );
    }

    #[test]
    fn blobs_are_no_joint_network() {
        // Grey blobs (20 % of the frame) on red: two materials, but no network of thin lines.
        let (w, h) = (200, 120);
        let mut rgb = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                let blob = (x % 50) < 22 && (y % 40) < 22;
                let c = if blob { [140, 140, 140] } else { [170, 70, 50] };
                rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&c);
            }
        }
        let mut vote = AdaptiveVote::new(AdaptiveConfig::default()).unwrap();
        assert_eq!(vote.run(w, h, &rgb, &mut Vec::new()), Verdict::Abstained);
    }

    #[test]
    fn the_working_grid_covers_the_frame() {
        assert_eq!(working_grid(848, 480, 240), (2, 424, 240));
        assert_eq!(working_grid(224, 224, 240), (1, 224, 224));
        assert_eq!(working_grid(849, 481, 240), (3, 283, 161));
    }

    /// The plain reference: every pixel's distance found by looking at every other pixel.
    fn p90_distance_reference(width: usize, height: usize, mask: &[u8], of: u8) -> u16 {
        let mut ds = Vec::new();
        for y in 0..height {
            for x in 0..width {
                if mask[y * width + x] != of {
                    continue;
                }
                let mut best = u16::MAX - 1;
                for yy in 0..height {
                    for xx in 0..width {
                        if mask[yy * width + xx] != of {
                            best = best.min((x.abs_diff(xx) + y.abs_diff(yy)) as u16);
                        }
                    }
                }
                ds.push(best);
            }
        }
        if ds.is_empty() {
            return 0;
        }
        ds.sort_unstable();
        ds[(ds.len() * 9 / 10).min(ds.len() - 1)]
    }

    proptest::proptest! {
        #[test]
        fn distance_percentile_matches_the_reference(
            width in 1usize..24,
            height in 1usize..24,
            bits in proptest::collection::vec(proptest::bool::weighted(0.3), 576),
        ) {
            let mask: Vec<u8> = bits[..width * height].iter().map(|&b| if b { MASK_MORTAR } else { MASK_BRICK }).collect();
            let mut d = Vec::new();
            for of in [MASK_MORTAR, MASK_BRICK] {
                proptest::prop_assert_eq!(
                    p90_distance(width, height, &mask, of, &mut d),
                    p90_distance_reference(width, height, &mask, of)
                );
            }
        }
    }

    #[test]
    fn distance_percentile_of_stripes_is_their_half_width() {
        // Mortar rows 4 px high between brick bands 6 px high, mortar at both frame edges.
        let (w, h) = (40, 24);
        let mask: Vec<u8> =
            (0..w * h).map(|i| if (i / w) % 10 < 4 { MASK_MORTAR } else { MASK_BRICK }).collect();
        let mut d = Vec::new();
        assert_eq!(p90_distance(w, h, &mask, MASK_BRICK, &mut d), 3);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let c = AdaptiveConfig { clusters: 5, ..AdaptiveConfig::default() };
        assert!(c.validate().unwrap_err().to_string().contains("adaptive.clusters"));
        let c = AdaptiveConfig { fusion_share: 1.0, ..AdaptiveConfig::default() };
        assert!(c.validate().unwrap_err().to_string().contains("adaptive.fusion_share"));
        let c = AdaptiveConfig { min_mortar_share: 0.6, ..AdaptiveConfig::default() };
        assert!(c.validate().unwrap_err().to_string().contains("adaptive.min_mortar_share"));
    }
}
