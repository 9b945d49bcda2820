//! AdaBoost SAMME with depth-1 trees (scikit-learn's `AdaBoostClassifier(n_estimators=50,
//! learning_rate=1, algorithm="SAMME")` over `DecisionTreeClassifier(max_depth=1)`), written
//! here: linfa-ensemble's AdaBoost resamples rows instead of weighting them and does not
//! serialise (rust-crates.md 1.4).
//!
//! SAMME (Zhu, Zou, Rosset & Hastie 2009) for K = 2 classes, as scikit-learn implements it:
//! weights w_i = 1/n; each round fits a weighted Gini stump h_m, err_m = sum of the weights it
//! gets wrong / sum of weights; alpha_m = lr (ln((1 - err_m) / err_m) + ln(K - 1)) (the second
//! term is 0 for K = 2); w_i *= exp(alpha_m) where h_m is wrong; normalise. A perfect stump
//! (err = 0) is kept with alpha 1 and ends training; a stump no better than chance
//! (err >= 1 - 1/K) ends training and is dropped (an error if it is the first).
//! Decision: d(x) = sum_m alpha_m (+1 if h_m(x) = brick, -1 otherwise) / sum_m alpha_m; brick
//! if d >= 0; P(brick) = 1 / (1 + exp(-d)) (scikit-learn's binary SAMME probability).

use serde::{Deserialize, Serialize};

use super::{PixelModel, TrainingSet, predict_by_score, proba_by_score};
use crate::classify::{ClassifyError, Result};

/// A depth-1 tree: `x[feature] < threshold` goes left (linfa-trees' rule).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stump {
    pub feature: usize,
    pub threshold: f32,
    pub left: u8,
    pub right: u8,
}

impl Stump {
    pub fn predict(&self, row: &[f32]) -> u8 {
        if row[self.feature] < self.threshold { self.left } else { self.right }
    }

