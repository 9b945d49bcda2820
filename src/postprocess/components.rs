//! 8-connected component labelling with statistics, and the area filter built on it.
//!
//! The paper removes brick components smaller than an area threshold, then does the same on the
//! inverted mask to fill small holes (paper-method.md, step 4), using OpenCV's
//! `connectedComponentsWithStats` with 8-connectivity. The reference set fixes the semantics
//! (`shared/reference/README.md`, "OpenCV details"): a component is removed when
//! `area < A`, so one of exactly `A` pixels stays; hole filling uses 8-connectivity on the
//! inverse too (not the 4-connected dual), and a hole that touches the image border is filled
//! like any other. Label numbers depend on the algorithm, so results are compared by label
//! count, sorted areas and canonical statistics (components ordered by their first pixel in
//! raster order), which [`Components::canonical`] gives.
//!
//! **Algorithm (fast path).** Two passes over 2x2 blocks with union-find, the block idea of
//! Grana, Borghesani & Cucchiara, "Optimized block-based connected components labeling with
//! decision trees", IEEE TIP 19(6) 2010. Any foreground pixels inside one 2x2 block touch each
//! other under 8-connectivity, so a block needs one label; scanning blocks in raster order, block
//! X (pixels `o p / s t`) joins
//! - the upper-left block P when `o` and the pixel diagonally above-left of `o` are set,
//! - the upper block Q when `o` or `p` is set and one of the two pixels above them is set,
//! - the upper-right block R when `p` and the pixel diagonally above-right of `p` are set,
//! - the left block S when `o` or `s` is set and one of the two pixels left of them is set.
//!
//! Equivalences live in a union-find array whose roots are always the smallest label of their
//! set, so one forward sweep flattens them into consecutive final labels. This implementation
//! evaluates those four conditions directly instead of Grana's optimised decision tree (which
//! only reorders the same pixel tests to read fewer of them). Block areas are summed per label
//! in the first pass, so the area filter never writes a per-pixel label image: its second pass
//! only visits blocks. The input is first copied into a zero-bordered 0/1 buffer so that no
//! pixel read needs a bounds test.
//!
//! **Reference.** [`label_components_reference`] is a breadth-first flood fill; property tests
//! check that both give the same partition and the same statistics.

use std::collections::VecDeque;

use super::{PostprocessError, check_binary, check_len};

/// Statistics of one component, as OpenCV's `CC_STAT_*` plus the centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ComponentStats {
    /// Leftmost column.
    pub left: u32,
    /// Topmost row.
    pub top: u32,
    /// Bounding-box width and height.
    pub width: u32,
    pub height: u32,
    /// Pixel count.
    pub area: u32,
    /// Mean column and row of the component's pixels.
    pub centroid_x: f64,
    pub centroid_y: f64,
    /// Raster index (`y * width + x`) of the component's first pixel in row-major order; the key
    /// of the canonical order.
    pub first_pixel: usize,
}

/// A labelling: `labels[y * width + x]` is 0 for pixels outside every component and `l >= 1`
/// otherwise; `stats[l - 1]` describes component `l`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Components {
    pub labels: Vec<u32>,
    pub stats: Vec<ComponentStats>,
}

impl Components {
    /// Number of components (OpenCV's returned label count is this plus one, for label 0).
    pub fn count(&self) -> usize {
        self.stats.len()
    }

    /// The statistics in canonical order: by first pixel in raster order.
    pub fn canonical(&self) -> Vec<ComponentStats> {
        let mut s = self.stats.clone();
        s.sort_by_key(|c| c.first_pixel);
        s
    }

    /// Areas sorted descending.
    pub fn sorted_areas(&self) -> Vec<u32> {
        let mut a: Vec<u32> = self.stats.iter().map(|c| c.area).collect();
        a.sort_unstable_by(|x, y| y.cmp(x));
        a
    }
}

/// What an area filter did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FilterReport {
    /// Components of the filtered class before filtering.
    pub components: usize,
    /// Components removed (islands) or filled (holes).
    pub changed_components: usize,
    /// Pixels that changed value.
    pub changed_pixels: usize,
}

/// Which class is the "foreground" being labelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Pixels that are non-zero (bricks).
    Brick,
    /// Pixels that are zero (mortar): labelling the inverted mask.
    Mortar,
}

