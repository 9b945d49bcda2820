//! Scores, shared by the layers that make them and those that read them: a model's test score
//! (the fusion weighs models by it, [`ModelScore`]) and the pixel scores of a mask against ground
//! truth, the six metrics of the paper's Table 1 ([`confusion`], [`Metrics`]). Depends on
//! `frame` only, so the classifiers, the UNet, the fusion and the commands all read it.
//!
//! Brick is the positive class (paper-method.md): a false negative is a brick pixel called
//! mortar, the dangerous error, and [`Metrics::fn_fraction`] is the paper's "1.44 % false
//! negative" figure (fraction of all scored pixels).
//!
//! Two ways to leave pixels out, both counted separately so nothing vanishes silently:
//! - **Ignore**: ground-truth pixels equal to [`MASK_IGNORE`] (255), and pixels where the
//!   optional ignore mask is 255.
//! - **Boundary band** ([`MetricsOptions::boundary_tolerance_px`] = N): a pixel is left out when
//!   its (2N+1)x(2N+1) neighbourhood (Chebyshev distance <= N, clipped to the image) holds both
//!   a brick and a mortar ground-truth pixel. With N = 1 that is the one-pixel row on each side
//!   of every brick/mortar boundary; N = 0 leaves nothing out. Hand-drawn ground truth is
//!   uncertain by a pixel or two at edges, which this keeps out of the scores.
//!
//! A ratio whose denominator is 0 is `None` (e.g. precision when nothing is called brick).

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::frame::{MASK_BRICK, MASK_IGNORE, MASK_MORTAR};

/// One model's test-set scores: what the fusion weighs it by (paper eq. 5,
/// `postprocess::fusion::softmax_weights`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelScore {
    pub f1: f64,
    pub accuracy: f64,
}

/// Why a mask could not be scored.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum ScoreError {
    #[error("{what} holds {len} values, {width}x{height} needs {expected}")]
    BufferSize { what: &'static str, len: usize, width: usize, height: usize, expected: usize },
    #[error("{what} has value {value} at (x {x}, y {y}); allowed values are {allowed}")]
    Value { what: &'static str, x: usize, y: usize, value: u8, allowed: &'static str },
    #[error("boundary tolerance {got} px is more than the maximum {max} px")]
    Tolerance { got: usize, max: usize },
}

fn check_len(what: &'static str, len: usize, width: usize, height: usize) -> Result<(), ScoreError> {
    let expected = width.saturating_mul(height);
    if len != expected {
        return Err(ScoreError::BufferSize { what, len, width, height, expected });
    }
    Ok(())
}

/// The first pixel of `values` that `ok` refuses, as the error naming it.
fn check_values(
    what: &'static str,
    width: usize,
    values: &[u8],
    allowed: &'static str,
    ok: impl Fn(u8) -> bool,
) -> Result<(), ScoreError> {
    match values.iter().position(|&v| !ok(v)) {
        Some(i) => Err(ScoreError::Value { what, x: i % width, y: i / width, value: values[i], allowed }),
        None => Ok(()),
    }
}

/// Largest boundary band half-width. Mortar joints are 8-14 px wide at the working distance
/// (reference scene); a band of 32 px on each side would leave out most of every brick face, so
/// anything larger is a mistake.
pub const MAX_BOUNDARY_TOLERANCE_PX: usize = 32;

/// Pixel counts. `fn_` is serialised as `fn`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Confusion {
    /// Brick called brick.
    pub tp: u64,
    /// Mortar called brick.
    pub fp: u64,
    /// Mortar called mortar.
    pub tn: u64,
    /// Brick called mortar (the dangerous error).
    #[serde(rename = "fn")]
    pub fn_: u64,
    /// Pixels left out as ignore.
    pub ignored: u64,
    /// Pixels left out by the boundary band (and not ignored).
    pub in_band: u64,
}

/// The metrics of Table 1 plus the error fractions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    /// tp / (tp + fn).
    pub recall: Option<f64>,
    /// tp / (tp + fp).
    pub precision: Option<f64>,
    /// tn / (tn + fp).
    pub specificity: Option<f64>,
    /// Negative predictive value, tn / (tn + fn).
    pub npv: Option<f64>,
    /// 2 tp / (2 tp + fp + fn).
    pub f1: Option<f64>,
    /// (tp + tn) / scored pixels.
    pub accuracy: Option<f64>,
    /// fp / scored pixels (mortar called brick).
    pub fp_fraction: Option<f64>,
    /// fn / scored pixels (brick called mortar).
    pub fn_fraction: Option<f64>,
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den != 0).then(|| num as f64 / den as f64)
}

impl Confusion {
    /// Pixels that were scored.
    pub fn scored(&self) -> u64 {
        self.tp + self.fp + self.tn + self.fn_
    }

