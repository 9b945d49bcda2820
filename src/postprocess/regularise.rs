//! Brick-shape regularisation: complete brick components that are nearly rectangles.
//!
//! Beyond the paper, from its own future work (fitting rectangular brick shapes to the combined
//! mask; paper-method.md, "Known weaknesses"). Brick faces are axis-aligned rectangles in the
//! image when the camera rides on rails along the courses, so a fused brick component that
//! already fills most of its bounding box is a brick with notches or holes: shadows at an edge,
//! a dark patch, a chipped corner that the classifiers called mortar. Filling its bounding box
//! turns those brick-called-mortar pixels (the dangerous error) back into brick, at the cost of
//! calling the mortar in the box corners brick (the safe error) when the brick is not quite
//! axis-aligned.
//!
//! A component is considered when its area is at least `min_area` and its bounding box at most
//! `max_box_area` (about one brick face: the reference scene's are ~215x57 px; bricks joined
//! across a joint have a larger box and are left alone, since filling it would cover the joint).
//! Its rectangular *core* is the span of rows (columns) holding at least half as many of its
//! pixels as its fullest row (column): this leaves out thin protrusions such as a brick-coloured
//! blob in the joint beside it. When the component covers at least `min_fill_ratio` of its core,
//! the core is filled.
//!
//! Whether this is on by default was decided on held-out synthetic data
//! (`cargo bench --bench postprocess -- --regularisation` prints F1 and the brick-called-mortar
//! rate with and without it): it lowered the dangerous error by a third at equal F1, so it is
//! on; see [`RectangleFill::enabled`]. It runs on the fused mask, after fusion.
//! The fast path labels with the 2x2-block labeller; [`fill_rectangles_reference`] uses the
//! flood fill, and a property test compares them.

use serde::{Deserialize, Serialize};

use super::components::{Components, ComponentsWorkspace, Target, label_components_reference};
use super::{PostprocessError, check_binary};

/// Settings of the rectangle completion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectangleFill {
    /// On by default: on the held-out synthetic walls of `tests/benches/postprocess.rs` it lowered the
    /// brick-called-mortar rate from 0.183 % to 0.123 % of pixels with F1 0.9860 -> 0.9861
    /// (mortar called brick 2.101 % -> 2.141 %).
    #[serde(default = "default_enabled")]
    pub enabled: bool,
    /// Smallest component (pixels) that is completed.
    #[serde(default = "default_min_area")]
    pub min_area: u32,
    /// Smallest `area / bounding-box area` for which a component counts as a rectangle.
    #[serde(default = "default_min_fill_ratio")]
    pub min_fill_ratio: f64,
    /// Largest bounding box (pixels) that is completed: bigger boxes are several bricks joined
    /// across a joint, whose box would cover the joint.
    #[serde(default = "default_max_box_area")]
    pub max_box_area: u32,
}

/// 1.5x a reference-scene brick face (~215x57 px = ~12,300 px): one brick with its edge
/// errors fits, two bricks joined across a joint (>= ~24,000 px) do not.
fn default_max_box_area() -> u32 {
    18_000
}

fn default_enabled() -> bool {
    true
}

/// A fifth of a reference-scene brick face (~215x55 px = ~11,800 px) at 848x480.
fn default_min_area() -> u32 {
    2000
}

/// Chosen on the tuning seeds of the synthetic benchmark (see `tests/benches/postprocess.rs`).
fn default_min_fill_ratio() -> f64 {
    0.85
}

impl Default for RectangleFill {
    fn default() -> Self {
        RectangleFill {
            enabled: default_enabled(),
            min_area: default_min_area(),
            min_fill_ratio: default_min_fill_ratio(),
            max_box_area: default_max_box_area(),
        }
    }
}

impl RectangleFill {
    pub fn validate(&self) -> Result<(), PostprocessError> {
        if !(self.min_fill_ratio.is_finite() && self.min_fill_ratio > 0.0 && self.min_fill_ratio <= 1.0) {
            return Err(PostprocessError::Config {
                what: "rectangle fill min_fill_ratio".to_string(),
                reason: format!("{} is not in (0, 1]", self.min_fill_ratio),
            });
        }
        Ok(())
    }
}

/// What [`fill_rectangles`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RectangleReport {
    /// Components completed to their bounding box.
    pub completed: usize,
    /// Pixels turned from mortar into brick.
    pub filled_pixels: usize,
}

/// Completes near-rectangular brick components of the 0/1 `mask` in place (nothing when
/// `cfg.enabled` is false). `components` is a reusable labelling buffer.
pub fn fill_rectangles(
    width: usize,
    height: usize,
    mask: &mut [u8],
    cfg: &RectangleFill,
    ws: &mut ComponentsWorkspace,
    components: &mut Components,
) -> Result<RectangleReport, PostprocessError> {
    cfg.validate()?;
    if !cfg.enabled {
        return check_binary("rectangle fill input", width, height, mask)
            .map(|()| RectangleReport::default());
    }
    ws.label(width, height, mask, Target::Brick, components)?;
    Ok(fill_boxes(width, mask, cfg, components))
}