/// Reusable buffers for labelling. Grows to the largest image seen; after that the area filters
/// allocate nothing. ([`ComponentsWorkspace::label`] grows its [`Components`] output the same way.)
#[derive(Debug, Default, Clone)]
pub struct ComponentsWorkspace {
    /// Zero-bordered 0/1 copy of the target class: one row above, one below, one column left
    /// and two right of the image.
    pad: Vec<u8>,
    pad_w: usize,
    pad_h: usize,
    /// Provisional label of each 2x2 block (0 = no target pixel).
    blocks: Vec<u32>,
    /// Union-find parents of provisional labels (index 0 unused).
    parent: Vec<u32>,
    /// Pixel count per provisional label, then per final label.
    area: Vec<u32>,
    comp_area: Vec<u32>,
    /// Per final label in [`ComponentsWorkspace::label`]: max x, max y, sum x, sum y.
    extra: Vec<(u32, u32, u64, u64)>,
}

impl ComponentsWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Removes brick components (8-connected) with fewer than `min_area` pixels, in place.
    pub fn remove_small_islands(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
        min_area: u32,
    ) -> Result<FilterReport, PostprocessError> {
        self.area_filter(width, height, mask, min_area, Target::Brick)
    }

    /// Fills mortar components (8-connected, border-touching ones included) with fewer than
    /// `min_area` pixels, in place.
    pub fn fill_small_holes(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
        min_area: u32,
    ) -> Result<FilterReport, PostprocessError> {
        self.area_filter(width, height, mask, min_area, Target::Mortar)
    }

    /// Labels the 8-connected components of `target` in the 0/1 `mask`, with statistics.
    pub fn label(
        &mut self,
        width: usize,
        height: usize,
        mask: &[u8],
        target: Target,
        out: &mut Components,
    ) -> Result<(), PostprocessError> {
        check_binary("labelling input", width, height, mask)?;
        self.fill_pad(width, height, mask, target);
        let n = self.first_pass(width, height);
        let finals = self.flatten(n);
        out.labels.clear();
        out.labels.resize(width * height, 0);
        out.stats.clear();
        out.stats.resize(
            finals,
            ComponentStats {
                left: u32::MAX,
                top: u32::MAX,
                width: 0,
                height: 0,
                area: 0,
                centroid_x: 0.0,
                centroid_y: 0.0,
                first_pixel: usize::MAX,
            },
        );
        // Per final label: max x, max y, sum x, sum y (sums in u64: 4096^2 * 4096 fits).
        let extra = &mut self.extra;
        extra.clear();
        extra.resize(finals, (0u32, 0u32, 0u64, 0u64));
        let bw = width.div_ceil(2);
        let pw = self.pad_w;
        for by in 0..height.div_ceil(2) {
            let y = 2 * by;
            let r1 = &self.pad[(y + 1) * pw..(y + 2) * pw];
            let r2 = &self.pad[(y + 2) * pw..(y + 3) * pw];
            for bx in 0..bw {
                let l = self.blocks[by * bw + bx];
                if l == 0 {
                    continue;
                }
                let f = self.parent[l as usize]; // final label after flatten
                let x = 2 * bx;
                // Pixels o p / s t of the block; outside the image they are padding (0).
                let (o, p, s2, t) = (r1[x + 1], r1[x + 2], r2[x + 1], r2[x + 2]);
                let i = y * width + x;
                for (set, j) in [(o, i), (p, i + 1), (s2, i + width), (t, i + width + 1)] {
                    if set != 0 {
                        out.labels[j] = f;
                    }
                }
                // The block's share of the statistics, then one update per block.
                let (left, right) = (if o | s2 != 0 { x } else { x + 1 }, if p | t != 0 { x + 1 } else { x });
                let (top, bottom) = (if o | p != 0 { y } else { y + 1 }, if s2 | t != 0 { y + 1 } else { y });
                let first = if o != 0 {
                    i
                } else if p != 0 {
                    i + 1
                } else if s2 != 0 {
                    i + width
                } else {
                    i + width + 1
                };
                let sx = (o + s2) as u64 * x as u64 + (p + t) as u64 * (x as u64 + 1);
                let sy = (o + p) as u64 * y as u64 + (s2 + t) as u64 * (y as u64 + 1);
                let st = &mut out.stats[f as usize - 1];
                let e = &mut extra[f as usize - 1];
                st.left = st.left.min(left as u32);
                st.top = st.top.min(top as u32);
                st.area += (o + p + s2 + t) as u32;
                st.first_pixel = st.first_pixel.min(first);
                e.0 = e.0.max(right as u32);
                e.1 = e.1.max(bottom as u32);
                e.2 += sx;
                e.3 += sy;
            }
        }
        for (s, e) in out.stats.iter_mut().zip(self.extra.iter()) {
            s.width = e.0 - s.left + 1;
            s.height = e.1 - s.top + 1;
            s.centroid_x = e.2 as f64 / s.area as f64;
            s.centroid_y = e.3 as f64 / s.area as f64;
        }
        Ok(())
    }

    fn area_filter(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
        min_area: u32,
        target: Target,
    ) -> Result<FilterReport, PostprocessError> {
        check_binary("area filter input", width, height, mask)?;
        Ok(self.area_filter_trusted(width, height, mask, min_area, target))
    }

    /// [`Self::area_filter`] on a mask the caller has already checked (size and 0/1 values).
    pub(crate) fn area_filter_trusted(
        &mut self,
        width: usize,
        height: usize,
        mask: &mut [u8],
        min_area: u32,
        target: Target,
    ) -> FilterReport {
        self.fill_pad(width, height, mask, target);
        let n = self.first_pass(width, height);
        let finals = self.flatten(n);
        // Component areas from the per-label block sums.
        self.comp_area.clear();
        self.comp_area.resize(finals + 1, 0);
        for l in 1..=n {
            self.comp_area[self.parent[l] as usize] += self.area[l];
        }
        let mut report = FilterReport { components: finals, ..FilterReport::default() };
        report.changed_components = self.comp_area[1..].iter().filter(|&&a| a < min_area).count();
        if report.changed_components == 0 {
            return report;
        }
        let new_value = match target {
            Target::Brick => 0,
            Target::Mortar => 1,
        };
        let bw = width.div_ceil(2);
        let pw = self.pad_w;
        for by in 0..height.div_ceil(2) {
            for bx in 0..bw {
                let l = self.blocks[by * bw + bx];
                if l == 0 || self.comp_area[self.parent[l as usize] as usize] >= min_area {
                    continue;
                }
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let (y, x) = (2 * by + dy, 2 * bx + dx);
                    if self.pad[(y + 1) * pw + x + 1] != 0 {
                        mask[y * width + x] = new_value;
                        report.changed_pixels += 1;
                    }
                }
            }
        }
        report
    }

    /// Copies the target class into the zero-bordered buffer.
    fn fill_pad(&mut self, width: usize, height: usize, mask: &[u8], target: Target) {
        let (pw, ph) = (width + 3, height + 2);
        if pw != self.pad_w || ph != self.pad_h {
            self.pad.clear();
            self.pad.resize(pw * ph, 0);
            self.pad_w = pw;
            self.pad_h = ph;
        }
        let flip = (target == Target::Mortar) as u8;
        for (y, row) in mask.chunks_exact(width).enumerate() {
            let dst = &mut self.pad[(y + 1) * pw + 1..(y + 1) * pw + 1 + width];
            for (d, &v) in dst.iter_mut().zip(row) {
                *d = v ^ flip; // v is 0 or 1 (checked by the caller)
            }
        }
    }

    /// First pass: provisional block labels, union-find equivalences, per-label pixel counts.
    /// Returns the number of provisional labels.
    fn first_pass(&mut self, width: usize, height: usize) -> usize {
        let (bw, bh) = (width.div_ceil(2), height.div_ceil(2));
        let pw = self.pad_w;
        self.blocks.clear();
        self.blocks.resize(bw * bh, 0);
        self.parent.clear();
        self.parent.push(0);
        self.area.clear();
        self.area.push(0);
        let pad = &self.pad;
        let parent = &mut self.parent;
        let blocks = &mut self.blocks;
        let area = &mut self.area;
        for by in 0..bh {
            // Padded rows: r0 = image row y - 1, r1 = row y, r2 = row y + 1.
            let y = 2 * by;
            let r0 = &pad[y * pw..(y + 1) * pw];
            let r1 = &pad[(y + 1) * pw..(y + 2) * pw];
            let r2 = &pad[(y + 2) * pw..(y + 3) * pw];
            for bx in 0..bw {
                let cx = 2 * bx + 1; // padded column of pixel o
                // One bounds check per row slice; the constant indices below need none.
                // a: the row above, from above-left of o to above-right of p;
                // b: left of o, o, p; c: left of s, s, t.
                let a = &r0[cx - 1..cx + 3];
                let b = &r1[cx - 1..cx + 2];
                let c = &r2[cx - 1..cx + 2];
                let (o, p, s, t) = (b[1], b[2], c[1], c[2]);
                let count = (o + p + s + t) as u32;
                if count == 0 {
                    continue;
                }
                let mut label = 0u32;
                let mut join = |other: u32, label: &mut u32| {
                    if *label == 0 {
                        *label = other;
                    } else if *label != other {
                        *label = union(parent, *label, other);
                    }
                };
                // S first: in a brick face the left block is the usual match.
                if (o | s) & (b[0] | c[0]) != 0 {
                    join(blocks[by * bw + bx - 1], &mut label);
                }
                if by > 0 {
                    let up = (by - 1) * bw + bx;
                    if (o | p) & (a[1] | a[2]) != 0 {
                        join(blocks[up], &mut label);
                    }
                    if o & a[0] != 0 {
                        join(blocks[up - 1], &mut label);
                    }
                    if p & a[3] != 0 {
                        join(blocks[up + 1], &mut label);
                    }
                }
                if label == 0 {
                    label = parent.len() as u32;
                    parent.push(label);
                    area.push(0);
                }
                blocks[by * bw + bx] = label;
                area[label as usize] += count;
            }
        }
        self.parent.len() - 1
    }

    /// See [`flatten`].
    fn flatten(&mut self, n: usize) -> usize {
        flatten(&mut self.parent[..=n])
    }
}

