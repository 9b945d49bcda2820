//! The prediction overlay: what the daemon's stages make of a frame with the current bundle, for
//! the person labelling to accept or correct.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::LabelFolder;
use super::server::{Predict, Prediction};
use crate::capture::images::read_photo;
use crate::classify::bundle::Bundle;
use crate::frame::Frame;
use crate::pixel::mask_to_png_value;
use crate::segment::{Segmented, Segmenter};
use crate::stages::StageSettings;

/// The fused mask in the page's values (255 brick, 0 mortar); a frame sent as the fail-safe is
/// all brick, as the daemon sends it, and says so.
pub fn viewable(r: &Segmented<'_>) -> Prediction {
    Prediction {
        // Anything but mortar shows as brick, the side the mill leaves alone.
        mask: r.fused.iter().map(|&m| mask_to_png_value(m).filter(|&v| v == 0).unwrap_or(255)).collect(),
        note: r.implausible.map(|v| format!("the stages sent this frame as the fail-safe (all brick): {v}")),
    }
}

/// Photos segmented on demand with a colour-only bundle (`segment`'s photo path), one
/// segmenter per photo size, each frame's result kept.
pub struct PhotoPredictor {
    settings: StageSettings,
    bundle: Bundle,
    bundle_path: PathBuf,
    segmenters: HashMap<(u32, u32), Segmenter>,
    done: HashMap<usize, Prediction>,
}

impl PhotoPredictor {
    pub fn new(settings: StageSettings, bundle: Bundle, bundle_path: &Path) -> PhotoPredictor {
        PhotoPredictor {
            settings,
            bundle,
            bundle_path: bundle_path.to_path_buf(),
            segmenters: HashMap::new(),
            done: HashMap::new(),
        }
    }
}

impl Predict for PhotoPredictor {
    fn predict(&mut self, folder: &LabelFolder, index: usize) -> Result<Prediction, String> {
        if let Some(m) = self.done.get(&index) {
            return Ok(m.clone());
        }
        let f = folder.frame(index).map_err(|e| e.to_string())?;
        let (w, h, rgb) = read_photo(&f.photo).map_err(|e| e.to_string())?;
        let seg = match self.segmenters.entry((w, h)) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(v) => v.insert(
                Segmenter::for_photo(
                    &self.settings,
                    (&self.bundle, &self.bundle_path),
                    w,
                    h,
                    &format!("photo {}", f.photo.display()),
                )
                .map_err(|e| e.to_string())?,
            ),
        };
        let frame = Frame { color: rgb, ..Frame::default() };
        let m = viewable(&seg.process(&frame).map_err(|e| format!("{}: {e}", f.name))?);
        self.done.insert(index, m.clone());
        Ok(m)
    }

    fn describe(&self) -> String {
        format!("prediction: {} through the daemon's stages", self.bundle_path.display())
    }
}

/// Predictions made beforehand (a capture's frames, segmented in order when exported), by frame
/// name.
pub struct Precomputed {
    pub what: String,
    pub masks: HashMap<String, Prediction>,
}

impl Predict for Precomputed {
    fn predict(&mut self, folder: &LabelFolder, index: usize) -> Result<Prediction, String> {
        let f = folder.frame(index).map_err(|e| e.to_string())?;
        self.masks
            .get(&f.name)
            .cloned()
            .ok_or_else(|| format!("no prediction for {}: it was not among the exported frames", f.name))
    }

    fn describe(&self) -> String {
        self.what.clone()
    }
}
