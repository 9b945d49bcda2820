//! The [`PixelModel`] trait, the seven models with the paper's settings, and [`Classifier`]
//! (a model with its feature domain and normalisation).
//!
//! Settings (paper-method.md, "The eight classifiers and their settings"; [`TrainParams`]
//! defaults): kNN k = 3 uniform Euclidean; Gaussian naive Bayes default (variance smoothing
//! 1e-9, scikit-learn's and linfa's default); QDA default (no regularisation); RBF SVM C = 1,
//! gamma = scikit-learn's 'scale', 1 / (n_features * X.var()), SMO tolerance 1e-3
//! (rust-crates.md 1.3: linfa's default 1e-7 does not converge in f32); decision tree max depth
//! 10, Gini; random forest 10 trees of max depth 10 on bootstrap samples; AdaBoost SAMME, 50
//! depth-1 trees, learning rate 1.
//!
//! Labels are `u8` 0 (mortar) / 1 (brick) as in frame.rs. Where a rule has to break a tie
//! (kNN with even k, forest or AdaBoost votes exactly split, equal QDA scores), it says brick:
//! calling a brick mortar is the dangerous error (paper).

mod boost;
mod forest;
mod knn;
mod linfa_models;
mod qda;

pub use boost::{AdaBoost, Stump};
pub use forest::Forest;
pub use knn::Knn;
pub use linfa_models::{NaiveBayes, SvmModel, Tree};
pub use qda::{Qda, QdaClass};
use serde::{Deserialize, Serialize};

use super::features::{FeatureDomain, Standardiser};
use super::{ClassifyError, Result};
use crate::frame::{MASK_BRICK, MASK_MORTAR};

/// A trained per-pixel binary classifier over `n_features()` columns.
pub trait PixelModel {
    /// Columns per row.
    fn n_features(&self) -> usize;

    /// Decisions for `out.len()` rows of `features` (`out.len() x n_features()`, row-major):
    /// 1 = brick, 0 = mortar.
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()>;

    /// Whether [`PixelModel::predict_proba`] is available.
    fn has_proba(&self) -> bool {
        false
    }

    /// Probability of brick per row. Errors with [`ClassifyError::NoProbability`] where the
    /// model has none.
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        let _ = (features, out);
        Err(ClassifyError::NoProbability { model: "this model".into() })
    }
}

/// `predict` for a model scored by a real-valued brick score (log-odds for QDA, the weighted
/// vote for AdaBoost): score >= 0 is brick.
pub(crate) fn predict_by_score(
    features: &[f32],
    dim: usize,
    out: &mut [u8],
    score: impl Fn(&[f32]) -> f64,
) -> Result<()> {
    check_rows(features, out.len(), dim)?;
    for (row, o) in features.chunks_exact(dim).zip(out.iter_mut()) {
        *o = u8::from(score(row) >= 0.0);
    }
    Ok(())
}

/// `predict_proba` for the same models: the logistic of the score.
pub(crate) fn proba_by_score(
    features: &[f32],
    dim: usize,
    out: &mut [f32],
    score: impl Fn(&[f32]) -> f64,
) -> Result<()> {
    check_rows(features, out.len(), dim)?;
    for (row, o) in features.chunks_exact(dim).zip(out.iter_mut()) {
        *o = (1.0 / (1.0 + (-score(row)).exp())) as f32;
    }
    Ok(())
}

/// Checks `features` holds `rows x dim` values and every one is finite.
pub(crate) fn check_rows(features: &[f32], rows: usize, dim: usize) -> Result<()> {
    if features.len() != rows * dim {
        return Err(ClassifyError::Length {
            what: format!("feature matrix of {rows} rows x {dim} columns"),
            expected: rows * dim,
            got: features.len(),
        });
    }
    if let Some(i) = features.iter().position(|v| !v.is_finite()) {
        return Err(ClassifyError::NonFinite { row: i / dim, col: i % dim, value: features[i] });
    }
    Ok(())
}

/// The seven kinds, in the paper's Table 1 order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    Knn,
    NaiveBayes,
    Qda,
    Svm,
    DecisionTree,
    RandomForest,
    AdaBoost,
}

