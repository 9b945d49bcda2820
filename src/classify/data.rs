//! Training data: pixel sampling from masked frames, the 4:1 split per recording, and the
//! paper's augmentation (paper-method.md, "Data and evaluation": flips about the vertical or
//! horizontal axis, contrast change, brightness change; split 4:1 per recording).
//!
//! Everything random takes a seed and uses Xoshiro256++ (rand_xoshiro), whose output is fixed by
//! its specification, so the same seed gives the same sample on every machine and rand release.

use rand::Rng;
use rand::seq::SliceRandom;

use super::features::FeatureMatrix;
use super::model::TrainingSet;
/// The generator the sampling functions take (defined with the models, which use it too).
pub use super::model::rng;
use super::{ClassifyError, Result};
use crate::frame::{MASK_BRICK, MASK_IGNORE, MASK_MORTAR};

/// How many pixels of each class to draw from one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClassBalance {
    /// Draw uniformly over the image's labelled pixels: classes keep their share.
    Natural,
    /// As many brick as mortar pixels (half of the budget each, or all of the rarer class).
    Equal,
}

/// Sampling settings for one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOptions {
    /// Most pixels to draw from one image.
    pub max_per_image: usize,
    pub balance: ClassBalance,
}

/// Draws pixels of one image into `set`: rows of `features` whose mask is 0 or 1 (255 and any
/// row with invalid features are skipped), chosen without replacement.
pub fn sample_pixels(
    features: &FeatureMatrix,
    mask: &[u8],
    options: &SampleOptions,
    rng: &mut impl Rng,
    set: &mut TrainingSet,
) -> Result<()> {
    if mask.len() != features.rows() {
        return Err(ClassifyError::Length {
            what: "mask".into(),
            expected: features.rows(),
            got: mask.len(),
        });
    }
    if set.dim != features.dim {
        return Err(ClassifyError::Length {
            what: "training set columns".into(),
            expected: set.dim,
            got: features.dim,
        });
    }
    let mut brick = Vec::new();
    let mut mortar = Vec::new();
    for (i, (&m, &ok)) in mask.iter().zip(&features.valid).enumerate() {
        if !ok {
            continue;
        }
        match m {
            MASK_BRICK => brick.push(i),
            MASK_MORTAR => mortar.push(i),
            MASK_IGNORE => {}
            v => return Err(ClassifyError::BadLabel { row: i, value: v }),
        }
    }
    let budget = options.max_per_image;
    let (nb, nm) = match options.balance {
        ClassBalance::Natural => {
            let total = brick.len() + mortar.len();
            if total <= budget {
                (brick.len(), mortar.len())
            } else {
                let nb = (budget as f64 * brick.len() as f64 / total as f64).round() as usize;
                (nb.min(brick.len()), (budget - nb.min(brick.len())).min(mortar.len()))
            }
        }
        ClassBalance::Equal => {
            let each = (budget / 2).min(brick.len()).min(mortar.len());
            (each, each)
        }
    };
    for (pool, take, label) in [(&mut brick, nb, MASK_BRICK), (&mut mortar, nm, MASK_MORTAR)] {
        let (chosen, _) = pool.partial_shuffle(rng, take);
        let mut chosen = chosen.to_vec();
        // Keep pixel order within a class so the sample is reproducible as a set and readable.
        chosen.sort_unstable();
        for i in chosen {
            set.x.extend_from_slice(features.row(i));
            set.y.push(label);
        }
    }
    Ok(())
}

/// Splits items 4:1 per recording (paper: 86 train / 22 test of 108): within each recording the
/// items are shuffled with `seed` and `round(n / 5)` of them (at least 1 when n >= 2) go to the
/// test set. `recordings[i]` names the recording of item i. Returns (train, test) item indices,
/// each sorted.
pub fn split_per_recording(recordings: &[&str], seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut names: Vec<&str> = recordings.to_vec();
    names.sort_unstable();
    names.dedup();
    let mut rng = rng(seed);
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for name in names {
        let mut items: Vec<usize> = (0..recordings.len()).filter(|&i| recordings[i] == name).collect();
        items.shuffle(&mut rng);
        let n = items.len();
        let n_test = if n >= 2 { ((n as f64 / 5.0).round() as usize).max(1) } else { 0 };
        test.extend_from_slice(&items[..n_test]);
        train.extend_from_slice(&items[n_test..]);
    }
    train.sort_unstable();
    test.sort_unstable();
    (train, test)
}

/// Mirrors an image about its vertical axis (left <-> right), in place. `channels` values per
/// pixel; works for colour (3), depth and masks (1).
pub fn flip_horizontal<T>(data: &mut [T], width: usize, height: usize, channels: usize) {
    debug_assert_eq!(data.len(), width * height * channels);
    for row in data.chunks_exact_mut(width * channels) {
        for x in 0..width / 2 {
            let (a, b) = (x * channels, (width - 1 - x) * channels);
            for c in 0..channels {
                row.swap(a + c, b + c);
            }
        }
    }
    let _ = height;
}

