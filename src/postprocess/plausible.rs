//! Whether a fused result looks like a brick wall at all, so a frame the classifiers cannot
//! read goes out as the fail-safe instead of a guess (issue 12, "knowing when it cannot").
//!
//! The classifiers fail in ways a per-pixel score cannot see: on a wall of grey or purple-brown
//! bricks the whole frame comes out mortar, a washed-out patch on a red face becomes a mortar
//! blob, models trained on other walls disagree over half the frame. What every brick wall in
//! view of the D435 at 100-250 mm has in common is checked instead, on the final mask:
//!
//! - **Mortar share.** A frame sees 1-3 bricks across and at least one bed joint (the colour
//!   camera's 42° vertical field is 77 mm at 100 mm, a course is 75 mm): mortar is some percent
//!   of the frame, never most of it. The labelled real photos have 9-40 % mortar (one patch,
//!   whose only gap is labelled ambiguous, none), the CC0 texture scans 11-23 %.
//! - **A joint network.** Joints are thin and long and run across the view; misread brick is
//!   blobs. The share of mortar pixels in 8-connected mortar components whose bounding box spans
//!   at least [`PlausibilityConfig::joint_span`] of the frame's width or height must reach
//!   [`PlausibilityConfig::min_joint_share`].
//! - **Agreement.** The share of pixels whose fused confidence lies within
//!   [`PlausibilityConfig::uncertain_band`] of the threshold (the models split) must stay below
//!   [`PlausibilityConfig::max_uncertain_share`].
//!
//! The joint network is measured by run-based labelling ([`JointRuns`]); the 2x2-block
//! labeller's components ([`joint_share_reference`]) are its plain reference, compared by a
//! property test.
//!
//! The fuse stage sends an implausible frame as all brick with the degraded flag and says why
//! ([`Implausible`]); the health line counts such frames. Brick is the safe answer: the mill
//! leaves a brick pixel alone.

use serde::{Deserialize, Serialize};

use super::components::{Components, ComponentsWorkspace, Target, flatten, union};
use super::{PostprocessError, check_binary, check_len};
use crate::frame::MASK_MORTAR;

/// `[fusion.plausibility]`: the limits of what a brick wall looks like.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlausibilityConfig {
    /// Off: every fused result goes out as it is.
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Fewest mortar pixels, as a share of the frame, a wall in view has.
    #[serde(default = "default_min_mortar")]
    pub min_mortar_share: f64,
    /// Most mortar pixels, as a share of the frame.
    #[serde(default = "default_max_mortar")]
    pub max_mortar_share: f64,
    /// Least share of the mortar that must lie in components spanning the view.
    #[serde(default = "default_joint_share")]
    pub min_joint_share: f64,
    /// How far, as a share of the frame's width or height, a component's bounding box must reach
    /// to count as part of the joint network.
    #[serde(default = "default_joint_span")]
    pub joint_span: f64,
    /// Most pixels, as a share of the frame, whose fused confidence may lie within
    /// `uncertain_band` of the threshold.
    #[serde(default = "default_uncertain_share")]
    pub max_uncertain_share: f64,
    /// Half-width of the "models split" band around the threshold, in confidence steps (0..255).
    #[serde(default = "default_uncertain_band")]
    pub uncertain_band: u8,
}

fn yes() -> bool {
    true
}
fn default_min_mortar() -> f64 {
    0.02
}
fn default_max_mortar() -> f64 {
    0.5
}
fn default_joint_share() -> f64 {
    0.5
}
fn default_joint_span() -> f64 {
    0.5
}
fn default_uncertain_share() -> f64 {
    0.3
}
fn default_uncertain_band() -> u8 {
    40
}

impl Default for PlausibilityConfig {
    fn default() -> Self {
        PlausibilityConfig {
            enabled: yes(),
            min_mortar_share: default_min_mortar(),
            max_mortar_share: default_max_mortar(),
            min_joint_share: default_joint_share(),
            joint_span: default_joint_span(),
            max_uncertain_share: default_uncertain_share(),
            uncertain_band: default_uncertain_band(),
        }
    }
}

