//! The pipeline stage that turns the per-model masks of a slot into the output mask:
//! closing and component cleaning per mask (paper step 4), weighted fusion and the threshold
//! (step 5), then the rectangle completion.
//!
//! **Fail-safe.** When no model produced a mask for a frame (none configured, or every one
//! disabled or failed), the output is *all brick* with the degraded flag and a zero confidence
//! map. Brick is the safe answer: a pixel called brick is left alone by the mill, a pixel
//! called mortar is milled. The controller sees the flag and the failed-model bits and can
//! stop; it never receives a mask that would send the mill into a brick for lack of a model.

use crate::output::protocol::FLAG_DEGRADED;
use crate::pipeline::{Slot, Stage, StageError};
use crate::postprocess::PostprocessError;
use crate::postprocess::components::{Components, ComponentsWorkspace};
use crate::postprocess::fusion::Fuser;
use crate::postprocess::fusion::MAX_MODELS;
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
}

impl FuseStage {
    /// A stage for `models` masks of `width` x `height`, fused with `fuser` (None when there are
    /// no models yet).
    pub fn new(
        width: usize,
        height: usize,
        fuser: Option<Fuser>,
        post: PostprocessConfig,
        rectangles: RectangleFill,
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
        })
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
        let Some(fuser) = self.fuser.as_mut().filter(|_| present != 0) else {
            slot.mask.fill(crate::frame::MASK_BRICK);
            slot.confidence.fill(0);
            slot.flags |= FLAG_DEGRADED;
            return Ok(());
        };
        for (i, mask) in slot.model_masks.iter_mut().enumerate().take(self.models) {
            if present & (1 << i) != 0 {
                self.post.process_in_place(self.width, self.height, mask).map_err(err)?;
            }
        }
        let mut inputs: [Option<&[u8]>; MAX_MODELS] = [None; MAX_MODELS];
        for (i, input) in inputs.iter_mut().enumerate().take(self.models) {
            if present & (1 << i) != 0 {
                *input = Some(&slot.model_masks[i]);
            }
        }
        let outcome = fuser
            .fuse(self.width, self.height, &inputs[..self.models], &mut slot.mask, Some(&mut slot.confidence))
            .map_err(err)?;
        if outcome.renormalised {
            slot.flags |= FLAG_DEGRADED;
        }
        if self.rectangles.enabled {
            let (ws, comps) = (&mut self.components_ws, &mut self.components);
            fill_rectangles(self.width, self.height, &mut slot.mask, &self.rectangles, ws, comps)
                .map_err(err)?;
        }
        Ok(())
    }
}
