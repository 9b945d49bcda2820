//! The lookup-table fast path (issue 4, "Real time"): up to eight classifiers compiled into one
//! table over a quantised (R, G, B[, extra]) space, one byte per cell, classifier i's decision
//! in bit i. A pixel then costs one table read for all of them.
//!
//! Why it is exact where it can be: every domain's feature row is a function of the pixel's
//! colour and one extra scalar ([`super::features`]), so a cell's entry is the exact model's
//! decision at the cell's representative (an actual pixel colour, and the middle of the extra
//! cell). The fast path therefore equals the exact path on representatives (property-tested
//! below) and differs from it only where the model's boundary crosses a cell; the agreement on
//! real pixels is measured (tests/classify.rs), never assumed.
//!
//! Quantisation: a colour channel with `b` bits keeps its top `b` bits (cell width 2^(8-b)
//! levels); the cell's representative level is the upper of its two middle levels,
//! `(q << (8 - b)) + 2^(7 - b)` (the level itself when b = 8). Representatives are real pixel
//! colours, so HSV goes through preprocess's integer conversion unchanged. The extra axis spans `[lo, hi)` in `2^bits` equal
//! cells; values outside are clamped into the first or last cell (e.g. depth deeper than the
//! deepest joint). Pixels whose extra is undefined (no depth) get no decision; the caller marks
//! them ignore.

use serde::{Deserialize, Serialize};

use super::features::{ExtraKind, FeatureDomain, pixel_features};
use super::model::{Classifier, PixelModel};
use super::{ClassifyError, Result};
use crate::frame::MASK_IGNORE;

/// Most bits of one table index: 2^24 cells = 16 MiB.
pub const MAX_INDEX_BITS: u32 = 24;
/// Most classifiers in one table: the bits of a byte.
pub const MAX_CLASSIFIERS: usize = 8;
/// Cells predicted per batch while compiling.
const COMPILE_BATCH: usize = 1 << 16;

/// The extra axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExtraAxis {
    pub lo: f32,
    pub hi: f32,
    pub bits: u8,
}

impl ExtraAxis {
    fn cells(&self) -> usize {
        1 << self.bits
    }

    fn width(&self) -> f32 {
        (self.hi - self.lo) / self.cells() as f32
    }

    /// Cell of value `e`, clamped.
    pub fn cell(&self, e: f32) -> usize {
        let q = ((e - self.lo) / self.width()).floor();
        if q.is_nan() { 0 } else { q.clamp(0.0, (self.cells() - 1) as f32) as usize }
    }

    /// Centre of cell `q`.
    pub fn centre(&self, q: usize) -> f32 {
        self.lo + (q as f32 + 0.5) * self.width()
    }
}

/// Table geometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LutSpec {
    /// Bits kept of each colour channel, 1..=8.
    pub rgb_bits: u8,
    /// The extra axis, required exactly when the classifiers' domains have an extra column.
    pub extra: Option<ExtraAxis>,
}

impl LutSpec {
    fn extra_bits(&self) -> u32 {
        self.extra.map_or(0, |e| e.bits as u32)
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        1usize << (3 * self.rgb_bits as u32 + self.extra_bits())
    }

    fn rgb_centre(&self, q: usize) -> u8 {
        let shift = 8 - self.rgb_bits as u32;
        ((q << shift) + ((1usize << shift) >> 1)) as u8
    }

    /// Table index of a pixel.
    #[inline]
    pub fn index(&self, rgb: [u8; 3], extra: f32) -> usize {
        let b = self.rgb_bits as u32;
        let shift = 8 - b;
        let c = (((rgb[0] >> shift) as usize) << (2 * b))
            | (((rgb[1] >> shift) as usize) << b)
            | (rgb[2] >> shift) as usize;
        match &self.extra {
            Some(e) => (c << e.bits) | e.cell(extra),
            None => c,
        }
    }