/// Mirrors an image about its horizontal axis (top <-> bottom), in place.
pub fn flip_vertical<T>(data: &mut [T], width: usize, height: usize, channels: usize) {
    let stride = width * channels;
    for y in 0..height / 2 {
        let (top, bottom) = data.split_at_mut((height - 1 - y) * stride);
        top[y * stride..(y + 1) * stride].swap_with_slice(&mut bottom[..stride]);
    }
}

fn clamp_u8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// Brightness change: every channel times `factor`, rounded and clamped to 0..=255 (PIL's
/// `ImageEnhance.Brightness`, a blend with black). `factor` 1 is the identity.
pub fn adjust_brightness(rgb: &mut [u8], factor: f32) {
    for v in rgb.iter_mut() {
        *v = clamp_u8(*v as f32 * factor);
    }
}

/// Contrast change: every channel moved away from (factor > 1) or towards (factor < 1) the
/// image's mean grey level, `mean + factor * (v - mean)`, rounded and clamped (PIL's
/// `ImageEnhance.Contrast`, a blend with the mean grey; grey = ITU-R 601 luma
/// 0.299 R + 0.587 G + 0.114 B, as PIL's "L" conversion). `factor` 1 is the identity.
pub fn adjust_contrast(rgb: &mut [u8], factor: f32) {
    if rgb.len() < 3 {
        return;
    }
    let n = (rgb.len() / 3) as f64;
    let mean = rgb
        .chunks_exact(3)
        .map(|p| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64)
        .sum::<f64>()
        / n;
    let mean = mean as f32;
    for v in rgb.iter_mut() {
        *v = clamp_u8(mean + factor * (*v as f32 - mean));
    }
}

/// One augmentation of a labelled frame (paper: flips, contrast, brightness).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Augment {
    FlipHorizontal,
    FlipVertical,
    Contrast(f32),
    Brightness(f32),
}

/// Applies `aug` to a colour frame with its mask and optional depth plane (flips move all three;
/// contrast and brightness touch colour only).
pub fn augment(
    aug: Augment,
    width: usize,
    height: usize,
    rgb: &mut [u8],
    mask: &mut [u8],
    depth: Option<&mut [u16]>,
) -> Result<()> {
    let n = width * height;
    for (what, len, want) in [("colour", rgb.len(), n * 3), ("mask", mask.len(), n)] {
        if len != want {
            return Err(ClassifyError::Length { what: format!("augment: {what}"), expected: want, got: len });
        }
    }
    if let Some(d) = &depth
        && d.len() != n
    {
        return Err(ClassifyError::Length { what: "augment: depth".into(), expected: n, got: d.len() });
    }
    match aug {
        Augment::FlipHorizontal => {
            flip_horizontal(rgb, width, height, 3);
            flip_horizontal(mask, width, height, 1);
            if let Some(d) = depth {
                flip_horizontal(d, width, height, 1);
            }
        }
        Augment::FlipVertical => {
            flip_vertical(rgb, width, height, 3);
            flip_vertical(mask, width, height, 1);
            if let Some(d) = depth {
                flip_vertical(d, width, height, 1);
            }
        }
        Augment::Contrast(f) => adjust_contrast(rgb, f),
        Augment::Brightness(f) => adjust_brightness(rgb, f),
    }
    Ok(())
}

