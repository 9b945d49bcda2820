//! The pipeline stage that turns the classifiers' [`Votes`] into the output, a [`Fused`]:
//! closing and component cleaning per mask (paper step 4), weighted fusion and the threshold
//! (step 5), then the rectangle completion.
//!
//! **Fail-safe.** When no model produced a mask for a frame (none configured, or every one
//! disabled or failed), the output is *all brick* with the degraded flag and a zero confidence
//! map. Brick is the safe answer: a pixel called brick is left alone by the mill, a pixel
//! called mortar is milled. The controller sees the flag and the failed-model bits and can
//! stop; it never receives a mask that would send the mill into a brick for lack of a model.
//!
//! A model that is configured but failed on this frame (a UNet whose output was not finite, say)
//! votes **brick** on every pixel with its full weight, and the frame is flagged degraded: its
//! pixels count as brick, never as mortar, and the other models cannot outvote that more easily
//! than they could with it present.
//!
//! A model that abstained (the adaptive vote, `crate::adaptive`, when it finds no joint network)
//! is left out of the fusion, the others' weights renormalised, and does not degrade the frame:
//! it had no opinion, which is not a failure.
//!
//! **Safety margin.** With `[fusion] safety_margin_mm` ([`SafetyMargin`]) mortar within that
//! distance of brick on the wall goes out as brick, after the plausibility check; the confidence
//! map stays the fusion's.
//!
//! A fused result that is no brick wall (`postprocess::plausible`: mortar share, joint network,
//! agreement) goes out as the same fail-safe, with [`Fused::implausible`] set so the health line
//! counts it; [`FuseStage::last_verdict`] says why.

use crate::classify::stage::Votes;
use crate::frame::{FLAG_DEGRADED, Intrinsics, MASK_BRICK};
use crate::pipeline::StageError;
use crate::postprocess::PostprocessError;
use crate::postprocess::components::{Components, ComponentsWorkspace};
use crate::postprocess::fusion::Fuser;
use crate::postprocess::fusion::MAX_MODELS;
use crate::postprocess::margin::{MarginDepth, MarginWorkspace};
use crate::postprocess::plausible::{Implausible, PlausibilityCheck, PlausibilityConfig};
use crate::postprocess::regularise::{RectangleFill, fill_rectangles};
use crate::postprocess::step::{PostprocessConfig, Postprocessor};

/// Name in logs and statistics.
pub const NAME: &str = "fuse";

/// The fused result of one frame: what goes to the controller.
#[derive(Debug, Default)]
pub struct Fused {
    /// The output mask, one byte per colour pixel: 1 brick, 0 mortar.
    pub mask: Vec<u8>,
    /// Fused brick confidence 0..=255 per colour pixel.
    pub confidence: Vec<u8>,
    /// Output flags (`frame::FLAG_*`, e.g. degraded).
    pub flags: u32,
    /// Bit i: model i was configured but disabled or failed for this frame.
    pub failed_models: u32,
    /// The fused result was implausible for a brick wall and the fail-safe went out instead
    /// (`postprocess::plausible`).
    pub implausible: bool,
}

impl Fused {
    /// A result with its buffers sized for `pixels` colour pixels.
    pub fn with_pixels(pixels: usize) -> Fused {
        Fused { mask: Vec::with_capacity(pixels), confidence: Vec::with_capacity(pixels), ..Fused::default() }
    }

    /// Forgets the previous frame's flags and verdict (the buffers are overwritten).
    pub fn begin_frame(&mut self) {
        self.flags = 0;
        self.failed_models = 0;
        self.implausible = false;
    }

    /// Makes this the fail-safe: `pixels` of brick, confidence 0, flagged degraded. What goes
    /// out when brickseg cannot tell.
    pub fn fail_safe(&mut self, pixels: usize) {
        self.mask.clear();
        self.mask.resize(pixels, MASK_BRICK);
        self.confidence.clear();
        self.confidence.resize(pixels, 0);
        self.flags |= FLAG_DEGRADED;
    }
}

/// `[fusion] safety_margin_mm` as the fuse stage applies it: mortar within `mm` of brick on the
/// wall goes out as brick (`postprocess::margin`), millimetres turned into pixels with the colour
/// camera's `intrinsics` at the frame's measured wall distance, or at `near_mm` (the near end of
/// the depth table's working range, where a millimetre spans the most pixels) on a frame whose
/// wall distance is unknown.
#[derive(Debug, Clone, Copy)]
pub struct SafetyMargin {
    pub mm: f32,
    pub intrinsics: Intrinsics,
    pub near_mm: f32,
}

