//! The classifiers as a pipeline stage: every model of a bundle compiled once, at start-up,
//! into lookup tables (see [`super::lut`]), so a frame costs one table read per pixel and table
//! for all of them. The stage reads the frame's colour and the preprocess stage's depth planes
//! ([`Preprocessed`]) and casts one mask per model into the frame's [`Votes`]; the fuse stage
//! post-processes and fuses them with the bundle's test scores (paper eq. 5).
//!
//! **Tables.** One table holds the models that share an extra feature column: one for the
//! colour-only models (RGB, HSV: the table is indexed by RGB, and HSV is a function of it),
//! one per depth kind with an extra axis. The paper's bundle (six colour models and the random
//! forest on HSV-D) needs two. Colour models are kept out of the depth tables although they
//! would fit: there they would be compiled once per depth cell (32 times the work for kNN and
//! the SVM, whose exact predictions are the slow part of start-up), to save a 0.3 ms pass.
//! The extra planes come from [`Preprocessed`]: raw depth from `aligned_depth` (times the depth
//! unit), plane-relative depth from `height_mm`. Colour + texture models are refused: the
//! preprocess stage does not make their texture plane (they remain for `eval`).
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
use crate::frame::{Frame, MASK_BRICK, StreamDescription};
use crate::pipeline::StageError;
use crate::preprocess::normalise::{ColourInput, FrameNormaliser};
use crate::preprocess::stage::Preprocessed;
use crate::score::ModelScore;

/// Name in logs and statistics.
pub const NAME: &str = "classify";

/// The classifiers' masks of one frame: what the classify and UNet stages cast and the fuse
/// stage fuses (cleaning each mask in place first).
#[derive(Debug, Default)]
pub struct Votes {
    /// One mask per configured model (1 brick, 0 mortar, colour resolution), in the order of
    /// the stages' model names (the bundle's, then the UNet).
    pub masks: Vec<Vec<u8>>,
    /// Bit i: model i wrote a valid mask for this frame.
    pub ok: u32,
    /// Bit i: model i had no opinion on this frame (the adaptive vote found no joint network):
    /// the fusion weighs the others as if it were not configured, and the frame is not degraded.
    pub abstained: u32,
}

impl Votes {
    /// Forgets which models voted on the previous frame (their masks are overwritten).
    pub fn begin_frame(&mut self) {
        self.ok = 0;
        self.abstained = 0;
    }
}

/// Bits per colour channel of the daemon's tables: 6 agreed with the exact models on
/// 99.81-99.99 % of held-out pixels (tests/classify.rs) in a 256 KiB colour table.
pub const DAEMON_RGB_BITS: u8 = 6;

/// The raw-depth axis in mm for the working range of the depth table in force
/// (`frame::DepthTable::working_range_mm`): the range widened to whole centimetres, with one
/// more below, in 32 cells. brickseg's table (`[camera.depth]`, 100..246 mm) gives 90..250 mm in
/// cells of 5 mm, which the shipped bundles' cached tables were compiled for; a daemon with
/// another table compiles its own at start-up. Depth outside falls into the end cells.
pub fn raw_depth_axis((near_mm, far_mm): (f32, f32)) -> ExtraAxis {
    let lo = ((near_mm / 10.0).floor() * 10.0 - 10.0).max(0.0);
    let hi = ((far_mm / 10.0).ceil() * 10.0).max(lo + 10.0);
    ExtraAxis { lo, hi, bits: 5 }
}

/// The plane-relative axis in mm: from the deepest joints (the synthetic walls recess mortar
/// 2-10 mm; paper: 5-15 mm of raking) to a brick face standing 4 mm proud, in 32 cells of 0.5 mm.
pub const PLANE_HEIGHT_AXIS: ExtraAxis = ExtraAxis { lo: -12.0, hi: 4.0, bits: 5 };

