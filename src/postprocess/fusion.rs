//! Fusion of several models' post-processed masks into one (paper step 5, eq. 5).
//!
//! Paper: weights `w_i = softmax(s_i)` with `s_i = mean(F1_i, accuracy_i)` on the test set;
//! `combined = sum_i w_i * mask_i` on a 0..255 scale; `mask = combined > threshold`, threshold
//! 140 chosen by hand. Here:
//!
//! - **Scale.** `combined(p) = sum_i (255 * w_i) * m_i(p)` with `m_i` in {0, 1}, summed in model
//!   order in `f64`.
//! - **Threshold.** Strictly greater, as the paper writes it: `combined > threshold`. It matters
//!   only when `combined` equals the threshold exactly, which explicit weights can make happen
//!   (e.g. weights summing to 140/255 on the models that say brick); with softmax weights it
//!   practically never does. With the paper's weights (all ~1/8) 140 means "at least 5 of 8
//!   models say brick" (4 give ~127.5, 5 ~159.4).
//! - **Confidence map.** `round(combined)` (half away from zero) as `u8`, 0..255.
//! - **Missing models.** A disabled or failed model is passed as `None`. The weights of the
//!   available models are divided by their sum, so they again sum to 1 and the threshold keeps
//!   its meaning; the outcome says so ([`FusionOutcome::renormalised`]). For softmax weights this
//!   is the same as the softmax over the available models' scores, since `e^{s_i} / sum_avail
//!   e^{s_j}` = `w_i / sum_avail w_j`.
//!
//! **Fast path.** Masks are binary, so a pixel's combined value depends only on which models say
//! brick: a bit pattern of at most [`MAX_MODELS`] bits. The fuser builds the pattern per pixel
//! (integer shifts and ORs over whole rows, which vectorise) and looks the confidence and the
//! decision up in a table of all patterns, computed with the same sums as the per-pixel
//! reference [`fuse_reference`], so the two agree exactly (checked by a property test). The table
//! is rebuilt only when the set of available models changes.

use super::{PostprocessError, check_binary, check_len};
use crate::score::ModelScore;

/// The paper's hand-chosen threshold on the 0..255 combined mask.
pub const DEFAULT_THRESHOLD: f64 = 140.0;

/// Most models one fuser takes: the pattern table has `2^MAX_MODELS` entries (64 Ki at 16).
/// The paper fuses 8.
pub const MAX_MODELS: usize = 16;

/// Eq. 5: `w_i = exp(s_i) / sum_j exp(s_j)`, `s_i = (F1_i + accuracy_i) / 2`.
///
/// Errors for an empty list, more than [`MAX_MODELS`] models, or a score outside 0..=1.
pub fn softmax_weights(scores: &[ModelScore]) -> Result<Vec<f64>, PostprocessError> {
    softmax_weights_at(scores, PAPER_TEMPERATURE)
}

/// The paper's eq. 5 has no temperature: scores divided by 1.
pub const PAPER_TEMPERATURE: f64 = 1.0;

/// Lowest temperature [`softmax_weights_at`] takes: below it a score difference of 0.001 already
/// weighs e^10 more, so nothing sharper means anything on test sets of a few thousand pixels.
pub const MIN_TEMPERATURE: f64 = 1e-4;

