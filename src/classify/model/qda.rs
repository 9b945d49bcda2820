//! Quadratic discriminant analysis (linfa has none, rust-crates.md 1.1), as scikit-learn's
//! `QuadraticDiscriminantAnalysis()` with its defaults (no regularisation): per class c the
//! mean mu_c, the unbiased covariance Sigma_c (divided by n_c - 1) and the prior
//! pi_c = n_c / n; the score of a row x is
//!
//! `s_c(x) = -1/2 (log det Sigma_c + (x - mu_c)^T Sigma_c^-1 (x - mu_c)) + log pi_c`,
//!
//! computed through the Cholesky factor Sigma_c = L L^T (nalgebra): log det = 2 sum log L_ii and
//! the quadratic form is |z|^2 with L z = x - mu_c (forward substitution). P(brick | x) is the
//! logistic of s_1 - s_0 (the common (2 pi)^(d/2) factor cancels). Fitting and scoring run in f64.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::{PixelModel, TrainingSet, predict_by_score, proba_by_score};
use crate::classify::{ClassifyError, Result};

/// One class's Gaussian.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QdaClass {
    pub mean: Vec<f64>,
    /// Lower Cholesky factor of the covariance, row-major `dim x dim`.
    pub chol: Vec<f64>,
    pub log_det: f64,
    pub log_prior: f64,
}

impl QdaClass {
    /// `s_c(x)` of the module docs.
    pub fn score(&self, x: &[f32]) -> f64 {
        let d = self.mean.len();
        let mut z = [0.0f64; 8];
        let mut maha = 0.0;
        for i in 0..d {
            let mut v = x[i] as f64 - self.mean[i];
            for (j, zj) in z.iter().enumerate().take(i) {
                v -= self.chol[i * d + j] * zj;
            }
            z[i] = v / self.chol[i * d + i];
            maha += z[i] * z[i];
        }
        -0.5 * (self.log_det + maha) + self.log_prior
    }
}

/// Most feature columns QDA takes (the scoring keeps z on the stack; domains have 3 or 4).
pub const QDA_MAX_DIM: usize = 8;

/// A two-class QDA: `classes[0]` is mortar, `classes[1]` brick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Qda {
    pub dim: usize,
    pub classes: [QdaClass; 2],
}

