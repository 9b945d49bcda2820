//! The classifiers as a pipeline stage: every model of a bundle compiled once, at start-up,
//! into lookup tables (see [`super::lut`]), so a frame costs one table read per pixel and table
//! for all of them. The stage writes one mask per model into the slot; the fuse stage
//! post-processes and fuses them with the bundle's test scores (paper eq. 5).
//!
//! **Tables.** One table holds the models that share an extra feature column: one for the
//! colour-only models (RGB, HSV: the table is indexed by RGB, and HSV is a function of it),
//! one per depth kind with an extra axis. The paper's bundle (six colour models and the random
//! forest on HSV-D) needs two. Colour models are kept out of the depth tables although they
//! would fit: there they would be compiled once per depth cell (32 times the work for kNN and
//! the SVM, whose exact predictions are the slow part of start-up), to save a 0.3 ms pass.
//! The extra planes come from the slot: raw depth from `aligned_depth` (times the depth unit),
//! plane-relative depth from `height_mm`, which the preprocess stage writes. Colour + texture
//! models are refused: their texture plane is not in the slot (they remain for `eval`).
//!
//! **Frame-relative colour.** A bundle trained on frame-normalised colour
//! (`preprocess::normalise`) has the frame's colour normalised once per frame before the tables
//! read it; the tables themselves are the same (a normalised frame is again RGB8).
//!
//! **No depth.** Where a pixel has no depth (a hole the filters left, the invalid band), a depth
//! model cannot decide and votes *brick*: brick is the safe side (the mill leaves it alone), and
//! fusion with the other models decides the pixel. A single such pixel inside mortar is a
//! brick island that the post-processing removes.

use std::path::Path;

use super::bundle::Bundle;
use super::features::ExtraKind;
use super::lut::{ExtraAxis, Lut, LutSpec, MAX_CLASSIFIERS};
use super::{ClassifyError, Result};
use crate::frame::{MASK_BRICK, PixelFormat, StreamDescription};
use crate::pipeline::{Slot, Stage, StageError};
use crate::preprocess::normalise::{ColourInput, FrameNormaliser};
use crate::score::ModelScore;

const NAME: &str = "classify";

/// Bits per colour channel of the daemon's tables: 6 agreed with the exact models on
/// 99.81-99.99 % of held-out pixels (tests/classify.rs) in a 256 KiB colour table.
pub const DAEMON_RGB_BITS: u8 = 6;

/// The raw-depth axis in mm: the working range the disparity shift of 86 gives (about 100 to
/// 246 mm, config/brickseg.toml `[camera.depth]`), widened a little, in 32 cells of 5 mm.
/// Depth outside falls into the end cells.
pub const RAW_DEPTH_AXIS: ExtraAxis = ExtraAxis { lo: 90.0, hi: 250.0, bits: 5 };

/// The plane-relative axis in mm: from the deepest joints (the synthetic walls recess mortar
/// 2-10 mm; paper: 5-15 mm of raking) to a brick face standing 4 mm proud, in 32 cells of 0.5 mm.
pub const PLANE_HEIGHT_AXIS: ExtraAxis = ExtraAxis { lo: -12.0, hi: 4.0, bits: 5 };

/// The table geometry the daemon uses for models whose extra column is `extra`.
pub fn daemon_spec(extra: ExtraKind) -> Option<LutSpec> {
    let axis = match extra {
        ExtraKind::None => None,
        ExtraKind::DepthRaw => Some(RAW_DEPTH_AXIS),
        ExtraKind::DepthPlane => Some(PLANE_HEIGHT_AXIS),
        ExtraKind::Texture => return None,
    };
    Some(LutSpec { rgb_bits: DAEMON_RGB_BITS, extra: axis })
}

/// How the daemon groups a bundle's models into tables: for each table its extra column and
/// the bundle indices of its bits, colour-only models first.
pub fn table_plan(bundle: &Bundle, path: &Path) -> Result<Vec<(ExtraKind, Vec<usize>)>> {
    let bad = |problem: String| ClassifyError::Bundle { path: path.to_path_buf(), problem };
    let mut plan: Vec<(ExtraKind, Vec<usize>)> = Vec::new();
    for (i, e) in bundle.entries.iter().enumerate() {
        let kind = e.classifier.domain.extra();
        if kind == ExtraKind::Texture {
            return Err(bad(format!(
                "{} uses the {} domain: its texture plane is not computed in the daemon \
                 (use it with eval, or train another domain)",
                e.name,
                e.classifier.domain.name()
            )));
        }
        match plan.iter_mut().find(|(k, m)| *k == kind && m.len() < MAX_CLASSIFIERS) {
            Some((_, members)) => members.push(i),
            None => plan.push((kind, vec![i])),
        }
    }
    plan.sort_by_key(|(k, _)| *k != ExtraKind::None);
    Ok(plan)
}

