//! The daemon's stages, built from its config: preprocess -> classify -> fuse. One function
//! builds them for every user (`brickseg run`, `brickseg bench`, `brickseg segment`), so the
//! offline tools give byte for byte the masks the daemon sends.
//!
//! Without a model bundle the chain is preprocess -> fuse, and the fuse stage emits its
//! fail-safe on every frame (all brick, flagged degraded): the mill never cuts on a guess.

use std::path::PathBuf;

use thiserror::Error;

use crate::classify::ClassifyError;
use crate::classify::bundle::Bundle;
use crate::classify::stage::ClassifyStage;
use crate::config::Config;
use crate::frame::StreamDescription;
use crate::pipeline::Stage;
use crate::postprocess::PostprocessError;
use crate::postprocess::fusion::Fuser;
use crate::postprocess::stage::FuseStage;
use crate::preprocess::PreprocessError;
use crate::preprocess::stage::PreprocessStage;

/// Why the stages could not be built; each names the config section or file at fault.
#[derive(Debug, Error)]
pub enum BuildError {
    #[error("[preprocess]: {0}")]
    Preprocess(#[from] PreprocessError),
    #[error(transparent)]
    Classify(#[from] ClassifyError),
    #[error("models {path}: fusion weights: {source}")]
    Weights { path: PathBuf, source: PostprocessError },
    #[error("[postprocess]/[fusion]: {0}")]
    Postprocess(#[from] PostprocessError),
}

/// The built chain and what the logs and the health line say about it.
pub struct DaemonStages {
    /// In pipeline order.
    pub stages: Vec<Box<dyn Stage>>,
    /// The classifiers, in the order of the slot's model masks; empty without a bundle.
    pub model_names: Vec<String>,
    /// Their fusion weights (softmax of the test scores, paper eq. 5), same order.
    pub weights: Vec<f64>,
}

/// Builds the stages for frames of `desc` as `config` says; loads and compiles the bundle.
pub fn build(config: &Config, desc: &StreamDescription) -> Result<DaemonStages, BuildError> {
    let (width, height) = (desc.color.width as usize, desc.color.height as usize);
    let mut stages: Vec<Box<dyn Stage>> = vec![Box::new(PreprocessStage::new(&config.preprocess, desc)?)];
    let (fuser, model_names) = match &config.models {
        Some(path) => {
            let bundle = Bundle::load(path)?;
            let (stage, names, scores) = ClassifyStage::new(&bundle, path, desc)?;
            if stage.needs_plane_height() && !config.preprocess.features.plane_height {
                return Err(BuildError::Preprocess(PreprocessError::Config(format!(
                    "the bundle {} has plane-relative depth models: set [features] plane_height = true",
                    path.display()
                ))));
            }
            let fuser = Fuser::from_scores(&scores, config.threshold)
                .map_err(|source| BuildError::Weights { path: path.clone(), source })?;
            stages.push(Box::new(stage));
            (Some(fuser), names)
        }
        None => (None, Vec::new()),
    };
    let weights = fuser.as_ref().map_or_else(Vec::new, |f| f.weights().to_vec());
    stages.push(Box::new(FuseStage::new(
        width,
        height,
        fuser,
        config.postprocess.clone(),
        config.rectangles,
    )?));
    Ok(DaemonStages { stages, model_names, weights })
}
