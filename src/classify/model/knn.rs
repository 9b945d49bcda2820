//! k nearest neighbours, uniform weights, Euclidean distance (scikit-learn's
//! `KNeighborsClassifier(n_neighbors=3)`), over linfa-nn's kd-tree.
//!
//! linfa-nn has the index but no classifier (rust-crates.md 1.1); the vote is here. The index
//! borrows the training matrix and cannot be serialised, so the model stores the (standardised)
//! training rows and builds the index per `predict` call (a few ms for a few thousand rows,
//! rust-crates.md 1.2, against seconds for the queries of a frame). linfa-nn's kd-tree panics
//! on a non-finite coordinate; every input is checked first.

use linfa_nn::distance::L2Dist;
use linfa_nn::{KdTree, NearestNeighbour};
use ndarray::{Array2, ArrayView1};
use serde::{Deserialize, Serialize};

use super::{PixelModel, TrainingSet, check_rows};
use crate::classify::{ClassifyError, Result};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Knn {
    pub dim: usize,
    pub k: usize,
    /// Training rows, row-major.
    pub x: Vec<f32>,
    pub y: Vec<u8>,
}

impl Knn {
    pub fn fit(set: &TrainingSet, k: usize) -> Result<Knn> {
        if k == 0 || k > set.len() {
            return Err(ClassifyError::InvalidParameter {
                what: "kNN".into(),
                message: format!("k = {k} with {} training rows", set.len()),
            });
        }
        Ok(Knn { dim: set.dim, k, x: set.x.clone(), y: set.y.clone() })
    }

    /// Brick votes among the k nearest, per row.
    fn votes(&self, features: &[f32], rows: usize) -> Result<Vec<usize>> {
        let err = |m: String| ClassifyError::Training { model: "knn".into(), message: m };
        let train = Array2::from_shape_vec((self.y.len(), self.dim), self.x.clone())
            .map_err(|e| err(e.to_string()))?;
        let index = KdTree.from_batch(&train, L2Dist).map_err(|e| err(e.to_string()))?;
        let mut votes = Vec::with_capacity(rows);
        for row in features.chunks_exact(self.dim) {
            let nn = index.k_nearest(ArrayView1::from(row), self.k).map_err(|e| err(e.to_string()))?;
            votes.push(nn.iter().filter(|(_, i)| self.y[*i] == 1).count());
        }
        Ok(votes)
    }
}

impl PixelModel for Knn {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let votes = self.votes(features, out.len())?;
        for (o, v) in out.iter_mut().zip(votes) {
            // A split vote (even k) goes to brick.
            *o = (2 * v >= self.k) as u8;
        }
        Ok(())
    }
    fn has_proba(&self) -> bool {
        true
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        check_rows(features, out.len(), self.dim)?;
        let votes = self.votes(features, out.len())?;
        for (o, v) in out.iter_mut().zip(votes) {
            *o = v as f32 / self.k as f32;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_nearest_by_hand() {
        // 1-D: mortar at 0, 1, 2; brick at 3, 10, 11.
        let set = TrainingSet { dim: 1, x: vec![0.0, 1.0, 2.0, 3.0, 10.0, 11.0], y: vec![0, 0, 0, 1, 1, 1] };
        let m = Knn::fit(&set, 3).unwrap();
        let q = [0.5, 2.6, 6.4, 7.0];
        // 0.5 -> {0, 1, 2}: no brick; 2.6 -> 3 (0.4), 2 (0.6), 1 (1.6): 1 brick;
        // 6.4 -> 3 (3.4), 10 (3.6), 2 (4.4): 2 bricks; 7.0 -> 10 (3), 3 (4), 11 (4): 3 bricks.
        let mut p = [0f32; 4];
        m.predict_proba(&q, &mut p).unwrap();
        assert_eq!(p, [0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
        let mut o = [0u8; 4];
        m.predict(&q, &mut o).unwrap();
        assert_eq!(o, [0, 0, 1, 1]);
        assert!(Knn::fit(&set, 7).is_err());
    }
}
