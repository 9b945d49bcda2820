//! The three models linfa 0.8.1 has as they are: Gaussian naive Bayes (linfa-bayes), the
//! decision tree (linfa-trees) and the RBF SVM (linfa-svm). linfa works on ndarray 0.16 arrays;
//! the slices of [`PixelModel`] are viewed as `ArrayView2` without copying.

use linfa::DatasetBase;
use linfa::prelude::*;
use linfa_bayes::{GaussianNb, NaiveBayes as _};
use linfa_svm::Svm;
use linfa_trees::{DecisionTree, SplitQuality};
use ndarray::{Array1, Array2, ArrayView1, ArrayView2};
use serde::{Deserialize, Serialize};

use super::{PixelModel, TrainingSet, check_rows};
use crate::classify::{ClassifyError, Result};

fn view(x: &[f32], rows: usize, dim: usize) -> Result<ArrayView2<'_, f32>> {
    ArrayView2::from_shape((rows, dim), x).map_err(|e| ClassifyError::Length {
        what: format!("feature matrix ({e})"),
        expected: rows * dim,
        got: x.len(),
    })
}

/// A linfa dataset with one label column.
pub(crate) type LabelSet = DatasetBase<Array2<f32>, Array1<usize>>;

fn dataset_usize(set: &TrainingSet) -> Result<LabelSet> {
    let x =
        Array2::from_shape_vec((set.len(), set.dim), set.x.clone()).map_err(|e| ClassifyError::Length {
            what: format!("training matrix ({e})"),
            expected: set.len() * set.dim,
            got: set.x.len(),
        })?;
    let y = Array1::from_iter(set.y.iter().map(|&v| v as usize));
    Ok(DatasetBase::new(x, y))
}

fn training_error(model: &str, e: impl std::fmt::Display) -> ClassifyError {
    ClassifyError::Training { model: model.into(), message: e.to_string() }
}

/// Gaussian naive Bayes (linfa-bayes `GaussianNb`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NaiveBayes {
    pub dim: usize,
    pub model: GaussianNb<f32, usize>,
}

impl NaiveBayes {
    pub fn fit(set: &TrainingSet, var_smoothing: f32) -> Result<NaiveBayes> {
        let ds = dataset_usize(set)?;
        let model = GaussianNb::params()
            .var_smoothing(var_smoothing)
            .fit(&ds)
            .map_err(|e| training_error("naive_bayes", e))?;
        Ok(NaiveBayes { dim: set.dim, model })
    }
}

impl PixelModel for NaiveBayes {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let pred = self.model.predict(&view(features, out.len(), self.dim)?);
        for (o, &p) in out.iter_mut().zip(pred.iter()) {
            *o = p as u8;
        }
        Ok(())
    }
    fn has_proba(&self) -> bool {
        true
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let (p, classes) = self.model.predict_proba(view(features, out.len(), self.dim)?);
        let col = classes.iter().position(|&&c| c == 1).ok_or_else(|| ClassifyError::Training {
            model: "naive_bayes".into(),
            message: "model holds no brick class".into(),
        })?;
        for (o, &v) in out.iter_mut().zip(p.column(col).iter()) {
            *o = v;
        }
        Ok(())
    }
}

/// Decision tree, Gini, limited depth (linfa-trees `DecisionTree`). Leaves hold only a label
/// (rust-crates.md 1.3), so it gives no probability.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tree {
    pub dim: usize,
    pub tree: DecisionTree<f32, usize>,
}

impl Tree {
    pub fn fit(set: &TrainingSet, max_depth: usize) -> Result<Tree> {
        let ds = dataset_usize(set)?;
        Ok(Tree { dim: set.dim, tree: fit_tree(&ds, max_depth)? })
    }
}

/// A Gini tree of at most `max_depth` on `ds` (linfa's other defaults: min weight per split 2,
/// per leaf 1, min impurity decrease 1e-5).
pub(crate) fn fit_tree(ds: &LabelSet, max_depth: usize) -> Result<DecisionTree<f32, usize>> {
    DecisionTree::params()
        .split_quality(SplitQuality::Gini)
        .max_depth(Some(max_depth))
        .fit(ds)
        .map_err(|e| training_error("decision_tree", e))
}

pub(crate) fn tree_predict(
    tree: &DecisionTree<f32, usize>,
    features: &[f32],
    dim: usize,
    out: &mut [u8],
) -> Result<()> {
    let pred = tree.predict(&view(features, out.len(), dim)?);
    for (o, &p) in out.iter_mut().zip(pred.iter()) {
        *o = p as u8;
    }
    Ok(())
}

impl PixelModel for Tree {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        tree_predict(&self.tree, features, self.dim, out)
    }
}

/// RBF SVM (linfa-svm `Svm<f32, bool>`), kernel `exp(-gamma |x - y|^2)` (linfa's
/// `gaussian_kernel(eps)` is `exp(-|x - y|^2 / eps)`, so eps = 1 / gamma).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SvmModel {
    pub dim: usize,
    /// scikit-learn's gamma = 'scale': 1 / (n_features * X.var()), X.var() over all values.
    pub gamma: f32,
    pub svm: Svm<f32, bool>,
}

impl SvmModel {
    pub fn fit(set: &TrainingSet, c: f32, eps: f32) -> Result<SvmModel> {
        let n = set.x.len() as f64;
        let mean = set.x.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = set.x.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        // scikit-learn uses gamma = 1 when X.var() is 0.
        let gamma = if var > 0.0 { (1.0 / (set.dim as f64 * var)) as f32 } else { 1.0 };
        let x = Array2::from_shape_vec((set.len(), set.dim), set.x.clone())
            .map_err(|e| training_error("svm", e))?;
        let y = Array1::from_iter(set.y.iter().map(|&v| v == 1));
        let ds = DatasetBase::new(x, y);
        let svm = Svm::<f32, bool>::params()
            .pos_neg_weights(c, c)
            .gaussian_kernel(1.0 / gamma)
            .eps(eps)
            .fit(&ds)
            .map_err(|e| training_error("svm", e))?;
        Ok(SvmModel { dim: set.dim, gamma, svm })
    }

    /// The raw decision value `sum_i alpha_i K(sv_i, x) - rho` of one row (> 0: brick).
    pub fn decision(&self, row: &[f32]) -> f32 {
        self.svm.weighted_sum(&ArrayView1::from(row)) - self.svm.rho
    }

    /// Number of support vectors.
    pub fn n_support(&self) -> usize {
        self.svm.nsupport()
    }
}

impl PixelModel for SvmModel {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        for (row, o) in features.chunks_exact(self.dim).zip(out.iter_mut()) {
            // linfa's own rule: decision >= 0 is the positive class.
            *o = (self.decision(row) >= 0.0) as u8;
        }
        Ok(())
    }
}
