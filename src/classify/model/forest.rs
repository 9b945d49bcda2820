//! Random forest: `n_trees` Gini trees of at most `max_depth` (linfa-trees), each on its own
//! bootstrap sample (n rows drawn with replacement, seeded), majority vote.
//!
//! Written here instead of linfa-ensemble's `RandomForest` (rust-crates.md 1.4): that one draws
//! one feature subset per tree, with replacement, and does not serialise. Known difference
//! from scikit-learn's `RandomForestClassifier`: linfa-trees cannot draw a feature subset per
//! split (scikit-learn's max_features = sqrt), so every split sees every feature (bagged trees).
//! Leaves hold labels only, so the vote is hard and the probability is the brick vote share.

use linfa::DatasetBase;
use linfa_trees::DecisionTree;
use ndarray::{Array1, Array2};
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::linfa_models::{fit_tree, tree_predict};
use super::{PixelModel, TrainingSet, check_rows};
use crate::classify::{ClassifyError, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Forest {
    pub dim: usize,
    pub trees: Vec<DecisionTree<f32, usize>>,
}

impl Forest {
    pub fn fit(set: &TrainingSet, n_trees: usize, max_depth: usize, seed: u64) -> Result<Forest> {
        if n_trees == 0 {
            return Err(ClassifyError::InvalidParameter {
                what: "random forest".into(),
                message: "needs at least one tree".into(),
            });
        }
        let mut rng = super::rng(seed);
        let n = set.len();
        let d = set.dim;
        let mut trees = Vec::with_capacity(n_trees);
        for _ in 0..n_trees {
            let mut x = Vec::with_capacity(n * d);
            let mut y = Vec::with_capacity(n);
            for _ in 0..n {
                let i = rng.gen_range(0..n);
                x.extend_from_slice(&set.x[i * d..(i + 1) * d]);
                y.push(set.y[i] as usize);
            }
            let x = Array2::from_shape_vec((n, d), x).map_err(|e| ClassifyError::Training {
                model: "random_forest".into(),
                message: e.to_string(),
            })?;
            trees.push(fit_tree(&DatasetBase::new(x, Array1::from(y)), max_depth)?);
        }
        Ok(Forest { dim: d, trees })
    }

    fn votes(&self, features: &[f32], rows: usize) -> Result<Vec<u16>> {
        let mut votes = vec![0u16; rows];
        let mut one = vec![0u8; rows];
        for t in &self.trees {
            tree_predict(t, features, self.dim, &mut one)?;
            for (v, &o) in votes.iter_mut().zip(&one) {
                *v += o as u16;
            }
        }
        Ok(votes)
    }
}

impl PixelModel for Forest {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let t = self.trees.len() as u16;
        let votes = self.votes(features, out.len())?;
        for (o, v) in out.iter_mut().zip(votes) {
            // A split vote goes to brick (module docs of model).
            *o = (2 * v >= t) as u8;
        }
        Ok(())
    }
    fn has_proba(&self) -> bool {
        true
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let t = self.trees.len() as f32;
        let votes = self.votes(features, out.len())?;
        for (o, v) in out.iter_mut().zip(votes) {
            *o = v as f32 / t;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::testdata::blobs;
    use super::*;

    #[test]
    fn seeded_bootstrap_is_reproducible_and_trees_differ() {
        let set = blobs(100, 2, 4);
        let a = Forest::fit(&set, 4, 3, 11).unwrap();
        let b = Forest::fit(&set, 4, 3, 11).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.trees.len(), 4);
        assert!(a.trees.iter().any(|t| *t != a.trees[0]), "bootstrap samples should give different trees");
        assert!(a.trees.iter().all(|t| t.max_depth() <= 3));
        let c = Forest::fit(&set, 4, 3, 12).unwrap();
        assert_ne!(a, c);
    }
}