    /// The weighted-Gini best stump (scikit-learn's splitter: thresholds halfway between
    /// consecutive distinct values; leaves take the weighted majority, ties to brick). With
    /// no possible split (all rows equal) it is a constant leaf.
    pub fn fit(x: &[f32], y: &[u8], w: &[f64], dim: usize) -> Stump {
        let n = y.len();
        let total = [0u8, 1].map(|c| y.iter().zip(w).filter(|(v, _)| **v == c).map(|(_, w)| *w).sum::<f64>());
        let majority = |s: [f64; 2]| if s[1] >= s[0] { 1u8 } else { 0u8 };
        let gini = |s: [f64; 2]| {
            let t = s[0] + s[1];
            if t <= 0.0 { 0.0 } else { t * (1.0 - (s[0] / t).powi(2) - (s[1] / t).powi(2)) }
        };
        let constant = majority(total);
        let mut best = Stump { feature: 0, threshold: f32::NEG_INFINITY, left: constant, right: constant };
        let mut best_impurity = f64::INFINITY;
        let mut order: Vec<usize> = (0..n).collect();
        for f in 0..dim {
            order.sort_by(|&a, &b| x[a * dim + f].total_cmp(&x[b * dim + f]));
            let mut left = [0.0f64; 2];
            for k in 0..n.saturating_sub(1) {
                let i = order[k];
                left[y[i] as usize] += w[i];
                let (v, next) = (x[i * dim + f], x[order[k + 1] * dim + f]);
                if v == next {
                    continue;
                }
                let right = [total[0] - left[0], total[1] - left[1]];
                let impurity = gini(left) + gini(right);
                // Strictly better by more than rounding: the first of equal splits wins.
                if impurity < best_impurity - 1e-12 {
                    best_impurity = impurity;
                    best = Stump {
                        feature: f,
                        threshold: v + (next - v) / 2.0,
                        left: majority(left),
                        right: majority(right),
                    };
                }
            }
        }
        best
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdaBoost {
    pub dim: usize,
    pub stumps: Vec<Stump>,
    pub alphas: Vec<f64>,
}

impl AdaBoost {
    pub fn fit(set: &TrainingSet, rounds: usize, learning_rate: f32) -> Result<AdaBoost> {
        if rounds == 0 || !(learning_rate > 0.0 && learning_rate.is_finite()) {
            return Err(ClassifyError::InvalidParameter {
                what: "AdaBoost".into(),
                message: format!(
                    "{rounds} rounds, learning rate {learning_rate}: need >= 1 round and a positive rate"
                ),
            });
        }
        let n = set.len();
        let mut w = vec![1.0 / n as f64; n];
        let (mut stumps, mut alphas) = (Vec::new(), Vec::new());
        for _ in 0..rounds {
            let s = Stump::fit(&set.x, &set.y, &w, set.dim);
            let wrong: Vec<bool> =
                set.x.chunks_exact(set.dim).zip(&set.y).map(|(r, &y)| s.predict(r) != y).collect();
            let sum: f64 = w.iter().sum();
            let err = wrong.iter().zip(&w).filter(|(m, _)| **m).map(|(_, w)| *w).sum::<f64>() / sum;
            if err <= 0.0 {
                stumps.push(s);
                alphas.push(1.0);
                break;
            }
            if err >= 0.5 {
                if stumps.is_empty() {
                    return Err(ClassifyError::Training {
                        model: "ada_boost".into(),
                        message: format!(
                            "the first stump is no better than chance (weighted error {err:.4})"
                        ),
                    });
                }
                break;
            }
            let alpha = learning_rate as f64 * ((1.0 - err) / err).ln();
            for (wi, &m) in w.iter_mut().zip(&wrong) {
                if m {
                    *wi *= alpha.exp();
                }
            }
            let sum: f64 = w.iter().sum();
            w.iter_mut().for_each(|wi| *wi /= sum);
            stumps.push(s);
            alphas.push(alpha);
        }
        Ok(AdaBoost { dim: set.dim, stumps, alphas })
    }

    /// d(x) of the module docs, in [-1, 1].
    pub fn decision(&self, row: &[f32]) -> f64 {
        let total: f64 = self.alphas.iter().sum();
        let s: f64 = self
            .stumps
            .iter()
            .zip(&self.alphas)
            .map(|(st, a)| if st.predict(row) == 1 { *a } else { -*a })
            .sum();
        s / total
    }
}

impl PixelModel for AdaBoost {
    fn n_features(&self) -> usize {
        self.dim
    }
    fn predict(&self, features: &[f32], out: &mut [u8]) -> Result<()> {
        predict_by_score(features, self.dim, out, |row| self.decision(row))
    }
    fn has_proba(&self) -> bool {
        true
    }
    fn predict_proba(&self, features: &[f32], out: &mut [f32]) -> Result<()> {
        proba_by_score(features, self.dim, out, |row| self.decision(row))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_rounds_by_hand() {
        // x = 1, 2, 3, 4 with labels 0, 1, 0, 1 (worked in the comments).
        let set = TrainingSet { dim: 1, x: vec![1.0, 2.0, 3.0, 4.0], y: vec![0, 1, 0, 1] };
        let m = AdaBoost::fit(&set, 2, 1.0).unwrap();
        // Round 1, w = 1/4 each: Gini of t = 1.5 and t = 3.5 is 1/3, of t = 2.5 is 1/2; the first
        // wins: left 0, right 1 (2 of 3 brick). Wrong: x = 3, err = 1/4, alpha = ln 3.
        assert_eq!(m.stumps[0], Stump { feature: 0, threshold: 1.5, left: 0, right: 1 });
        assert!((m.alphas[0] - 3f64.ln()).abs() < 1e-12);
        // Round 2, w = (1, 1, 3, 1) / 6: t = 1.5 -> 0.4, t = 2.5 -> 5/12, t = 3.5 -> 4/15; so
        // t = 3.5, left 0 right 1; wrong: x = 2, err = 1/6, alpha = ln 5.
        assert_eq!(m.stumps[1], Stump { feature: 0, threshold: 3.5, left: 0, right: 1 });
        assert!((m.alphas[1] - 5f64.ln()).abs() < 1e-12);
        // x = 2, 3: +ln 3 - ln 5 < 0 -> mortar; x = 4: both brick.
        let mut o = [9u8; 4];
        m.predict(&set.x, &mut o).unwrap();
        assert_eq!(o, [0, 0, 0, 1]);
        let d = (3f64.ln() - 5f64.ln()) / (3f64.ln() + 5f64.ln());
        assert!((m.decision(&[2.0]) - d).abs() < 1e-12);
        let mut p = [0f32];
        m.predict_proba(&[2.0], &mut p).unwrap();
        assert!((p[0] as f64 - 1.0 / (1.0 + (-d).exp())).abs() < 1e-6);
    }

    #[test]
    fn perfect_stump_stops_with_weight_one() {
        let set =
            TrainingSet { dim: 2, x: vec![5.0, 0.0, 5.0, 1.0, 5.0, 2.0, 5.0, 3.0], y: vec![0, 0, 1, 1] };
        let m = AdaBoost::fit(&set, 50, 1.0).unwrap();
        assert_eq!(m.stumps, vec![Stump { feature: 1, threshold: 1.5, left: 0, right: 1 }]);
        assert_eq!(m.alphas, vec![1.0]);
    }
}
