//! Offline segmentation exactly as the daemon does it: the daemon's stage list
//! ([`crate::stages`]), built from the daemon's config the daemon's way, run in sequence on one
//! [`Slot`] per frame, with no threads or queues in between (`brickseg segment`, `eval`).
//!
//! Why it shares the daemon's code instead of calling the classifiers directly: the fused mask
//! a client receives is the output of the stages (the LUT, not the exact models; closing and
//! component cleaning per mask; weighted fusion; rectangle completion; plausibility).
//! [`DaemonStages::build`] is the one place those stages are made and ordered, so `segment`'s
//! fused mask is byte-identical to the daemon's for the same capture frame. The pipeline adds
//! nothing to a slot beyond what [`Slot::begin_frame`] resets, and its stages see frames in
//! source order, as here.
//! Stages may keep state from frame to frame (the preprocess chain's temporal filter), so a
//! [`Segmenter`] must see a capture's frames in order from the first, as the daemon's
//! lossless replay does.
//!
//! Photos (PNG/JPG, no depth) are built without the preprocess stage, which needs a depth
//! frame; the bundle must then be colour-only ([`Segmenter::for_photo`] names the model that is not). The UNet
//! runs on photos as on frames.
//!
//! Per frame the output ([`Segmented`]) holds each model's mask as the classify stage wrote it
//! (before the fuse stage's per-mask cleaning, i.e. the model's own decision through the LUT),
//! the same masks after cleaning (what was fused), the fused mask and its confidence.

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::classify::bundle::Bundle;
use crate::frame::{Frame, StreamDescription};
use crate::pipeline::{Slot, StageError};
use crate::postprocess::plausible::Implausible;
use crate::stages::{BuildError, DaemonStages, FrameProducts, StageSettings};

/// Errors of building or running the stages.
#[derive(Debug, Error)]
pub enum SegmentError {
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error("bundle {bundle}: model {model} uses the {domain} domain, which needs depth; {input} has none")]
    NeedsDepth { bundle: PathBuf, model: String, domain: String, input: String },
    #[error("frame {index}: {source}")]
    Stage {
        index: u64,
        #[source]
        source: StageError,
    },
    #[error("frame {index}: {what} has {got} bytes, the stream needs {expected}")]
    FrameSize { index: u64, what: &'static str, got: usize, expected: usize },
}

pub type Result<T> = std::result::Result<T, SegmentError>;

/// One frame's result; borrowed from the [`Segmenter`] until its next frame.
#[derive(Debug, Clone, Copy)]
pub struct Segmented<'a> {
    /// Each model's mask from the classify stage (1 brick, 0 mortar), in
    /// [`Segmenter::model_names`] order.
    pub model_masks: &'a [Vec<u8>],
    /// The same masks after the fuse stage's closing and component cleaning.
    pub cleaned_masks: &'a [Vec<u8>],
    /// The fused mask the daemon sends (1 brick, 0 mortar).
    pub fused: &'a [u8],
    /// The same before the safety margin grew its bricks (`fused` itself without a margin).
    pub before_margin: &'a [u8],
    /// Fused brick confidence 0..=255.
    pub confidence: &'a [u8],
    /// Output flags (`output::protocol`), e.g. degraded.
    pub flags: u32,
    /// Bit i: model i failed on this frame.
    pub failed_models: u32,
    /// Camera to wall-plane distance, mm (0 without depth or plane).
    pub wall_distance_mm: f32,
    /// The depth aligned to the colour frame (Z16 in the stream's depth unit, 0 = none); empty
    /// for photos.
    pub aligned_depth: &'a [u16],
    /// Why the fused result was implausible for a brick wall and `fused` is the fail-safe (all
    /// brick, flagged degraded) instead; `None` for a plausible result.
    pub implausible: Option<Implausible>,
}

/// Runs the daemon's stages on one frame at a time.
pub struct Segmenter {
    stages: DaemonStages,
    desc: StreamDescription,
    slot: Slot<FrameProducts>,
    sequence: u64,
}

impl Segmenter {
    /// The daemon's stages for frames of `desc` (a capture or camera stream, with depth).
    pub fn new(
        settings: &StageSettings,
        bundle: Option<(&Bundle, &Path)>,
        desc: &StreamDescription,
    ) -> Result<Segmenter> {
        let stages = DaemonStages::build(settings, bundle, desc, true)?;
        Ok(Segmenter::from_stages(stages, desc))
    }