fn fill_boxes(width: usize, mask: &mut [u8], cfg: &RectangleFill, c: &Components) -> RectangleReport {
    let mut report = RectangleReport::default();
    let (mut rows, mut cols) = (Vec::new(), Vec::new());
    for (i, s) in c.stats.iter().enumerate() {
        let label = i as u32 + 1;
        let (x0, y0, bw, bh) = (s.left as usize, s.top as usize, s.width as usize, s.height as usize);
        if s.area < cfg.min_area || (bw * bh) as u64 > cfg.max_box_area as u64 {
            continue;
        }
        // Row and column counts of the component inside its box.
        rows.clear();
        rows.resize(bh, 0u32);
        cols.clear();
        cols.resize(bw, 0u32);
        for (y, row_count) in rows.iter_mut().enumerate() {
            let line = &c.labels[(y0 + y) * width + x0..(y0 + y) * width + x0 + bw];
            for (x, &l) in line.iter().enumerate() {
                if l == label {
                    *row_count += 1;
                    cols[x] += 1;
                }
            }
        }
        let (Some((ya, yb)), Some((xa, xb))) = (core_span(&rows), core_span(&cols)) else {
            continue;
        };
        let inside: u32 = (ya..=yb)
            .map(|y| {
                let line = &c.labels[(y0 + y) * width + x0 + xa..=(y0 + y) * width + x0 + xb];
                line.iter().filter(|&&l| l == label).count() as u32
            })
            .sum();
        let rect = ((yb - ya + 1) * (xb - xa + 1)) as f64;
        if (inside as f64) < cfg.min_fill_ratio * rect {
            continue;
        }
        report.completed += 1;
        for y in y0 + ya..=y0 + yb {
            for v in &mut mask[y * width + x0 + xa..=y * width + x0 + xb] {
                report.filled_pixels += (*v == 0) as usize;
                *v = 1;
            }
        }
    }
    report
}

/// First and last index whose count is at least half the largest: the extent of the
/// component's rectangular core, ignoring thin protrusions (a brick-coloured blob in the joint
/// next to a brick adds rows or columns with few pixels).
fn core_span(counts: &[u32]) -> Option<(usize, usize)> {
    let max = *counts.iter().max()?;
    let keep = |&c: &u32| 2 * c >= max && c > 0;
    Some((counts.iter().position(keep)?, counts.iter().rposition(keep)?))
}

/// [`fill_rectangles`] with the flood-fill labeller.
pub fn fill_rectangles_reference(
    width: usize,
    height: usize,
    mask: &[u8],
    cfg: &RectangleFill,
) -> Result<Vec<u8>, PostprocessError> {
    cfg.validate()?;
    check_binary("rectangle fill input", width, height, mask)?;
    let c = label_components_reference(width, height, mask, Target::Brick)?;
    let mut out = mask.to_vec();
    if cfg.enabled {
        fill_boxes(width, &mut out, cfg, &c);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn notched_brick_is_completed_bridged_pair_is_not() {
        // 30x12 image: brick A = 10x8 at (1,1) with a 2x2 notch in its bottom edge (76 of 80
        // px, ratio 0.95); bricks B, C = 6x4 at (14,1) and (22,1) joined by a 2-px bridge
        // (48 + 2 px in a 14x4 box: ratio 0.89 < 0.9).
        let (w, h) = (30, 12);
        let mut m = vec![0u8; w * h];
        let mut rect = |x0: usize, y0: usize, rw: usize, rh: usize, v: u8| {
            for y in y0..y0 + rh {
                for x in x0..x0 + rw {
                    m[y * w + x] = v;
                }
            }
        };
        rect(1, 1, 10, 8, 1);
        rect(4, 7, 2, 2, 0);
        rect(14, 1, 6, 4, 1);
        rect(22, 1, 6, 4, 1);
        rect(20, 2, 2, 1, 1);
        let cfg = RectangleFill { enabled: true, min_area: 20, min_fill_ratio: 0.9, max_box_area: 100 };
        let mut out = m.clone();
        let r = fill_rectangles(
            w,
            h,
            &mut out,
            &cfg,
            &mut ComponentsWorkspace::new(),
            &mut Components::default(),
        )
        .unwrap();
        assert_eq!(r, RectangleReport { completed: 1, filled_pixels: 4 });
        assert_eq!(out[8 * w + 4], 1);
        assert_eq!(out[w + 20], 0, "the joint between the bridged pair stays mortar");
        assert!(RectangleFill { min_fill_ratio: 1.5, ..cfg }.validate().is_err());
        // A box above max_box_area is left alone.
        let mut out = m.clone();
        let small = RectangleFill { max_box_area: 79, ..cfg };
        fill_rectangles(w, h, &mut out, &small, &mut ComponentsWorkspace::new(), &mut Components::default())
            .unwrap();
        assert_eq!(out, m);
        let mut out = m.clone();
        let off = RectangleFill { enabled: false, ..cfg };
        fill_rectangles(w, h, &mut out, &off, &mut ComponentsWorkspace::new(), &mut Components::default())
            .unwrap();
        assert_eq!(out, m);
        let parsed: RectangleFill = toml::from_str("min_fill_ratio = 0.9").unwrap();
        assert_eq!(parsed, RectangleFill { min_fill_ratio: 0.9, ..RectangleFill::default() });
        assert!(toml::from_str::<RectangleFill>("min_fill = 0.9").is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(150))]

        #[test]
        fn fast_matches_reference(
            (w, h) in (1usize..60, 1usize..40),
            bits in proptest::collection::vec(proptest::bool::weighted(0.6), 60 * 40),
            min_area in 1u32..30,
            ratio in 0.3f64..1.0,
            max_box_area in 1u32..400,
        ) {
            let m: Vec<u8> = bits[..w * h].iter().map(|&b| b as u8).collect();
            let cfg = RectangleFill { enabled: true, min_area, min_fill_ratio: ratio, max_box_area };
            let want = fill_rectangles_reference(w, h, &m, &cfg).unwrap();
            let mut got = m.clone();
            fill_rectangles(w, h, &mut got, &cfg, &mut ComponentsWorkspace::new(), &mut Components::default()).unwrap();
            prop_assert_eq!(got, want);
        }
    }
}
