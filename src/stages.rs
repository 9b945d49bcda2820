//! The daemon's stages in one place: what each one reads and writes of a frame, the order they
//! run in, and how they are built from the stage settings (`Config::stage_settings`) and a model
//! bundle. `brickseg run` and `brickseg bench` hand the list to the pipeline (a thread per stage
//! or group of stages); `segment::Segmenter` (`brickseg segment`, the fusion row of `eval`) runs
//! the same list in sequence on one slot. There is no other copy of the order.
//!
//! A frame's products ([`FrameProducts`]) are one per layer, each made by one stage:
//!
//! | stage | reads | writes |
//! |---|---|---|
//! | preprocess | the frame (depth, colour) | [`Preprocessed`]: aligned depth, plane height, wall distance, RGB |
//! | classify | the frame's colour (RGB) and depth planes, both from [`Preprocessed`] | [`Votes`]: the bundle's masks and bits |
//! | UNet | the frame's colour (RGB from [`Preprocessed`]) | [`Votes`]: its mask after the bundle's, its bit |
//! | adaptive | the frame's colour (RGB from [`Preprocessed`]) | [`Votes`]: its mask last and its bit, or its abstention bit |
//! | fuse | [`Votes`] (each mask cleaned in place), the wall distance from [`Preprocessed`] (for the safety margin) | [`Fused`]: mask, confidence, flags, failed models |
//!
//! The `match` in [`DaemonStage::process`] is where those signatures meet; a stage's own
//! `run` takes only what the table says.

use std::path::Path;

use thiserror::Error;

use crate::adaptive::AdaptiveConfig;
use crate::adaptive::stage::AdaptiveStage;
use crate::classify::ClassifyError;
use crate::classify::bundle::Bundle;
use crate::classify::stage::{ClassifyStage, Votes};
use crate::frame::StreamDescription;
use crate::pipeline::{Products, Slot, Stage, StageError};
use crate::postprocess::PostprocessError;
use crate::postprocess::fusion::{Fuser, softmax_weights_at};
use crate::postprocess::plausible::{Implausible, PlausibilityConfig};
use crate::postprocess::regularise::RectangleFill;
use crate::postprocess::stage::{FuseStage, Fused, SafetyMargin};
use crate::postprocess::step::PostprocessConfig;
use crate::preprocess::PreprocessError;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::stage::{PreprocessStage, Preprocessed};
use crate::score::ModelScore;
use crate::unet::UnetError;
use crate::unet::stage::{ScoreError, UnetConfig, UnetStage, training_score};

/// Why the stages could not be built.
#[derive(Debug, Error)]
pub enum BuildError {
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
}

/// What the daemon's stages make of one frame, one product per layer (the table above).
#[derive(Debug, Default)]
pub struct FrameProducts {
    /// The preprocess stage's.
    pub pre: Preprocessed,
    /// The classify and UNet stages'.
    pub votes: Votes,
    /// The fuse stage's: what goes to the controller.
    pub fused: Fused,
    /// When set (`Segmenter` sets it, the daemon does not), the votes as the classifiers cast
    /// them are copied here before the fuse stage cleans them in place.
    pub raw_votes: Option<Vec<Vec<u8>>>,
}

impl Products for FrameProducts {
    fn for_stream(desc: &StreamDescription) -> FrameProducts {
        FrameProducts {
            pre: Preprocessed::for_stream(desc),
            votes: Votes::default(),
            fused: Fused::with_pixels(desc.color.pixels()),
            raw_votes: None,
        }
    }

    fn begin_frame(&mut self) {
        self.pre.begin_frame();
        self.votes.begin_frame();
        self.fused.begin_frame();
    }

    fn fail_safe(&mut self, pixels: usize) {
        self.fused.fail_safe(pixels);
    }
}

/// One of the daemon's stages.
// Each is built once at start-up and then stays where it is (in the list, or boxed on its
// thread): the unequal sizes cost nothing per frame.
#[allow(clippy::large_enum_variant)]
pub enum DaemonStage {
    /// Depth filters, alignment, plane, RGB.
    Preprocess(PreprocessStage),
    /// The bundle's models through their lookup tables.
    Classify(ClassifyStage),
    /// The eighth classifier.
    Unet(UnetStage),
    /// The per-frame adaptive vote.
    Adaptive(AdaptiveStage),
    /// Cleaning, fusion, plausibility, the fail-safe.
    Fuse(FuseStage),
}