impl ModelKind {
    pub const ALL: [ModelKind; 7] = [
        ModelKind::Knn,
        ModelKind::NaiveBayes,
        ModelKind::Qda,
        ModelKind::Svm,
        ModelKind::DecisionTree,
        ModelKind::RandomForest,
        ModelKind::AdaBoost,
    ];

    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Knn => "knn",
            ModelKind::NaiveBayes => "naive_bayes",
            ModelKind::Qda => "qda",
            ModelKind::Svm => "svm",
            ModelKind::DecisionTree => "decision_tree",
            ModelKind::RandomForest => "random_forest",
            ModelKind::AdaBoost => "ada_boost",
        }
    }

    /// The domain of the paper's Table 1 (random forest: HSV-D, its feature importances name D).
    pub fn paper_domain(self) -> FeatureDomain {
        use super::features::DepthFeature;
        match self {
            ModelKind::Qda | ModelKind::AdaBoost => FeatureDomain::Rgb,
            ModelKind::RandomForest => FeatureDomain::HsvD(DepthFeature::Raw),
            _ => FeatureDomain::Hsv,
        }
    }
}

/// Training settings; `Default` is the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainParams {
    pub knn_k: usize,
    pub nb_var_smoothing: f32,
    pub svm_c: f32,
    pub svm_eps: f32,
    pub tree_max_depth: usize,
    pub forest_trees: usize,
    pub forest_max_depth: usize,
    pub boost_rounds: usize,
    pub boost_learning_rate: f32,
}

impl Default for TrainParams {
    fn default() -> Self {
        TrainParams {
            knn_k: 3,
            nb_var_smoothing: 1e-9,
            svm_c: 1.0,
            svm_eps: 1e-3,
            tree_max_depth: 10,
            forest_trees: 10,
            forest_max_depth: 10,
            boost_rounds: 50,
            boost_learning_rate: 1.0,
        }
    }
}

/// The seeded generator of training and sampling (the forest's bootstrap, `data`'s pixel
/// draws): one algorithm everywhere, so a seed gives the same bundle on every machine.
pub fn rng(seed: u64) -> rand_xoshiro::Xoshiro256PlusPlus {
    use rand::SeedableRng;
    rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed)
}

/// Labelled rows: `x` is `y.len() x dim` row-major, `y` is 0/1.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainingSet {
    pub dim: usize,
    pub x: Vec<f32>,
    pub y: Vec<u8>,
}

impl TrainingSet {
    pub fn new(dim: usize) -> TrainingSet {
        TrainingSet { dim, x: Vec::new(), y: Vec::new() }
    }

    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// (mortar, brick) counts.
    pub fn class_counts(&self) -> (usize, usize) {
        let b = self.y.iter().filter(|&&y| y == MASK_BRICK).count();
        (self.y.len() - b, b)
    }

    /// Checks shape, finiteness, labels and that both classes are present.
    pub fn validate(&self) -> Result<()> {
        if self.dim == 0 {
            return Err(ClassifyError::InvalidParameter {
                what: "training set".into(),
                message: "has 0 feature columns".into(),
            });
        }
        if self.y.is_empty() {
            return Err(ClassifyError::EmptyTrainingSet);
        }
        check_rows(&self.x, self.y.len(), self.dim)?;
        if let Some(i) = self.y.iter().position(|&y| y != MASK_BRICK && y != MASK_MORTAR) {
            return Err(ClassifyError::BadLabel { row: i, value: self.y[i] });
        }
        match self.class_counts() {
            (0, b) => Err(ClassifyError::OneClass { class: "brick", count: b }),
            (m, 0) => Err(ClassifyError::OneClass { class: "mortar", count: m }),
            _ => Ok(()),
        }
    }
}

/// One trained model of any kind (serialised with a `kind` tag).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", content = "model", rename_all = "snake_case")]
pub enum Model {
    Knn(Knn),
    NaiveBayes(NaiveBayes),
    Qda(Qda),
    Svm(SvmModel),
    DecisionTree(Tree),
    RandomForest(Forest),
    AdaBoost(AdaBoost),
}

