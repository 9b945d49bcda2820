//! The model bundle: one JSON file holding every trained classifier with its feature domain,
//! standardisation, model, training time and test-set scores (which set the fusion weights,
//! paper eq. 5), plus the training metadata.
//!
//! Format (version [`BUNDLE_VERSION`]), a JSON object:
//! - `format`: always [`BUNDLE_FORMAT`]; `version`: the integer format version. Both are read
//!   first, so a file of another format or version is refused with a clear error before the
//!   rest is parsed.
//! - `training`: [`TrainingMeta`] (sources, seed, parameters, sampling, row counts).
//! - `entries`: one [`BundleEntry`] per classifier: `name`, `classifier` (`domain`,
//!   `standardiser` {mean, scale}, `model` {kind, model}), `train_rows` (mortar, brick),
//!   `train_seconds`, `test_scores`
//!   (pixel counts tp/fp/tn/fn and the six metrics, or null).
//! - `luts` (version 2; absent when empty): the lookup tables compiled at training time
//!   ([`CachedLut`]), so the daemon starts without compiling them: each holds its
//!   [`LutSpec`], the classifier names of its bits, a CRC-32 of those classifiers' canonical
//!   JSON (a retrained or edited model no longer matches: the cache is stale, and
//!   [`Bundle::lut`] compiles afresh with a warning), a CRC-32 of the table, and the table
//!   itself, LZ4-compressed (lz4_flex's size-prepended block) and base64-encoded (standard
//!   alphabet, padded). A cache is only a cache: one that is stale or damaged is never used.
//!
//! Version 1 bundles (no `luts`) are read as version 2 without a cache.
//!
//! linfa's models are stored through their own serde derives (linfa 0.8.1 with feature
//! `serde`), so a linfa upgrade that changes their fields must bump [`BUNDLE_VERSION`]. Any
//! change to the feature definitions (features.rs module table) must bump it too.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64;

use super::features::FeatureDomain;
use super::lut::{Lut, LutSpec};
use super::model::{Classifier, ModelKind, PixelModel, TrainParams};
use super::{ClassifyError, Result};
use crate::preprocess::normalise::ColourInput;
use crate::score::{Confusion, Metrics};

/// The `format` field of every bundle.
pub const BUNDLE_FORMAT: &str = "brickseg-classifier-bundle";
/// The format version this build writes (it reads versions [`OLDEST_BUNDLE_VERSION`] to this).
/// 2: the lookup-table cache `luts`.
pub const BUNDLE_VERSION: u32 = 2;
/// The oldest version this build reads: version 1 is version 2 without `luts`.
pub const OLDEST_BUNDLE_VERSION: u32 = 1;

/// Test-set scores of one classifier.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Scores {
    pub tp: u64,
    pub fp: u64,
    pub tn: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub recall: Option<f64>,
    pub precision: Option<f64>,
    pub specificity: Option<f64>,
    pub npv: Option<f64>,
    pub f1: Option<f64>,
    pub accuracy: Option<f64>,
}

impl Scores {
    /// From postprocess's counts (the one implementation of the metrics).
    pub fn from_confusion(c: &Confusion) -> Scores {
        let Metrics { recall, precision, specificity, npv, f1, accuracy, .. } = c.metrics();
        Scores { tp: c.tp, fp: c.fp, tn: c.tn, fn_: c.fn_, recall, precision, specificity, npv, f1, accuracy }
    }

    /// Back to counts.
    pub fn confusion(&self) -> Confusion {
        Confusion { tp: self.tp, fp: self.fp, tn: self.tn, fn_: self.fn_, ..Default::default() }
    }
}

/// How the bundle was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingMeta {
    /// Where the frames came from (capture paths, scenario names, folders).
    pub sources: Vec<String>,
    pub seed: u64,
    pub params: TrainParams,
    /// Free-form description of the sampling and augmentation used.
    pub sampling: String,
    pub train_frames: usize,
    pub test_frames: usize,
    /// brickseg version that trained it.
    pub brickseg_version: String,
}

