//! The UNet as a pipeline stage, the eighth classifier beside the seven of the classify stage:
//! it reads the frame's colour ([`Preprocessed::rgb`]), casts its mask into
//! `Votes::masks[index]` (after the seven) and sets its bit of `Votes::ok`, so the fuse stage
//! weighs it like the others. Its fusion score (paper eq. 5:
//! the mean of test F1 and accuracy) comes from the training log the script wrote next to the
//! model (`final_test.full_frame`), measured on held-out frames as the bundle's
//! scores are.

use std::path::{Path, PathBuf};

use super::{Unet, UnetError};
use crate::classify::stage::Votes;
use crate::frame::{Frame, StreamDescription};
use crate::preprocess::stage::Preprocessed;
use crate::score::ModelScore;

/// Name in logs and statistics.
pub const NAME: &str = "unet";

/// Why the UNet's fusion score could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error("UNet training log {path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("UNet training log {path}: {problem}")]
    Content { path: PathBuf, problem: String },
}

/// The test scores of the training log at `path` (`final_test.full_frame.f1` and `.accuracy`,
/// each in 0..=1, at each test frame's own size; logs before free-size models call it
/// `full_848x480`).
pub fn training_score(path: &Path) -> Result<ModelScore, ScoreError> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| ScoreError::Read { path: path.to_path_buf(), source })?;
    let bad = |problem: String| ScoreError::Content { path: path.to_path_buf(), problem };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let get = |key: &str| {
        ["full_frame", "full_848x480"]
            .iter()
            .find_map(|size| v.pointer(&format!("/final_test/{size}/{key}")))
            .and_then(serde_json::Value::as_f64)
            .filter(|x| (0.0..=1.0).contains(x))
            .ok_or_else(|| bad(format!("final_test.full_frame.{key} is missing or not in 0..=1")))
    };
    Ok(ModelScore { f1: get("f1")?, accuracy: get("accuracy")? })
}

/// `[unet]` of the daemon's config: the UNet's files, checked to exist, its threads and its share of the fusion weight.
#[derive(Debug, Clone, PartialEq)]
pub struct UnetConfig {
    pub model: PathBuf,
    pub training_log: PathBuf,
    pub threads: usize,
    /// `fusion_share`: the UNet's weight in fusion, the bundle's models sharing `1 - share`;
    /// `None`: softmax over all models' test scores (paper eq. 5).
    pub fusion_share: Option<f64>,
}

/// Runs the UNet on every frame.
pub struct UnetStage {
    unet: Unet,
    /// The index of the UNet's mask in [`Votes::masks`].
    index: usize,
    prob: Vec<u8>,
    /// Frames the network failed on; the first and every 1000th are logged.
    failures: u64,
}

impl UnetStage {
    /// Loads, checks and optimises the model for frames of `desc` (errors at start-up, not at
    /// the first frame); its mask goes to model index `index`.
    pub fn new(
        model: &Path,
        threads: usize,
        desc: &StreamDescription,
        index: usize,
    ) -> Result<Self, UnetError> {
        let (w, h) = (desc.color.width as usize, desc.color.height as usize);
        let mut unet = Unet::load(model, w, h)?;
        if threads > 1 {
            unet = unet.with_threads(threads);
        }
        Ok(UnetStage { unet, index, prob: vec![0; w * h], failures: 0 })
    }

    /// The fused 0..255 brick probability of the last frame, at frame size.
    pub fn probability(&self) -> &[u8] {
        &self.prob
    }
}

impl UnetStage {
    /// Casts the UNet's vote on `frame` (its colour from `pre`) into `votes`. A failed run
    /// loses the UNet for this frame only: its bit stays clear, the fuse stage fuses the others
    /// and flags the frame degraded, so the stage itself never fails. `sequence` names the frame
    /// in the log.
    pub fn run(&mut self, frame: &Frame, pre: &Preprocessed, votes: &mut Votes, sequence: u64) {
        if votes.masks.len() <= self.index {
            votes.masks.resize_with(self.index + 1, Vec::new);
        }
        let mask = &mut votes.masks[self.index];
        mask.resize(self.prob.len(), 0);
        match self.unet.infer(pre.rgb(frame), &mut self.prob, mask) {
            Ok(()) => votes.ok |= 1 << self.index,
            Err(e) => {
                self.failures += 1;
                if self.failures == 1 || self.failures.is_multiple_of(1000) {
                    tracing::warn!(
                        sequence,
                        failures = self.failures,
                        error = %e,
                        "UNet failed on this frame: it votes brick (the first and every 1000th failure are logged; the health line counts degraded frames)"
                    );
                }
            }
        }
    }
}
