//! The pre-processing step as a stage of the real-time pipeline ([`crate::pipeline::Stage`]).
//!
//! It runs [`Preprocessor`] on the slot's frame and writes the filtered depth aligned to colour
//! into `slot.aligned_depth`, the height above the fitted wall plane into `slot.height_mm`
//! (when `[features] plane_height` is on; the plane-relative depth models read it), and the
//! camera's perpendicular distance to that plane (`|d|` of the plane, millimetres; 0 when no
//! plane was found) into `slot.wall_distance_mm`. The stage does not compute the HSV and
//! texture planes, whatever `[features]` says: the slot has no place for them and the classify
//! stage does not need them (its lookup tables are indexed by RGB, of which HSV is a function),
//! so computing them would only cost time on every frame.

use super::config::PreprocessConfig;
use super::pipeline::Preprocessor;
use super::{PreprocessError, Result};
use crate::frame::StreamDescription;
use crate::pipeline::{Slot, Stage, StageError};

/// Name in logs and statistics.
const NAME: &str = "preprocess";

/// The pipeline stage.
#[derive(Debug)]
pub struct PreprocessStage {
    pre: Preprocessor,
}

impl PreprocessStage {
    /// Builds the stage; alignment must be on (the slot's depth plane is in the colour frame).
    pub fn new(config: &PreprocessConfig, desc: &StreamDescription) -> Result<Self> {
        if !config.align.enabled {
            return Err(PreprocessError::Config(
                "the pipeline stage writes depth aligned to colour: enable [align]".to_string(),
            ));
        }
        let mut config = config.clone();
        config.features.hsv = false;
        config.features.texture = false;
        Ok(PreprocessStage { pre: Preprocessor::new(&config, desc)? })
    }

    /// The per-frame pre-processor (its last output holds the depth planes).
    pub fn preprocessor(&self) -> &Preprocessor {
        &self.pre
    }
}

impl Stage for PreprocessStage {
    fn name(&self) -> &'static str {
        NAME
    }

    fn process(&mut self, slot: &mut Slot) -> std::result::Result<(), StageError> {
        let out = self
            .pre
            .process(&slot.frame.depth, &slot.frame.color)
            .map_err(|e| StageError { stage: NAME, message: e.to_string() })?;
        slot.aligned_depth.clear();
        slot.aligned_depth.extend_from_slice(&out.depth);
        slot.height_mm.clear();
        slot.height_mm.extend_from_slice(&out.height_mm);
        slot.wall_distance_mm = out.plane.map_or(0.0, |p| p.d.abs() as f32);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::*;

    #[test]
    fn writes_aligned_depth_and_wall_distance() {
        let i = Intrinsics::pinhole(16, 8, 20.0, 20.0, 8.0, 4.0);
        let desc = StreamDescription::bare(i, i, PixelFormat::Rgb8, Extrinsics::IDENTITY, 100.0);
        let mut stage = PreprocessStage::new(&PreprocessConfig::author_default(), &desc).unwrap();
        assert_eq!(stage.name(), "preprocess");
        let mut slot = Slot::for_stream(&desc);
        slot.frame.depth = vec![1800; 128];
        slot.frame.color = vec![100; 16 * 8 * 3];
        stage.process(&mut slot).unwrap();
        assert_eq!(slot.aligned_depth, vec![1800u16; 128]);
        // A flat wall: every pixel on the plane.
        assert_eq!(slot.height_mm.len(), 128);
        assert!(slot.height_mm.iter().all(|h| h.abs() < 1e-3), "{:?}", slot.height_mm);
        assert!((slot.wall_distance_mm - 180.0).abs() < 0.01, "{}", slot.wall_distance_mm);
        slot.frame.depth.pop();
        let e = stage.process(&mut slot).unwrap_err();
        assert_eq!(e.stage, "preprocess");
        let mut cfg = PreprocessConfig::author_default();
        cfg.align.enabled = false;
        assert!(PreprocessStage::new(&cfg, &desc).is_err());
    }
}
