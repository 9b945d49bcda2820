//! Area filters on bit-packed rows by run-based labelling: the fast path of the post-processing
//! step.
//!
//! Algorithm: the run-based two-scan labelling of He, Chao & Suzuki, "A run-based two-scan
//! labeling algorithm", IEEE TIP 17(5) 2008. Each row is cut into runs of the target class
//! (found with `trailing_zeros` on the packed `u64` words that [`super::morphology`] produces);
//! a run joins every run of the row above that it touches under 8-connectivity, i.e. runs
//! `[s1, e1)` and `[s2, e2)` (end exclusive) on consecutive rows connect iff `s1 <= e2` and
//! `s2 <= e1`. Equivalences are kept in a union-find array whose roots are the smallest label,
//! as in [`super::components`], and a run's length is added to its label's area. A filtered
//! component is then erased run by run with word-wide bit operations.
//!
//! Why a second labeller: a cleaned brick mask has a few long runs per row (a brick face is
//! ~230 px wide), so there are some 10-50x fewer runs than 2x2 blocks, and the step never has to
//! leave the packed form between closing, island removal and hole filling. The 2x2-block labeller
//! stays for full labelling with per-pixel labels and statistics. Both are compared with the
//! flood-fill reference by property tests, and the step with OpenCV's outputs.

use super::components::{FilterReport, Target, flatten, union};
use super::morphology::{last_word_mask, pack_into, unpack_into};
use super::{PostprocessError, check_binary};

/// Reusable buffers for the run-based filter.
#[derive(Debug, Default, Clone)]
pub struct RunWorkspace {
    /// All runs, row after row: (start, end) with end exclusive.
    runs: Vec<(u32, u32)>,
    /// `row_start[y]..row_start[y + 1]` are row y's runs.
    row_start: Vec<u32>,
    /// Provisional label per run.
    labels: Vec<u32>,
    parent: Vec<u32>,
    area: Vec<u32>,
    comp_area: Vec<u32>,
    /// Packed copy for [`RunWorkspace::filter`].
    bits: Vec<u64>,
}

impl RunWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Removes `target` components (8-connected) with fewer than `min_area` pixels from the 0/1
    /// `mask`, in place: the same result as
    /// [`ComponentsWorkspace::remove_small_islands`](super::ComponentsWorkspace::remove_small_islands)
    /// and [`ComponentsWorkspace::fill_small_holes`](super::ComponentsWorkspace::fill_small_holes).
    pub fn filter(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
        min_area: u32,
        target: Target,
    ) -> Result<FilterReport, PostprocessError> {
        check_binary("area filter input", width, height, mask)?;
        let mut bits = std::mem::take(&mut self.bits);
        bits.resize(width.div_ceil(64) * height, 0);
        pack_into(width, mask, &mut bits);
        let report = self.filter_packed(&mut bits, width, height, min_area, target);
        unpack_into(width, &bits, mask);
        self.bits = bits;
        Ok(report)
    }

    /// Removes `target` components with fewer than `min_area` pixels from the packed image
    /// `bits` (`words_per_row` words per row, padding bits past `width` are 0), in place.
    pub(crate) fn filter_packed(
        &mut self,
        bits: &mut [u64],
        width: usize,
        height: usize,
        min_area: u32,
        target: Target,
    ) -> FilterReport {
        let wpr = width.div_ceil(64);
        let invert = target == Target::Mortar;
        self.runs.clear();
        self.row_start.clear();
        for row in bits.chunks_exact(wpr).take(height) {
            self.row_start.push(self.runs.len() as u32);
            extract_runs(row, width, invert, &mut self.runs);
        }
        self.row_start.push(self.runs.len() as u32);

        // First scan: provisional labels and equivalences.
        self.labels.clear();
        self.labels.resize(self.runs.len(), 0);
        self.parent.clear();
        self.parent.push(0);
        self.area.clear();
        self.area.push(0);
        for y in 0..height {
            let (cur0, cur1) = (self.row_start[y] as usize, self.row_start[y + 1] as usize);
            let (mut j, prev1) = if y > 0 { (self.row_start[y - 1] as usize, cur0) } else { (0, 0) };
            for r in cur0..cur1 {
                let (s2, e2) = self.runs[r];
                // Skip runs of the row above that end before this one can touch them.
                while j < prev1 && self.runs[j].1 < s2 {
                    j += 1;
                }
                let mut label = 0u32;
                let mut k = j;
                while k < prev1 && self.runs[k].0 <= e2 {
                    let other = self.labels[k];
                    label = if label == 0 {
                        other
                    } else if label == other {
                        label
                    } else {
                        union(&mut self.parent, label, other)
                    };
                    k += 1;
                }
                if label == 0 {
                    label = self.parent.len() as u32;
                    self.parent.push(label);
                    self.area.push(0);
                }
                self.labels[r] = label;
                self.area[label as usize] += e2 - s2;
            }
        }

        // Flatten to final labels (roots are the smallest label of their set).
        let n = self.parent.len() - 1;
        let finals = flatten(&mut self.parent) as u32;
        self.comp_area.clear();
        self.comp_area.resize(finals as usize + 1, 0);
        for l in 1..=n {
            self.comp_area[self.parent[l] as usize] += self.area[l];
        }
        let mut report = FilterReport { components: finals as usize, ..FilterReport::default() };
        report.changed_components = self.comp_area[1..].iter().filter(|&&a| a < min_area).count();
        if report.changed_components == 0 {
            return report;
        }

        // Second scan: erase the small components' runs.
        for y in 0..height {
            let row = &mut bits[y * wpr..(y + 1) * wpr];
            for r in self.row_start[y] as usize..self.row_start[y + 1] as usize {
                let f = self.parent[self.labels[r] as usize] as usize;
                if self.comp_area[f] < min_area {
                    let (s, e) = self.runs[r];
                    flip_range(row, s as usize, e as usize);
                    report.changed_pixels += (e - s) as usize;
                }
            }
        }
        report
    }
}