    /// The (colour, extra) representative of cell `index`.
    pub fn centre(&self, index: usize) -> ([u8; 3], f32) {
        let eb = self.extra_bits();
        let (c, e) = (index >> eb, index & ((1 << eb) - 1));
        let b = self.rgb_bits as u32;
        let m = (1usize << b) - 1;
        let rgb =
            [self.rgb_centre((c >> (2 * b)) & m), self.rgb_centre((c >> b) & m), self.rgb_centre(c & m)];
        (rgb, self.extra.map_or(0.0, |x| x.centre(e)))
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(ClassifyError::Lut { message: m });
        if !(1..=8).contains(&self.rgb_bits) {
            return bad(format!("{} bits per colour channel; 1..=8 allowed", self.rgb_bits));
        }
        if let Some(e) = &self.extra {
            if !(e.lo.is_finite() && e.hi.is_finite() && e.hi > e.lo) {
                return bad(format!("extra axis [{}, {}) is empty or not finite", e.lo, e.hi));
            }
            if !(1..=8).contains(&e.bits) {
                return bad(format!("{} extra bits; 1..=8 allowed", e.bits));
            }
        }
        let bits = 3 * self.rgb_bits as u32 + self.extra_bits();
        if bits > MAX_INDEX_BITS {
            return bad(format!("{bits} index bits; at most {MAX_INDEX_BITS} (16 MiB)"));
        }
        Ok(())
    }
}

/// A compiled table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lut {
    pub spec: LutSpec,
    /// The extra column all the compiled domains share.
    pub extra_kind: ExtraKind,
    /// Domain of the classifier in each bit.
    pub domains: Vec<FeatureDomain>,
    /// One byte per cell.
    pub table: Vec<u8>,
}

impl Lut {
    /// Compiles `classifiers` (bit i = `classifiers[i]`) through their exact `predict`.
    pub fn compile(classifiers: &[&Classifier], spec: LutSpec) -> Result<Lut> {
        let extra_kind = Lut::check_compatible(classifiers, spec)?;
        let cells = spec.cells();
        let mut table = vec![0u8; cells];
        let mut feats = Vec::new();
        let mut out = Vec::new();
        for start in (0..cells).step_by(COMPILE_BATCH) {
            let end = (start + COMPILE_BATCH).min(cells);
            for (bit, c) in classifiers.iter().enumerate() {
                let d = c.domain.dim();
                feats.resize((end - start) * d, 0.0);
                for (k, idx) in (start..end).enumerate() {
                    let (rgb, e) = spec.centre(idx);
                    pixel_features(c.domain, rgb, e, &mut feats[k * d..(k + 1) * d]);
                }
                out.resize(end - start, 0u8);
                c.predict(&feats, &mut out)?;
                for (t, &o) in table[start..end].iter_mut().zip(&out) {
                    *t |= (o & 1) << bit;
                }
            }
        }
        Ok(Lut { spec, extra_kind, domains: classifiers.iter().map(|c| c.domain).collect(), table })
    }

    /// A table compiled earlier for `classifiers` with `spec` (e.g. the bundle's cache),
    /// checked for size and for fitting the classifiers as [`Lut::compile`] checks them. The
    /// caller vouches that `table` came from these classifiers.
    pub fn from_table(classifiers: &[&Classifier], spec: LutSpec, table: Vec<u8>) -> Result<Lut> {
        let extra_kind = Lut::check_compatible(classifiers, spec)?;
        if table.len() != spec.cells() {
            return Err(ClassifyError::Lut {
                message: format!("table of {} cells for a spec of {}", table.len(), spec.cells()),
            });
        }
        Ok(Lut { spec, extra_kind, domains: classifiers.iter().map(|c| c.domain).collect(), table })
    }

    /// Checks the spec, the classifier count and the extra columns; returns the extra kind.
    fn check_compatible(classifiers: &[&Classifier], spec: LutSpec) -> Result<ExtraKind> {
        spec.validate()?;
        if classifiers.is_empty() || classifiers.len() > MAX_CLASSIFIERS {
            return Err(ClassifyError::Lut {
                message: format!("{} classifiers; 1..={MAX_CLASSIFIERS} fit one byte", classifiers.len()),
            });
        }
        let extras: Vec<ExtraKind> =
            classifiers.iter().map(|c| c.domain.extra()).filter(|&e| e != ExtraKind::None).collect();
        let extra_kind = extras.first().copied().unwrap_or(ExtraKind::None);
        if extras.iter().any(|&e| e != extra_kind) {
            return Err(ClassifyError::Lut {
                message: format!("the domains use different extra columns ({extras:?}); one table holds one"),
            });
        }
        match (extra_kind, spec.extra) {
            (ExtraKind::None, Some(_)) => {
                return Err(ClassifyError::Lut {
                    message: "an extra axis was given but no domain uses one".into(),
                });
            }
            (k, None) if k != ExtraKind::None => {
                return Err(ClassifyError::Lut {
                    message: format!("the domains use {k:?}; the spec needs an extra axis"),
                });
            }
            _ => {}
        }
        Ok(extra_kind)
    }