impl Model {
    /// Trains `kind` on a validated set (features already standardised by the caller if wanted).
    pub fn train(kind: ModelKind, set: &TrainingSet, params: &TrainParams, seed: u64) -> Result<Model> {
        set.validate()?;
        Ok(match kind {
            ModelKind::Knn => Model::Knn(Knn::fit(set, params.knn_k)?),
            ModelKind::NaiveBayes => Model::NaiveBayes(NaiveBayes::fit(set, params.nb_var_smoothing)?),
            ModelKind::Qda => Model::Qda(Qda::fit(set)?),
            ModelKind::Svm => Model::Svm(SvmModel::fit(set, params.svm_c, params.svm_eps)?),
            ModelKind::DecisionTree => Model::DecisionTree(Tree::fit(set, params.tree_max_depth)?),
            ModelKind::RandomForest => {
                Model::RandomForest(Forest::fit(set, params.forest_trees, params.forest_max_depth, seed)?)
            }
            ModelKind::AdaBoost => {
                Model::AdaBoost(AdaBoost::fit(set, params.boost_rounds, params.boost_learning_rate)?)
            }
        })
    }

    pub fn kind(&self) -> ModelKind {
        match self {
            Model::Knn(_) => ModelKind::Knn,
            Model::NaiveBayes(_) => ModelKind::NaiveBayes,
            Model::Qda(_) => ModelKind::Qda,
            Model::Svm(_) => ModelKind::Svm,
            Model::DecisionTree(_) => ModelKind::DecisionTree,
            Model::RandomForest(_) => ModelKind::RandomForest,
            Model::AdaBoost(_) => ModelKind::AdaBoost,
        }
    }

    /// Checks what prediction relies on, so a damaged or hand-edited bundle gives an error here
    /// instead of a panic or nonsense later: shapes, labels 0/1, finite parameters, split
    /// features inside the row. (linfa's naive Bayes and SVM keep their parameters private; for
    /// those only the column count is checked, by the caller.)
    pub fn validate(&self) -> std::result::Result<(), String> {
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let tree_ok = |t: &linfa_trees::DecisionTree<f32, usize>, dim: usize| {
            t.iter_nodes().all(|n| {
                if n.is_leaf() {
                    matches!(n.prediction(), Some(0 | 1))
                } else {
                    let (f, thr, _) = n.split();
                    f < dim && thr.is_finite()
                }
            })
        };
        let ok = match self {
            Model::Knn(m) => {
                m.k >= 1
                    && m.k <= m.y.len()
                    && m.x.len() == m.y.len() * m.dim
                    && m.y.iter().all(|&y| y <= 1)
                    && m.x.iter().all(|v| v.is_finite())
            }
            Model::NaiveBayes(_) | Model::Svm(_) => true,
            Model::Qda(m) => {
                m.classes.iter().all(|c| {
                    c.mean.len() == m.dim
                        && c.chol.len() == m.dim * m.dim
                        && finite(&c.mean)
                        && finite(&c.chol)
                        && c.log_det.is_finite()
                        && c.log_prior.is_finite()
                        && (0..m.dim).all(|i| c.chol[i * m.dim + i] > 0.0)
                }) && m.dim <= qda::QDA_MAX_DIM
            }
            Model::DecisionTree(m) => tree_ok(&m.tree, m.dim),
            Model::RandomForest(m) => {
                !m.trees.is_empty()
                    && m.trees.len() < u16::MAX as usize
                    && m.trees.iter().all(|t| tree_ok(t, m.dim))
            }
            Model::AdaBoost(m) => {
                !m.stumps.is_empty()
                    && m.stumps.len() == m.alphas.len()
                    && finite(&m.alphas)
                    && m.alphas.iter().sum::<f64>() > 0.0
                    && m.stumps
                        .iter()
                        .all(|s| s.feature < m.dim && s.left <= 1 && s.right <= 1 && !s.threshold.is_nan())
            }
        };
        if ok { Ok(()) } else { Err(format!("{} model parameters are inconsistent", self.kind().name())) }
    }

