//! The classifiers as a pipeline stage: every model of a bundle compiled once, at start-up,
//! into one lookup table (see [`super::lut`]), so a frame costs one table read per pixel for
//! all of them. The stage writes one mask per model into the slot; the fuse stage
//! post-processes and fuses them with the bundle's test scores (paper eq. 5).
//!
//! Only colour-domain models (RGB, HSV) are served here so far: the depth domains need the
//! per-pixel wall-plane height in the slot, which the preprocess stage does not hand on yet.
//! A bundle with depth models is refused at start-up with that reason.

use std::path::Path;

use super::bundle::Bundle;
use super::features::ExtraKind;
use super::lut::{Lut, LutSpec};
use super::{ClassifyError, Result};
use crate::frame::{PixelFormat, StreamDescription};
use crate::pipeline::{Slot, Stage, StageError};
use crate::postprocess::fusion::ModelScore;
use crate::preprocess::color::yuyv_to_rgb;

const NAME: &str = "classify";

/// Bits per colour channel of the daemon's table: 6 agreed with the exact models on
/// 99.81-99.99 % of held-out pixels (tests/classify.rs) in a 256 KiB table.
pub const DAEMON_RGB_BITS: u8 = 6;

/// Runs every model of a bundle through one lookup table.
pub struct ClassifyStage {
    lut: Lut,
    models: usize,
    /// Width and height of a YUYV colour stream to convert, None for RGB8.
    yuyv: Option<(usize, usize)>,
    rgb: Vec<u8>,
    packed: Vec<u8>,
}

impl ClassifyStage {
    /// Compiles the bundle's models for frames of `desc`; returns the stage, the model names
    /// and their fusion scores (mean of test F1 and accuracy).
    pub fn new(
        bundle: &Bundle,
        path: &Path,
        desc: &StreamDescription,
    ) -> Result<(Self, Vec<String>, Vec<ModelScore>)> {
        let bad = |problem: String| ClassifyError::Bundle { path: path.to_path_buf(), problem };
        if bundle.entries.is_empty() {
            return Err(bad("the bundle holds no model".into()));
        }
        let mut scores = Vec::new();
        for e in &bundle.entries {
            if e.classifier.domain.extra() != ExtraKind::None {
                return Err(bad(format!(
                    "{} uses the {} domain: the daemon serves colour-only models so far (train with --no-depth)",
                    e.name,
                    e.classifier.domain.name()
                )));
            }
            let m = e.test_scores.as_ref().map(|s| s.confusion().metrics());
            let (Some(f1), Some(accuracy)) = (m.and_then(|m| m.f1), m.and_then(|m| m.accuracy)) else {
                return Err(bad(format!("{} has no test scores to weigh it by", e.name)));
            };
            scores.push(ModelScore { f1, accuracy });
        }
        let classifiers: Vec<_> = bundle.entries.iter().map(|e| &e.classifier).collect();
        let lut = Lut::compile(&classifiers, LutSpec { rgb_bits: DAEMON_RGB_BITS, extra: None })?;
        let pixels = desc.color.pixels();
        let stage = ClassifyStage {
            lut,
            models: classifiers.len(),
            yuyv: (desc.color.format == PixelFormat::Yuyv)
                .then_some((desc.color.width as usize, desc.color.height as usize)),
            rgb: vec![0; pixels * 3],
            packed: vec![0; pixels],
        };
        Ok((stage, bundle.entries.iter().map(|e| e.name.clone()).collect(), scores))
    }
}

impl Stage for ClassifyStage {
    fn name(&self) -> &'static str {
        NAME
    }

    fn process(&mut self, slot: &mut Slot) -> std::result::Result<(), StageError> {
        let err = |message: String| StageError { stage: NAME, message };
        let color: &[u8] = match self.yuyv {
            Some((w, h)) => {
                yuyv_to_rgb(&slot.frame.color, w, h, &mut self.rgb).map_err(|e| err(e.to_string()))?;
                &self.rgb
            }
            None => &slot.frame.color,
        };
        self.lut.classify(color, None, &mut self.packed).map_err(|e| err(e.to_string()))?;
        slot.model_masks.resize_with(self.models, Vec::new);
        for (bit, mask) in slot.model_masks.iter_mut().enumerate() {
            mask.resize(self.packed.len(), 0);
            Lut::unpack(&self.packed, bit, None, mask);
        }
        slot.models_ok = (1u32 << self.models) - 1;
        Ok(())
    }
}