    /// The packed decisions of one pixel.
    #[inline]
    pub fn lookup(&self, rgb: [u8; 3], extra: f32) -> u8 {
        self.table[self.spec.index(rgb, extra)]
    }

    /// Packed decisions of every pixel of an RGB8 frame; `extra` is the frame's extra plane
    /// ([`super::features::extra_plane`]), required when the table has an extra axis. Pixels
    /// whose extra is invalid get 0 here; [`Lut::unpack`] marks them ignore.
    pub fn classify(&self, color: &[u8], extra: Option<&[f32]>, packed: &mut [u8]) -> Result<()> {
        let n = packed.len();
        if color.len() != n * 3 {
            return Err(ClassifyError::Length {
                what: "LUT: colour frame".into(),
                expected: n * 3,
                got: color.len(),
            });
        }
        match (self.spec.extra.is_some(), extra) {
            (true, Some(e)) => {
                if e.len() != n {
                    return Err(ClassifyError::Length {
                        what: "LUT: extra plane".into(),
                        expected: n,
                        got: e.len(),
                    });
                }
                for ((p, c), &x) in packed.iter_mut().zip(color.chunks_exact(3)).zip(e) {
                    *p = self.table[self.spec.index([c[0], c[1], c[2]], x)];
                }
            }
            (true, None) => {
                return Err(ClassifyError::Lut {
                    message: "this table needs the frame's extra plane".into(),
                });
            }
            (false, _) => {
                for (p, c) in packed.iter_mut().zip(color.chunks_exact(3)) {
                    *p = self.table[self.spec.index([c[0], c[1], c[2]], 0.0)];
                }
            }
        }
        Ok(())
    }

