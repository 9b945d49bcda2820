//! Labels proposed from depth alone (zero labels): on a capture, the preprocess stage fits the
//! wall plane (RANSAC) and gives every colour pixel its height above it; a pixel recessed
//! beyond `recess_mm` is proposed mortar, one within `face_mm` of the plane brick, the rest is
//! left unlabelled (ignore), and so is every pixel within `margin_px` of another label or of an
//! unlabelled one: what depth cannot see sharply (joint edges, alignment, the invalid band) is
//! not guessed. `train --auto-label` trains from the proposals; `label` shows them.
//!
//! [`propose`] is the per-frame rule; its erosion runs on summed-area tables and is checked
//! against a plain window scan ([`propose_reference`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::export::{Selection, next_readable};
use super::{LabelError, Result};
use crate::capture::CaptureReader;
use crate::capture::images::color_as_rgb;
use crate::frame::Frame;
use crate::preprocess::config::PreprocessConfig;
use crate::preprocess::stage::{PreprocessStage, Preprocessed};

/// Viewable label values (as in `NAME.mask.png`).
pub const BRICK: u8 = 255;
pub const MORTAR: u8 = 0;
pub const NONE: u8 = 128;

/// The proposal rule's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProposalConfig {
    /// A pixel this far behind the wall plane or more is mortar, mm.
    pub recess_mm: f32,
    /// A pixel within this of the plane is brick face, mm.
    pub face_mm: f32,
    /// A label is kept only where every pixel within this many pixels (a square) has it.
    pub margin_px: usize,
}

impl Default for ProposalConfig {
    /// Chosen on synthetic seed 601 (README, "Calibrating on a new wall").
    fn default() -> Self {
        ProposalConfig { recess_mm: 3.0, face_mm: 0.6, margin_px: 6 }
    }
}

impl ProposalConfig {
    pub fn validate(&self) -> Result<()> {
        let ok = self.recess_mm.is_finite()
            && self.face_mm.is_finite()
            && self.face_mm > 0.0
            && self.recess_mm > self.face_mm
            && self.margin_px <= 64;
        if ok {
            Ok(())
        } else {
            Err(LabelError::Selection(format!(
                "depth proposal: recess {} mm, face {} mm, margin {} px: need 0 < face < recess and a margin of at most 64 px",
                self.recess_mm, self.face_mm, self.margin_px
            )))
        }
    }
}

fn raw_label(h: f32, cfg: &ProposalConfig) -> u8 {
    if h <= -cfg.recess_mm {
        MORTAR
    } else if h.abs() <= cfg.face_mm {
        BRICK
    } else {
        // NaN (no depth, no plane) lands here too.
        NONE
    }
}

/// The proposal for one frame: `height_mm` (width x height, mortar negative, NaN without depth)
/// into `out` (viewable values). Empty heights (no plane) give no labels.
pub fn propose(height_mm: &[f32], width: usize, height: usize, cfg: &ProposalConfig, out: &mut Vec<u8>) {
    out.clear();
    out.resize(width * height, NONE);
    if height_mm.len() != width * height {
        return;
    }
    let raw: Vec<u8> = height_mm.iter().map(|&h| raw_label(h, cfg)).collect();
    let m = cfg.margin_px;
    // Summed-area tables of each label, (width + 1) x (height + 1).
    let stride = width + 1;
    let table = |label: u8| {
        let mut s = vec![0u32; stride * (height + 1)];
        for y in 0..height {
            let mut row = 0u32;
            for x in 0..width {
                row += u32::from(raw[y * width + x] == label);
                s[(y + 1) * stride + x + 1] = s[y * stride + x + 1] + row;
            }
        }
        s
    };
    let tables = [(BRICK, table(BRICK)), (MORTAR, table(MORTAR))];
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(m), (y + m + 1).min(height));
        for x in 0..width {
            let label = raw[y * width + x];
            let Some((_, s)) = tables.iter().find(|(l, _)| *l == label) else { continue };
            let (x0, x1) = (x.saturating_sub(m), (x + m + 1).min(width));
            let count = s[y1 * stride + x1] + s[y0 * stride + x0] - s[y0 * stride + x1] - s[y1 * stride + x0];
            if count as usize == (x1 - x0) * (y1 - y0) {
                out[y * width + x] = label;
            }
        }
    }
}