/// One classifier in the bundle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BundleEntry {
    /// Unique within the bundle, e.g. `random_forest`.
    pub name: String,
    pub classifier: Classifier,
    /// Training pixels (mortar, brick).
    pub train_rows: (usize, usize),
    pub train_seconds: f64,
    pub test_scores: Option<Scores>,
}

/// A lookup table compiled at training time and stored in the bundle (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CachedLut {
    pub spec: LutSpec,
    /// The classifier of each bit, by name.
    pub models: Vec<String>,
    /// [`Bundle::models_crc32`] of `models` when the table was compiled.
    pub models_crc32: u32,
    /// CRC-32 of the uncompressed table.
    pub table_crc32: u32,
    /// The table: lz4_flex `compress_prepend_size`, then base64.
    pub table_lz4_base64: String,
}

impl CachedLut {
    /// The uncompressed table, checked against its CRC.
    fn table(&self) -> std::result::Result<Vec<u8>, String> {
        let lz4 = BASE64.decode(&self.table_lz4_base64).map_err(|e| format!("base64: {e}"))?;
        let table = lz4_flex::decompress_size_prepended(&lz4).map_err(|e| format!("LZ4: {e}"))?;
        let crc = crc32fast::hash(&table);
        if crc != self.table_crc32 {
            return Err(format!("table CRC-32 {crc:08x}, stored {:08x}", self.table_crc32));
        }
        Ok(table)
    }
}

/// Where [`Bundle::lut_with_origin`] got its table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LutOrigin {
    /// From the bundle's cache.
    Cached,
    /// Compiled: the bundle holds no table for this spec and these models.
    NotCached,
    /// Compiled: the cached table was compiled from other models (retrained or edited).
    Stale,
    /// Compiled: the cached table is damaged (the reason).
    Damaged(String),
}

/// A set of trained classifiers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bundle {
    pub format: String,
    pub version: u32,
    pub training: TrainingMeta,
    pub entries: Vec<BundleEntry>,
    /// How the models see colour: as the camera gives it, or frame-normalised
    /// (`preprocess::normalise`) - the stage and eval apply the same before every model. Bundles
    /// written before this field see absolute colour.
    #[serde(default, skip_serializing_if = "is_absolute")]
    pub colour: ColourInput,
    /// Lookup tables compiled at training time (version 2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub luts: Vec<CachedLut>,
}

fn is_absolute(c: &ColourInput) -> bool {
    *c == ColourInput::Absolute
}

#[derive(Deserialize)]
struct Header {
    format: Option<String>,
    version: Option<u32>,
}

fn problem(path: &Path, p: impl Into<String>) -> ClassifyError {
    ClassifyError::Bundle { path: path.to_path_buf(), problem: p.into() }
}

impl Bundle {
    pub fn new(training: TrainingMeta, entries: Vec<BundleEntry>) -> Bundle {
        Bundle {
            format: BUNDLE_FORMAT.into(),
            version: BUNDLE_VERSION,
            training,
            entries,
            colour: ColourInput::Absolute,
            luts: Vec::new(),
        }
    }

    /// Checks the internal consistency `load` relies on: unique names, and for each entry the
    /// domain's columns = standardiser columns = model columns.
    pub fn validate(&self, path: &Path) -> Result<()> {
        for (i, e) in self.entries.iter().enumerate() {
            if self.entries[..i].iter().any(|o| o.name == e.name) {
                return Err(problem(path, format!("two classifiers are named {:?}", e.name)));
            }
            let c = &e.classifier;
            let d = c.domain.dim();
            let s = c.standardiser.dim();
            let m = c.model.n_features();
            if d != s || d != m || c.standardiser.scale.len() != s {
                return Err(problem(
                    path,
                    format!(
                        "classifier {:?}: domain {} has {d} columns but its standardiser has {s} and its model {m}",
                        e.name, c.domain
                    ),
                ));
            }
            c.model.validate().map_err(|m| problem(path, format!("classifier {:?}: {m}", e.name)))?;
            if c.standardiser.scale.iter().any(|v| !(v.is_finite() && *v > 0.0))
                || c.standardiser.mean.iter().any(|v| !v.is_finite())
            {
                return Err(problem(
                    path,
                    format!("classifier {:?}: standardiser holds a bad value", e.name),
                ));
            }
        }
        Ok(())
    }