    /// Sum of two counts (e.g. over frames).
    pub fn add(&mut self, other: &Confusion) {
        self.tp += other.tp;
        self.fp += other.fp;
        self.tn += other.tn;
        self.fn_ += other.fn_;
        self.ignored += other.ignored;
        self.in_band += other.in_band;
    }

    pub fn metrics(&self) -> Metrics {
        let n = self.scored();
        Metrics {
            recall: ratio(self.tp, self.tp + self.fn_),
            precision: ratio(self.tp, self.tp + self.fp),
            specificity: ratio(self.tn, self.tn + self.fp),
            npv: ratio(self.tn, self.tn + self.fn_),
            f1: ratio(2 * self.tp, 2 * self.tp + self.fp + self.fn_),
            accuracy: ratio(self.tp + self.tn, n),
            fp_fraction: ratio(self.fp, n),
            fn_fraction: ratio(self.fn_, n),
        }
    }
}

/// What to leave out of the scores.
#[derive(Debug, Clone, Copy, Default)]
pub struct MetricsOptions<'a> {
    /// Optional mask: 255 = leave out, 0 = score. Other values are errors.
    pub ignore: Option<&'a [u8]>,
    /// Half-width N of the boundary band, in pixels; 0 = no band.
    pub boundary_tolerance_px: usize,
}

/// Counts a 0/1 prediction against ground truth (0, 1 or 255 = ignore).
pub fn confusion(
    width: usize,
    height: usize,
    predicted: &[u8],
    truth: &[u8],
    options: &MetricsOptions<'_>,
) -> Result<Confusion, ScoreError> {
    check_len("predicted mask", predicted.len(), width, height)?;
    check_values("predicted mask", width, predicted, "0 (mortar) and 1 (brick)", |v| v <= 1)?;
    check_len("ground truth", truth.len(), width, height)?;
    check_values("ground truth", width, truth, "0 (mortar), 1 (brick) and 255 (ignore)", |v| {
        v == MASK_BRICK || v == MASK_MORTAR || v == MASK_IGNORE
    })?;
    if let Some(ignore) = options.ignore {
        check_len("ignore mask", ignore.len(), width, height)?;
        check_values("ignore mask", width, ignore, "0 (score) and 255 (ignore)", |v| {
            v == 0 || v == MASK_IGNORE
        })?;
    }
    if options.boundary_tolerance_px > MAX_BOUNDARY_TOLERANCE_PX {
        return Err(ScoreError::Tolerance {
            got: options.boundary_tolerance_px,
            max: MAX_BOUNDARY_TOLERANCE_PX,
        });
    }
    let band = match options.boundary_tolerance_px {
        0 => None,
        n => Some(boundary_band(width, height, truth, n)),
    };
    let mut c = Confusion::default();
    for i in 0..truth.len() {
        if truth[i] == MASK_IGNORE || options.ignore.is_some_and(|m| m[i] == MASK_IGNORE) {
            c.ignored += 1;
            continue;
        }
        if band.as_ref().is_some_and(|b| b[i] != 0) {
            c.in_band += 1;
            continue;
        }
        match (truth[i] == MASK_BRICK, predicted[i] == MASK_BRICK) {
            (true, true) => c.tp += 1,
            (true, false) => c.fn_ += 1,
            (false, true) => c.fp += 1,
            (false, false) => c.tn += 1,
        }
    }
    Ok(c)
}

/// 1 where the (2n+1)^2 neighbourhood holds both ground-truth classes.
fn boundary_band(width: usize, height: usize, truth: &[u8], n: usize) -> Vec<u8> {
    let near_brick = near(width, height, truth, n, MASK_BRICK);
    let near_mortar = near(width, height, truth, n, MASK_MORTAR);
    near_brick.iter().zip(&near_mortar).map(|(a, b)| a & b).collect()
}