impl Stage<FrameProducts> for DaemonStage {
    fn name(&self) -> &'static str {
        match self {
            DaemonStage::Preprocess(_) => crate::preprocess::stage::NAME,
            DaemonStage::Classify(_) => crate::classify::stage::NAME,
            DaemonStage::Unet(_) => crate::unet::stage::NAME,
            DaemonStage::Adaptive(_) => crate::adaptive::stage::NAME,
            DaemonStage::Fuse(_) => crate::postprocess::stage::NAME,
        }
    }

    fn process(&mut self, slot: &mut Slot<FrameProducts>) -> Result<(), StageError> {
        let Slot { frame, products: p, sequence, .. } = slot;
        match self {
            DaemonStage::Preprocess(s) => s.run(frame, &mut p.pre),
            DaemonStage::Classify(s) => s.run(frame, &p.pre, &mut p.votes),
            DaemonStage::Unet(s) => {
                s.run(frame, &p.pre, &mut p.votes, *sequence);
                Ok(())
            }
            DaemonStage::Adaptive(s) => {
                s.run(frame, &p.pre, &mut p.votes);
                Ok(())
            }
            DaemonStage::Fuse(s) => {
                if let Some(raw) = &mut p.raw_votes {
                    raw.resize_with(p.votes.masks.len(), Vec::new);
                    for (r, m) in raw.iter_mut().zip(&p.votes.masks) {
                        r.clone_from(m);
                    }
                }
                s.run(&mut p.votes, p.pre.wall_distance_mm, &mut p.fused, *sequence)
            }
        }
    }
}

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
    /// `[fusion] safety_margin_mm` (0: none). Frames with depth only: a photo has no scale.
    pub safety_margin_mm: f32,
    /// `[fusion] score_temperature`: the softmax temperature of the bundle's fusion weights
    /// (the paper: 1).
    pub score_temperature: f64,
    /// `[unet]`: the eighth classifier, after the bundle's models.
    pub unet: Option<UnetConfig>,
    /// `[adaptive]`: the per-frame adaptive vote, after the UNet.
    pub adaptive: Option<AdaptiveConfig>,
}

/// The frame the pixel sizes of the stage settings are given for (the closing kernel, the
/// component areas, the rectangle fill's areas): the D435's colour stream as the daemon runs it.
/// Only photos are rescaled ([`StageSettings::for_image_size`], from `Segmenter::for_photo`);
/// the daemon and captures apply the sizes as given, at whatever size the camera streams.
pub const SETTINGS_FRAME: (u32, u32) = (848, 480);

impl StageSettings {
    /// These settings for images of `width` x `height`: every pixel size in proportion, areas by
    /// the ratio of pixel counts to [`SETTINGS_FRAME`]'s, the closing kernel by its square root
    /// (to the nearest odd size, halves up; at least 1, no closing). A 848x480 image keeps them
    /// as they are. For photos, whose size says nothing of the wall's scale but bounds it: a
    /// 224x224 patch showing several bricks gets a 1 px kernel and 62 px areas where the
    /// daemon's 5 and 500 would close its 3 px joints and fill its bricks' holes, and a
    /// rectangle fill that would join two of its bricks across a joint at 18,000 px.
    pub fn for_image_size(&self, width: u32, height: u32) -> StageSettings {
        let ratio = f64::from(width) * f64::from(height)
            / (f64::from(SETTINGS_FRAME.0) * f64::from(SETTINGS_FRAME.1));
        let area = |a: u32| if a <= 1 { a } else { ((f64::from(a) * ratio).round() as u32).max(2) };
        let mut s = self.clone();
        let k = self.postprocess.kernel_size as f64 * ratio.sqrt();
        // The nearest odd size: round half-steps of 2 above 1 (f64::round takes halves up here).
        s.postprocess.kernel_size = 2 * ((k - 1.0) / 2.0).round().max(0.0) as usize + 1;
        s.postprocess.min_island_area = area(self.postprocess.min_island_area);
        s.postprocess.min_hole_area = area(self.postprocess.min_hole_area);
        s.rectangles.min_area = area(self.rectangles.min_area);
        s.rectangles.max_box_area = area(self.rectangles.max_box_area);
        s
    }
}

/// The daemon's processing stages, in their order: preprocess (frames with depth), classify
/// (with a bundle), UNet (with `[unet]`), adaptive (with `[adaptive]` and some other model),
/// fuse (always, last). With neither classifier the fuse
/// stage emits its all-brick fail-safe.
pub struct DaemonStages {
    list: Vec<DaemonStage>,
    /// The bundle's model names, then `unet`, then `adaptive`, in [`Votes::masks`] order.
    pub model_names: Vec<String>,
    /// The fusion weight of each model (softmax of the bundle's test scores, paper eq. 5).
    pub weights: Vec<f64>,
}