    /// Writes the bundle (pretty JSON) to `path`.
    pub fn save(&self, path: &Path) -> Result<()> {
        self.validate(path)?;
        let json = serde_json::to_vec(self).map_err(|e| problem(path, format!("cannot serialise: {e}")))?;
        std::fs::write(path, json).map_err(|source| ClassifyError::Io { path: path.to_path_buf(), source })
    }

    /// Reads and checks a bundle.
    pub fn load(path: &Path) -> Result<Bundle> {
        let bytes =
            std::fs::read(path).map_err(|source| ClassifyError::Io { path: path.to_path_buf(), source })?;
        Bundle::from_slice(&bytes, path)
    }

    /// Parses a bundle from bytes; `path` names it in errors.
    pub fn from_slice(bytes: &[u8], path: &Path) -> Result<Bundle> {
        let header: Header = serde_json::from_slice(bytes)
            .map_err(|e| problem(path, format!("not a JSON bundle (corrupt or truncated?): {e}")))?;
        match header.format.as_deref() {
            Some(BUNDLE_FORMAT) => {}
            Some(other) => {
                return Err(problem(path, format!("format is {other:?}, expected {BUNDLE_FORMAT:?}")));
            }
            None => return Err(problem(path, format!("no \"format\" field: not a {BUNDLE_FORMAT}"))),
        }
        let version = header.version.ok_or_else(|| problem(path, "no \"version\" field"))?;
        if !(OLDEST_BUNDLE_VERSION..=BUNDLE_VERSION).contains(&version) {
            return Err(ClassifyError::BundleVersion {
                path: path.to_path_buf(),
                found: version,
                expected: BUNDLE_VERSION,
            });
        }
        let mut bundle: Bundle = serde_json::from_slice(bytes)
            .map_err(|e| problem(path, format!("malformed version-{version} bundle: {e}")))?;
        if version == 1 && !bundle.luts.is_empty() {
            return Err(problem(path, "a version-1 bundle holds no \"luts\""));
        }
        // Read as the current version: saving it again writes version 2.
        bundle.version = BUNDLE_VERSION;
        bundle.validate(path)?;
        Ok(bundle)
    }

    /// The classifier named `name`, checked to be of `domain` when one is asked for.
    pub fn classifier(&self, name: &str, domain: Option<FeatureDomain>, path: &Path) -> Result<&Classifier> {
        let e = self.entries.iter().find(|e| e.name == name).ok_or_else(|| {
            let names: Vec<&str> = self.entries.iter().map(|e| e.name.as_str()).collect();
            problem(path, format!("no classifier named {name:?}; it holds {names:?}"))
        })?;
        if let Some(d) = domain
            && d != e.classifier.domain
        {
            return Err(problem(
                path,
                format!(
                    "classifier {name:?} was trained for feature domain {}, not {d}",
                    e.classifier.domain
                ),
            ));
        }
        Ok(&e.classifier)
    }

    /// The classifiers named `names`, in that order.
    fn named(&self, names: &[&str], path: &Path) -> Result<Vec<&Classifier>> {
        names.iter().map(|n| self.classifier(n, None, path)).collect()
    }