    fn inner(&self) -> &dyn PixelModel {
        match self {
            Model::Knn(m) => m,
            Model::NaiveBayes(m) => m,
            Model::Qda(m) => m,
            Model::Svm(m) => m,
            Model::DecisionTree(m) => m,
            Model::RandomForest(m) => m,
            Model::AdaBoost(m) => m,
        }
    }
}

impl PixelModel for Model {
    fn n_features(&self) -> usize {
        self.inner().n_features()
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        self.inner().predict(features, out)
    }
    fn has_proba(&self) -> bool {
        self.inner().has_proba()
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        if !self.has_proba() {
            return Err(ClassifyError::NoProbability { model: self.kind().name().into() });
        }
        self.inner().predict_proba(features, out)
    }
}

/// Rows standardised per call, so a frame never needs a second full-size copy.
const CHUNK_ROWS: usize = 8192;

/// A model with its feature domain and the standardisation of its inputs. Its [`PixelModel`]
/// methods take **raw** features of `domain` (as [`super::features::extract`] gives them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Classifier {
    pub domain: FeatureDomain,
    pub standardiser: Standardiser,
    pub model: Model,
}

impl Classifier {
    /// Fits the standardiser on `set` (raw features of `domain`) and trains `kind` on the
    /// standardised rows.
    pub fn train(
        kind: ModelKind,
        domain: FeatureDomain,
        set: &TrainingSet,
        params: &TrainParams,
        seed: u64,
    ) -> Result<Classifier> {
        if set.dim != domain.dim() {
            return Err(ClassifyError::Length {
                what: format!("training set columns for domain {domain}"),
                expected: domain.dim(),
                got: set.dim,
            });
        }
        set.validate()?;
        let standardiser = Standardiser::fit(&set.x, set.dim);
        let mut std_set = set.clone();
        standardiser.apply(&mut std_set.x);
        let model = Model::train(kind, &std_set, params, seed)?;
        Ok(Classifier { domain, standardiser, model })
    }

    pub fn kind(&self) -> ModelKind {
        self.model.kind()
    }

    fn chunked<T>(
        &self,
        features: &[f32],
        out: &mut [T],
        f: impl Fn(&Model, &[f32], &mut [T]) -> Result<()>,
    ) -> Result<()> {
        let d = self.n_features();
        check_rows(features, out.len(), d)?;
        let mut buf = Vec::with_capacity(CHUNK_ROWS.min(out.len()) * d);
        for (x, o) in features.chunks(CHUNK_ROWS * d).zip(out.chunks_mut(CHUNK_ROWS)) {
            buf.clear();
            buf.extend_from_slice(x);
            self.standardiser.apply(&mut buf);
            f(&self.model, &buf, o)?;
        }
        Ok(())
    }
}

impl PixelModel for Classifier {
    fn n_features(&self) -> usize {
        self.domain.dim()
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        self.chunked(features, out, |m, x, o| m.predict(x, o))
    }
    fn has_proba(&self) -> bool {
        self.model.has_proba()
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        self.chunked(features, out, |m, x, o| m.predict_proba(x, o))
    }
}

#[cfg(test)]
pub(crate) mod testdata {
    //! Two well-separated Gaussian blobs: a case with a known answer for every model.
    use rand::Rng;

    use super::TrainingSet;

    /// One standard normal draw (Box-Muller; rand 0.8 has no Normal without rand_distr).
    pub fn normal(rng: &mut impl Rng) -> f32 {
        let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
        let u2: f64 = rng.r#gen();
        ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
    }

    /// `n` rows per class in `dim` columns, alternating mortar / brick: mortar around -2, brick
    /// around +2 in every column, unit variance. The Bayes boundary is the hyperplane
    /// sum(x) = 0; its error rate is Phi(-2 sqrt(dim)) (< 0.3 % for dim >= 2).
    pub fn blobs(n: usize, dim: usize, seed: u64) -> TrainingSet {
        let mut rng = super::rng(seed);
        let mut set = TrainingSet::new(dim);
        for i in 0..2 * n {
            let label = (i % 2) as u8;
            let centre = if label == 1 { 2.0 } else { -2.0 };
            for _ in 0..dim {
                set.x.push(centre + normal(&mut rng));
            }
            set.y.push(label);
        }
        set
    }
}

