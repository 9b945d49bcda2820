//! A capture's frames as a photo folder to label: every `every`-th frame's colour as
//! `frame-NNNNNN.png` (the stem `brickseg segment` gives the frame), and, with a bundle, the
//! daemon's fused mask for each of them, the stages run over every frame in order up to the
//! last one exported (the temporal filter sees what the daemon would).
//!
//! Masks already in the folder are never touched: re-exporting the same capture after
//! labelling some frames keeps the labels.

use std::collections::HashMap;
use std::path::Path;

use super::predict::{Precomputed, viewable};
use super::{LabelError, Result};
use crate::capture::CaptureReader;
use crate::capture::images::{color_as_rgb, write_rgb_png};
use crate::classify::bundle::Bundle;
use crate::frame::Frame;
use crate::segment::Segmenter;
use crate::stages::StageSettings;

/// Which frames of a capture to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Selection {
    /// Every this many frames, from the first (1 = every frame).
    pub every: u64,
    /// At most this many frames.
    pub frames: u64,
}

impl Selection {
    pub fn validate(&self) -> Result<()> {
        if self.every == 0 || self.frames == 0 {
            return Err(LabelError::Selection(format!(
                "every {} frames, at most {}: both must be at least 1",
                self.every, self.frames
            )));
        }
        Ok(())
    }

    /// Whether capture frame `index` (file order) is one of the selected.
    pub fn wants(&self, index: u64) -> bool {
        index.is_multiple_of(self.every)
    }
}

/// The stem of capture frame `index` (file order): `frame-000030`.
pub fn frame_name(index: u64) -> String {
    format!("frame-{index:06}")
}

/// The next frame of `reader` that reads whole, damaged records stepped over with a warning;
/// its place in the file, or `None` at the end.
pub(super) fn next_readable(
    reader: &mut CaptureReader<std::io::BufReader<std::fs::File>>,
    frame: &mut Frame,
    capture: &Path,
) -> Result<Option<u64>> {
    loop {
        match reader.next_frame(frame) {
            Ok(true) => return Ok(Some(reader.frames_read() - 1)),
            Ok(false) => return Ok(None),
            Err(err) if err.is_skippable() => {
                tracing::warn!(file = %capture.display(), %err, "damaged frame skipped");
            }
            Err(source) => return Err(LabelError::Capture { path: capture.to_path_buf(), source }),
        }
    }
}

/// Exports the selected frames of `capture` into `dir` (created if missing); with `predict`
/// (the stage settings and a bundle), also their predictions. Returns the names written, in
/// order, and the predictions.
pub fn export_capture(
    capture: &Path,
    dir: &Path,
    sel: Selection,
    predict: Option<(&StageSettings, &Bundle, &Path)>,
) -> Result<(Vec<String>, Option<Precomputed>)> {
    sel.validate()?;
    let open_err = |source| LabelError::Capture { path: capture.to_path_buf(), source };
    let mut reader = CaptureReader::open(capture).map_err(open_err)?;
    let desc = reader.description().clone();
    std::fs::create_dir_all(dir).map_err(|source| LabelError::Write {
        name: dir.display().to_string(),
        path: dir.to_path_buf(),
        source,
    })?;
    let mut seg = match predict {
        Some((settings, bundle, path)) => Some(Segmenter::new(settings, Some((bundle, path)), &desc)?),
        None => None,
    };
    let mut names = Vec::new();
    let mut masks = HashMap::new();
    let mut frame = Frame::default();
    while (names.len() as u64) < sel.frames {
        let Some(index) = next_readable(&mut reader, &mut frame, capture)? else { break };
        let wanted = sel.wants(index);
        let predicted = match seg.as_mut() {
            Some(s) => Some(viewable(&s.process(&frame)?)),
            None => None,
        };
        if !wanted {
            continue;
        }
        let name = frame_name(index);
        let rgb = color_as_rgb(&desc, &frame)?;
        write_rgb_png(&dir.join(format!("{name}.png")), &rgb, desc.color.width, desc.color.height)?;
        if let Some(m) = predicted {
            masks.insert(name.clone(), m);
        }
        names.push(name);
    }
    if names.is_empty() {
        return Err(LabelError::Selection(format!("{} has no readable frame to export", capture.display())));
    }
    let pre = predict.map(|(_, _, path)| Precomputed {
        what: format!("prediction: {} through the daemon's stages, frames in order", path.display()),
        masks,
    });
    Ok((names, pre))
}