    /// CRC-32 of the canonical JSON of the classifiers named `names`, in order: what a cached
    /// table was compiled from. Canonical: serialised through `serde_json::Value`, whose
    /// objects keep their keys sorted, because linfa's naive Bayes holds a `HashMap` whose
    /// order changes from run to run.
    pub fn models_crc32(&self, names: &[&str], path: &Path) -> Result<u32> {
        let mut h = crc32fast::Hasher::new();
        for c in self.named(names, path)? {
            let v = serde_json::to_value(c).map_err(|e| problem(path, format!("cannot serialise: {e}")))?;
            h.update(v.to_string().as_bytes());
            h.update(b"\n");
        }
        Ok(h.finalize())
    }

    /// Compiles the table of `names` (bit i = `names[i]`) with `spec` and stores it in the
    /// bundle's cache, replacing one of the same spec and names.
    pub fn cache_lut(&mut self, spec: LutSpec, names: &[&str], path: &Path) -> Result<()> {
        let lut = Lut::compile(&self.named(names, path)?, spec)?;
        let cached = CachedLut {
            spec,
            models: names.iter().map(|n| n.to_string()).collect(),
            models_crc32: self.models_crc32(names, path)?,
            table_crc32: crc32fast::hash(&lut.table),
            table_lz4_base64: BASE64.encode(lz4_flex::compress_prepend_size(&lut.table)),
        };
        self.luts.retain(|c| !(c.spec == spec && c.models == cached.models));
        self.luts.push(cached);
        Ok(())
    }

    /// The table of `names` with `spec`: the cached one when it was compiled from these very
    /// models, compiled otherwise (with a warning when a cache was there but stale or damaged).
    pub fn lut(&self, spec: LutSpec, names: &[&str], path: &Path) -> Result<Lut> {
        self.lut_with_origin(spec, names, path).map(|(lut, _)| lut)
    }

    /// [`Bundle::lut`], also saying where the table came from.
    pub fn lut_with_origin(&self, spec: LutSpec, names: &[&str], path: &Path) -> Result<(Lut, LutOrigin)> {
        let classifiers = self.named(names, path)?;
        let cached = self.luts.iter().find(|c| c.spec == spec && c.models.iter().eq(names.iter()));
        let origin = match cached {
            None => LutOrigin::NotCached,
            Some(c) if c.models_crc32 != self.models_crc32(names, path)? => {
                tracing::warn!(
                    bundle = %path.display(),
                    models = %names.join(", "),
                    "the cached lookup table was compiled from other models (stale): compiling it afresh"
                );
                LutOrigin::Stale
            }
            Some(c) => match c
                .table()
                .and_then(|t| Lut::from_table(&classifiers, spec, t).map_err(|e| e.to_string()))
            {
                Ok(lut) => return Ok((lut, LutOrigin::Cached)),
                Err(why) => {
                    tracing::warn!(bundle = %path.display(), %why, "the cached lookup table is damaged: compiling it afresh");
                    LutOrigin::Damaged(why)
                }
            },
        };
        Ok((Lut::compile(&classifiers, spec)?, origin))
    }

    /// Entries of one kind.
    pub fn of_kind(&self, kind: ModelKind) -> impl Iterator<Item = &BundleEntry> {
        self.entries.iter().filter(move |e| e.classifier.kind() == kind)
    }
}