/// 1 where a pixel equal to `class` lies within Chebyshev distance `n` (the window clipped to
/// the image): a square dilation done as a row pass, then a column pass, of running maxima.
fn near(width: usize, height: usize, truth: &[u8], n: usize, class: u8) -> Vec<u8> {
    let mut rows = vec![0u8; truth.len()];
    for y in 0..height {
        let row = &truth[y * width..(y + 1) * width];
        for x in 0..width {
            let window = &row[x.saturating_sub(n)..(x + n + 1).min(width)];
            rows[y * width + x] = u8::from(window.contains(&class));
        }
    }
    let mut out = vec![0u8; truth.len()];
    for y in 0..height {
        for x in 0..width {
            out[y * width + x] =
                u8::from((y.saturating_sub(n)..(y + n + 1).min(height)).any(|yy| rows[yy * width + x] != 0));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_metrics_with_ignore() {
        // truth: B B B M M I ; pred: B B M B M B  -> tp 2, fn 1, fp 1, tn 1, ignored 1.
        let truth = [1u8, 1, 1, 0, 0, 255];
        let pred = [1u8, 1, 0, 1, 0, 1];
        let c = confusion(6, 1, &pred, &truth, &MetricsOptions::default()).unwrap();
        assert_eq!(c, Confusion { tp: 2, fp: 1, tn: 1, fn_: 1, ignored: 1, in_band: 0 });
        let m = c.metrics();
        assert_eq!(m.recall, Some(2.0 / 3.0));
        assert_eq!(m.precision, Some(2.0 / 3.0));
        assert_eq!(m.specificity, Some(0.5));
        assert_eq!(m.npv, Some(0.5));
        assert_eq!(m.f1, Some(4.0 / 6.0));
        assert_eq!(m.accuracy, Some(3.0 / 5.0));
        assert_eq!(m.fn_fraction, Some(1.0 / 5.0));
        // An ignore mask on pixel 2 (the false negative) removes it too.
        let ignore = [0u8, 0, 255, 0, 0, 0];
        let opts = MetricsOptions { ignore: Some(&ignore), boundary_tolerance_px: 0 };
        let c = confusion(6, 1, &pred, &truth, &opts).unwrap();
        assert_eq!(c, Confusion { tp: 2, fp: 1, tn: 1, fn_: 0, ignored: 2, in_band: 0 });
        assert_eq!(c.metrics().recall, Some(1.0));
        assert_eq!(c.metrics().npv, Some(1.0));
    }

    #[test]
    fn boundary_band_leaves_out_both_sides() {
        // 8x2, truth B B B B M M M M in both rows, prediction shifted by one: column 4 is called
        // brick. Band N=1: columns 3 and 4 out, so the edge error is not counted.
        let truth: Vec<u8> = [1, 1, 1, 1, 0, 0, 0, 0].repeat(2);
        let pred: Vec<u8> = [1, 1, 1, 1, 1, 0, 0, 0].repeat(2);
        let opts = MetricsOptions { ignore: None, boundary_tolerance_px: 1 };
        let c = confusion(8, 2, &pred, &truth, &opts).unwrap();
        assert_eq!(c, Confusion { tp: 6, fp: 0, tn: 6, fn_: 0, ignored: 0, in_band: 4 });
        // N = 2: columns 2..=5 out.
        let opts = MetricsOptions { ignore: None, boundary_tolerance_px: 2 };
        let c = confusion(8, 2, &pred, &truth, &opts).unwrap();
        assert_eq!(c, Confusion { tp: 4, fp: 0, tn: 4, fn_: 0, ignored: 0, in_band: 8 });
        // Without the band the error counts.
        let c = confusion(8, 2, &pred, &truth, &MetricsOptions::default()).unwrap();
        assert_eq!((c.tp, c.fp, c.tn, c.fn_), (8, 2, 6, 0));
    }

    #[test]
    fn empty_denominators_are_none_and_bad_values_are_errors() {
        let c = confusion(2, 1, &[0, 0], &[0, 0], &MetricsOptions::default()).unwrap();
        let m = c.metrics();
        assert_eq!((m.recall, m.precision, m.f1), (None, None, None));
        assert_eq!((m.specificity, m.accuracy), (Some(1.0), Some(1.0)));
        let e = confusion(2, 1, &[0, 0], &[0, 7], &MetricsOptions::default()).unwrap_err();
        assert!(matches!(e, ScoreError::Value { x: 1, y: 0, value: 7, .. }), "{e}");
        let e = confusion(2, 1, &[0, 255], &[0, 1], &MetricsOptions::default()).unwrap_err();
        assert!(matches!(e, ScoreError::Value { x: 1, value: 255, .. }), "{e}");
        let bad = [0u8, 1];
        let opts = MetricsOptions { ignore: Some(&bad), boundary_tolerance_px: 0 };
        assert!(confusion(2, 1, &[0, 0], &[0, 1], &opts).is_err());
        assert!(confusion(2, 2, &[0, 0], &[0, 1], &MetricsOptions::default()).is_err());
        let wide = MetricsOptions { ignore: None, boundary_tolerance_px: 33 };
        assert!(matches!(
            confusion(2, 1, &[0, 0], &[0, 1], &wide),
            Err(ScoreError::Tolerance { got: 33, max: 32 })
        ));
    }

    #[test]
    fn serialises_with_fn_key() {
        let c = Confusion { tp: 3, fp: 1, tn: 4, fn_: 2, ignored: 0, in_band: 0 };
        let t = toml::to_string(&c).unwrap();
        assert!(t.contains("fn = 2"), "{t}");
        let t = toml::to_string(&c.metrics()).unwrap();
        assert!(t.contains("recall = 0.6"), "{t}");
    }
}