/// [`propose`] by scanning each pixel's window: the reference.
pub fn propose_reference(height_mm: &[f32], width: usize, height: usize, cfg: &ProposalConfig) -> Vec<u8> {
    let mut out = vec![NONE; width * height];
    if height_mm.len() != width * height {
        return out;
    }
    let m = cfg.margin_px as isize;
    for y in 0..height as isize {
        for x in 0..width as isize {
            let label = raw_label(height_mm[(y as usize) * width + x as usize], cfg);
            if label == NONE {
                continue;
            }
            let mut pure = true;
            for dy in -m..=m {
                for dx in -m..=m {
                    let (u, v) = (x + dx, y + dy);
                    if u < 0 || v < 0 || u >= width as isize || v >= height as isize {
                        continue;
                    }
                    pure &= raw_label(height_mm[v as usize * width + u as usize], cfg) == label;
                }
            }
            if pure {
                out[y as usize * width + x as usize] = label;
            }
        }
    }
    out
}

/// One proposed frame of a capture.
#[derive(Debug, Clone)]
pub struct Proposed {
    /// The frame's place in the file (0-based).
    pub index: u64,
    pub width: u32,
    pub height: u32,
    /// The colour as RGB8.
    pub rgb: Vec<u8>,
    /// Viewable values: 255 brick, 0 mortar, 128 unlabelled.
    pub labels: Vec<u8>,
    /// The capture's own ground truth when it has one (brickseg's values: 1 brick, 0 mortar,
    /// 255 ignore), for scoring the proposal.
    pub truth: Option<Vec<u8>>,
}

/// How a proposal agrees with the truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ProposalScore {
    /// Pixels in all.
    pub pixels: u64,
    /// Pixels proposed brick or mortar.
    pub labelled: u64,
    /// Of those, where the truth has a label.
    pub scored: u64,
    pub correct: u64,
    /// Proposed mortar where the truth says brick (the dangerous error), and the reverse.
    pub brick_as_mortar: u64,
    pub mortar_as_brick: u64,
    /// Pixels the truth calls mortar, and those of them proposed mortar: a bundle trained on
    /// the proposal needs some of every joint.
    pub truth_mortar: u64,
    pub mortar_found: u64,
}

impl ProposalScore {
    /// Adds one frame (`truth` in brickseg's values).
    pub fn add(&mut self, labels: &[u8], truth: &[u8]) {
        self.pixels += labels.len() as u64;
        for (&l, &t) in labels.iter().zip(truth) {
            if t == 0 {
                self.truth_mortar += 1;
                self.mortar_found += u64::from(l == MORTAR);
            }
            if l == NONE {
                continue;
            }
            self.labelled += 1;
            let t = match t {
                1 => BRICK,
                0 => MORTAR,
                _ => continue,
            };
            self.scored += 1;
            if l == t {
                self.correct += 1;
            } else if l == MORTAR {
                self.brick_as_mortar += 1;
            } else {
                self.mortar_as_brick += 1;
            }
        }
    }

    /// Share of the proposed pixels (with a truth) that are right.
    pub fn precision(&self) -> f64 {
        self.correct as f64 / self.scored.max(1) as f64
    }

    /// Share of the true mortar proposed mortar.
    pub fn mortar_coverage(&self) -> f64 {
        self.mortar_found as f64 / self.truth_mortar.max(1) as f64
    }

    /// Adds another score's counts.
    pub fn merge(&mut self, o: &ProposalScore) {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        self.scored += o.scored;
        self.correct += o.correct;
        self.brick_as_mortar += o.brick_as_mortar;
        self.mortar_as_brick += o.mortar_as_brick;
        self.truth_mortar += o.truth_mortar;
        self.mortar_found += o.mortar_found;
    }

    /// Share of all pixels that got a label.
    pub fn coverage(&self) -> f64 {
        self.labelled as f64 / self.pixels.max(1) as f64
    }
}