/// Post-processes each model's mask and fuses them.
pub struct FuseStage {
    width: usize,
    height: usize,
    /// `None` with no models configured: only the fail-safe runs.
    fuser: Option<Fuser>,
    models: usize,
    post: Postprocessor,
    rectangles: RectangleFill,
    components_ws: ComponentsWorkspace,
    components: Components,
    plausibility: PlausibilityCheck,
    last_verdict: Option<Implausible>,
    margin: Option<SafetyMargin>,
    margin_ws: MarginWorkspace,
    unmargined: Vec<u8>,
    /// Whether `unmargined` holds this frame's mask before the margin.
    margin_applied: bool,
}

impl FuseStage {
    /// A stage for `models` masks of `width` x `height`, fused with `fuser` (None when there are
    /// no models yet), its results judged by `plausibility`.
    pub fn new(
        width: usize,
        height: usize,
        fuser: Option<Fuser>,
        post: PostprocessConfig,
        rectangles: RectangleFill,
        plausibility: PlausibilityConfig,
    ) -> Result<Self, PostprocessError> {
        let models = fuser.as_ref().map_or(0, |f| f.weights().len());
        if models > MAX_MODELS {
            return Err(PostprocessError::ModelCount(format!("{models} models, at most {MAX_MODELS}")));
        }
        rectangles.validate()?;
        Ok(FuseStage {
            width,
            height,
            fuser,
            models,
            post: Postprocessor::new(post)?,
            rectangles,
            components_ws: ComponentsWorkspace::new(),
            components: Components::default(),
            plausibility: PlausibilityCheck::new(plausibility)?,
            last_verdict: None,
            margin: None,
            margin_ws: MarginWorkspace::new(),
            unmargined: Vec::new(),
            margin_applied: false,
        })
    }

    /// The stage with `margin` applied to every result that goes out as fused (a margin of 0 mm
    /// changes nothing and is dropped). Errors for a margin outside
    /// 0..=[`crate::postprocess::margin::MAX_MARGIN_MM`] or a distance that is not positive.
    pub fn with_safety_margin(mut self, margin: SafetyMargin) -> Result<Self, PostprocessError> {
        let max = crate::postprocess::margin::MAX_MARGIN_MM;
        if !(margin.mm.is_finite() && (0.0..=max).contains(&margin.mm)) {
            return Err(PostprocessError::Config {
                what: "fusion.safety_margin_mm".into(),
                reason: format!("{} is not in 0..={max} mm", margin.mm),
            });
        }
        if !(margin.near_mm.is_finite() && margin.near_mm > 0.0) {
            return Err(PostprocessError::Config {
                what: "safety margin distance".into(),
                reason: format!("{} mm is not a positive distance", margin.near_mm),
            });
        }
        self.margin = Some(margin).filter(|m| m.mm > 0.0);
        Ok(self)
    }

    /// Why the last frame's fused result was sent as the fail-safe, when it was implausible.
    pub fn last_verdict(&self) -> Option<Implausible> {
        self.last_verdict
    }

    /// The last result's mask before the safety margin grew its bricks, when a margin was
    /// applied (`None`: the fused mask is that mask). What the joint geometry measures: the
    /// joint the mortar fills, the margin narrowing only its corridor.
    pub fn before_margin(&self) -> Option<&[u8]> {
        self.margin_applied.then_some(&self.unmargined[..])
    }
}