/// Compiles the daemon's tables ([`table_plan`], [`daemon_spec`]) into the bundle's cache, so
/// the daemon and `segment` start without compiling them; returns (models, cells) per table.
pub fn cache_daemon_tables(bundle: &mut Bundle, path: &Path) -> Result<Vec<(Vec<String>, usize)>> {
    let mut cached = Vec::new();
    for (extra, models) in table_plan(bundle, path)? {
        let spec = daemon_spec(extra).expect("table_plan refuses texture");
        let names: Vec<String> = models.iter().map(|&i| bundle.entries[i].name.clone()).collect();
        let refs: Vec<&str> = names.iter().map(String::as_str).collect();
        bundle.cache_lut(spec, &refs, path)?;
        cached.push((names, spec.cells()));
    }
    Ok(cached)
}

/// One compiled table and where its bits go.
struct Table {
    extra: ExtraKind,
    lut: Lut,
    /// Bundle index (= slot mask index) of bit i.
    models: Vec<usize>,
}

/// Runs every model of a bundle through its lookup table(s).
pub struct ClassifyStage {
    tables: Vec<Table>,
    models: usize,
    /// Width and height of a YUYV colour stream to convert, None for RGB8.
    yuyv: Option<(usize, usize)>,
    /// Millimetres per Z16 step.
    depth_mm: f32,
    packed: Vec<u8>,
    /// The extra plane of the table being run; NaN where the pixel has no depth.
    extra: Vec<f32>,
    /// Set for a frame-normalised bundle: the frame's colour is normalised into `normalised`
    /// once per frame and every table reads that.
    normaliser: Option<FrameNormaliser>,
    normalised: Vec<u8>,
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
            let m = e.test_scores.as_ref().map(|s| s.confusion().metrics());
            let (Some(f1), Some(accuracy)) = (m.and_then(|m| m.f1), m.and_then(|m| m.accuracy)) else {
                return Err(bad(format!("{} has no test scores to weigh it by", e.name)));
            };
            scores.push(ModelScore { f1, accuracy });
        }
        let mut tables = Vec::new();
        for (extra, models) in table_plan(bundle, path)? {
            let spec = daemon_spec(extra).expect("table_plan refuses texture");
            let names: Vec<&str> = models.iter().map(|&i| bundle.entries[i].name.as_str()).collect();
            // The bundle's cached table when it matches these models, else compiled now.
            let lut = bundle.lut(spec, &names, path)?;
            tables.push(Table { extra, lut, models });
        }
        let pixels = desc.color.pixels();
        let stage = ClassifyStage {
            tables,
            models: bundle.entries.len(),
            yuyv: (desc.color.format == PixelFormat::Yuyv)
                .then_some((desc.color.width as usize, desc.color.height as usize)),
            depth_mm: desc.depth_units_um * 1e-3,
            packed: vec![0; pixels],
            extra: vec![0.0; pixels],
            normaliser: (bundle.colour == ColourInput::FrameNormalised).then(FrameNormaliser::new),
            normalised: if bundle.colour == ColourInput::FrameNormalised {
                vec![0; pixels * 3]
            } else {
                Vec::new()
            },
        };
        Ok((stage, bundle.entries.iter().map(|e| e.name.clone()).collect(), scores))
    }

    /// Whether some model reads the plane-relative height (`slot.height_mm`), so the preprocess
    /// stage must compute it.
    pub fn needs_plane_height(&self) -> bool {
        self.tables.iter().any(|t| t.extra == ExtraKind::DepthPlane)
    }

    /// Whether some model reads depth at all.
    pub fn needs_depth(&self) -> bool {
        self.tables.iter().any(|t| t.extra != ExtraKind::None)
    }
}