/// Eq. 5 at a temperature `t`: `w_i = exp(s_i / t) / sum_j exp(s_j / t)`.
///
/// At the paper's 1, test scores of 0.6 and 0.97 weigh 0.41 : 0.59, so a model that failed its
/// test block keeps almost a full vote; at 0.02 the same gap is e^-18.5 and a model 0.02 behind
/// the best keeps e^-1 of its weight. Errors as [`softmax_weights`], and for a temperature that
/// is not finite or below [`MIN_TEMPERATURE`].
pub fn softmax_weights_at(scores: &[ModelScore], temperature: f64) -> Result<Vec<f64>, PostprocessError> {
    check_model_count(scores.len())?;
    if !(temperature.is_finite() && temperature >= MIN_TEMPERATURE) {
        return Err(PostprocessError::Config {
            what: "score temperature".to_string(),
            reason: format!("{temperature} is not a number >= {MIN_TEMPERATURE}"),
        });
    }
    for (i, s) in scores.iter().enumerate() {
        for (name, v) in [("f1", s.f1), ("accuracy", s.accuracy)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(PostprocessError::Config {
                    what: format!("model {i} score {name}"),
                    reason: format!("{v} is not in 0..=1"),
                });
            }
        }
    }
    let s: Vec<f64> = scores.iter().map(|m| 0.5 * (m.f1 + m.accuracy) / temperature).collect();
    // Subtracting the maximum keeps exp() in range; it cancels in the ratio.
    let max = s.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let e: Vec<f64> = s.iter().map(|v| (v - max).exp()).collect();
    let sum: f64 = e.iter().sum();
    Ok(e.into_iter().map(|v| v / sum).collect())
}

fn check_model_count(n: usize) -> Result<(), PostprocessError> {
    if n == 0 {
        return Err(PostprocessError::NoModels("the model list is empty".to_string()));
    }
    if n > MAX_MODELS {
        return Err(PostprocessError::ModelCount(format!(
            "{n} models given, at most {MAX_MODELS} are supported"
        )));
    }
    Ok(())
}

/// What a fusion call used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FusionOutcome {
    /// Bit `i` set: model `i` contributed.
    pub available: u32,
    /// Number of models in the fuser.
    pub models: usize,
    /// True when some model was missing and the weights were renormalised over the rest.
    pub renormalised: bool,
}

/// Weighted fusion with a pattern table; reusable across frames.
#[derive(Debug, Clone)]
pub struct Fuser {
    weights: Vec<f64>,
    threshold: f64,
    /// Availability pattern the tables were built for.
    table_for: Option<u32>,
    table_conf: Vec<u8>,
    table_mask: Vec<u8>,
}

/// Pixels per fusion chunk: 4096 `u16` patterns (8 KiB) plus the chunk of each mask stay in a
/// 32 KiB L1 data cache.
const FUSE_CHUNK: usize = 4096;

impl Fuser {
    /// Fuser with softmax weights from test scores (eq. 5).
    pub fn from_scores(scores: &[ModelScore], threshold: f64) -> Result<Self, PostprocessError> {
        Self::from_weights(&softmax_weights(scores)?, threshold)
    }

    /// Fuser with explicit weights (non-negative, finite, not all zero; they need not sum to 1,
    /// they are normalised over the available models at each call).
    pub fn from_weights(weights: &[f64], threshold: f64) -> Result<Self, PostprocessError> {
        check_model_count(weights.len())?;
        for (i, &w) in weights.iter().enumerate() {
            if !(w.is_finite() && w >= 0.0) {
                return Err(PostprocessError::Config {
                    what: format!("model {i} weight"),
                    reason: format!("{w} is not a finite non-negative number"),
                });
            }
        }
        if weights.iter().all(|&w| w == 0.0) {
            return Err(PostprocessError::Config {
                what: "fusion weights".to_string(),
                reason: "all weights are zero".to_string(),
            });
        }
        if !(threshold.is_finite() && (0.0..=255.0).contains(&threshold)) {
            return Err(PostprocessError::Config {
                what: "fusion threshold".to_string(),
                reason: format!("{threshold} is not in 0..=255"),
            });
        }
        Ok(Fuser {
            weights: weights.to_vec(),
            threshold,
            table_for: None,
            table_conf: Vec::new(),
            table_mask: Vec::new(),
        })
    }