/// Flattens a union-find array (index 0 unused, roots the smallest label of their set) into
/// consecutive final labels, stored back in place (`parent[l]` = final label of `l`). Returns
/// the number of sets.
pub(crate) fn flatten(parent: &mut [u32]) -> usize {
    let mut next = 0u32;
    for l in 1..parent.len() {
        let p = parent[l] as usize;
        if p == l {
            next += 1;
            parent[l] = next;
        } else {
            // Roots are the smallest label of their set, so p < l is final already.
            parent[l] = parent[p];
        }
    }
    next as usize
}

/// Root of `l`, halving the path on the way.
pub(crate) fn find(parent: &mut [u32], mut l: u32) -> u32 {
    while parent[l as usize] != l {
        let gp = parent[parent[l as usize] as usize];
        parent[l as usize] = gp;
        l = gp;
    }
    l
}

/// Merges the sets of `a` and `b`; the smaller root becomes the root. Returns it.
pub(crate) fn union(parent: &mut [u32], a: u32, b: u32) -> u32 {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra < rb {
        parent[rb as usize] = ra;
        ra
    } else {
        parent[ra as usize] = rb;
        rb
    }
}

/// Plain labelling by breadth-first flood fill, labels in canonical order (by first pixel).
pub fn label_components_reference(
    width: usize,
    height: usize,
    mask: &[u8],
    target: Target,
) -> Result<Components, PostprocessError> {
    check_binary("labelling input", width, height, mask)?;
    let want = match target {
        Target::Brick => 1,
        Target::Mortar => 0,
    };
    let mut labels = vec![0u32; width * height];
    let mut stats = Vec::new();
    let mut queue = VecDeque::new();
    for start in 0..width * height {
        if mask[start] != want || labels[start] != 0 {
            continue;
        }
        let l = stats.len() as u32 + 1;
        labels[start] = l;
        queue.push_back(start);
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        let (mut area, mut sx, mut sy) = (0u32, 0u64, 0u64);
        while let Some(i) = queue.pop_front() {
            let (x, y) = (i % width, i / width);
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
            area += 1;
            sx += x as u64;
            sy += y as u64;
            for ny in y.saturating_sub(1)..=(y + 1).min(height - 1) {
                for nx in x.saturating_sub(1)..=(x + 1).min(width - 1) {
                    let j = ny * width + nx;
                    if mask[j] == want && labels[j] == 0 {
                        labels[j] = l;
                        queue.push_back(j);
                    }
                }
            }
        }
        stats.push(ComponentStats {
            left: x0 as u32,
            top: y0 as u32,
            width: (x1 - x0 + 1) as u32,
            height: (y1 - y0 + 1) as u32,
            area,
            centroid_x: sx as f64 / area as f64,
            centroid_y: sy as f64 / area as f64,
            first_pixel: start,
        });
    }
    Ok(Components { labels, stats })
}