/// Fills `extra` with the table's extra plane from the slot, NaN where undefined.
fn extra_plane(
    kind: ExtraKind,
    slot: &Slot,
    depth_mm: f32,
    extra: &mut [f32],
) -> std::result::Result<(), String> {
    let n = extra.len();
    let check = |what: &str, len: usize| {
        if len == n {
            Ok(())
        } else {
            Err(format!(
                "{what} has {len} values for {n} colour pixels (is the preprocess stage configured?)"
            ))
        }
    };
    match kind {
        ExtraKind::None | ExtraKind::Texture => {}
        ExtraKind::DepthRaw => {
            check("the aligned depth", slot.aligned_depth.len())?;
            for (e, &d) in extra.iter_mut().zip(&slot.aligned_depth) {
                *e = if d == 0 { f32::NAN } else { f32::from(d) * depth_mm };
            }
        }
        ExtraKind::DepthPlane => {
            check("the plane height", slot.height_mm.len())?;
            extra.copy_from_slice(&slot.height_mm);
        }
    }
    Ok(())
}

impl Stage for ClassifyStage {
    fn name(&self) -> &'static str {
        NAME
    }

    fn process(&mut self, slot: &mut Slot) -> std::result::Result<(), StageError> {
        let err = |message: String| StageError { stage: NAME, message };
        slot.model_masks.resize_with(self.models, Vec::new);
        if let Some(n) = &mut self.normaliser {
            let color = slot.rgb(self.yuyv).map_err(|e| err(e.to_string()))?;
            self.normalised.resize(color.len(), 0);
            n.normalise(color, &mut self.normalised).map_err(|e| err(e.to_string()))?;
        }
        for t in &self.tables {
            let extra = match t.extra {
                ExtraKind::None => None,
                kind => {
                    extra_plane(kind, slot, self.depth_mm, &mut self.extra).map_err(err)?;
                    Some(&self.extra[..])
                }
            };
            let color = match self.normaliser {
                Some(_) => &self.normalised[..],
                None => slot.rgb(self.yuyv).map_err(|e| err(e.to_string()))?,
            };
            t.lut.classify(color, extra, &mut self.packed).map_err(|e| err(e.to_string()))?;
            for (bit, &m) in t.models.iter().enumerate() {
                let mask = &mut slot.model_masks[m];
                mask.resize(self.packed.len(), 0);
                let colour_only = t.lut.domains[bit].extra() == ExtraKind::None;
                match extra {
                    Some(e) if !colour_only => {
                        for ((o, &p), &x) in mask.iter_mut().zip(&self.packed).zip(e) {
                            *o = if x.is_nan() { MASK_BRICK } else { (p >> bit) & 1 };
                        }
                    }
                    _ => Lut::unpack(&self.packed, bit, None, mask),
                }
            }
        }
        slot.models_ok |= (1u32 << self.models) - 1;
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
        let (stage, names, scores) = ClassifyStage::new(&bundle, path, &desc()).unwrap();
        assert_eq!((names.len(), scores.len()), (7, 7));
        assert!(!stage.needs_depth() && !stage.needs_plane_height());

        let mut texture = bundle.clone();
        texture.entries[2].classifier.domain = FeatureDomain::ColorTexture;
        let err = ClassifyStage::new(&texture, path, &desc()).err().unwrap().to_string();
        assert!(err.contains("texture") && err.contains("models-color.json"), "{err}");

        let mut unscored = bundle.clone();
        unscored.entries[0].test_scores = None;
        let err = ClassifyStage::new(&unscored, path, &desc()).err().unwrap().to_string();
        assert!(err.contains("no test scores"), "{err}");

        let mut empty = bundle;
        empty.entries.clear();
        assert!(ClassifyStage::new(&empty, path, &desc()).err().unwrap().to_string().contains("no model"));
    }

    #[test]
    fn models_are_grouped_by_their_extra_column() {
        let path = Path::new(SHIPPED);
        let mut bundle = Bundle::load(path).unwrap();
        assert_eq!(table_plan(&bundle, path).unwrap(), vec![(ExtraKind::None, (0..7).collect())]);
        bundle.entries[4].classifier.domain = FeatureDomain::HsvD(DepthFeature::Raw);
        bundle.entries[1].classifier.domain = FeatureDomain::RgbD(DepthFeature::PlaneRelative);
        bundle.entries[6].classifier.domain = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
        assert_eq!(
            table_plan(&bundle, path).unwrap(),
            vec![
                (ExtraKind::None, vec![0, 2, 3, 5]),
                (ExtraKind::DepthPlane, vec![1, 6]),
                (ExtraKind::DepthRaw, vec![4])
            ]
        );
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