/// A path for error messages when a bundle is parsed from memory.
pub fn memory_path() -> PathBuf {
    PathBuf::from("<memory>")
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;
    use crate::classify::model::testdata::blobs;

    fn bundle() -> Bundle {
        let set = blobs(100, 3, 9);
        let params = TrainParams::default();
        let entries = [ModelKind::NaiveBayes, ModelKind::Qda, ModelKind::DecisionTree, ModelKind::Svm]
            .into_iter()
            .map(|k| BundleEntry {
                name: k.name().into(),
                classifier: Classifier::train(k, FeatureDomain::Hsv, &set, &params, 1).unwrap(),
                train_rows: set.class_counts(),
                train_seconds: 0.0,
                test_scores: Some(Scores::from_confusion(&Confusion {
                    tp: 5,
                    fp: 1,
                    tn: 3,
                    fn_: 1,
                    ..Default::default()
                })),
            })
            .collect();
        Bundle::new(
            TrainingMeta {
                sources: vec!["blobs".into()],
                seed: 9,
                params,
                sampling: "test".into(),
                train_frames: 0,
                test_frames: 0,
                brickseg_version: env!("CARGO_PKG_VERSION").into(),
            },
            entries,
        )
    }

    #[test]
    fn round_trip_keeps_predictions() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.json");
        let b = bundle();
        b.save(&path).unwrap();
        let back = Bundle::load(&path).unwrap();
        for (e, f) in b.entries.iter().zip(&back.entries) {
            assert_eq!(e, f, "{}", e.name);
        }
        assert_eq!(back, b);
        let x = blobs(50, 3, 10).x;
        for (e, f) in b.entries.iter().zip(&back.entries) {
            let (mut o1, mut o2) = (vec![0u8; 100], vec![0u8; 100]);
            e.classifier.predict(&x, &mut o1).unwrap();
            f.classifier.predict(&x, &mut o2).unwrap();
            assert_eq!(o1, o2, "{}", e.name);
        }
        assert_eq!(back.entries[0].test_scores.unwrap().f1, Some(10.0 / 12.0));
        assert!(back.classifier("qda", Some(FeatureDomain::Hsv), &path).is_ok());
        let e = back.classifier("qda", Some(FeatureDomain::Rgb), &path).unwrap_err().to_string();
        assert!(e.contains("trained for feature domain hsv, not rgb"), "{e}");
        assert!(back.classifier("unet", None, &path).is_err());
    }

    #[test]
    fn corrupt_and_mismatched_bundles_are_named_errors() {
        let p = Path::new("/x/models.json");
        let good = serde_json::to_string(&bundle()).unwrap();
        let e = Bundle::from_slice(&good.as_bytes()[..good.len() / 2], p).unwrap_err().to_string();
        assert!(e.contains("/x/models.json") && e.contains("corrupt or truncated"), "{e}");
        let v3 = good.replacen("\"version\":2", "\"version\":3", 1);
        let e = Bundle::from_slice(v3.as_bytes(), p).unwrap_err();
        assert!(matches!(e, ClassifyError::BundleVersion { found: 3, expected: 2, .. }), "{e}");
        assert!(e.to_string().contains("versions 1 to 2"), "{e}");
        // Version 1 is version 2 without a cache: read, and saved again as version 2.
        let v1 = good.replacen("\"version\":2", "\"version\":1", 1);
        let b1 = Bundle::from_slice(v1.as_bytes(), p).unwrap();
        assert_eq!((b1.version, b1.luts.len()), (BUNDLE_VERSION, 0));
        let other = good.replacen(BUNDLE_FORMAT, "something-else", 1);
        assert!(Bundle::from_slice(other.as_bytes(), p).unwrap_err().to_string().contains("something-else"));
        let e = Bundle::from_slice(b"{\"version\": 1}", p).unwrap_err().to_string();
        assert!(e.contains("no \"format\""), "{e}");
        // A well-formed file whose model does not match its domain.
        let mut b = bundle();
        b.entries[0].classifier.domain = FeatureDomain::ColorTexture;
        let bad = serde_json::to_string(&b).unwrap();
        let e = Bundle::from_slice(bad.as_bytes(), p).unwrap_err().to_string();
        assert!(e.contains("has 4 columns"), "{e}");
        // A tree split on a column the rows do not have.
        let mut b = bundle();
        let j = serde_json::to_string(&b).unwrap().replacen("\"feature_idx\":", "\"feature_idx\":7", 1);
        let e = Bundle::from_slice(j.as_bytes(), p).unwrap_err().to_string();
        assert!(e.contains("decision_tree model parameters are inconsistent"), "{e}");
        b.entries[1].name = b.entries[0].name.clone();
        assert!(Bundle::from_slice(serde_json::to_string(&b).unwrap().as_bytes(), p).is_err());
        assert!(matches!(Bundle::load(Path::new("/nonexistent/b.json")), Err(ClassifyError::Io { .. })));
    }

    fn spec() -> LutSpec {
        LutSpec { rgb_bits: 4, extra: None }
    }

    #[test]
    fn cached_lut_is_used_equal_to_compiled_and_survives_a_round_trip() {
        let p = Path::new("cache.json");
        let mut b = bundle();
        let names = ["naive_bayes", "qda", "decision_tree"];
        let (fresh, origin) = b.lut_with_origin(spec(), &names, p).unwrap();
        assert_eq!(origin, LutOrigin::NotCached);
        b.cache_lut(spec(), &names, p).unwrap();
        b.cache_lut(spec(), &names, p).unwrap();
        assert_eq!(b.luts.len(), 1, "the same spec and names replace the old table");
        let back = Bundle::from_slice(&serde_json::to_vec(&b).unwrap(), p).unwrap();
        let (cached, origin) = back.lut_with_origin(spec(), &names, p).unwrap();
        assert_eq!(origin, LutOrigin::Cached);
        assert_eq!(cached, fresh);
        // Another order of the same models is another table.
        let (_, origin) = back.lut_with_origin(spec(), &["qda", "naive_bayes", "decision_tree"], p).unwrap();
        assert_eq!(origin, LutOrigin::NotCached);
        let (_, origin) = back.lut_with_origin(LutSpec { rgb_bits: 3, extra: None }, &names, p).unwrap();
        assert_eq!(origin, LutOrigin::NotCached);
        assert!(back.lut(spec(), &["unet"], p).unwrap_err().to_string().contains("no classifier named"));
    }

    #[test]
    fn stale_and_damaged_caches_are_detected_and_compiled_afresh() {
        let p = Path::new("cache.json");
        let mut b = bundle();
        let names = ["naive_bayes", "svm"];
        b.cache_lut(spec(), &names, p).unwrap();
        // A model retrained on other data: the cache no longer fits it.
        let mut retrained = b.clone();
        let set = blobs(100, 3, 77);
        retrained.entries[3].classifier =
            Classifier::train(ModelKind::Svm, FeatureDomain::Hsv, &set, &TrainParams::default(), 1).unwrap();
        let (lut, origin) = retrained.lut_with_origin(spec(), &names, p).unwrap();
        assert_eq!(origin, LutOrigin::Stale);
        let refs: Vec<&Classifier> = [0, 3].iter().map(|&i| &retrained.entries[i].classifier).collect();
        assert_eq!(lut, Lut::compile(&refs, spec()).unwrap());
        // A damaged table (one base64 character changed) fails its CRC or its decoding.
        let mut damaged = b.clone();
        let t = &mut damaged.luts[0].table_lz4_base64;
        let mid = t.len() / 2;
        let c = if &t[mid..mid + 1] == "A" { "B" } else { "A" };
        t.replace_range(mid..mid + 1, c);
        let (lut, origin) = damaged.lut_with_origin(spec(), &names, p).unwrap();
        assert!(matches!(origin, LutOrigin::Damaged(_)), "{origin:?}");
        assert_eq!(lut, b.lut(spec(), &names, p).unwrap());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// Damaged bundles (bytes overwritten or cut) give an error or, where the damage happens
        /// to keep a valid bundle, a bundle; never a panic.
        #[test]
        fn damaged_bundles_never_panic(pos in 0usize..100_000, byte: u8, cut in 0usize..100_000) {
            use std::sync::OnceLock;
            static GOOD: OnceLock<Vec<u8>> = OnceLock::new();
            let good = GOOD.get_or_init(|| serde_json::to_vec(&bundle()).unwrap());
            let mut bytes = good.clone();
            let p = pos % bytes.len();
            bytes[p] = byte;
            bytes.truncate(bytes.len() - cut % 64);
            let p = Path::new("damaged.json");
            if let Ok(b) = Bundle::from_slice(&bytes, p) {
                prop_assert!(b.validate(p).is_ok());
            }
        }
    }
}