/// Appends the runs of set bits (of cleared bits if `invert`) of one packed row.
fn extract_runs(row: &[u64], width: usize, invert: bool, out: &mut Vec<(u32, u32)>) {
    let n = row.len();
    let last = last_word_mask(width);
    let word = |k: usize| {
        let w = if invert { !row[k] } else { row[k] };
        if k == n - 1 { w & last } else { w }
    };
    let mut k = 0;
    let mut w = word(0);
    loop {
        // Next set bit: the start of a run.
        while w == 0 {
            k += 1;
            if k == n {
                return;
            }
            w = word(k);
        }
        let start = 64 * k + w.trailing_zeros() as usize;
        // Next clear bit at or after it: the end. Bits past `width` are clear, so a run ends
        // at `width` at the latest (or at the last word's end when width is a multiple of 64).
        let mut z = !w & (u64::MAX << (start - 64 * k));
        while z == 0 {
            k += 1;
            if k == n {
                out.push((start as u32, width as u32));
                return;
            }
            w = word(k);
            z = !w;
        }
        let end_bit = z.trailing_zeros() as usize;
        out.push((start as u32, (64 * k + end_bit) as u32));
        // Drop the bits of this run from the current word.
        w &= u64::MAX << end_bit;
    }
}

/// Flips bits `s..e` of a packed row (all of the same value, so this sets or clears them).
fn flip_range(row: &mut [u64], s: usize, e: usize) {
    let (ks, ke) = (s / 64, (e - 1) / 64);
    for (k, w) in row.iter_mut().enumerate().take(ke + 1).skip(ks) {
        let lo = if k == ks { s % 64 } else { 0 };
        let hi = if k == ke { (e - 1) % 64 + 1 } else { 64 };
        let m = if hi - lo == 64 { u64::MAX } else { ((1u64 << (hi - lo)) - 1) << lo };
        *w ^= m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::postprocess::components::remove_small_components_reference;
    use crate::postprocess::morphology::{pack_rows, unpack_rows};
    use proptest::prelude::*;

    #[test]
    fn runs_across_word_boundaries() {
        // Width 130: a run 60..70 crosses word 0/1, a run 120..130 ends at the image edge.
        let w = 130;
        let mut px = vec![0u8; w];
        px[60..70].fill(1);
        px[120..130].fill(1);
        px[0] = 1;
        let bits = pack_rows(w, 1, &px);
        let mut runs = Vec::new();
        extract_runs(&bits, w, false, &mut runs);
        assert_eq!(runs, vec![(0, 1), (60, 70), (120, 130)]);
        runs.clear();
        extract_runs(&bits, w, true, &mut runs);
        assert_eq!(runs, vec![(1, 60), (70, 120)]);
        // Width 128 (a multiple of 64), all set: one run to the end.
        let bits = pack_rows(128, 1, &[1u8; 128]);
        runs.clear();
        extract_runs(&bits, 128, false, &mut runs);
        assert_eq!(runs, vec![(0, 128)]);
    }

    #[test]
    fn flip_range_spans_words() {
        let mut row = vec![0u64; 3];
        flip_range(&mut row, 60, 130);
        let px = unpack_rows(192, 1, &row);
        assert!(px.iter().enumerate().all(|(i, &v)| v == ((60..130).contains(&i)) as u8));
        flip_range(&mut row, 0, 192);
        flip_range(&mut row, 0, 192);
        flip_range(&mut row, 64, 128);
        assert_eq!(row, vec![0xf000_0000_0000_0000, 0, 0x3]);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn runs_match_flood_fill(
            (w, h) in (1usize..140, 1usize..30),
            p in prop_oneof![Just(0.2), Just(0.5), Just(0.85)],
            seed in proptest::collection::vec(any::<u64>(), 140 * 30 / 64 + 1),
            a in 0u32..15,
        ) {
            // Pixel i is set when a hash of (seed, i) falls under p.
            let m: Vec<u8> = (0..w * h)
                .map(|i| {
                    let x = seed[i / 64].rotate_left((i % 64) as u32).wrapping_mul(0x9e37_79b9_7f4a_7c15);
                    ((x >> 11) as f64 / (1u64 << 53) as f64) < p
                })
                .map(u8::from)
                .collect();
            let mut ws = RunWorkspace::new();
            for target in [Target::Brick, Target::Mortar] {
                let want = remove_small_components_reference(w, h, &m, a, target).unwrap();
                let mut bits = pack_rows(w, h, &m);
                ws.filter_packed(&mut bits, w, h, a, target);
                prop_assert_eq!(unpack_rows(w, h, &bits), want.clone());
                let mut bytes = m.clone();
                ws.filter(w, h, &mut bytes, a, target).unwrap();
                prop_assert_eq!(bytes, want);
            }
        }
    }
}
