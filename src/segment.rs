//! Offline segmentation exactly as the daemon does it: the daemon's stages, built from the
//! daemon's config the daemon's way, run in sequence on one [`Slot`] per frame, with no threads
//! or queues in between (issue 4, `brickseg segment`).
//!
//! Why it shares the daemon's code instead of calling the classifiers directly: the fused mask
//! a client receives is the output of `PreprocessStage -> ClassifyStage -> FuseStage` (the LUT,
//! not the exact models; closing and component cleaning per mask; softmax-weighted fusion;
//! rectangle completion). [`DaemonStages::build`] is the one place those stages are made from a
//! [`Config`] and a bundle, so `segment`'s fused mask is byte-identical to the daemon's for the
//! same capture frame. The pipeline adds nothing to a slot beyond what [`Segmenter::process`]
//! resets (sequence, flags, model bits), and its stages see frames in source order, as here.
//! Stages may keep state from frame to frame (the preprocess chain's temporal filter), so a
//! [`Segmenter`] must see a capture's frames in order from the first, as the daemon's
//! lossless replay does.
//!
//! Photos (PNG/JPG, no depth) skip the preprocess stage, which needs a depth frame; the bundle
//! must then be colour-only ([`Segmenter::for_photo`] names the model that is not). The UNet
//! runs on photos as on frames.
//!
//! Per frame the output ([`Segmented`]) holds each model's mask as the classify stage wrote it
//! (before the fuse stage's per-mask cleaning, i.e. the model's own decision through the LUT),
//! the same masks after cleaning (what was fused), the fused mask and its confidence.

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::classify::ClassifyError;
use crate::classify::bundle::Bundle;
use crate::classify::stage::ClassifyStage;
use crate::config::Config;
use crate::config::UnetConfig;
use crate::frame::{Frame, StreamDescription};
use crate::pipeline::{Slot, Stage, StageError};
use crate::postprocess::PostprocessError;
use crate::postprocess::fusion::{Fuser, softmax_weights};
use crate::postprocess::plausible::{Implausible, PlausibilityConfig};
use crate::postprocess::regularise::RectangleFill;
use crate::postprocess::stage::FuseStage;
use crate::postprocess::step::PostprocessConfig;
use crate::preprocess::PreprocessError;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::stage::PreprocessStage;
use crate::score::ModelScore;
use crate::unet::UnetError;
use crate::unet::stage::{ScoreError, UnetStage, training_score};