    /// The configured (not renormalised) weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// Fuses `masks` (one per model, `None` = model disabled or failed) into the 0/1 `mask_out`
    /// and, if given, the 0..255 confidence map.
    pub fn fuse(
        &mut self,
        width: usize,
        height: usize,
        masks: &[Option<&[u8]>],
        mask_out: &mut [u8],
        confidence_out: Option<&mut [u8]>,
    ) -> Result<FusionOutcome, PostprocessError> {
        let (outcome, terms) = prepare(&self.weights, width, height, masks, mask_out.len())?;
        if self.table_for != Some(outcome.available) {
            let n = self.weights.len();
            self.table_conf.resize(1 << n, 0);
            self.table_mask.resize(1 << n, 0);
            for code in 0..1usize << n {
                let mut acc = 0.0f64;
                for (i, t) in terms.iter().enumerate().take(n) {
                    if code & (1 << i) != 0 {
                        acc += t;
                    }
                }
                self.table_conf[code] = confidence(acc);
                self.table_mask[code] = (acc > self.threshold) as u8;
            }
            self.table_for = Some(outcome.available);
        }
        let mut confidence_out = match confidence_out {
            Some(c) => {
                check_len("fusion confidence output", c.len(), width, height)?;
                Some(c)
            }
            None => None,
        };
        // Pixels in chunks that stay in L1: build the patterns, then look both outputs up.
        let mut codes = [0u16; FUSE_CHUNK];
        for start in (0..mask_out.len()).step_by(FUSE_CHUNK) {
            let end = (start + FUSE_CHUNK).min(mask_out.len());
            let codes = &mut codes[..end - start];
            codes.fill(0);
            for (i, m) in masks.iter().enumerate() {
                if let Some(m) = m {
                    for (c, &v) in codes.iter_mut().zip(&m[start..end]) {
                        *c |= (v as u16) << i;
                    }
                }
            }
            for (o, &c) in mask_out[start..end].iter_mut().zip(codes.iter()) {
                *o = self.table_mask[c as usize];
            }
            if let Some(conf) = confidence_out.as_deref_mut() {
                for (o, &c) in conf[start..end].iter_mut().zip(codes.iter()) {
                    *o = self.table_conf[c as usize];
                }
            }
        }
        Ok(outcome)
    }
}

/// Validates the inputs; returns the outcome and `255 * w_i / sum_avail w` per model (0 for
/// missing ones).
fn prepare(
    weights: &[f64],
    width: usize,
    height: usize,
    masks: &[Option<&[u8]>],
    out_len: usize,
) -> Result<(FusionOutcome, [f64; MAX_MODELS]), PostprocessError> {
    if masks.len() != weights.len() {
        return Err(PostprocessError::ModelCount(format!(
            "{} masks given for {} weighted models",
            masks.len(),
            weights.len()
        )));
    }
    check_len("fusion mask output", out_len, width, height)?;
    let mut available = 0u32;
    let mut sum = 0.0;
    for (i, m) in masks.iter().enumerate() {
        if let Some(m) = m {
            // Named after the model only on failure, so the steady state allocates nothing.
            check_binary("model mask", width, height, m).map_err(|e| e.renamed(format!("model {i} mask")))?;
            available |= 1 << i;
            sum += weights[i];
        }
    }
    if available == 0 {
        return Err(PostprocessError::NoModels(format!(
            "none of the {} models produced a mask",
            masks.len()
        )));
    }
    if sum <= 0.0 {
        return Err(PostprocessError::NoModels("the available models all have weight zero".to_string()));
    }
    let mut terms = [0.0f64; MAX_MODELS];
    for i in 0..weights.len() {
        if available & (1 << i) != 0 {
            terms[i] = 255.0 * (weights[i] / sum);
        }
    }
    let all = (1u32 << weights.len()) - 1; // weights.len() <= MAX_MODELS = 16
    Ok((FusionOutcome { available, models: weights.len(), renormalised: available != all }, terms))
}

fn confidence(combined: f64) -> u8 {
    combined.round().clamp(0.0, 255.0) as u8
}

