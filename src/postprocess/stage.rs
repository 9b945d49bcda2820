//! The pipeline stage that turns the per-model masks of a slot into the output mask:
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
//! A fused result that is no brick wall (`postprocess::plausible`: mortar share, joint network,
//! agreement) goes out as the same fail-safe, with `Slot::implausible` set so the health line
//! counts it; [`FuseStage::last_verdict`] says why.

use crate::frame::FLAG_DEGRADED;
use crate::pipeline::{Slot, Stage, StageError};
use crate::postprocess::PostprocessError;
use crate::postprocess::components::{Components, ComponentsWorkspace};
use crate::postprocess::fusion::Fuser;
use crate::postprocess::fusion::MAX_MODELS;
use crate::postprocess::plausible::{Implausible, PlausibilityCheck, PlausibilityConfig};
use crate::postprocess::regularise::{RectangleFill, fill_rectangles};
use crate::postprocess::step::{PostprocessConfig, Postprocessor};

const NAME: &str = "fuse";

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
        })
    }

    /// Why the last frame's fused result was sent as the fail-safe, when it was implausible.
    pub fn last_verdict(&self) -> Option<Implausible> {
        self.last_verdict
    }
}

impl Stage for FuseStage {
    fn name(&self) -> &'static str {
        NAME
    }

    fn process(&mut self, slot: &mut Slot) -> Result<(), StageError> {
        let err = |e: PostprocessError| StageError { stage: NAME, message: e.to_string() };
        let pixels = self.width * self.height;
        slot.mask.resize(pixels, 0);
        slot.confidence.resize(pixels, 0);
        let all_models = if self.models == 0 { 0 } else { (1u32 << self.models) - 1 };
        let present = all_models & slot.models_ok;
        slot.failed_models = all_models & !present;
        self.last_verdict = None;
        let Some(fuser) = self.fuser.as_mut().filter(|_| present != 0) else {
            slot.fail_safe(pixels);
            return Ok(());
        };
        if slot.model_masks.len() < self.models {
            slot.model_masks.resize_with(self.models, Vec::new);
        }
        for (i, mask) in slot.model_masks.iter_mut().enumerate().take(self.models) {
            if present & (1 << i) != 0 {
                self.post.process_in_place(self.width, self.height, mask).map_err(err)?;
            } else {
                // A failed model votes brick everywhere.
                mask.clear();
                mask.resize(pixels, crate::frame::MASK_BRICK);
            }
        }
        let mut inputs: [Option<&[u8]>; MAX_MODELS] = [None; MAX_MODELS];
        for (i, input) in inputs.iter_mut().enumerate().take(self.models) {
            *input = Some(&slot.model_masks[i]);
        }
        fuser
            .fuse(self.width, self.height, &inputs[..self.models], &mut slot.mask, Some(&mut slot.confidence))
            .map_err(err)?;
        if slot.failed_models != 0 {
            slot.flags |= FLAG_DEGRADED;
        }
        if self.rectangles.enabled {
            let (ws, comps) = (&mut self.components_ws, &mut self.components);
            fill_rectangles(self.width, self.height, &mut slot.mask, &self.rectangles, ws, comps)
                .map_err(err)?;
        }
        let verdict = self
            .plausibility
            .check(self.width, self.height, &slot.mask, Some(&slot.confidence), fuser.threshold())
            .map_err(err)?;
        if let Some(v) = verdict {
            tracing::debug!(sequence = slot.sequence, reason = %v, "implausible result: sent as the fail-safe");
            slot.fail_safe(pixels);
            slot.implausible = true;
            self.last_verdict = Some(v);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{MASK_BRICK, MASK_MORTAR};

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

    fn slot(masks: &[Vec<u8>], ok: u32) -> Slot {
        let mut s = Slot::default();
        s.begin_frame(0);
        s.model_masks = masks.to_vec();
        s.models_ok = ok;
        s
    }

    #[test]
    fn a_plausible_wall_goes_out_as_fused() {
        let mut f = stage(2, PlausibilityConfig::default());
        let mut s = slot(&[wall(), wall()], 0b11);
        f.process(&mut s).unwrap();
        assert_eq!(s.mask, wall());
        assert_eq!(s.flags & FLAG_DEGRADED, 0);
        assert!(!s.implausible && f.last_verdict().is_none());
    }

    #[test]
    fn an_all_mortar_frame_goes_out_as_all_brick_flagged() {
        let mut f = stage(2, PlausibilityConfig::default());
        let mortar = vec![MASK_MORTAR; W * H];
        let mut s = slot(&[mortar.clone(), mortar], 0b11);
        f.process(&mut s).unwrap();
        assert!(s.mask.iter().all(|&m| m == MASK_BRICK));
        assert!(s.confidence.iter().all(|&c| c == 0));
        assert_ne!(s.flags & FLAG_DEGRADED, 0);
        assert!(s.implausible);
        assert!(matches!(f.last_verdict(), Some(Implausible::MortarShare { share, .. }) if share == 1.0));
        // The next, plausible frame is judged afresh.
        let mut s2 = slot(&[wall(), wall()], 0b11);
        f.process(&mut s2).unwrap();
        assert_eq!(s2.mask, wall());
        assert!(!s2.implausible && f.last_verdict().is_none());
    }

    #[test]
    fn with_the_check_off_an_all_mortar_frame_goes_out_as_it_is() {
        let off = PlausibilityConfig { enabled: false, ..PlausibilityConfig::default() };
        let mut f = stage(1, off);
        let mut s = slot(&[vec![MASK_MORTAR; W * H]], 0b1);
        f.process(&mut s).unwrap();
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
        let mut s = slot(&[wall(), Vec::new()], 0b01);
        f.process(&mut s).unwrap();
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
        let mut s3 = slot(&[wall(), wall(), Vec::new()], 0b011);
        f3.process(&mut s3).unwrap();
        assert_eq!(s3.mask, wall());
        assert_eq!(s3.failed_models, 0b100);
        for (&m, &c) in s3.mask.iter().zip(&s3.confidence) {
            assert_eq!(c, if m == MASK_BRICK { 255 } else { 85 });
        }
    }

    #[test]
    fn no_model_at_all_is_the_fail_safe() {
        let mut f = stage(2, PlausibilityConfig::default());
        let mut s = slot(&[Vec::new(), Vec::new()], 0);
        f.process(&mut s).unwrap();
        assert_eq!(s.mask.len(), W * H);
        assert!(s.mask.iter().all(|&m| m == MASK_BRICK));
        assert_eq!(s.failed_models, 0b11);
        assert_ne!(s.flags & FLAG_DEGRADED, 0);
    }
}