impl FuseStage {
    /// Cleans each model's mask of `votes` in place, fuses them into `out`, judges the result and
    /// applies the safety margin at `wall_distance_mm` (0: unknown); `sequence` names the frame
    /// in the log.
    pub fn run(
        &mut self,
        votes: &mut Votes,
        wall_distance_mm: f32,
        out: &mut Fused,
        sequence: u64,
    ) -> Result<(), StageError> {
        let err = |e: PostprocessError| StageError { stage: NAME, message: e.to_string() };
        let pixels = self.width * self.height;
        out.mask.resize(pixels, 0);
        out.confidence.resize(pixels, 0);
        let all_models = if self.models == 0 { 0 } else { (1u32 << self.models) - 1 };
        let present = all_models & votes.ok;
        let abstained = all_models & votes.abstained & !present;
        out.failed_models = all_models & !present & !abstained;
        self.last_verdict = None;
        self.margin_applied = false;
        let Some(fuser) = self.fuser.as_mut().filter(|_| present != 0) else {
            out.fail_safe(pixels);
            return Ok(());
        };
        if votes.masks.len() < self.models {
            votes.masks.resize_with(self.models, Vec::new);
        }
        for (i, mask) in votes.masks.iter_mut().enumerate().take(self.models) {
            if abstained & (1 << i) != 0 {
                continue;
            }
            if present & (1 << i) != 0 {
                self.post.process_in_place(self.width, self.height, mask).map_err(err)?;
            } else {
                // A failed model votes brick everywhere.
                mask.clear();
                mask.resize(pixels, MASK_BRICK);
            }
        }
        let mut inputs: [Option<&[u8]>; MAX_MODELS] = [None; MAX_MODELS];
        for (i, input) in inputs.iter_mut().enumerate().take(self.models) {
            if abstained & (1 << i) == 0 {
                *input = Some(&votes.masks[i]);
            }
        }
        fuser
            .fuse(self.width, self.height, &inputs[..self.models], &mut out.mask, Some(&mut out.confidence))
            .map_err(err)?;
        if out.failed_models != 0 {
            out.flags |= FLAG_DEGRADED;
        }
        if self.rectangles.enabled {
            let (ws, comps) = (&mut self.components_ws, &mut self.components);
            fill_rectangles(self.width, self.height, &mut out.mask, &self.rectangles, ws, comps)
                .map_err(err)?;
        }
        let verdict = self
            .plausibility
            .check(self.width, self.height, &out.mask, Some(&out.confidence), fuser.threshold())
            .map_err(err)?;
        if let Some(v) = verdict {
            tracing::debug!(sequence, reason = %v, "implausible result: sent as the fail-safe");
            out.fail_safe(pixels);
            out.implausible = true;
            self.last_verdict = Some(v);
            return Ok(());
        }
        // The margin comes after the judgement: the check reads what the models saw, the margin
        // is what the mill is allowed near.
        if let Some(m) = &self.margin {
            let z_mm = if wall_distance_mm.is_finite() && wall_distance_mm > 0.0 {
                wall_distance_mm
            } else {
                m.near_mm
            };
            self.unmargined.clone_from(&out.mask);
            self.margin_applied = true;
            self.margin_ws
                .grow_bricks(
                    self.width,
                    self.height,
                    &self.unmargined,
                    &mut out.mask,
                    m.mm,
                    &m.intrinsics,
                    MarginDepth::Constant { z_mm },
                )
                .map_err(err)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::MASK_MORTAR;

    const W: usize = 120;
    const H: usize = 80;

    /// Courses 20 px high with a 4 px bed joint, bricks 60 px long with 4 px head joints.
    fn wall() -> Vec<u8> {
        let mut m = vec![MASK_BRICK; W * H];
        for y in 0..H {
            for x in 0..W {
                let course = y / 20;
                if y % 20 >= 16 || (x + course * 30) % 60 >= 56 {
                    m[y * W + x] = MASK_MORTAR;
                }
            }
        }
        m
    }

    fn stage(models: usize, plausibility: PlausibilityConfig) -> FuseStage {
        let fuser = Fuser::from_weights(&vec![1.0; models], 140.0).unwrap();
        // No cleaning, no rectangles: what is fused is what the models said.
        let post =
            PostprocessConfig { kernel_size: 1, min_island_area: 0, min_hole_area: 0, ..Default::default() };
        let rect = RectangleFill { enabled: false, ..RectangleFill::default() };
        FuseStage::new(W, H, Some(fuser), post, rect, plausibility).unwrap()
    }

    /// Runs `f` on one frame of `masks`, of which those in `ok` voted.
    fn fuse(f: &mut FuseStage, masks: &[Vec<u8>], ok: u32) -> Fused {
        let mut votes = Votes { masks: masks.to_vec(), ok, abstained: 0 };
        let mut out = Fused::default();
        f.run(&mut votes, 0.0, &mut out, 0).unwrap();
        out
    }

    #[test]
    fn a_plausible_wall_goes_out_as_fused() {
        let mut f = stage(2, PlausibilityConfig::default());
        let s = fuse(&mut f, &[wall(), wall()], 0b11);
        assert_eq!(s.mask, wall());
        assert_eq!(s.flags & FLAG_DEGRADED, 0);
        assert!(!s.implausible && f.last_verdict().is_none());
    }

    #[test]
    fn an_all_mortar_frame_goes_out_as_all_brick_flagged() {
        let mut f = stage(2, PlausibilityConfig::default());
        let mortar = vec![MASK_MORTAR; W * H];
        let s = fuse(&mut f, &[mortar.clone(), mortar], 0b11);
        assert!(s.mask.iter().all(|&m| m == MASK_BRICK));
        assert!(s.confidence.iter().all(|&c| c == 0));
        assert_ne!(s.flags & FLAG_DEGRADED, 0);
        assert!(s.implausible);
        assert!(matches!(f.last_verdict(), Some(Implausible::MortarShare { share, .. }) if share == 1.0));
        // The next, plausible frame is judged afresh.
        let s2 = fuse(&mut f, &[wall(), wall()], 0b11);
        assert_eq!(s2.mask, wall());
        assert!(!s2.implausible && f.last_verdict().is_none());
    }

    #[test]
    fn with_the_check_off_an_all_mortar_frame_goes_out_as_it_is() {
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let mut f = stage(1, off);
        let s = fuse(&mut f, &[vec![MASK_MORTAR; W * H]], 0b1);
        assert!(s.mask.iter().all(|&m| m == MASK_MORTAR));
        assert!(!s.implausible);
    }

    #[test]
    fn a_failed_model_votes_brick_with_its_weight() {
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let post =
            PostprocessConfig { kernel_size: 1, min_island_area: 0, min_hole_area: 0, ..Default::default() };
        let rect = RectangleFill { enabled: false, ..RectangleFill::default() };
        // Weights 1/3 and 2/3; the heavier model failed. Renormalised over the first alone, its
        // mortar would go out as mortar. Voting brick, the failed model gives 2/3 * 255 = 170 >
        // 140 on every pixel: all brick.
        let fuser = Fuser::from_weights(&[1.0, 2.0], 140.0).unwrap();
        let mut f = FuseStage::new(W, H, Some(fuser), post.clone(), rect, off).unwrap();
        let s = fuse(&mut f, &[wall(), Vec::new()], 0b01);
        assert_eq!(s.failed_models, 0b10);
        assert_ne!(s.flags & FLAG_DEGRADED, 0);
        assert!(s.mask.iter().all(|&m| m == MASK_BRICK));
        assert!(
            s.confidence.iter().all(|&c| c == 170 || c == 255),
            "the failed model's 170 is in every pixel"
        );
        // Three equal models, one failed: two agreeing on mortar still outvote its brick vote
        // (85 < 140), and the confidence shows that vote.
        let fuser = Fuser::from_weights(&[1.0, 1.0, 1.0], 140.0).unwrap();
        let mut f3 = FuseStage::new(W, H, Some(fuser), post, rect, off).unwrap();
        let s3 = fuse(&mut f3, &[wall(), wall(), Vec::new()], 0b011);
        assert_eq!(s3.mask, wall());
        assert_eq!(s3.failed_models, 0b100);
        for (&m, &c) in s3.mask.iter().zip(&s3.confidence) {
            assert_eq!(c, if m == MASK_BRICK { 255 } else { 85 });
        }
    }

    #[test]
    fn an_abstaining_model_is_left_out_and_the_frame_is_not_degraded() {
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let post =
            PostprocessConfig { kernel_size: 1, min_island_area: 0, min_hole_area: 0, ..Default::default() };
        let rect = RectangleFill { enabled: false, ..RectangleFill::default() };
        // Weights 1/3 and 2/3; the heavier model abstained (the adaptive vote found no joint
        // network). Left out, the weights renormalise over the first, whose mortar goes out as
        // mortar; had it failed instead, its brick vote (170 > 140) would cover every pixel.
        let fuser = Fuser::from_weights(&[1.0, 2.0], 140.0).unwrap();
        let mut f = FuseStage::new(W, H, Some(fuser), post, rect, off).unwrap();
        let mut votes = Votes { masks: vec![wall(), vec![MASK_BRICK; W * H]], ok: 0b01, abstained: 0b10 };
        let mut out = Fused::default();
        f.run(&mut votes, 0.0, &mut out, 0).unwrap();
        assert_eq!(out.mask, wall());
        assert_eq!(out.failed_models, 0);
        assert_eq!(out.flags & FLAG_DEGRADED, 0);
        for (&m, &c) in out.mask.iter().zip(&out.confidence) {
            assert_eq!(c, if m == MASK_BRICK { 255 } else { 0 });
        }
        // Abstaining with nobody else voting is no vote at all: the fail-safe, degraded.
        let mut votes = Votes { masks: vec![Vec::new(), vec![MASK_BRICK; W * H]], ok: 0, abstained: 0b10 };
        f.run(&mut votes, 0.0, &mut out, 1).unwrap();
        assert!(out.mask.iter().all(|&m| m == MASK_BRICK));
        assert_eq!(out.failed_models, 0b01);
        assert_ne!(out.flags & FLAG_DEGRADED, 0);
    }

    #[test]
    fn the_safety_margin_grows_the_bricks_at_the_wall_distance_or_the_near_end() {
        use crate::postprocess::margin::grow_bricks;
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let post =
            PostprocessConfig { kernel_size: 1, min_island_area: 0, min_hole_area: 0, ..Default::default() };
        let rect = RectangleFill { enabled: false, ..RectangleFill::default() };
        let intrinsics = Intrinsics::pinhole(W as u32, H as u32, 600.0, 600.0, 59.5, 39.5);
        let margin = SafetyMargin { mm: 0.3, intrinsics, near_mm: 100.0 };
        let fuser = Fuser::from_weights(&[1.0], 140.0).unwrap();
        let mut f =
            FuseStage::new(W, H, Some(fuser), post, rect, off).unwrap().with_safety_margin(margin).unwrap();
        // 4 px joints; 0.3 mm is 1 px at 180 mm, 1.8 px at 100 mm and 0.75 px at 240 mm.
        for (distance, z) in [(180.0, 180.0), (0.0, 100.0), (f32::NAN, 100.0)] {
            let mut votes = Votes { masks: vec![wall()], ok: 0b1, abstained: 0 };
            let mut out = Fused::default();
            f.run(&mut votes, distance, &mut out, 0).unwrap();
            let mut want = vec![0; W * H];
            grow_bricks(W, H, &wall(), &mut want, 0.3, &intrinsics, MarginDepth::Constant { z_mm: z })
                .unwrap();
            assert_eq!(out.mask, want, "wall distance {distance}");
            let mortar = |m: &[u8]| m.iter().filter(|&&v| v == MASK_MORTAR).count();
            assert!(mortar(&out.mask) > 0 && mortar(&out.mask) < mortar(&wall()), "wall distance {distance}");
            assert_eq!(out.flags & FLAG_DEGRADED, 0);
        }
        // The nearer the wall, the more pixels the same millimetres span.
        let mortar_at = |f: &mut FuseStage, d: f32| {
            let mut votes = Votes { masks: vec![wall()], ok: 0b1, abstained: 0 };
            let mut out = Fused::default();
            f.run(&mut votes, d, &mut out, 0).unwrap();
            out.mask.iter().filter(|&&v| v == MASK_MORTAR).count()
        };
        assert!(mortar_at(&mut f, 100.0) < mortar_at(&mut f, 240.0));
        let bad = |mm: f32, near_mm: f32| {
            let fuser = Fuser::from_weights(&[1.0], 140.0).unwrap();
            FuseStage::new(W, H, Some(fuser), PostprocessConfig::default(), rect, off)
                .unwrap()
                .with_safety_margin(SafetyMargin { mm, intrinsics, near_mm })
                .err()
                .map(|e| e.to_string())
        };
        assert!(bad(30.0, 100.0).unwrap().contains("fusion.safety_margin_mm"));
        assert!(bad(f32::NAN, 100.0).unwrap().contains("fusion.safety_margin_mm"));
        assert!(bad(-1.0, 100.0).unwrap().contains("fusion.safety_margin_mm"));
        assert!(bad(1.0, 0.0).is_some());
        assert!(bad(0.0, 100.0).is_none());
    }

    #[test]
    fn an_implausible_frame_gets_the_fail_safe_not_a_margin() {
        let post =
            PostprocessConfig { kernel_size: 1, min_island_area: 0, min_hole_area: 0, ..Default::default() };
        let rect = RectangleFill { enabled: false, ..RectangleFill::default() };
        let intrinsics = Intrinsics::pinhole(W as u32, H as u32, 600.0, 600.0, 59.5, 39.5);
        let fuser = Fuser::from_weights(&[1.0], 140.0).unwrap();
        let mut f = FuseStage::new(W, H, Some(fuser), post, rect, PlausibilityConfig::default())
            .unwrap()
            .with_safety_margin(SafetyMargin { mm: 1.0, intrinsics, near_mm: 100.0 })
            .unwrap();
        let mut votes = Votes { masks: vec![vec![MASK_MORTAR; W * H]], ok: 0b1, abstained: 0 };
        let mut out = Fused::default();
        f.run(&mut votes, 180.0, &mut out, 0).unwrap();
        assert!(out.implausible && out.mask.iter().all(|&m| m == MASK_BRICK));
    }

    #[test]
    fn no_model_at_all_is_the_fail_safe() {
        let mut f = stage(2, PlausibilityConfig::default());
        let s = fuse(&mut f, &[Vec::new(), Vec::new()], 0);
        assert_eq!(s.mask.len(), W * H);
        assert!(s.mask.iter().all(|&m| m == MASK_BRICK));
        assert_eq!(s.failed_models, 0b11);
        assert_ne!(s.flags & FLAG_DEGRADED, 0);
    }
}