#[cfg(test)]
mod tests {
    use super::testdata::blobs;
    use super::*;

    #[test]
    fn every_model_separates_two_blobs() {
        let train = blobs(300, 3, 1);
        let test = blobs(500, 3, 2);
        let params = TrainParams::default();
        for kind in ModelKind::ALL {
            let m = Model::train(kind, &train, &params, 5).unwrap();
            assert_eq!(m.n_features(), 3);
            let mut out = vec![0u8; test.len()];
            m.predict(&test.x, &mut out).unwrap();
            let acc = out.iter().zip(&test.y).filter(|(a, b)| a == b).count() as f64 / test.len() as f64;
            // Bayes error for dim 3 is Phi(-3.46) = 0.03 %; every model should be near it.
            assert!(acc > 0.985, "{kind:?}: accuracy {acc}");
            if m.has_proba() {
                let mut p = vec![0f32; test.len()];
                m.predict_proba(&test.x, &mut p).unwrap();
                for ((&pi, &oi), row) in p.iter().zip(&out).zip(test.x.chunks(3)) {
                    assert!((0.0..=1.0).contains(&pi), "{kind:?}: p {pi}");
                    // The decision and the probability agree away from the boundary.
                    if row.iter().sum::<f32>().abs() > 1.0 {
                        assert_eq!(oi, (pi >= 0.5) as u8, "{kind:?}: row {row:?} p {pi}");
                    }
                }
            } else {
                let mut p = vec![0f32; 1];
                assert!(matches!(
                    m.predict_proba(&test.x[..3], &mut p),
                    Err(ClassifyError::NoProbability { .. })
                ));
            }
        }
    }

    #[test]
    fn bad_training_sets_are_typed_errors() {
        let params = TrainParams::default();
        let empty = TrainingSet::new(3);
        assert!(matches!(
            Model::train(ModelKind::Qda, &empty, &params, 0),
            Err(ClassifyError::EmptyTrainingSet)
        ));
        let mut one = blobs(10, 3, 1);
        one.y.iter_mut().for_each(|y| *y = 1);
        assert!(matches!(
            Model::train(ModelKind::DecisionTree, &one, &params, 0),
            Err(ClassifyError::OneClass { class: "brick", count: 20 })
        ));
        let mut nan = blobs(10, 3, 1);
        nan.x[4] = f32::NAN;
        assert!(matches!(
            Model::train(ModelKind::Knn, &nan, &params, 0),
            Err(ClassifyError::NonFinite { row: 1, col: 1, .. })
        ));
        let set = blobs(10, 3, 1);
        let m = Model::train(ModelKind::Knn, &set, &params, 0).unwrap();
        let mut out = [0u8; 2];
        assert!(matches!(m.predict(&[0.0; 5], &mut out), Err(ClassifyError::Length { .. })));
        assert!(matches!(
            m.predict(&[0.0, 0.0, f32::INFINITY, 0.0, 0.0, 0.0], &mut out),
            Err(ClassifyError::NonFinite { .. })
        ));
    }

    #[test]
    fn classifier_standardises_and_round_trips() {
        // Columns on wildly different scales: kNN only works after standardisation.
        let mut train = blobs(200, 3, 3);
        for row in train.x.chunks_mut(3) {
            row[0] *= 1000.0;
            row[2] = row[2] * 0.001 + 50.0;
        }
        let domain = FeatureDomain::Rgb;
        let c = Classifier::train(ModelKind::Knn, domain, &train, &TrainParams::default(), 0).unwrap();
        let mut out = vec![0u8; train.len()];
        c.predict(&train.x, &mut out).unwrap();
        let acc = out.iter().zip(&train.y).filter(|(a, b)| a == b).count() as f64 / train.len() as f64;
        assert!(acc > 0.99, "{acc}");
        let json = serde_json::to_string(&c).unwrap();
        let back: Classifier = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        let bad = Classifier::train(
            ModelKind::Knn,
            FeatureDomain::HsvD(super::super::DepthFeature::Raw),
            &train,
            &TrainParams::default(),
            0,
        );
        assert!(matches!(bad, Err(ClassifyError::Length { .. })));
    }
}