/// Plain area filter on top of [`label_components_reference`]: pixels of `target` components
/// with `area < min_area` take the other class. Returns the filtered mask.
pub fn remove_small_components_reference(
    width: usize,
    height: usize,
    mask: &[u8],
    min_area: u32,
    target: Target,
) -> Result<Vec<u8>, PostprocessError> {
    let c = label_components_reference(width, height, mask, target)?;
    check_len("area filter input", mask.len(), width, height)?;
    let mut out = mask.to_vec();
    for (o, &l) in out.iter_mut().zip(&c.labels) {
        if l != 0 && c.stats[l as usize - 1].area < min_area {
            *o ^= 1;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn parse(rows: &[&str]) -> (usize, usize, Vec<u8>) {
        let w = rows[0].len();
        let v = rows.iter().flat_map(|r| r.bytes().map(|b| (b == b'#') as u8)).collect();
        (w, rows.len(), v)
    }

    #[test]
    fn diagonal_touch_is_one_component_and_stats_are_right() {
        let (w, h, m) = parse(&["#....", ".#...", "..#.#", "...#."]);
        let mut ws = ComponentsWorkspace::new();
        let mut c = Components::default();
        ws.label(w, h, &m, Target::Brick, &mut c).unwrap();
        assert_eq!(c.count(), 1);
        let s = c.stats[0];
        assert_eq!((s.left, s.top, s.width, s.height, s.area), (0, 0, 5, 4, 5));
        // x: 0+1+2+4+3 = 10, y: 0+1+2+2+3 = 8.
        assert_eq!((s.centroid_x, s.centroid_y), (2.0, 8.0 / 5.0));
        ws.label(w, h, &m, Target::Mortar, &mut c).unwrap();
        // 8-connected mortar crosses the diagonal brick line, e.g. between (1,0) and (0,1).
        assert_eq!(c.count(), 1, "{:?}", c.stats);
        assert_eq!(c.stats[0].area, 15);
    }

    #[test]
    fn area_filter_keeps_exactly_a() {
        // Islands of 3 and 4 pixels; A = 4 keeps the 4-pixel one.
        let (w, h, mut m) = parse(&["###....", ".......", "....##.", "....##."]);
        let mut ws = ComponentsWorkspace::new();
        let r = ws.remove_small_islands(w, h, &mut m, 4).unwrap();
        assert_eq!(r, FilterReport { components: 2, changed_components: 1, changed_pixels: 3 });
        assert_eq!(m, parse(&[".......", ".......", "....##.", "....##."]).2);
    }

    #[test]
    fn hole_filling_fills_border_holes_too() {
        let (w, h, mut m) = parse(&[".####", "#####", "##.##", "#####"]);
        let mut ws = ComponentsWorkspace::new();
        let r = ws.fill_small_holes(w, h, &mut m, 2).unwrap();
        assert_eq!(r.changed_components, 2);
        assert_eq!(m, vec![1; w * h]);
    }

    #[test]
    fn non_binary_is_an_error() {
        let mut m = vec![0u8, 1, 3, 0];
        let e = ComponentsWorkspace::new().remove_small_islands(2, 2, &mut m, 5).unwrap_err();
        assert!(matches!(e, PostprocessError::NonBinary { x: 0, y: 1, value: 3, .. }), "{e}");
    }

    fn mask_strategy() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
        (1usize..70, 1usize..50, prop_oneof![Just(0.2), Just(0.45), Just(0.6), Just(0.9)]).prop_flat_map(
            |(w, h, p)| {
                (Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(p), w * h))
                    .prop_map(|(w, h, v)| (w, h, v.into_iter().map(u8::from).collect()))
            },
        )
    }

    /// Two labellings describe the same partition iff the label maps are a bijection.
    fn same_partition(a: &[u32], b: &[u32]) -> bool {
        use std::collections::HashMap;
        let (mut ab, mut ba) = (HashMap::new(), HashMap::new());
        a.iter().zip(b).all(|(&x, &y)| {
            (x == 0) == (y == 0) && *ab.entry(x).or_insert(y) == y && *ba.entry(y).or_insert(x) == x
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn blocks_match_flood_fill((w, h, m) in mask_strategy(), a in 0u32..12) {
            let mut ws = ComponentsWorkspace::new();
            let mut fast = Components::default();
            for target in [Target::Brick, Target::Mortar] {
                ws.label(w, h, &m, target, &mut fast).unwrap();
                let slow = label_components_reference(w, h, &m, target).unwrap();
                prop_assert!(same_partition(&fast.labels, &slow.labels));
                prop_assert_eq!(fast.canonical(), slow.stats.clone());
                let want = remove_small_components_reference(w, h, &m, a, target).unwrap();
                let mut got = m.clone();
                match target {
                    Target::Brick => ws.remove_small_islands(w, h, &mut got, a).unwrap(),
                    Target::Mortar => ws.fill_small_holes(w, h, &mut got, a).unwrap(),
                };
                prop_assert_eq!(got, want);
            }
        }
    }
}