impl PlausibilityConfig {
    /// Checks every share is a fraction and the mortar bounds are ordered; errors name the key.
    pub fn validate(&self) -> Result<(), PostprocessError> {
        let fraction = |what: &str, v: f64| {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(PostprocessError::Config {
                    what: format!("fusion.plausibility.{what}"),
                    reason: format!("{v} is not a share in 0..=1"),
                })
            }
        };
        fraction("min_mortar_share", self.min_mortar_share)?;
        fraction("max_mortar_share", self.max_mortar_share)?;
        fraction("min_joint_share", self.min_joint_share)?;
        fraction("joint_span", self.joint_span)?;
        fraction("max_uncertain_share", self.max_uncertain_share)?;
        if self.min_mortar_share > self.max_mortar_share {
            return Err(PostprocessError::Config {
                what: "fusion.plausibility.min_mortar_share".into(),
                reason: format!(
                    "{} is above max_mortar_share {}",
                    self.min_mortar_share, self.max_mortar_share
                ),
            });
        }
        Ok(())
    }
}

/// Why a result is not a brick wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Implausible {
    /// The mortar share is outside the configured bounds.
    MortarShare { share: f64, min: f64, max: f64 },
    /// Too little of the mortar forms joints that run across the view.
    NoJointNetwork { joint_share: f64, min: f64 },
    /// Too many pixels are near the threshold: the models disagree.
    Disagreement { uncertain_share: f64, max: f64 },
}

impl std::fmt::Display for Implausible {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Implausible::MortarShare { share, min, max } => write!(
                f,
                "mortar covers {:.1} % of the frame, outside {:.1}..{:.1} %",
                share * 100.0,
                min * 100.0,
                max * 100.0
            ),
            Implausible::NoJointNetwork { joint_share, min } => write!(
                f,
                "only {:.1} % of the mortar forms joints across the view (at least {:.1} %)",
                joint_share * 100.0,
                min * 100.0
            ),
            Implausible::Disagreement { uncertain_share, max } => write!(
                f,
                "the models split on {:.1} % of the frame (at most {:.1} %)",
                uncertain_share * 100.0,
                max * 100.0
            ),
        }
    }
}

impl Implausible {
    /// A short name for counters and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            Implausible::MortarShare { .. } => "mortar_share",
            Implausible::NoJointNetwork { .. } => "no_joint_network",
            Implausible::Disagreement { .. } => "disagreement",
        }
    }
}

/// The check with its reusable labelling buffers (no allocation after the first frame of a size).
#[derive(Debug, Clone, Default)]
pub struct PlausibilityCheck {
    config: PlausibilityConfig,
    runs: JointRuns,
}

impl PlausibilityCheck {
    /// A check with `config` (validated here).
    pub fn new(config: PlausibilityConfig) -> Result<Self, PostprocessError> {
        config.validate()?;
        Ok(PlausibilityCheck { config, runs: JointRuns::default() })
    }

    pub fn config(&self) -> &PlausibilityConfig {
        &self.config
    }

    /// Judges the 0/1 `mask` (and the fused brick `confidence`, 0..255, when there is one,
    /// against `threshold`): `None` when it looks like a brick wall or the check is off.
    pub fn check(
        &mut self,
        width: usize,
        height: usize,
        mask: &[u8],
        confidence: Option<&[u8]>,
        threshold: f64,
    ) -> Result<Option<Implausible>, PostprocessError> {
        check_binary("plausibility mask", width, height, mask)?;
        if let Some(conf) = confidence {
            check_len("plausibility confidence", conf.len(), width, height)?;
        }
        if !self.config.enabled {
            return Ok(None);
        }
        let c = self.config;
        let pixels = (width * height) as f64;
        let mortar = mask.iter().filter(|&&m| m == MASK_MORTAR).count();
        let share = mortar as f64 / pixels;
        if share < c.min_mortar_share || share > c.max_mortar_share {
            return Ok(Some(Implausible::MortarShare {
                share,
                min: c.min_mortar_share,
                max: c.max_mortar_share,
            }));
        }
        if let Some(conf) = confidence {
            let uncertain_share = uncertain_share(conf, threshold, c.uncertain_band);
            if uncertain_share > c.max_uncertain_share {
                return Ok(Some(Implausible::Disagreement { uncertain_share, max: c.max_uncertain_share }));
            }
        }
        let joint_share = self.runs.joint_share(width, height, mask, c.joint_span);
        if joint_share < c.min_joint_share {
            return Ok(Some(Implausible::NoJointNetwork { joint_share, min: c.min_joint_share }));
        }
        Ok(None)
    }
}