/// The table geometry the daemon uses for models whose extra column is `extra`, with a depth
/// table whose working range is `working_range_mm`.
pub fn daemon_spec(extra: ExtraKind, working_range_mm: (f32, f32)) -> Option<LutSpec> {
    let axis = match extra {
        ExtraKind::None => None,
        ExtraKind::DepthRaw => Some(raw_depth_axis(working_range_mm)),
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

/// Compiles the daemon's tables ([`table_plan`], [`daemon_spec`]) for a depth table whose working
/// range is `working_range_mm` into the bundle's cache, so the daemon and `segment` start
/// without compiling them; returns (models, cells) per table.
pub fn cache_daemon_tables(
    bundle: &mut Bundle,
    path: &Path,
    working_range_mm: (f32, f32),
) -> Result<Vec<(Vec<String>, usize)>> {
    let mut cached = Vec::new();
    for (extra, models) in table_plan(bundle, path)? {
        let spec = daemon_spec(extra, working_range_mm).expect("table_plan refuses texture");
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
    /// Bundle index (= index in [`Votes::masks`]) of bit i.
    models: Vec<usize>,
}

/// Runs every model of a bundle through its lookup table(s).
pub struct ClassifyStage {
    tables: Vec<Table>,
    models: usize,
    /// Bytes of an RGB8 colour frame.
    rgb_bytes: usize,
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
        let range = desc.settings.depth_table.working_range_mm();
        for (extra, models) in table_plan(bundle, path)? {
            let spec = daemon_spec(extra, range).expect("table_plan refuses texture");
            let names: Vec<&str> = models.iter().map(|&i| bundle.entries[i].name.as_str()).collect();
            // The bundle's cached table when it matches these models, else compiled now.
            let lut = bundle.lut(spec, &names, path)?;
            tables.push(Table { extra, lut, models });
        }
        let pixels = desc.color.pixels();
        let stage = ClassifyStage {
            tables,
            models: bundle.entries.len(),
            rgb_bytes: pixels * 3,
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

    /// Whether some model reads the plane-relative height ([`Preprocessed::height_mm`]), so the preprocess
    /// stage must compute it.
    pub fn needs_plane_height(&self) -> bool {
        self.tables.iter().any(|t| t.extra == ExtraKind::DepthPlane)
    }

    /// Whether some model reads depth at all.
    pub fn needs_depth(&self) -> bool {
        self.tables.iter().any(|t| t.extra != ExtraKind::None)
    }
}

/// Fills `extra` with the table's extra plane from the depth planes, NaN where undefined.
fn extra_plane(
    kind: ExtraKind,
    pre: &Preprocessed,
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
            check("the aligned depth", pre.aligned_depth.len())?;
            for (e, &d) in extra.iter_mut().zip(&pre.aligned_depth) {
                *e = if d == 0 { f32::NAN } else { f32::from(d) * depth_mm };
            }
        }
        ExtraKind::DepthPlane => {
            check("the plane height", pre.height_mm.len())?;
            extra.copy_from_slice(&pre.height_mm);
        }
    }
    Ok(())
}

impl ClassifyStage {
    /// Casts every model's vote on `frame`, reading its colour and depth planes from `pre`.
    pub fn run(
        &mut self,
        frame: &Frame,
        pre: &Preprocessed,
        votes: &mut Votes,
    ) -> std::result::Result<(), StageError> {
        let err = |message: String| StageError { stage: NAME, message };
        let rgb = pre.rgb(frame);
        if rgb.len() != self.rgb_bytes {
            return Err(err(format!(
                "the colour has {} bytes, an RGB8 frame {} (a YUYV frame the preprocess stage did not convert?)",
                rgb.len(),
                self.rgb_bytes
            )));
        }
        votes.masks.resize_with(votes.masks.len().max(self.models), Vec::new);
        if let Some(n) = &mut self.normaliser {
            self.normalised.resize(rgb.len(), 0);
            n.normalise(rgb, &mut self.normalised).map_err(|e| err(e.to_string()))?;
        }
        for t in &self.tables {
            let extra = match t.extra {
                ExtraKind::None => None,
                kind => {
                    extra_plane(kind, pre, self.depth_mm, &mut self.extra).map_err(err)?;
                    Some(&self.extra[..])
                }
            };
            let color = match self.normaliser {
                Some(_) => &self.normalised[..],
                None => rgb,
            };
            t.lut.classify(color, extra, &mut self.packed).map_err(|e| err(e.to_string()))?;
            for (bit, &m) in t.models.iter().enumerate() {
                let mask = &mut votes.masks[m];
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
        votes.ok |= (1u32 << self.models) - 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::features::{DepthFeature, FeatureDomain};
    use crate::frame::{Extrinsics, Intrinsics, PixelFormat};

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
    fn every_model_votes_on_a_yuyv_frame_the_preprocess_stage_converted() {
        use crate::preprocess::config::PreprocessConfig;
        use crate::preprocess::stage::PreprocessStage;
        let path = Path::new(SHIPPED);
        let bundle = Bundle::load(path).unwrap();
        let mut d = desc();
        d.color.format = PixelFormat::Yuyv;
        let (mut stage, _, _) = ClassifyStage::new(&bundle, path, &d).unwrap();
        // Brick-red in the left half, mortar-grey in the right, as YUYV (Y0 U Y1 V).
        let color = (0..16 * 8 / 2)
            .flat_map(|p| if p % 8 < 4 { [95u8, 100, 95, 190] } else { [180, 128, 180, 128] })
            .collect();
        let frame = Frame { depth: vec![1800; 128], color, ..Frame::default() };
        let mut pre = Preprocessed::for_stream(&d);
        let mut votes = Votes::default();
        // Not converted: refused, not misread as RGB.
        let e = stage.run(&frame, &pre, &mut votes).unwrap_err().to_string();
        assert!(e.contains("YUYV") && e.contains("256 bytes"), "{e}");
        PreprocessStage::new(&PreprocessConfig::author_default(), &d).unwrap().run(&frame, &mut pre).unwrap();
        stage.run(&frame, &pre, &mut votes).unwrap();
        assert_eq!(votes.ok, 0b111_1111);
        assert_eq!(votes.masks.len(), 7);
        for mask in &votes.masks {
            assert_eq!(mask.len(), 128);
            assert!(mask[0] == 1 && mask[15] == 0, "left brick, right mortar: {mask:?}");
        }
    }

    #[test]
    fn the_raw_depth_axis_follows_the_depth_table_in_force() {
        use crate::frame::DepthTable;
        let shipped = DepthTable {
            depth_units_um: 100,
            depth_clamp_min: 1000,
            depth_clamp_max: 2460,
            disparity_shift: 86,
        };
        assert_eq!(shipped.working_range_mm(), (100.0, 246.0));
        assert_eq!(raw_depth_axis(shipped.working_range_mm()), ExtraAxis { lo: 90.0, hi: 250.0, bits: 5 });
        // A table reaching farther, in coarser units: the axis follows it.
        let farther =
            DepthTable { depth_units_um: 1000, depth_clamp_min: 150, depth_clamp_max: 300, ..shipped };
        assert_eq!(farther.working_range_mm(), (150.0, 300.0));
        assert_eq!(
            daemon_spec(ExtraKind::DepthRaw, farther.working_range_mm()).unwrap().extra,
            Some(ExtraAxis { lo: 140.0, hi: 300.0, bits: 5 })
        );
        // A table from a damaged header (clamps crossed, no unit) still gives an axis that runs
        // forwards, not a panic or an empty table.
        let crossed = DepthTable { depth_clamp_min: 2460, depth_clamp_max: 1000, ..shipped };
        let a = raw_depth_axis(crossed.working_range_mm());
        assert!(a.hi > a.lo && a.lo >= 0.0, "{a:?}");
        let a = raw_depth_axis(DepthTable { depth_units_um: 0, ..shipped }.working_range_mm());
        assert_eq!((a.lo, a.hi), (0.0, 10.0));
        // The shipped depth bundle's cached raw-depth table is the one the shipped table asks
        // for, so the daemon starts without compiling it.
        let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-depth.json"));
        let bundle = Bundle::load(path).unwrap();
        let (plan, want) =
            (table_plan(&bundle, path).unwrap(), daemon_spec(ExtraKind::DepthRaw, (100.0, 246.0)));
        assert!(
            plan.iter().any(|(k, _)| *k == ExtraKind::DepthRaw),
            "the shipped depth bundle has a raw-depth model"
        );
        assert!(
            bundle.luts.iter().any(|c| Some(c.spec) == want),
            "{:?}",
            bundle.luts.iter().map(|c| c.spec).collect::<Vec<_>>()
        );
    }
}