/// Proposes labels for the selected frames of `capture`, the preprocess stage (`pre`, which
/// must compute plane heights) run over every frame in order up to the last.
pub fn propose_capture(
    capture: &Path,
    pre: &PreprocessConfig,
    cfg: &ProposalConfig,
    sel: Selection,
) -> Result<Vec<Proposed>> {
    cfg.validate()?;
    sel.validate()?;
    if !pre.features.plane_height {
        return Err(LabelError::Selection(
            "labels from depth need the wall plane: set [features] plane_height = true in the preprocess config"
                .to_string(),
        ));
    }
    let open_err = |source| LabelError::Capture { path: capture.to_path_buf(), source };
    let mut reader = CaptureReader::open(capture).map_err(open_err)?;
    let desc = reader.description().clone();
    let preprocess_err = |message: String| LabelError::Preprocess { path: capture.to_path_buf(), message };
    let mut stage = PreprocessStage::new(pre, &desc).map_err(|e| preprocess_err(e.to_string()))?;
    let mut products = Preprocessed::for_stream(&desc);
    let (w, h) = (desc.color.width as usize, desc.color.height as usize);
    let mut frame = Frame::default();
    let mut out = Vec::new();
    while (out.len() as u64) < sel.frames {
        let Some(index) = next_readable(&mut reader, &mut frame, capture)? else { break };
        products.begin_frame();
        stage.run(&frame, &mut products).map_err(|e| preprocess_err(format!("frame {index}: {e}")))?;
        if !sel.wants(index) {
            continue;
        }
        let mut labels = Vec::new();
        propose(&products.height_mm, w, h, cfg, &mut labels);
        out.push(Proposed {
            index,
            width: w as u32,
            height: h as u32,
            rgb: color_as_rgb(&desc, &frame)?,
            labels,
            truth: frame.mask.clone(),
        });
    }
    if out.is_empty() {
        return Err(LabelError::Selection(format!("{} has no readable frame", capture.display())));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn recessed_pixels_are_mortar_face_pixels_brick_and_edges_unlabelled() {
        // A 20x9 wall: a joint 5 mm deep in rows 3..6, the face elsewhere, no depth at x 0.
        let (w, h) = (20, 9);
        let mut heights = vec![0.1f32; w * h];
        for y in 3..6 {
            for x in 0..w {
                heights[y * w + x] = -5.0;
            }
        }
        for y in 0..h {
            heights[y * w] = f32::NAN;
        }
        let cfg = ProposalConfig { recess_mm: 1.5, face_mm: 0.6, margin_px: 1 };
        let mut out = Vec::new();
        propose(&heights, w, h, &cfg, &mut out);
        assert_eq!(out[4 * w + 10], MORTAR, "the joint's middle row");
        assert_eq!(out[3 * w + 10], NONE, "the joint's edge");
        assert_eq!(out[2 * w + 10], NONE, "the face beside the joint");
        assert_eq!(out[w + 10], BRICK, "the face away from it");
        assert_eq!(out[w + 1], NONE, "beside no depth");
        assert_eq!(out[w], NONE, "no depth");
        assert_eq!(out, propose_reference(&heights, w, h, &cfg));
    }

    #[test]
    fn a_file_that_is_no_capture_and_an_empty_selection_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("wall.bsc");
        std::fs::write(&bad, b"not a capture at all").unwrap();
        let mut pre = PreprocessConfig::author_default();
        pre.features.plane_height = true;
        let one = Selection { every: 1, frames: 1 };
        let e = propose_capture(&bad, &pre, &ProposalConfig::default(), one).unwrap_err();
        assert!(matches!(e, LabelError::Capture { .. }) && e.to_string().contains("wall.bsc"), "{e}");
        let none = Selection { every: 1, frames: 0 };
        let e = propose_capture(&bad, &pre, &ProposalConfig::default(), none).unwrap_err();
        assert!(e.to_string().contains("at least 1"), "{e}");
    }

    #[test]
    fn bad_settings_are_named() {
        let e = ProposalConfig { recess_mm: 0.5, face_mm: 0.6, margin_px: 2 }.validate().unwrap_err();
        assert!(e.to_string().contains("face < recess"), "{e}");
    }

    proptest! {
        #[test]
        fn the_table_erosion_is_the_window_scan(
            w in 1usize..24,
            h in 1usize..16,
            margin in 0usize..5,
            seed in any::<u64>(),
        ) {
            let mut s = seed;
            let heights: Vec<f32> = (0..w * h)
                .map(|_| {
                    s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    match s >> 61 {
                        0 => f32::NAN,
                        1 | 2 => -4.0,
                        3 => -1.0,
                        _ => 0.2,
                    }
                })
                .collect();
            let cfg = ProposalConfig { recess_mm: 1.5, face_mm: 0.6, margin_px: margin };
            let mut out = Vec::new();
            propose(&heights, w, h, &cfg, &mut out);
            prop_assert_eq!(out, propose_reference(&heights, w, h, &cfg));
        }
    }
}