/// Share of pixels whose confidence is strictly within `band` of `threshold`.
pub fn uncertain_share(confidence: &[u8], threshold: f64, band: u8) -> f64 {
    if confidence.is_empty() {
        return 0.0;
    }
    let (lo, hi) = (threshold - f64::from(band), threshold + f64::from(band));
    let mut inside = [0u8; 256];
    for (v, x) in inside.iter_mut().enumerate() {
        *x = u8::from(v as f64 > lo && (v as f64) < hi);
    }
    let n: usize = confidence.iter().map(|&v| usize::from(inside[v as usize])).sum();
    n as f64 / confidence.len() as f64
}

/// Share of the mortar pixels of the 0/1 `mask` in 8-connected mortar components whose bounding
/// box spans at least `span` of the width or of the height (1.0 when there is no mortar: nothing
/// to judge). The plain version: the 2x2-block labeller's components and their statistics.
/// [`JointRuns::joint_share`] is the fast path; a property test holds them equal.
pub fn joint_share_reference(
    width: usize,
    height: usize,
    mask: &[u8],
    span: f64,
) -> Result<f64, PostprocessError> {
    let mut comps = Components::default();
    ComponentsWorkspace::new().label(width, height, mask, Target::Mortar, &mut comps)?;
    let mortar = mask.iter().filter(|&&m| m == MASK_MORTAR).count() as u64;
    let boxes = comps.stats.iter().map(|s| (u64::from(s.area), s.width, s.height));
    Ok(spanning_share(boxes, width, height, mortar, span))
}

/// Share of `mortar` pixels in the components, given as (area, box width, box height), whose box
/// reaches `span` of the width or height; 1.0 without mortar.
fn spanning_share(
    boxes: impl Iterator<Item = (u64, u32, u32)>,
    width: usize,
    height: usize,
    mortar: u64,
    span: f64,
) -> f64 {
    if mortar == 0 {
        return 1.0;
    }
    let (min_w, min_h) = (span * width as f64, span * height as f64);
    let in_joints: u64 =
        boxes.filter(|&(_, w, h)| f64::from(w) >= min_w || f64::from(h) >= min_h).map(|(a, _, _)| a).sum();
    in_joints as f64 / mortar as f64
}

/// Run-based labelling of the mortar for [`joint_share_reference`]'s figure: each row's mortar
/// runs, joined to the touching runs of the row above (8-connected: `[s1, e1)` and `[s2, e2)`
/// touch iff `s1 <= e2` and `s2 <= e1`) in a union-find whose roots are the smallest label, then
/// area and bounding box per set. A joint network has a few runs per row, so this is some tens of
/// thousands of runs for a 848x480 frame instead of a label per pixel.
#[derive(Debug, Clone, Default)]
pub struct JointRuns {
    /// (start, end exclusive, row) of every run, row after row.
    runs: Vec<(u32, u32, u32)>,
    parent: Vec<u32>,
    /// Per final set: area, min x, max x (exclusive), min y, max y.
    sets: Vec<(u64, u32, u32, u32, u32)>,
}