/// Errors of building or running the stages.
#[derive(Debug, Error)]
pub enum SegmentError {
    #[error("[preprocess]: {0}")]
    Preprocess(#[from] PreprocessError),
    #[error("classifiers: {0}")]
    Classify(#[from] ClassifyError),
    #[error("{0}")]
    Unet(#[from] UnetError),
    #[error("{0}")]
    UnetScore(#[from] ScoreError),
    #[error("fusion weights: {0}")]
    Fusion(PostprocessError),
    #[error("[postprocess]: {0}")]
    Postprocess(PostprocessError),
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

/// What of the daemon's config the stages are built from.
#[derive(Debug, Clone)]
pub struct StageSettings {
    pub preprocess: PreprocessConfig,
    pub postprocess: PostprocessConfig,
    /// `[fusion] threshold`.
    pub threshold: f64,
    /// `[fusion] rectangle_fill`.
    pub rectangles: RectangleFill,
    /// `[fusion.plausibility]`.
    pub plausibility: PlausibilityConfig,
    /// `[unet]`: the eighth classifier, after the bundle's models.
    pub unet: Option<UnetConfig>,
}

impl StageSettings {
    /// The settings of a loaded daemon config.
    pub fn from_config(config: &Config) -> StageSettings {
        StageSettings {
            preprocess: config.preprocess.clone(),
            postprocess: config.postprocess.clone(),
            threshold: config.threshold,
            rectangles: config.rectangles,
            plausibility: config.plausibility,
            unet: config.unet.clone(),
        }
    }
}

/// The daemon's processing stages, in their order.
pub struct DaemonStages {
    /// Depth filters and alignment; `None` for photos (no depth).
    pub preprocess: Option<PreprocessStage>,
    /// `None` without a bundle.
    pub classify: Option<ClassifyStage>,
    /// `None` without `[unet]`. With neither classifier, the fuse stage emits its all-brick
    /// fail-safe.
    pub unet: Option<UnetStage>,
    pub fuse: FuseStage,
    /// The bundle's model names, then `unet`, in mask order.
    pub model_names: Vec<String>,
    /// The fusion weight of each model (softmax of the bundle's test scores, paper eq. 5).
    pub weights: Vec<f64>,
}

impl DaemonStages {
    /// Builds the stages for frames of `desc`: the preprocess stage when `with_depth`, the
    /// classify stage from `bundle` (read from `bundle_path`, which names it in errors), and
    /// the fuse stage with the bundle's fusion weights.
    pub fn build(
        settings: &StageSettings,
        bundle: Option<(&Bundle, &Path)>,
        desc: &StreamDescription,
        with_depth: bool,
    ) -> Result<DaemonStages> {
        let preprocess =
            if with_depth { Some(PreprocessStage::new(&settings.preprocess, desc)?) } else { None };
        let (classify, mut scores, mut model_names) = match bundle {
            Some((bundle, path)) => {
                let (stage, names, scores) = ClassifyStage::new(bundle, path, desc)?;
                if with_depth && stage.needs_plane_height() && !settings.preprocess.features.plane_height {
                    return Err(SegmentError::Preprocess(PreprocessError::Config(format!(
                        "the bundle {} has plane-relative depth models: set [features] plane_height = true",
                        path.display()
                    ))));
                }
                (Some(stage), scores, names)
            }
            None => (None, Vec::new(), Vec::new()),
        };
        let unet = match &settings.unet {
            Some(u) => {
                let score = training_score(&u.training_log)?;
                let stage = UnetStage::new(&u.model, u.threads, desc, model_names.len())?;
                scores.push(score);
                model_names.push("unet".to_string());
                Some(stage)
            }
            None => None,
        };
        let share = settings.unet.as_ref().and_then(|u| u.fusion_share).filter(|_| unet.is_some());
        let fuser = if scores.is_empty() {
            None
        } else {
            let weights = fusion_weights(&scores, share).map_err(SegmentError::Fusion)?;
            Some(Fuser::from_weights(&weights, settings.threshold).map_err(SegmentError::Fusion)?)
        };
        let weights = fuser.as_ref().map_or_else(Vec::new, |f| f.weights().to_vec());
        let (width, height) = (desc.color.width as usize, desc.color.height as usize);
        let fuse = FuseStage::new(
            width,
            height,
            fuser,
            settings.postprocess.clone(),
            settings.rectangles,
            settings.plausibility,
        )
        .map_err(SegmentError::Postprocess)?;
        Ok(DaemonStages { preprocess, classify, unet, fuse, model_names, weights })
    }

    /// The daemon's stages for frames with depth, as `config` says, its bundle loaded from
    /// `config.models` (none: the fail-safe chain). `brickseg run` and `brickseg bench` use it.
    pub fn from_config(config: &Config, desc: &StreamDescription) -> Result<DaemonStages> {
        let bundle = match &config.models {
            Some(path) => Some((Bundle::load(path)?, path.as_path())),
            None => None,
        };
        let bundle = bundle.as_ref().map(|(b, p)| (b, *p));
        DaemonStages::build(&StageSettings::from_config(config), bundle, desc, true)
    }

    /// The stages as the pipeline takes them.
    pub fn into_stages(self) -> Vec<Box<dyn Stage>> {
        let mut stages: Vec<Box<dyn Stage>> = Vec::new();
        if let Some(p) = self.preprocess {
            stages.push(Box::new(p));
        }
        if let Some(c) = self.classify {
            stages.push(Box::new(c));
        }
        if let Some(u) = self.unet {
            stages.push(Box::new(u));
        }
        stages.push(Box::new(self.fuse));
        stages
    }
}

/// The fusion weight of each model from its test score (`scores`, the UNet's last): the paper's
/// softmax over all of them (eq. 5), or, with `unet_share`, the UNet's weight `unet_share` and the
/// others' softmax weights scaled to share `1 - unet_share`.
///
/// Why a share: the seven models of a bundle all judge a pixel by its colour, and err together
/// where a wall's colours are unlike their training walls; the UNet judges the joint network
/// around the pixel. Softmax of test scores of 0.95-0.99 weighs all eight about equally, so the
/// one vote that reads structure is outvoted seven to one (the README, "On real walls").
pub fn fusion_weights(
    scores: &[ModelScore],
    unet_share: Option<f64>,
) -> std::result::Result<Vec<f64>, PostprocessError> {
    let Some(share) = unet_share.filter(|_| scores.len() > 1) else { return softmax_weights(scores) };
    let (others, _) = scores.split_at(scores.len() - 1);
    let mut weights: Vec<f64> = softmax_weights(others)?.iter().map(|w| w * (1.0 - share)).collect();
    weights.push(share);
    Ok(weights)
}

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
    /// Fused brick confidence 0..=255.
    pub confidence: &'a [u8],
    /// Output flags (`output::protocol`), e.g. degraded.
    pub flags: u32,
    /// Bit i: model i failed on this frame.
    pub failed_models: u32,
    /// Camera to wall-plane distance, mm (0 without depth or plane).
    pub wall_distance_mm: f32,
    /// Why the fused result was implausible for a brick wall and `fused` is the fail-safe (all
    /// brick, flagged degraded) instead; `None` for a plausible result.
    pub implausible: Option<Implausible>,
}

/// Runs the daemon's stages on one frame at a time.
pub struct Segmenter {
    stages: DaemonStages,
    desc: StreamDescription,
    slot: Slot,
    raw: Vec<Vec<u8>>,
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
    /// aspect ratio only). Every model of the bundle must be colour-only; `photo` names the
    /// input in that error.
    pub fn for_photo(
        settings: &StageSettings,
        bundle: (&Bundle, &Path),
        width: u32,
        height: u32,
        photo: &str,
    ) -> Result<Segmenter> {
        check_colour_only(bundle.0, bundle.1, photo)?;
        let desc = StreamDescription::photo(width, height);
        let stages = DaemonStages::build(settings, Some(bundle), &desc, false)?;
        Ok(Segmenter::from_stages(stages, &desc))
    }

    fn from_stages(stages: DaemonStages, desc: &StreamDescription) -> Segmenter {
        Segmenter { stages, desc: desc.clone(), slot: Slot::for_stream(desc), raw: Vec::new(), sequence: 0 }
    }

    /// The bundle's model names, in mask order.
    pub fn model_names(&self) -> &[String] {
        &self.stages.model_names
    }

    /// Fusion weight of each model.
    pub fn weights(&self) -> &[f64] {
        &self.stages.weights
    }

    /// Width and height of the frames it takes.
    pub fn size(&self) -> (usize, usize) {
        (self.desc.color.width as usize, self.desc.color.height as usize)
    }

    /// Runs the stages on `frame` (the next frame of the stream, in order). The preprocess
    /// stage runs when the frame has depth.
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
        let stage_err = |source| SegmentError::Stage { index, source };
        match (&mut self.stages.preprocess, frame.depth.is_empty()) {
            (Some(p), false) => p.process(slot).map_err(stage_err)?,
            _ => {
                slot.aligned_depth.clear();
                slot.wall_distance_mm = 0.0;
            }
        }
        if let Some(c) = &mut self.stages.classify {
            c.process(slot).map_err(stage_err)?;
        }
        if let Some(u) = &mut self.stages.unet {
            u.process(slot).map_err(stage_err)?;
        }
        self.raw.resize_with(slot.model_masks.len(), Vec::new);
        for (r, m) in self.raw.iter_mut().zip(&slot.model_masks) {
            r.clone_from(m);
        }
        self.stages.fuse.process(slot).map_err(stage_err)?;
        let n = self.stages.model_names.len();
        Ok(Segmented {
            model_masks: &self.raw[..n.min(self.raw.len())],
            cleaned_masks: &slot.model_masks[..n.min(slot.model_masks.len())],
            fused: &slot.mask,
            confidence: &slot.confidence,
            flags: slot.flags,
            failed_models: slot.failed_models,
            wall_distance_mm: slot.wall_distance_mm,
            implausible: self.stages.fuse.last_verdict(),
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

    const SHIPPED: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-color.json");

    fn settings() -> StageSettings {
        StageSettings {
            preprocess: PreprocessConfig::author_default(),
            postprocess: PostprocessConfig::default(),
            threshold: 140.0,
            rectangles: RectangleFill::default(),
            plausibility: PlausibilityConfig::default(),
            unet: None,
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
