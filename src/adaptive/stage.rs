//! The adaptive vote as a pipeline stage, after the UNet: it reads the frame's colour
//! ([`Preprocessed::rgb`]) and either casts its mask into `Votes::masks[index]` and sets its bit
//! of `Votes::ok`, or abstains and sets its bit of `Votes::abstained`, so the fuse stage weighs
//! the other models as if it were not configured (an abstention is no failure: the frame is not
//! degraded by it).

use super::{AdaptiveConfig, AdaptiveVote, Verdict};
use crate::classify::stage::Votes;
use crate::frame::{Frame, StreamDescription};
use crate::postprocess::PostprocessError;
use crate::preprocess::stage::Preprocessed;

/// Name in logs and statistics.
pub const NAME: &str = "adaptive";

/// Runs the adaptive vote on every frame.
pub struct AdaptiveStage {
    vote: AdaptiveVote,
    width: usize,
    height: usize,
    /// The index of its mask in [`Votes::masks`].
    index: usize,
    last: Option<Verdict>,
}

impl AdaptiveStage {
    /// A stage for frames of `desc` whose mask goes to model index `index`.
    pub fn new(
        config: AdaptiveConfig,
        desc: &StreamDescription,
        index: usize,
    ) -> Result<Self, PostprocessError> {
        let (width, height) = (desc.color.width as usize, desc.color.height as usize);
        Ok(AdaptiveStage { vote: AdaptiveVote::new(config)?, width, height, index, last: None })
    }

    /// What the vote made of the last frame.
    pub fn last_verdict(&self) -> Option<Verdict> {
        self.last
    }

    /// Casts the vote on `frame` (its colour from `pre`) into `votes`, or abstains.
    pub fn run(&mut self, frame: &Frame, pre: &Preprocessed, votes: &mut Votes) {
        if votes.masks.len() <= self.index {
            votes.masks.resize_with(self.index + 1, Vec::new);
        }
        let rgb = pre.rgb(frame);
        if rgb.len() != self.width * self.height * 3 {
            // Not this stream's colour (a YUYV frame nobody converted): no vote rather than a
            // misread; the fuse stage counts the model as failed, so the frame is degraded.
            return;
        }
        let verdict = self.vote.run(self.width, self.height, rgb, &mut votes.masks[self.index]);
        match verdict {
            Verdict::Voted { .. } => votes.ok |= 1 << self.index,
            Verdict::Abstained => votes.abstained |= 1 << self.index,
        }
        tracing::debug!(?verdict, "adaptive vote");
        self.last = Some(verdict);
    }
}