impl JointRuns {
    /// The share of `mask`'s mortar in components spanning `span` of the width or height. `mask`
    /// must be 0/1 and `width * height` long (the caller checks).
    pub fn joint_share(&mut self, width: usize, height: usize, mask: &[u8], span: f64) -> f64 {
        self.runs.clear();
        self.parent.clear();
        self.parent.push(0); // label 0 unused
        // The row above's runs are `above..prev_end` (`above` moves past those that are done).
        let (mut above, mut prev_end) = (0usize, 0usize);
        for y in 0..height {
            let row = &mask[y * width..(y + 1) * width];
            let start = self.runs.len();
            let mut x = 0;
            while x < width {
                if row[x] != MASK_MORTAR {
                    x += 1;
                    continue;
                }
                let s = x;
                while x < width && row[x] == MASK_MORTAR {
                    x += 1;
                }
                let label = self.runs.len() as u32 + 1;
                self.runs.push((s as u32, x as u32, y as u32));
                self.parent.push(label);
                // Runs above that end before this one starts touch neither it nor any later run
                // of this row; the rest touch it while they start no later than it ends.
                while above < prev_end && (self.runs[above].1 as usize) < s {
                    above += 1;
                }
                let mut k = above;
                while k < prev_end && self.runs[k].0 as usize <= x {
                    union(&mut self.parent, k as u32 + 1, label);
                    k += 1;
                }
            }
            (above, prev_end) = (start, self.runs.len());
        }
        let n = flatten(&mut self.parent);
        self.sets.clear();
        self.sets.resize(n, (0, u32::MAX, 0, u32::MAX, 0));
        let mut mortar = 0u64;
        for (i, &(s, e, y)) in self.runs.iter().enumerate() {
            let set = &mut self.sets[self.parent[i + 1] as usize - 1];
            set.0 += u64::from(e - s);
            set.1 = set.1.min(s);
            set.2 = set.2.max(e);
            set.3 = set.3.min(y);
            set.4 = set.4.max(y);
            mortar += u64::from(e - s);
        }
        let boxes = self.sets.iter().map(|&(a, x0, x1, y0, y1)| (a, x1 - x0, y1 - y0 + 1));
        spanning_share(boxes, width, height, mortar, span)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::MASK_BRICK;
    use proptest::prelude::Strategy;

    /// A 100x60 wall: courses 20 px high with a 3 px bed joint, bricks 40 px long with 3 px head
    /// joints, offset every other course.
    fn wall() -> (usize, usize, Vec<u8>) {
        let (w, h) = (100, 60);
        let mut m = vec![MASK_BRICK; w * h];
        for y in 0..h {
            for x in 0..w {
                let course = y / 20;
                let bed = y % 20 >= 17;
                let head = (x + course * 20) % 40 >= 37;
                if bed || head {
                    m[y * w + x] = MASK_MORTAR;
                }
            }
        }
        (w, h, m)
    }

    #[test]
    fn a_wall_is_plausible() {
        let (w, h, m) = wall();
        let mut c = PlausibilityCheck::new(PlausibilityConfig::default()).unwrap();
        assert_eq!(c.check(w, h, &m, None, 140.0).unwrap(), None);
    }

    #[test]
    fn all_mortar_and_no_mortar_are_implausible() {
        let (w, h) = (100, 60);
        let mut c = PlausibilityCheck::new(PlausibilityConfig::default()).unwrap();
        for (value, share) in [(MASK_MORTAR, 1.0), (MASK_BRICK, 0.0)] {
            let m = vec![value; w * h];
            match c.check(w, h, &m, None, 140.0).unwrap() {
                Some(Implausible::MortarShare { share: s, .. }) => assert_eq!(s, share),
                other => panic!("{other:?}"),
            }
        }
    }

    #[test]
    fn mortar_blobs_without_joints_are_implausible() {
        let (w, h) = (100, 60);
        let mut m = vec![MASK_BRICK; w * h];
        // Four 15x15 blobs: 15 % mortar, none spanning half the frame.
        for (bx, by) in [(5, 5), (60, 5), (5, 40), (60, 40)] {
            for y in by..by + 15 {
                for x in bx..bx + 15 {
                    m[y * w + x] = MASK_MORTAR;
                }
            }
        }
        let mut c = PlausibilityCheck::new(PlausibilityConfig::default()).unwrap();
        let v = c.check(w, h, &m, None, 140.0).unwrap();
        assert!(
            matches!(v, Some(Implausible::NoJointNetwork { joint_share, .. }) if joint_share == 0.0),
            "{v:?}"
        );
        assert!(v.unwrap().to_string().contains("0.0 % of the mortar"), "{}", v.unwrap());
    }

    #[test]
    fn models_that_split_are_implausible() {
        let (w, h, m) = wall();
        let mut conf: Vec<u8> = m.iter().map(|&v| if v == MASK_BRICK { 255 } else { 0 }).collect();
        let mut c = PlausibilityCheck::new(PlausibilityConfig::default()).unwrap();
        assert_eq!(c.check(w, h, &m, Some(&conf), 140.0).unwrap(), None);
        // 40 % of the pixels at 150: within 40 of 140.
        for v in conf.iter_mut().take(w * h * 4 / 10) {
            *v = 150;
        }
        let v = c.check(w, h, &m, Some(&conf), 140.0).unwrap();
        assert!(
            matches!(v, Some(Implausible::Disagreement { uncertain_share, .. }) if (uncertain_share - 0.4).abs() < 1e-9),
            "{v:?}"
        );
    }

    #[test]
    fn off_lets_everything_through_and_bad_settings_name_the_key() {
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let mut c = PlausibilityCheck::new(off).unwrap();
        assert_eq!(c.check(10, 10, &[MASK_MORTAR; 100], None, 140.0).unwrap(), None);
        let bad = PlausibilityConfig { max_mortar_share: 1.5, ..PlausibilityConfig::default() };
        let e = PlausibilityCheck::new(bad).unwrap_err().to_string();
        assert!(e.contains("fusion.plausibility.max_mortar_share") && e.contains("1.5"), "{e}");
        let crossed = PlausibilityConfig { min_mortar_share: 0.6, ..PlausibilityConfig::default() };
        let e = PlausibilityCheck::new(crossed).unwrap_err().to_string();
        assert!(e.contains("min_mortar_share") && e.contains("max_mortar_share"), "{e}");
        let nan = PlausibilityConfig { joint_span: f64::NAN, ..PlausibilityConfig::default() };
        assert!(PlausibilityCheck::new(nan).unwrap_err().to_string().contains("joint_span"));
    }

    proptest::proptest! {
        #[test]
        fn joint_runs_equal_the_block_labeller(
            (w, h, mask) in (1usize..40, 1usize..30).prop_flat_map(|(w, h)| {
                let px = proptest::prop_oneof![3 => proptest::prelude::Just(MASK_BRICK), 1 => proptest::prelude::Just(MASK_MORTAR)];
                (proptest::prelude::Just(w), proptest::prelude::Just(h), proptest::collection::vec(px, w * h))
            }),
            span in 0.0f64..1.0,
        ) {
            let mut runs = JointRuns::default();
            let fast = runs.joint_share(w, h, &mask, span);
            let slow = joint_share_reference(w, h, &mask, span).unwrap();
            proptest::prop_assert_eq!(fast, slow);
            // Reused on another mask of another size, the workspace still agrees.
            let (w2, h2) = (h, w);
            let other: Vec<u8> = mask.iter().rev().copied().collect();
            proptest::prop_assert_eq!(runs.joint_share(w2, h2, &other, span), joint_share_reference(w2, h2, &other, span).unwrap());
        }
    }

    #[test]
    fn joint_runs_on_a_wall_and_without_mortar() {
        let (w, h, m) = wall();
        assert_eq!(JointRuns::default().joint_share(w, h, &m, 0.5), 1.0);
        assert_eq!(joint_share_reference(w, h, &m, 0.5).unwrap(), 1.0);
        assert_eq!(JointRuns::default().joint_share(w, h, &vec![MASK_BRICK; w * h], 0.5), 1.0);
    }

    #[test]
    fn a_wrong_sized_mask_is_an_error() {
        let mut c = PlausibilityCheck::new(PlausibilityConfig::default()).unwrap();
        assert!(c.check(10, 10, &[MASK_BRICK; 99], None, 140.0).is_err());
        assert!(c.check(10, 10, &[MASK_BRICK; 100], Some(&[0; 99]), 140.0).is_err());
    }
}