    /// The 0/1 mask of classifier `bit`, 255 where `valid` is false.
    pub fn unpack(packed: &[u8], bit: usize, valid: Option<&[bool]>, mask: &mut [u8]) {
        for (i, (m, &p)) in mask.iter_mut().zip(packed).enumerate() {
            *m = if valid.is_some_and(|v| !v[i]) { MASK_IGNORE } else { (p >> bit) & 1 };
        }
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::classify::features::DepthFeature;
    use crate::classify::model::{ModelKind, TrainParams, TrainingSet};

    /// Reddish bricks vs grey mortar in colour, recessed mortar in depth: a small synthetic
    /// pixel set with a curved boundary.
    fn pixels(n: usize, seed: u64, domain: FeatureDomain) -> TrainingSet {
        use rand::Rng;
        let mut rng = crate::classify::data::rng(seed);
        let mut set = TrainingSet::new(domain.dim());
        let mut row = vec![0f32; domain.dim()];
        for i in 0..n {
            let brick = i % 2 == 1;
            let rgb = if brick {
                [rng.gen_range(120.0..230.0), rng.gen_range(40.0..110.0), rng.gen_range(30.0..90.0)]
            } else {
                let g: f32 = rng.gen_range(90.0..200.0);
                [
                    g + rng.gen_range(-15.0..25.0),
                    g + rng.gen_range(-15.0..15.0),
                    g + rng.gen_range(-20.0..10.0),
                ]
            };
            let rgb = rgb.map(|v: f32| v.round().clamp(0.0, 255.0) as u8);
            // Recessed mortar is negative (preprocess's height sign).
            let depth = if brick { rng.gen_range(-1.5..1.5) } else { rng.gen_range(-8.0..-1.0) };
            pixel_features(domain, rgb, depth, &mut row);
            set.x.extend_from_slice(&row);
            set.y.push(brick as u8);
        }
        set
    }

    fn trained(kind: ModelKind, domain: FeatureDomain) -> Classifier {
        Classifier::train(kind, domain, &pixels(600, 1, domain), &TrainParams::default(), 3).unwrap()
    }

    #[test]
    fn index_and_centre_agree() {
        let spec = LutSpec { rgb_bits: 5, extra: Some(ExtraAxis { lo: -4.0, hi: 12.0, bits: 4 }) };
        let idx = spec.index([255, 8, 7], 0.5);
        let (rgb, e) = spec.centre(idx);
        // 5 bits: cells of 8 levels, representatives at 8q + 4.
        assert_eq!(rgb, [252, 12, 4]);
        // Extra cells of 1 mm from -4: 0.5 is in cell 4, centre 0.5.
        assert_eq!(e, 0.5);
        assert_eq!(spec.index([0, 0, 0], -100.0), 0);
        assert_eq!(spec.index([255, 255, 255], 100.0), spec.cells() - 1);
        assert_eq!(spec.index([0, 0, 0], f32::NAN), 0);
    }

    #[test]
    fn bad_specs_and_mixed_extras_are_errors() {
        let hsv = trained(ModelKind::NaiveBayes, FeatureDomain::Hsv);
        let tex = Classifier::train(
            ModelKind::NaiveBayes,
            FeatureDomain::ColorTexture,
            &pixels(200, 2, FeatureDomain::ColorTexture),
            &TrainParams::default(),
            0,
        )
        .unwrap();
        let dep = trained(ModelKind::NaiveBayes, FeatureDomain::HsvD(DepthFeature::PlaneRelative));
        let axis = Some(ExtraAxis { lo: -12.0, hi: 4.0, bits: 2 });
        assert!(Lut::compile(&[&hsv], LutSpec { rgb_bits: 0, extra: None }).is_err());
        assert!(
            Lut::compile(
                &[&hsv],
                LutSpec { rgb_bits: 7, extra: Some(ExtraAxis { lo: 0.0, hi: 1.0, bits: 4 }) }
            )
            .is_err()
        );
        assert!(Lut::compile(&[&hsv], LutSpec { rgb_bits: 2, extra: axis }).is_err());
        assert!(Lut::compile(&[&dep], LutSpec { rgb_bits: 2, extra: None }).is_err());
        assert!(Lut::compile(&[&dep, &tex], LutSpec { rgb_bits: 2, extra: axis }).is_err());
        let nine: Vec<&Classifier> = std::iter::repeat_n(&hsv, 9).collect();
        assert!(Lut::compile(&nine, LutSpec { rgb_bits: 2, extra: None }).is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// The fast path equals the reference at every cell representative, for every bit.
        #[test]
        fn lut_equals_exact_models_at_cell_representatives(r: u8, g: u8, b: u8, e in -20.0f32..10.0) {
            use std::sync::OnceLock;
            static SETUP: OnceLock<(Vec<Classifier>, Lut)> = OnceLock::new();
            let (models, lut) = SETUP.get_or_init(|| {
                let d = FeatureDomain::HsvD(DepthFeature::PlaneRelative);
                let models = vec![
                    trained(ModelKind::NaiveBayes, d),
                    trained(ModelKind::Qda, FeatureDomain::Rgb),
                    trained(ModelKind::DecisionTree, d),
                    trained(ModelKind::AdaBoost, FeatureDomain::Rgb),
                ];
                let refs: Vec<&Classifier> = models.iter().collect();
                let spec = LutSpec { rgb_bits: 4, extra: Some(ExtraAxis { lo: -12.0, hi: 4.0, bits: 3 }) };
                let lut = Lut::compile(&refs, spec).unwrap();
                (models, lut)
            });
            let idx = lut.spec.index([r, g, b], e);
            let (rgb, ec) = lut.spec.centre(idx);
            // The representative falls in its own cell.
            prop_assert_eq!(lut.spec.index(rgb, ec), idx);
            for (bit, m) in models.iter().enumerate() {
                let mut row = vec![0f32; m.domain.dim()];
                pixel_features(m.domain, rgb, ec, &mut row);
                let mut o = [0u8];
                m.predict(&row, &mut o).unwrap();
                prop_assert_eq!((lut.lookup([r, g, b], e) >> bit) & 1, o[0], "bit {}", bit);
            }
        }
    }

    #[test]
    fn classify_frame_and_unpack() {
        let m = trained(ModelKind::Qda, FeatureDomain::Rgb);
        let lut = Lut::compile(&[&m], LutSpec { rgb_bits: 6, extra: None }).unwrap();
        let color = [200u8, 70, 50, 150, 150, 150];
        let mut packed = [0u8; 2];
        lut.classify(&color, None, &mut packed).unwrap();
        let mut mask = [0u8; 2];
        Lut::unpack(&packed, 0, Some(&[true, false]), &mut mask);
        assert_eq!(mask, [1, MASK_IGNORE]);
        Lut::unpack(&packed, 0, None, &mut mask);
        assert_eq!(mask, [1, 0]);
        assert!(lut.classify(&color[..5], None, &mut packed).is_err());
    }
}