/// Plain per-pixel fusion with the same semantics as [`Fuser::fuse`].
pub fn fuse_reference(
    weights: &[f64],
    threshold: f64,
    width: usize,
    height: usize,
    masks: &[Option<&[u8]>],
    mask_out: &mut [u8],
    confidence_out: &mut [u8],
) -> Result<FusionOutcome, PostprocessError> {
    check_model_count(weights.len())?;
    let (outcome, terms) = prepare(weights, width, height, masks, mask_out.len())?;
    check_len("fusion confidence output", confidence_out.len(), width, height)?;
    for p in 0..mask_out.len() {
        let mut combined = 0.0f64;
        for (i, m) in masks.iter().enumerate() {
            if m.is_some_and(|m| m[p] == 1) {
                combined += terms[i];
            }
        }
        mask_out[p] = (combined > threshold) as u8;
        confidence_out[p] = confidence(combined);
    }
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Paper Table 1 (F1, accuracy): kNN, NB, QDA, SVM, DT, RF, AdaBoost, UNet.
    const TABLE1: [(f64, f64); 8] = [
        (0.93, 0.94),
        (0.85, 0.90),
        (0.90, 0.93),
        (0.92, 0.94),
        (0.92, 0.94),
        (0.93, 0.95),
        (0.90, 0.93),
        (0.92, 0.94),
    ];
    /// Paper's fusion weights in the same order.
    const PAPER_WEIGHTS: [f64; 8] = [0.127, 0.119, 0.124, 0.126, 0.126, 0.127, 0.124, 0.126];

    #[test]
    fn softmax_of_table1_gives_the_papers_weights() {
        let scores: Vec<ModelScore> =
            TABLE1.iter().map(|&(f1, accuracy)| ModelScore { f1, accuracy }).collect();
        let w = softmax_weights(&scores).unwrap();
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        for (i, (&got, &paper)) in w.iter().zip(&PAPER_WEIGHTS).enumerate() {
            // The paper prints three decimals, so agreement to half a unit in the third.
            assert!((got - paper).abs() <= 0.0005, "model {i}: {got} vs paper {paper}");
        }
        // Hand check of one: exp(0.935) / sum_j exp(s_j) with s = 0.935, 0.875, 0.915, 0.93,
        // 0.93, 0.94, 0.915, 0.93.
        let s = [0.935f64, 0.875, 0.915, 0.93, 0.93, 0.94, 0.915, 0.93];
        let den: f64 = s.iter().map(|v| v.exp()).sum();
        assert!((w[0] - 0.935f64.exp() / den).abs() < 1e-15);
        // At temperature 0.01 the same scores: exp(s_i / 0.01), random forest (0.94) first.
        let t = softmax_weights_at(&scores, 0.01).unwrap();
        let den: f64 = s.iter().map(|v| ((v - 0.94) / 0.01).exp()).sum();
        assert!((t[5] - 1.0 / den).abs() < 1e-12 && (t[0] - (-0.5f64).exp() / den).abs() < 1e-12);
        assert!(t[1] < 1e-2, "kNN, 0.065 behind: {}", t[1]);
        assert_eq!(softmax_weights_at(&scores, 1.0).unwrap(), w);
        for bad in [0.0, MIN_TEMPERATURE / 2.0, f64::NAN, -1.0] {
            assert!(softmax_weights_at(&scores, bad).is_err(), "temperature {bad}");
        }
    }

    #[test]
    fn threshold_is_strict_and_missing_models_renormalise() {
        // Equal weights, threshold 127.5: model 0 alone gives combined exactly 127.5 (255 / 2
        // is exact in f64) -> mortar, because the test is strict.
        let mut f = Fuser::from_weights(&[1.0, 1.0], 127.5).unwrap();
        let a = [1u8, 1, 0, 0];
        let b = [0u8, 1, 1, 0];
        let (mut m, mut c) = ([9u8; 4], [9u8; 4]);
        let o = f.fuse(2, 2, &[Some(&a), Some(&b)], &mut m, Some(&mut c)).unwrap();
        assert_eq!(m, [0, 1, 0, 0]);
        assert_eq!(c, [128, 255, 128, 0]);
        assert_eq!(o, FusionOutcome { available: 0b11, models: 2, renormalised: false });
        // Model 0 fails: model 1 alone has weight 1 -> its mask, flagged.
        let o = f.fuse(2, 2, &[None, Some(&b)], &mut m, Some(&mut c)).unwrap();
        assert_eq!(m, [0, 1, 1, 0]);
        assert_eq!(c, [0, 255, 255, 0]);
        assert!(o.renormalised);
        assert_eq!(o.available, 0b10);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(matches!(Fuser::from_weights(&[], 140.0), Err(PostprocessError::NoModels(_))));
        assert!(matches!(softmax_weights(&[]), Err(PostprocessError::NoModels(_))));
        assert!(Fuser::from_weights(&[0.5, -0.1], 140.0).is_err());
        assert!(Fuser::from_weights(&[0.0, 0.0], 140.0).is_err());
        assert!(Fuser::from_weights(&[1.0], 256.0).is_err());
        assert!(softmax_weights(&[ModelScore { f1: 1.2, accuracy: 0.9 }]).is_err());
        assert!(Fuser::from_weights(&[1.0; 17], 140.0).is_err());
        let mut f = Fuser::from_weights(&[1.0, 1.0], 140.0).unwrap();
        let (a, b3, bad) = ([0u8; 4], [0u8; 3], [0u8, 2, 0, 0]);
        let mut m = [0u8; 4];
        assert!(matches!(f.fuse(2, 2, &[Some(&a)], &mut m, None), Err(PostprocessError::ModelCount(_))));
        assert!(matches!(f.fuse(2, 2, &[None, None], &mut m, None), Err(PostprocessError::NoModels(_))));
        let e = f.fuse(2, 2, &[Some(&a), Some(&b3)], &mut m, None).unwrap_err();
        assert!(
            matches!(&e, PostprocessError::BufferSize { what, len: 3, .. } if what == "model 1 mask"),
            "{e}"
        );
        let e = f.fuse(2, 2, &[Some(&a), Some(&bad)], &mut m, None).unwrap_err();
        assert!(matches!(&e, PostprocessError::NonBinary { x: 1, y: 0, value: 2, .. }), "{e}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn table_matches_reference(
            n in 1usize..9,
            seed_weights in proptest::collection::vec(0.0f64..1.0, 8),
            avail in 1u32..256,
            pixels in proptest::collection::vec(0u16..256, 1..200),
            threshold in prop_oneof![Just(140.0), 0.0f64..255.0],
        ) {
            let weights: Vec<f64> = seed_weights[..n].iter().map(|w| w + 0.01).collect();
            let avail = if avail & ((1 << n) - 1) == 0 { 1 } else { avail & ((1 << n) - 1) };
            let len = pixels.len();
            let masks_owned: Vec<Vec<u8>> =
                (0..n).map(|i| pixels.iter().map(|&p| ((p >> i) & 1) as u8).collect()).collect();
            let masks: Vec<Option<&[u8]>> = masks_owned
                .iter()
                .enumerate()
                .map(|(i, m)| if avail & (1 << i) != 0 { Some(m.as_slice()) } else { None })
                .collect();
            let mut f = Fuser::from_weights(&weights, threshold).unwrap();
            let (mut m1, mut c1, mut m2, mut c2) = (vec![0; len], vec![0; len], vec![0; len], vec![0; len]);
            let o1 = f.fuse(len, 1, &masks, &mut m1, Some(&mut c1)).unwrap();
            let o2 = fuse_reference(&weights, threshold, len, 1, &masks, &mut m2, &mut c2).unwrap();
            prop_assert_eq!(o1, o2);
            prop_assert_eq!(m1, m2);
            prop_assert_eq!(c1, c2);
        }
    }
}