    /// The stages for RGB8 photos of `width` x `height`: no preprocess stage, the bundle's
    /// models and, with `[unet]`, the UNet at the working size [`crate::unet::Unet::load`]
    /// picks for the photo's size (a model of free size; one of fixed size takes photos of its
    /// aspect ratio only), the cleaning's pixel sizes in proportion to the photo's size
    /// ([`StageSettings::for_image_size`]). Every model of the bundle must be colour-only;
    /// `photo` names the input in that error.
    pub fn for_photo(
        settings: &StageSettings,
        bundle: (&Bundle, &Path),
        width: u32,
        height: u32,
        photo: &str,
    ) -> Result<Segmenter> {
        check_colour_only(bundle.0, bundle.1, photo)?;
        let desc = StreamDescription::photo(width, height);
        let settings = settings.for_image_size(width, height);
        let stages = DaemonStages::build(&settings, Some(bundle), &desc, false)?;
        Ok(Segmenter::from_stages(stages, &desc))
    }

    fn from_stages(stages: DaemonStages, desc: &StreamDescription) -> Segmenter {
        let mut slot = Slot::<FrameProducts>::for_stream(desc);
        slot.products.raw_votes = Some(Vec::new());
        Segmenter { stages, desc: desc.clone(), slot, sequence: 0 }
    }

    /// The bundle's model names, in mask order.
    pub fn model_names(&self) -> &[String] {
        &self.stages.model_names
    }

    /// Fusion weight of each model.
    pub fn weights(&self) -> &[f64] {
        &self.stages.weights
    }

    /// The stream it takes.
    pub fn description(&self) -> &StreamDescription {
        &self.desc
    }

    /// Width and height of the frames it takes.
    pub fn size(&self) -> (usize, usize) {
        (self.desc.color.width as usize, self.desc.color.height as usize)
    }

    /// Runs the stages on `frame` (the next frame of the stream, in order).
    pub fn process(&mut self, frame: &Frame) -> Result<Segmented<'_>> {
        let index = self.sequence;
        let want = self.desc.color.frame_bytes();
        if frame.color.len() != want {
            return Err(SegmentError::FrameSize {
                index,
                what: "colour",
                got: frame.color.len(),
                expected: want,
            });
        }
        let slot = &mut self.slot;
        slot.frame.clone_from(frame);
        // As the pipeline's source thread does for every frame it hands on.
        slot.begin_frame(index);
        self.sequence += 1;
        self.stages.run_in_sequence(slot).map_err(|source| SegmentError::Stage { index, source })?;
        let n = self.stages.model_names.len();
        let p = &slot.products;
        let raw = p.raw_votes.as_deref().unwrap_or_default();
        Ok(Segmented {
            model_masks: &raw[..n.min(raw.len())],
            cleaned_masks: &p.votes.masks[..n.min(p.votes.masks.len())],
            fused: &p.fused.mask,
            before_margin: self.stages.before_margin().unwrap_or(&p.fused.mask),
            confidence: &p.fused.confidence,
            flags: p.fused.flags,
            failed_models: p.fused.failed_models,
            wall_distance_mm: p.pre.wall_distance_mm,
            aligned_depth: &p.pre.aligned_depth,
            implausible: self.stages.last_verdict(),
        })
    }
}

/// Refuses a bundle with a model that needs depth, for an input without it (`input` names it).
pub fn check_colour_only(bundle: &Bundle, path: &Path, input: &str) -> Result<()> {
    match bundle.entries.iter().find(|e| e.classifier.domain.needs_depth()) {
        Some(e) => Err(SegmentError::NeedsDepth {
            bundle: path.to_path_buf(),
            model: e.name.clone(),
            domain: e.classifier.domain.name().into(),
            input: input.into(),
        }),
        None => Ok(()),
    }
}

/// Overlay tint of a pixel predicted brick (and not an error): green, blended half and half
/// with the photo.
pub const OVERLAY_BRICK: [u8; 3] = [0, 200, 0];
/// Overlay tint of a pixel predicted mortar (and not an error): blue, blended half and half.
pub const OVERLAY_MORTAR: [u8; 3] = [0, 80, 255];
/// A brick pixel predicted mortar, the dangerous error (the mill would cut the brick): solid
/// red, the photo not shown.
pub const OVERLAY_BRICK_AS_MORTAR: [u8; 3] = [255, 0, 0];
/// A mortar pixel predicted brick (mortar left in the joint): solid yellow.
pub const OVERLAY_MORTAR_AS_BRICK: [u8; 3] = [255, 255, 0];