impl DaemonStages {
    /// Builds the stages for frames of `desc`: the preprocess stage when `with_depth`, the
    /// classify stage from `bundle` (read from `bundle_path`, which names it in errors), the UNet
    /// from `[unet]`, and the fuse stage with the models' fusion weights.
    pub fn build(
        settings: &StageSettings,
        bundle: Option<(&Bundle, &Path)>,
        desc: &StreamDescription,
        with_depth: bool,
    ) -> Result<DaemonStages, BuildError> {
        let preprocess =
            if with_depth { Some(PreprocessStage::new(&settings.preprocess, desc)?) } else { None };
        let (classify, mut scores, mut model_names) = match bundle {
            Some((bundle, path)) => {
                let (stage, names, scores) = ClassifyStage::new(bundle, path, desc)?;
                if with_depth && stage.needs_plane_height() && !settings.preprocess.features.plane_height {
                    return Err(BuildError::Preprocess(PreprocessError::Config(format!(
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
        // The adaptive vote only ever joins other models: alone it would be the only judge of
        // the frame it also judges plausible.
        let adaptive = match settings.adaptive.filter(|_| !scores.is_empty()) {
            Some(a) => Some(AdaptiveStage::new(a, desc, model_names.len()).map_err(BuildError::Fusion)?),
            None => None,
        };
        let fuser = if scores.is_empty() {
            None
        } else {
            let mut weights =
                fusion_weights(&scores, share, settings.score_temperature).map_err(BuildError::Fusion)?;
            if let Some(a) = &settings.adaptive {
                let a = a.fusion_share;
                weights.iter_mut().for_each(|w| *w *= 1.0 - a);
                weights.push(a);
                model_names.push(crate::adaptive::stage::NAME.to_string());
            }
            Some(Fuser::from_weights(&weights, settings.threshold).map_err(BuildError::Fusion)?)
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
        .map_err(BuildError::Postprocess)?;
        let fuse = if with_depth {
            let margin = SafetyMargin {
                mm: settings.safety_margin_mm,
                intrinsics: desc.color_intrinsics,
                near_mm: desc.settings.depth_table.working_range_mm().0,
            };
            fuse.with_safety_margin(margin).map_err(BuildError::Postprocess)?
        } else {
            fuse
        };
        let mut list = Vec::new();
        list.extend(preprocess.map(DaemonStage::Preprocess));
        list.extend(classify.map(DaemonStage::Classify));
        list.extend(unet.map(DaemonStage::Unet));
        list.extend(adaptive.map(DaemonStage::Adaptive));
        list.push(DaemonStage::Fuse(fuse));
        Ok(DaemonStages { list, model_names, weights })
    }

    /// The daemon's stages for frames with depth, as `settings` say, the bundle loaded from
    /// `models` (none: the fail-safe chain). `brickseg run` and `brickseg bench` use it with the
    /// daemon config's `Config::stage_settings` and `models`.
    pub fn load(
        settings: &StageSettings,
        models: Option<&Path>,
        desc: &StreamDescription,
    ) -> Result<DaemonStages, BuildError> {
        let bundle = match models {
            Some(path) => Some((Bundle::load(path)?, path)),
            None => None,
        };
        let bundle = bundle.as_ref().map(|(b, p)| (b, *p));
        DaemonStages::build(settings, bundle, desc, true)
    }

    /// Runs every stage on `slot` in order, without threads: what the pipeline does to a frame
    /// when nothing fails. The first error ends the frame (the pipeline would send it as the
    /// fail-safe; here the caller decides).
    pub fn run_in_sequence(&mut self, slot: &mut Slot<FrameProducts>) -> Result<(), StageError> {
        for stage in &mut self.list {
            stage.process(slot)?;
        }
        Ok(())
    }

    /// Why the fuse stage's last result was sent as the fail-safe, when it was implausible.
    pub fn last_verdict(&self) -> Option<Implausible> {
        self.list.iter().find_map(|s| match s {
            DaemonStage::Fuse(f) => f.last_verdict(),
            _ => None,
        })
    }

    /// The fuse stage's last mask before the safety margin, when it applied one.
    pub fn before_margin(&self) -> Option<&[u8]> {
        self.list.iter().find_map(|s| match s {
            DaemonStage::Fuse(f) => f.before_margin(),
            _ => None,
        })
    }

    /// The stages as the pipeline takes them, in the same order.
    pub fn into_stages(self) -> Vec<Box<dyn Stage<FrameProducts>>> {
        self.list.into_iter().map(|s| Box::new(s) as Box<dyn Stage<FrameProducts>>).collect()
    }
}

/// The fusion weight of each model from its test score (`scores`, the UNet's last): the paper's
/// softmax over all of them (eq. 5) at `temperature` (the paper's: 1), or, with `unet_share`, the
/// UNet's weight `unet_share` and the others' softmax weights scaled to share `1 - unet_share`.
///
/// Why a share: the seven models of a bundle all judge a pixel by its colour, and err together
/// where a wall's colours are unlike their training walls; the UNet judges the joint network
/// around the pixel. Softmax of test scores of 0.95-0.99 weighs all eight about equally, so the
/// one vote that reads structure is outvoted seven to one (the README, "On real walls").
pub fn fusion_weights(
    scores: &[ModelScore],
    unet_share: Option<f64>,
    temperature: f64,
) -> Result<Vec<f64>, PostprocessError> {
    let Some(share) = unet_share.filter(|_| scores.len() > 1) else {
        return softmax_weights_at(scores, temperature);
    };
    let (others, _) = scores.split_at(scores.len() - 1);
    let mut weights: Vec<f64> =
        softmax_weights_at(others, temperature)?.iter().map(|w| w * (1.0 - share)).collect();
    weights.push(share);
    Ok(weights)
}