/// The paper's augmentation count: 27 frames became 108 samples, i.e. each frame plus three
/// variants. This is the set used by default: the original, a flip (horizontal for even
/// `index`, vertical for odd), a contrast change and a brightness change, with factors drawn
/// from [0.7, 1.3] by `seed` (the paper gives no factors; +-30 % spans the light of its four
/// recordings).
pub fn default_augmentations(index: usize, seed: u64) -> Vec<Option<Augment>> {
    let mut r = rng(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let flip = if index.is_multiple_of(2) { Augment::FlipHorizontal } else { Augment::FlipVertical };
    vec![
        None,
        Some(flip),
        Some(Augment::Contrast(r.gen_range(0.7..1.3))),
        Some(Augment::Brightness(r.gen_range(0.7..1.3))),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flips_on_a_known_image() {
        // 3x2, one channel.
        let mut a = [1, 2, 3, 4, 5, 6];
        flip_horizontal(&mut a, 3, 2, 1);
        assert_eq!(a, [3, 2, 1, 6, 5, 4]);
        let mut b = [1, 2, 3, 4, 5, 6];
        flip_vertical(&mut b, 3, 2, 1);
        assert_eq!(b, [4, 5, 6, 1, 2, 3]);
        // 2x1 RGB keeps channel order within a pixel.
        let mut c = [1u8, 2, 3, 4, 5, 6];
        flip_horizontal(&mut c, 2, 1, 3);
        assert_eq!(c, [4, 5, 6, 1, 2, 3]);
    }

    #[test]
    fn flips_are_involutions_odd_sizes() {
        let orig: Vec<u16> = (0..5 * 7 * 3).collect();
        let mut a = orig.clone();
        flip_horizontal(&mut a, 5, 7, 3);
        assert_ne!(a, orig);
        flip_horizontal(&mut a, 5, 7, 3);
        assert_eq!(a, orig);
        flip_vertical(&mut a, 5, 7, 3);
        flip_vertical(&mut a, 5, 7, 3);
        assert_eq!(a, orig);
    }

    #[test]
    fn brightness_and_contrast_hand_values() {
        let mut p = [100u8, 200, 10];
        adjust_brightness(&mut p, 1.5);
        assert_eq!(p, [150, 255, 15]);
        // Two grey pixels 100 and 200: mean 150; factor 2 -> 50 and 250; factor 0 -> 150.
        let mut q = [100u8, 100, 100, 200, 200, 200];
        adjust_contrast(&mut q, 2.0);
        assert_eq!(q, [50, 50, 50, 250, 250, 250]);
        let mut r = [100u8, 100, 100, 200, 200, 200];
        adjust_contrast(&mut r, 0.0);
        assert_eq!(r, [150; 6]);
        let mut s = [13u8, 77, 201, 4, 99, 250];
        let t = s;
        adjust_contrast(&mut s, 1.0);
        adjust_brightness(&mut s, 1.0);
        assert_eq!(s, t);
    }

    #[test]
    fn augment_moves_mask_with_colour() {
        let mut rgb = [1u8, 1, 1, 2, 2, 2];
        let mut mask = [0u8, 1];
        let mut depth = [10u16, 20];
        augment(Augment::FlipHorizontal, 2, 1, &mut rgb, &mut mask, Some(&mut depth)).unwrap();
        assert_eq!((rgb, mask, depth), ([2, 2, 2, 1, 1, 1], [1, 0], [20, 10]));
        assert!(augment(Augment::FlipVertical, 2, 2, &mut rgb, &mut mask, None).is_err());
    }

    fn matrix(n: usize) -> FeatureMatrix {
        FeatureMatrix { dim: 1, data: (0..n).map(|i| i as f32).collect(), valid: vec![true; n] }
    }

    #[test]
    fn sampling_balance_ignore_and_seed() {
        // 100 pixels: 0..80 brick, 80..95 mortar, 95..100 ignore; pixel 3 has no feature.
        let mut f = matrix(100);
        f.valid[3] = false;
        let mask: Vec<u8> = (0..100)
            .map(|i| {
                if i < 80 {
                    1
                } else if i < 95 {
                    0
                } else {
                    255
                }
            })
            .collect();
        let opts = SampleOptions { max_per_image: 20, balance: ClassBalance::Equal };
        let mut a = TrainingSet::new(1);
        sample_pixels(&f, &mask, &opts, &mut rng(7), &mut a).unwrap();
        assert_eq!(a.y.iter().filter(|&&y| y == 1).count(), 10);
        assert_eq!(a.y.iter().filter(|&&y| y == 0).count(), 10);
        for (&x, &y) in a.x.iter().zip(&a.y) {
            let i = x as usize;
            assert!(i < 95 && i != 3);
            assert_eq!(y, mask[i]);
        }
        let mut b = TrainingSet::new(1);
        sample_pixels(&f, &mask, &opts, &mut rng(7), &mut b).unwrap();
        assert_eq!(a, b);
        let mut c = TrainingSet::new(1);
        sample_pixels(&f, &mask, &opts, &mut rng(8), &mut c).unwrap();
        assert_ne!(a.x, c.x);
        // Natural with a large budget takes every labelled valid pixel.
        let mut d = TrainingSet::new(1);
        let all = SampleOptions { max_per_image: 1000, balance: ClassBalance::Natural };
        sample_pixels(&f, &mask, &all, &mut rng(1), &mut d).unwrap();
        assert_eq!(d.y.len(), 94);
        // Equal with a rare class takes all of it.
        let mut e = TrainingSet::new(1);
        let eq = SampleOptions { max_per_image: 1000, balance: ClassBalance::Equal };
        sample_pixels(&f, &mask, &eq, &mut rng(1), &mut e).unwrap();
        assert_eq!(e.y.len(), 30);
        let bad = vec![7u8; 100];
        assert!(matches!(
            sample_pixels(&f, &bad, &opts, &mut rng(1), &mut e),
            Err(ClassifyError::BadLabel { row: 0, value: 7 })
        ));
    }

    #[test]
    fn split_is_four_to_one_per_recording() {
        let rec: Vec<&str> =
            ["a"; 10].iter().chain(["b"; 5].iter()).chain(["c"; 1].iter()).copied().collect();
        let (train, test) = split_per_recording(&rec, 3);
        assert_eq!(train.len() + test.len(), 16);
        assert_eq!(test.iter().filter(|&&i| rec[i] == "a").count(), 2);
        assert_eq!(test.iter().filter(|&&i| rec[i] == "b").count(), 1);
        assert_eq!(test.iter().filter(|&&i| rec[i] == "c").count(), 0);
        assert_eq!(split_per_recording(&rec, 3), (train.clone(), test.clone()));
        let mut all: Vec<usize> = train.iter().chain(&test).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..16).collect::<Vec<_>>());
    }
}