/// An error overlay in the manner of the paper's Fig. 8: the RGB8 `photo` with the
/// `predicted` mask coloured over it, brick [`OVERLAY_BRICK`] and mortar [`OVERLAY_MORTAR`]
/// (each `(photo + tint)` halved, rounding up, per channel), and, where `truth` says otherwise, the errors
/// in solid colours: brick called mortar [`OVERLAY_BRICK_AS_MORTAR`] (red), mortar called brick
/// [`OVERLAY_MORTAR_AS_BRICK`] (yellow). Pixels the prediction leaves undecided (255) show the
/// photo as it is; pixels the truth ignores (255) show the prediction's tint only.
pub fn error_overlay(photo: &[u8], predicted: &[u8], truth: Option<&[u8]>) -> Vec<u8> {
    use crate::frame::{MASK_BRICK, MASK_MORTAR};
    let blend = |p: &[u8], t: [u8; 3]| {
        let mut o = [0u8; 3];
        for c in 0..3 {
            o[c] = (u16::from(p[c]) + u16::from(t[c])).div_ceil(2) as u8;
        }
        o
    };
    let mut out = Vec::with_capacity(predicted.len() * 3);
    for (i, (p, &m)) in photo.chunks_exact(3).zip(predicted).enumerate() {
        let t = truth.map_or(crate::frame::MASK_IGNORE, |t| t[i]);
        let rgb = match (m, t) {
            (MASK_MORTAR, MASK_BRICK) => OVERLAY_BRICK_AS_MORTAR,
            (MASK_BRICK, MASK_MORTAR) => OVERLAY_MORTAR_AS_BRICK,
            (MASK_BRICK, _) => blend(p, OVERLAY_BRICK),
            (MASK_MORTAR, _) => blend(p, OVERLAY_MORTAR),
            _ => [p[0], p[1], p[2]],
        };
        out.extend_from_slice(&rgb);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::features::{DepthFeature, FeatureDomain};
    use crate::frame::{MASK_BRICK, MASK_MORTAR};
    use crate::postprocess::plausible::PlausibilityConfig;
    use crate::postprocess::regularise::RectangleFill;
    use crate::postprocess::step::PostprocessConfig;
    use crate::preprocess::config::PreprocessConfig;

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-color.json");

    fn settings() -> StageSettings {
        StageSettings {
            preprocess: PreprocessConfig::author_default(),
            postprocess: PostprocessConfig::default(),
            threshold: 140.0,
            rectangles: RectangleFill::default(),
            plausibility: PlausibilityConfig::default(),
            unet: None,
            adaptive: None,
            safety_margin_mm: 0.0,
            score_temperature: 1.0,
        }
    }

    #[test]
    fn a_photo_of_two_halves_is_brick_then_mortar() {
        let path = Path::new(SHIPPED);
        let bundle = Bundle::load(path).unwrap();
        let mut s = Segmenter::for_photo(&settings(), (&bundle, path), 64, 32, "two-halves").unwrap();
        assert_eq!(s.model_names().len(), 7);
        assert!((s.weights().iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let color =
            (0..64 * 32).flat_map(|p| if p % 64 < 32 { [180u8, 80, 60] } else { [185, 180, 170] }).collect();
        let mut frame = Frame { color, ..Frame::default() };
        let out = s.process(&frame).unwrap();
        assert_eq!(out.model_masks.len(), 7);
        assert_eq!((out.fused[0], out.fused[63]), (MASK_BRICK, MASK_MORTAR));
        assert!(out.confidence[0] > out.confidence[63]);
        assert_eq!(out.flags, 0);
        frame.color.pop();
        assert!(matches!(s.process(&frame), Err(SegmentError::FrameSize { index: 1, .. })));
    }

    #[test]
    fn pixel_sizes_follow_the_image_size() {
        let s = settings();
        let sized = |w, h| {
            let t = s.for_image_size(w, h);
            let p = &t.postprocess;
            (
                p.kernel_size,
                p.min_island_area,
                p.min_hole_area,
                t.rectangles.min_area,
                t.rectangles.max_box_area,
            )
        };
        let (r, p) = (&s.rectangles, &s.postprocess);
        let own = (p.kernel_size, p.min_island_area, p.min_hole_area, r.min_area, r.max_box_area);
        assert_eq!(own, (5, 500, 500, 2000, 18_000));
        assert_eq!(sized(848, 480), own, "the daemon's frame keeps them");
        // A quarter of the pixels: half the side, 5 x 0.5 = 2.5 -> 3 (halves up).
        assert_eq!(sized(424, 240), (3, 125, 125, 500, 4500));
        // 224 x 224 = 0.1233 of the pixels: 5 x 0.351 = 1.76 -> 1, 61.6 -> 62.
        assert_eq!(sized(224, 224), (1, 62, 62, 247, 2219));
        // Twice the side: 10 -> 11 (the nearest odd at or above a half).
        assert_eq!(sized(1696, 960).0, 11);
        // Areas never fall to 1 or 0 (which switch a filter off), and off stays off.
        assert_eq!(sized(8, 8), (1, 2, 2, 2, 3));
        let mut off = s.clone();
        off.postprocess.min_hole_area = 0;
        off.postprocess.min_island_area = 1;
        let t = off.for_image_size(224, 224);
        assert_eq!((t.postprocess.min_island_area, t.postprocess.min_hole_area), (1, 0));
    }

    #[test]
    fn a_photo_keeps_joints_thinner_than_the_daemons_kernel() {
        // 224 x 224, red bricks 40 x 12 px between 3 px grey joints: the daemon's 5 x 5 closing
        // at its own size would shut every joint; in proportion (1 px, no closing) they stay.
        let path = Path::new(SHIPPED);
        let bundle = Bundle::load(path).unwrap();
        let (w, h) = (224usize, 224usize);
        let joint =
            |x: usize, y: usize| y % 15 < 3 || (x + if (y / 15).is_multiple_of(2) { 0 } else { 21 }) % 43 < 3;
        let color = (0..w * h)
            .flat_map(|p| if joint(p % w, p / w) { [185u8, 180, 170] } else { [180, 80, 60] })
            .collect();
        let frame = Frame { color, ..Frame::default() };
        let mut seg =
            Segmenter::for_photo(&settings(), (&bundle, path), w as u32, h as u32, "joints").unwrap();
        let out = seg.process(&frame).unwrap();
        let joints = (0..w * h).filter(|&p| joint(p % w, p / w)).count();
        let found = (0..w * h).filter(|&p| joint(p % w, p / w) && out.fused[p] == MASK_MORTAR).count();
        assert!(found * 10 > joints * 9, "{found} of {joints} joint pixels found");
        // The same photo cleaned at the daemon's sizes loses them: what the scaling is for.
        let desc = StreamDescription::photo(w as u32, h as u32);
        let stages = DaemonStages::build(&settings(), Some((&bundle, path)), &desc, false).unwrap();
        let mut unscaled = Segmenter::from_stages(stages, &desc);
        let out = unscaled.process(&frame).unwrap();
        let kept = (0..w * h).filter(|&p| joint(p % w, p / w) && out.fused[p] == MASK_MORTAR).count();
        assert!(kept * 10 < joints, "{kept} of {joints} joint pixels kept by the 5 x 5 closing");
    }

    #[test]
    fn overlay_colours_at_known_pixels() {
        // Four pixels: brick right, mortar right, brick called mortar, mortar called brick;
        // then one the prediction leaves undecided and one the truth ignores.
        let photo = [100u8, 50, 20].repeat(6);
        let predicted = [1, 0, 0, 1, 255, 0];
        let truth = [1, 0, 1, 0, 1, 255];
        let o = error_overlay(&photo, &predicted, Some(&truth));
        assert_eq!(&o[0..3], &[50, 125, 10]);
        assert_eq!(&o[3..6], &[50, 65, 138]);
        assert_eq!(&o[6..9], &OVERLAY_BRICK_AS_MORTAR);
        assert_eq!(&o[9..12], &OVERLAY_MORTAR_AS_BRICK);
        assert_eq!(&o[12..15], &[100, 50, 20]);
        assert_eq!(&o[15..18], &[50, 65, 138]);
        assert_eq!(error_overlay(&photo, &predicted, None)[6..9], [50, 65, 138]);
    }

    #[test]
    fn a_depth_model_is_refused_for_photos_naming_it() {
        let path = Path::new(SHIPPED);
        let mut bundle = Bundle::load(path).unwrap();
        bundle.entries[5].classifier.domain = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
        let e =
            Segmenter::for_photo(&settings(), (&bundle, path), 8, 8, "wall.jpg").err().unwrap().to_string();
        let name = &bundle.entries[5].name;
        assert!(e.contains(name.as_str()) && e.contains("wall.jpg") && e.contains("hsv-d-plane"), "{e}");
    }
}