fn fit_class(set: &TrainingSet, label: u8, name: &'static str) -> Result<QdaClass> {
    let d = set.dim;
    let rows: Vec<&[f32]> =
        set.x.chunks_exact(d).zip(&set.y).filter(|(_, y)| **y == label).map(|(r, _)| r).collect();
    let n = rows.len();
    if n <= d {
        // n_c - 1 < d: the covariance has rank < d.
        return Err(ClassifyError::SingularCovariance { class: name });
    }
    let mut mean = vec![0.0f64; d];
    for r in &rows {
        for (m, &v) in mean.iter_mut().zip(r.iter()) {
            *m += v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut cov = DMatrix::<f64>::zeros(d, d);
    for r in &rows {
        for i in 0..d {
            let di = r[i] as f64 - mean[i];
            for j in 0..=i {
                cov[(i, j)] += di * (r[j] as f64 - mean[j]);
            }
        }
    }
    for i in 0..d {
        for j in 0..=i {
            let v = cov[(i, j)] / (n - 1) as f64;
            cov[(i, j)] = v;
            cov[(j, i)] = v;
        }
    }
    let l = match cov.clone().cholesky() {
        Some(c) => c.l(),
        None => {
            // A class of one colour (a flat test pattern, a clipped patch): its covariance has
            // rank < d. Shrunk toward the identity, as scikit-learn's `reg_param` does, by a
            // thousandth of its mean variance plus a floor far below 8-bit colour's step.
            let lambda = 1e-3 * cov.trace() / d as f64 + 1e-8;
            for i in 0..d {
                cov[(i, i)] += lambda;
            }
            tracing::warn!(class = name, lambda, "QDA: singular covariance, regularised");
            cov.cholesky().ok_or(ClassifyError::SingularCovariance { class: name })?.l()
        }
    };
    let mut chol = vec![0.0; d * d];
    let mut log_det = 0.0;
    for i in 0..d {
        for j in 0..=i {
            chol[i * d + j] = l[(i, j)];
        }
        if !(l[(i, i)] > 0.0 && l[(i, i)].is_finite()) {
            return Err(ClassifyError::SingularCovariance { class: name });
        }
        log_det += 2.0 * l[(i, i)].ln();
    }
    Ok(QdaClass { mean, chol, log_det, log_prior: (n as f64 / set.len() as f64).ln() })
}

impl Qda {
    pub fn fit(set: &TrainingSet) -> Result<Qda> {
        if set.dim > QDA_MAX_DIM {
            return Err(ClassifyError::InvalidParameter {
                what: "QDA".into(),
                message: format!("{} feature columns, at most {QDA_MAX_DIM}", set.dim),
            });
        }
        Ok(Qda { dim: set.dim, classes: [fit_class(set, 0, "mortar")?, fit_class(set, 1, "brick")?] })
    }

    /// s_1(x) - s_0(x): > 0 favours brick.
    pub fn log_odds(&self, row: &[f32]) -> f64 {
        self.classes[1].score(row) - self.classes[0].score(row)
    }
}

impl PixelModel for Qda {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        predict_by_score(features, self.dim, out, |row| self.log_odds(row))
    }
    fn has_proba(&self) -> bool {
        true
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        proba_by_score(features, self.dim, out, |row| self.log_odds(row))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_dimensional_posterior_by_hand() {
        // Mortar {0, 2}: mean 1, variance ((1)^2 + (1)^2) / 1 = 2, prior 2/5.
        // Brick {4, 6, 8}: mean 6, variance (4 + 0 + 4) / 2 = 4, prior 3/5.
        let set = TrainingSet { dim: 1, x: vec![0.0, 2.0, 4.0, 6.0, 8.0], y: vec![0, 0, 1, 1, 1] };
        let q = Qda::fit(&set).unwrap();
        assert!((q.classes[0].mean[0] - 1.0).abs() < 1e-12);
        assert!((q.classes[1].log_det - 4f64.ln()).abs() < 1e-12);
        // At x = 3: s0 = -1/2 (ln 2 + 4/2) + ln 0.4 = -2.262864...,
        //           s1 = -1/2 (ln 4 + 9/4) + ln 0.6 = -2.328973...
        let s0 = -0.5 * (2f64.ln() + 2.0) + 0.4f64.ln();
        let s1 = -0.5 * (4f64.ln() + 2.25) + 0.6f64.ln();
        assert!((s0 - -2.262864).abs() < 1e-6 && (s1 - -2.328973).abs() < 1e-6);
        assert!((q.classes[0].score(&[3.0]) - s0).abs() < 1e-12);
        assert!((q.classes[1].score(&[3.0]) - s1).abs() < 1e-12);
        let mut p = [0f32];
        q.predict_proba(&[3.0], &mut p).unwrap();
        // 1 / (1 + exp(s0 - s1)) = 0.483479
        assert!((p[0] - 0.483479).abs() < 1e-5, "{}", p[0]);
        let mut o = [9u8; 2];
        q.predict(&[3.0, 5.0], &mut o).unwrap();
        assert_eq!(o, [0, 1]);
    }

    #[test]
    fn two_dimensional_correlated_covariance() {
        // Brick: four points whose covariance is [[2/3*.., ]] computed by hand below; mortar a
        // spread square. Check the Cholesky-based score against the explicit inverse.
        let brick = [(0.0, 0.0), (2.0, 1.0), (4.0, 4.0), (2.0, 3.0)];
        let mortar = [(10.0, 0.0), (12.0, 0.0), (10.0, 2.0), (12.0, 2.0), (11.0, 1.0)];
        let mut set = TrainingSet::new(2);
        for &(a, b) in &mortar {
            set.x.extend([a, b]);
            set.y.push(0);
        }
        for &(a, b) in &brick {
            set.x.extend([a, b]);
            set.y.push(1);
        }
        let q = Qda::fit(&set).unwrap();
        // Brick mean (2, 2); deviations (-2,-2), (0,-1), (2,2), (0,1):
        // Sxx = 8, Sxy = 8, Syy = 10 -> Sigma = [[8/3, 8/3], [8/3, 10/3]], det = 80/9 - 64/9 = 16/9.
        let (a, b, c) = (8.0 / 3.0, 8.0 / 3.0, 10.0 / 3.0);
        let det: f64 = a * c - b * b;
        assert!((det - 16.0 / 9.0).abs() < 1e-12);
        assert!((q.classes[1].log_det - det.ln()).abs() < 1e-12);
        let x = [3.0f32, 1.0];
        let (dx, dy) = (1.0, -1.0);
        let maha = (c * dx * dx - 2.0 * b * dx * dy + a * dy * dy) / det;
        let want = -0.5 * (det.ln() + maha) + (4.0f64 / 9.0).ln();
        assert!((q.classes[1].score(&x) - want).abs() < 1e-12);
    }

    #[test]
    fn a_singular_covariance_is_regularised_and_too_few_rows_are_an_error() {
        // Brick points on a line: rank-1 covariance, shrunk toward the identity; the fit still
        // tells its own points apart.
        let set = TrainingSet {
            dim: 2,
            x: vec![0.0, 0.0, 1.0, 1.0, 2.0, 2.0, 5.0, 1.0, 6.0, 3.0, 7.0, 2.0],
            y: vec![1, 1, 1, 0, 0, 0],
        };
        let q = Qda::fit(&set).unwrap();
        assert!(q.classes.iter().all(|c| c.log_det.is_finite()));
        for (row, &y) in set.x.chunks_exact(2).zip(&set.y) {
            let brick = q.classes[1].score(row) > q.classes[0].score(row);
            assert_eq!(brick, y == 1, "{row:?}");
        }
        // One colour only: regularised too.
        let flat = TrainingSet {
            dim: 2,
            x: vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 5.0, 1.0, 6.0, 3.0, 7.0, 2.0],
            y: set.y.clone(),
        };
        assert!(Qda::fit(&flat).is_ok());
        // Rows no more than the dimension: no covariance to speak of.
        let few = TrainingSet {
            dim: 2,
            x: vec![0.0, 0.0, 1.0, 1.0, 5.0, 1.0, 6.0, 3.0, 7.0, 2.0],
            y: vec![1, 1, 0, 0, 0],
        };
        assert!(matches!(Qda::fit(&few), Err(ClassifyError::SingularCovariance { class: "brick" })));
    }
}
