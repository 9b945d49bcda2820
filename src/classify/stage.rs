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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::features::{DepthFeature, FeatureDomain};
    use crate::frame::{Extrinsics, Intrinsics};

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-color.json");

    fn desc() -> StreamDescription {
        let i = Intrinsics::pinhole(16, 8, 20.0, 20.0, 8.0, 4.0);
        StreamDescription::bare(i, i, PixelFormat::Rgb8, Extrinsics::IDENTITY, 100.0)
    }

    #[test]
    fn bundles_the_daemon_cannot_serve_are_refused_at_start_up() {
        let path = Path::new(SHIPPED);
        let bundle = Bundle::load(path).unwrap();
        let (_, names, scores) = ClassifyStage::new(&bundle, path, &desc()).unwrap();
        assert_eq!((names.len(), scores.len()), (7, 7));

        let mut depth = bundle.clone();
        depth.entries[2].classifier.domain = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
        let err = ClassifyStage::new(&depth, path, &desc()).err().unwrap().to_string();
        assert!(err.contains("--no-depth") && err.contains("models-color.json"), "{err}");

        let mut unscored = bundle.clone();
        unscored.entries[0].test_scores = None;
        let err = ClassifyStage::new(&unscored, path, &desc()).err().unwrap().to_string();
        assert!(err.contains("no test scores"), "{err}");

        let mut empty = bundle;
        empty.entries.clear();
        assert!(ClassifyStage::new(&empty, path, &desc()).err().unwrap().to_string().contains("no model"));
    }

    #[test]
    fn every_model_writes_a_mask_and_yuyv_is_converted() {
        let path = Path::new(SHIPPED);
        let bundle = Bundle::load(path).unwrap();
        let mut d = desc();
        d.color.format = PixelFormat::Yuyv;
        let (mut stage, _, _) = ClassifyStage::new(&bundle, path, &d).unwrap();
        let mut slot = Slot::for_stream(&d);
        // Brick-red in the left half, mortar-grey in the right, as YUYV (Y0 U Y1 V).
        slot.frame.color = (0..16 * 8 / 2)
            .flat_map(|p| if p % 8 < 4 { [95u8, 100, 95, 190] } else { [180, 128, 180, 128] })
            .collect();
        stage.process(&mut slot).unwrap();
        assert_eq!(slot.models_ok, 0b111_1111);
        assert_eq!(slot.model_masks.len(), 7);
        for mask in &slot.model_masks {
            assert_eq!(mask.len(), 128);
            assert!(mask[0] == 1 && mask[15] == 0, "left brick, right mortar: {mask:?}");
        }
    }
}
