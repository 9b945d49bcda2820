//! Binary morphology (dilation, erosion, closing) matching OpenCV's `morphologyEx` bit for bit.
//!
//! The paper closes each classifier's mask (dilate, then erode) to shut small gaps inside bricks
//! (paper-method.md, pipeline step 4). The reference set `shared/reference/opencv_mask` was made
//! with `cv2.morphologyEx(mask, MORPH_CLOSE, K)` and all defaults, which fixes the semantics here:
//!
//! - **Structuring elements** are built as OpenCV 5.1's `getStructuringElement` builds them:
//!   `Rect` is all ones, `Cross` is the centre row and column, and `Ellipse` of size `k` has, in
//!   row `i`, the columns `c - dx ..= c + dx` with `r = c = k / 2`, `dy = i - r` and
//!   `dx = round(c * sqrt((r^2 - dy^2) / r^2))` (round half to even, like OpenCV's
//!   `saturate_cast<int>`). That gives the 3x3 cross, `00100/11111x3/00100` at 5x5 and
//!   `0001000/0111110/1111111x3/0111110/0001000` at 7x7 documented in the reference README.
//! - **Anchor** at the centre, one iteration.
//! - **Border**: `BORDER_CONSTANT` with `morphologyDefaultBorderValue()`, which is neutral: pixels
//!   outside the image count as 0 for the dilation and as the maximum for the erosion. So a
//!   closing never erodes at the border (README, "OpenCV details").
//!
//! Every kernel here is point-symmetric about its anchor, so the reflection OpenCV's dilation
//! applies to the kernel does not change anything.
//!
//! **Fast path.** Each image row is packed into `u64` words (bit `x % 64` of word `x / 64`).
//! Each kernel row is one contiguous run of ones, so a dilation is: for every distinct run width,
//! OR together shifted copies of each packed row (horizontal), then OR the rows the kernel covers
//! (vertical). Erosion with the neutral border is the complement of the dilation of the
//! complement, with the complement's outside at 0; so one dilation routine serves both. At
//! 848x480 a row is 14 words, which makes closing cost a few tens of microseconds plus packing.
//! The plain per-pixel definition ([`dilate_reference`], [`erode_reference`],
//! [`close_reference`]) is compared with the fast path by property tests.

use serde::{Deserialize, Serialize};

use super::{PostprocessError, check_binary, check_len};

/// Shape of a structuring element, as OpenCV's `MORPH_RECT`, `MORPH_ELLIPSE` and `MORPH_CROSS`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelShape {
    Rect,
    Ellipse,
    Cross,
}

impl std::fmt::Display for KernelShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            KernelShape::Rect => "rect",
            KernelShape::Ellipse => "ellipse",
            KernelShape::Cross => "cross",
        })
    }
}

/// A square structuring element of odd size with its anchor at the centre.
///
/// Every row is one run of ones `[start, end)`, which the fast path relies on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StructuringElement {
    shape: KernelShape,
    size: usize,
    /// Per kernel row: the run of ones as column range `start..end`.
    rows: Vec<(usize, usize)>,
}

impl StructuringElement {
    /// Builds the element as `getStructuringElement(shape, (size, size))` does.
    ///
    /// Errors with [`PostprocessError::KernelSize`] for an even or zero size (an even kernel has
    /// no centre, so OpenCV would shift the anchor; brickseg refuses instead).
    pub fn new(shape: KernelShape, size: usize) -> Result<Self, PostprocessError> {
        if size == 0 || size.is_multiple_of(2) {
            return Err(PostprocessError::KernelSize { what: "structuring element", size });
        }
        let c = size / 2;
        let rows = (0..size)
            .map(|i| match shape {
                KernelShape::Rect => (0, size),
                KernelShape::Cross if i == c => (0, size),
                KernelShape::Cross => (c, c + 1),
                KernelShape::Ellipse => {
                    let r = c as f64;
                    let inv_r2 = if c == 0 { 0.0 } else { 1.0 / (r * r) };
                    let dy = i as f64 - r;
                    let dx = (r * ((r * r - dy * dy) * inv_r2).sqrt()).round_ties_even() as usize;
                    (c.saturating_sub(dx), (c + dx + 1).min(size))
                }
            })
            .collect();
        Ok(StructuringElement { shape, size, rows })
    }

    pub fn shape(&self) -> KernelShape {
        self.shape
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// The element as a row-major `size * size` matrix of 0/1, like OpenCV's.
    pub fn to_matrix(&self) -> Vec<u8> {
        let mut m = vec![0u8; self.size * self.size];
        for (i, &(a, b)) in self.rows.iter().enumerate() {
            m[i * self.size + a..i * self.size + b].fill(1);
        }
        m
    }

    /// Is kernel cell (row `i`, column `j`) set?
    fn contains(&self, i: usize, j: usize) -> bool {
        let (a, b) = self.rows[i];
        j >= a && j < b
    }
}

/// Dilation by the plain definition: `dst(x, y) = 1` iff some in-image pixel under the kernel
/// (anchored at `(x, y)`) is 1. Pixels outside the image count as 0.
pub fn dilate_reference(
    se: &StructuringElement,
    width: usize,
    height: usize,
    src: &[u8],
    dst: &mut [u8],
) -> Result<(), PostprocessError> {
    morph_reference(se, width, height, src, dst, false)
}

/// Erosion by the plain definition: `dst(x, y) = 1` iff every in-image pixel under the kernel is
/// 1. Pixels outside the image count as 1 (OpenCV's default border value for erosion).
pub fn erode_reference(
    se: &StructuringElement,
    width: usize,
    height: usize,
    src: &[u8],
    dst: &mut [u8],
) -> Result<(), PostprocessError> {
    morph_reference(se, width, height, src, dst, true)
}

/// Closing by the plain definitions: [`dilate_reference`] then [`erode_reference`].
pub fn close_reference(
    se: &StructuringElement,
    width: usize,
    height: usize,
    src: &[u8],
    dst: &mut [u8],
) -> Result<(), PostprocessError> {
    let mut tmp = vec![0u8; check_len("closing input", src.len(), width, height)?];
    dilate_reference(se, width, height, src, &mut tmp)?;
    erode_reference(se, width, height, &tmp, dst)
}

fn morph_reference(
    se: &StructuringElement,
    width: usize,
    height: usize,
    src: &[u8],
    dst: &mut [u8],
    erode: bool,
) -> Result<(), PostprocessError> {
    check_binary("morphology input", width, height, src)?;
    check_len("morphology output", dst.len(), width, height)?;
    let c = se.size / 2;
    for y in 0..height {
        for x in 0..width {
            // Erosion: all in-image pixels under the kernel are 1; dilation: any is 1.
            let mut acc = erode;
            for i in 0..se.size {
                for j in 0..se.size {
                    if !se.contains(i, j) {
                        continue;
                    }
                    let (yy, xx) =
                        (y as isize + i as isize - c as isize, x as isize + j as isize - c as isize);
                    if yy < 0 || xx < 0 || yy >= height as isize || xx >= width as isize {
                        continue;
                    }
                    let v = src[yy as usize * width + xx as usize] != 0;
                    if erode {
                        acc &= v;
                    } else {
                        acc |= v;
                    }
                }
            }
            dst[y * width + x] = acc as u8;
        }
    }
    Ok(())
}

/// Packing multiplier: for a `u64` whose eight bytes are each 0 or 1, `(v * PACK_MAGIC) >> 56`
/// has bit `i` equal to byte `i`. Term for byte `i` is `2^(56 - 7 i)`, which moves bit `8 i` to
/// bit `56 + i`; the other partial products land below bit 56 or above bit 63 without carrying
/// into bits 56..63 (checked exhaustively by `pack_magic_all_bytes`).
const PACK_MAGIC: u64 = 0x0102_0408_1020_4080;

/// `UNPACK_LUT[b]` has byte `i` equal to bit `i` of `b`.
const UNPACK_LUT: [u64; 256] = {
    let mut lut = [0u64; 256];
    let mut b = 0;
    while b < 256 {
        let mut v = 0u64;
        let mut i = 0;
        while i < 8 {
            if b & (1 << i) != 0 {
                v |= 1 << (8 * i);
            }
            i += 1;
        }
        lut[b] = v;
        b += 1;
    }
    lut
};

/// Reusable buffers for the bit-packed morphology. Grows to the largest image seen; after that
/// the operations allocate nothing.
#[derive(Debug, Default, Clone)]
pub struct MorphWorkspace {
    width: usize,
    height: usize,
    words_per_row: usize,
    a: Vec<u64>,
    b: Vec<u64>,
    /// One horizontally dilated image per distinct kernel run.
    spans: Vec<u64>,
    /// Per kernel row: index of its run in `spans`.
    row_span: Vec<usize>,
    /// Distinct runs as (left reach, right reach).
    span_reach: Vec<(usize, usize)>,
}

impl MorphWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Closing (dilate, then erode) of the 0/1 mask `src` into `dst`, bit-exact with OpenCV's
    /// `morphologyEx(MORPH_CLOSE)` with default border and anchor.
    pub fn close(
        &mut self,
        se: &StructuringElement,
        width: usize,
        height: usize,
        src: &[u8],
        dst: &mut [u8],
    ) -> Result<(), PostprocessError> {
        check_binary("closing input", width, height, src)?;
        check_len("closing output", dst.len(), width, height)?;
        self.pack(width, height, src);
        self.close_packed(se);
        self.unpack(dst);
        Ok(())
    }

    /// [`MorphWorkspace::close`] in place.
    pub fn close_in_place(
        &mut self,
        se: &StructuringElement,
        width: usize,
        height: usize,
        mask: &mut [u8],
    ) -> Result<(), PostprocessError> {
        check_binary("closing input", width, height, mask)?;
        self.close_in_place_trusted(se, width, height, mask);
        Ok(())
    }

    /// [`Self::close_in_place`] on a mask the caller has already checked (size and 0/1 values).
    pub(crate) fn close_in_place_trusted(
        &mut self,
        se: &StructuringElement,
        width: usize,
        height: usize,
        mask: &mut [u8],
    ) {
        self.pack(width, height, mask);
        self.close_packed(se);
        self.unpack(mask);
    }

    /// Dilation of the 0/1 mask `src` into `dst` (outside counts as 0).
    pub fn dilate(
        &mut self,
        se: &StructuringElement,
        width: usize,
        height: usize,
        src: &[u8],
        dst: &mut [u8],
    ) -> Result<(), PostprocessError> {
        check_binary("dilation input", width, height, src)?;
        check_len("dilation output", dst.len(), width, height)?;
        self.pack(width, height, src);
        self.dilate_a_into_b(se);
        std::mem::swap(&mut self.a, &mut self.b);
        self.unpack(dst);
        Ok(())
    }

    /// Erosion of the 0/1 mask `src` into `dst` (outside counts as 1).
    pub fn erode(
        &mut self,
        se: &StructuringElement,
        width: usize,
        height: usize,
        src: &[u8],
        dst: &mut [u8],
    ) -> Result<(), PostprocessError> {
        check_binary("erosion input", width, height, src)?;
        check_len("erosion output", dst.len(), width, height)?;
        self.pack(width, height, src);
        self.complement(false);
        self.dilate_a_into_b(se);
        self.complement(true);
        std::mem::swap(&mut self.a, &mut self.b);
        self.unpack(dst);
        Ok(())
    }

    fn close_packed(&mut self, se: &StructuringElement) {
        // a -> b: dilation. Then erosion of b = NOT dilate(NOT b).
        self.dilate_a_into_b(se);
        self.complement(true);
        std::mem::swap(&mut self.a, &mut self.b);
        self.dilate_a_into_b(se);
        self.complement(true);
        std::mem::swap(&mut self.a, &mut self.b);
    }

    /// Complements `b` (if `in_b`) or `a`, keeping the padding bits past `width` at 0.
    fn complement(&mut self, in_b: bool) {
        let buf = if in_b { &mut self.b } else { &mut self.a };
        let wpr = self.words_per_row;
        let last = last_word_mask(self.width);
        for row in buf.chunks_exact_mut(wpr) {
            for w in row.iter_mut() {
                *w = !*w;
            }
            row[wpr - 1] &= last;
        }
    }

    /// Packs a validated 0/1 mask into `a`, resizing the buffers for this image size.
    pub(crate) fn pack(&mut self, width: usize, height: usize, src: &[u8]) {
        let wpr = width.div_ceil(64);
        self.width = width;
        self.height = height;
        self.words_per_row = wpr;
        self.a.resize(wpr * height, 0);
        self.b.resize(wpr * height, 0);
        pack_into(width, src, &mut self.a);
    }

    /// Unpacks `a` into a 0/1 mask.
    pub(crate) fn unpack(&self, dst: &mut [u8]) {
        unpack_into(self.width, &self.a, dst);
    }

    /// The packed image `a` (after [`Self::pack`] or an operation), for stages that continue on
    /// the packed form.
    pub(crate) fn packed_mut(&mut self) -> &mut [u64] {
        &mut self.a
    }

    /// Closing of the packed image `a`, in place.
    pub(crate) fn close_packed_a(&mut self, se: &StructuringElement) {
        self.close_packed(se);
    }

    /// Dilates packed `a` into packed `b` with the element `se` (outside = 0).
    fn dilate_a_into_b(&mut self, se: &StructuringElement) {
        let (width, height, wpr) = (self.width, self.height, self.words_per_row);
        let c = se.size / 2;
        // Distinct runs of the kernel rows, as reaches left and right of the anchor column.
        self.span_reach.clear();
        self.row_span.clear();
        for &(s, e) in &se.rows {
            let reach = (c - s, e - 1 - c);
            let idx = match self.span_reach.iter().position(|&r| r == reach) {
                Some(i) => i,
                None => {
                    self.span_reach.push(reach);
                    self.span_reach.len() - 1
                }
            };
            self.row_span.push(idx);
        }
        let plane = wpr * height;
        self.spans.resize(plane * self.span_reach.len(), 0);
        let last = last_word_mask(width);
        // Horizontal pass: for each run, OR of the row shifted by every offset in the run.
        for (si, &(left, right)) in self.span_reach.iter().enumerate() {
            let out_plane = &mut self.spans[si * plane..(si + 1) * plane];
            for (src_row, out_row) in self.a.chunks_exact(wpr).zip(out_plane.chunks_exact_mut(wpr)) {
                out_row.copy_from_slice(src_row);
                for d in 1..=right {
                    or_shifted_right(src_row, out_row, d);
                }
                for d in 1..=left {
                    or_shifted_left(src_row, out_row, d);
                }
                out_row[wpr - 1] &= last;
            }
        }
        // Vertical pass: output row y is the OR over kernel rows i of run(i) at row y + i - c.
        for y in 0..height {
            let out = &mut self.b[y * wpr..(y + 1) * wpr];
            out.fill(0);
            let i_lo = c.saturating_sub(y);
            let i_hi = (height - 1 + c - y).min(se.size - 1);
            for i in i_lo..=i_hi {
                let sy = y + i - c;
                let si = self.row_span[i];
                let src = &self.spans[si * plane + sy * wpr..si * plane + (sy + 1) * wpr];
                for (o, &s) in out.iter_mut().zip(src) {
                    *o |= s;
                }
            }
        }
    }
}

/// Packs a 0/1 mask (row-major, `width` per row) into `bits`, `width.div_ceil(64)` words per
/// row, bit `x % 64` of word `x / 64`; padding bits are 0.
pub(crate) fn pack_into(width: usize, src: &[u8], bits: &mut [u64]) {
    let wpr = width.div_ceil(64);
    for (row_bits, row) in bits.chunks_exact_mut(wpr).zip(src.chunks_exact(width)) {
        for (k, word) in row_bits.iter_mut().enumerate() {
            let px = &row[k * 64..((k + 1) * 64).min(width)];
            let mut w = 0u64;
            let mut chunks = px.chunks_exact(8);
            let mut shift = 0;
            for c in &mut chunks {
                let v = u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]);
                w |= (v.wrapping_mul(PACK_MAGIC) >> 56) << shift;
                shift += 8;
            }
            for (i, &p) in chunks.remainder().iter().enumerate() {
                w |= (p as u64) << (shift + i);
            }
            *word = w;
        }
    }
}

/// Inverse of [`pack_into`].
pub(crate) fn unpack_into(width: usize, bits: &[u64], dst: &mut [u8]) {
    let wpr = width.div_ceil(64);
    for (row_bits, row) in bits.chunks_exact(wpr).zip(dst.chunks_exact_mut(width)) {
        for (k, &word) in row_bits.iter().enumerate() {
            let px = &mut row[k * 64..((k + 1) * 64).min(width)];
            let mut chunks = px.chunks_exact_mut(8);
            let mut shift = 0;
            for c in &mut chunks {
                c.copy_from_slice(&UNPACK_LUT[((word >> shift) & 0xff) as usize].to_le_bytes());
                shift += 8;
            }
            for (i, p) in chunks.into_remainder().iter_mut().enumerate() {
                *p = ((word >> (shift + i)) & 1) as u8;
            }
        }
    }
}

/// Packs into a new vector (tests).
#[cfg(test)]
pub(crate) fn pack_rows(width: usize, height: usize, src: &[u8]) -> Vec<u64> {
    let mut v = vec![0u64; width.div_ceil(64) * height];
    pack_into(width, src, &mut v);
    v
}

/// Unpacks into a new vector (tests).
#[cfg(test)]
pub(crate) fn unpack_rows(width: usize, height: usize, bits: &[u64]) -> Vec<u8> {
    let mut v = vec![0u8; width * height];
    unpack_into(width, bits, &mut v);
    v
}

/// Mask of the valid bits of a row's last word.
pub(crate) fn last_word_mask(width: usize) -> u64 {
    match width % 64 {
        0 => u64::MAX,
        r => (1u64 << r) - 1,
    }
}

/// `out |= src shifted so that bit x takes bit x + d` (d >= 1), zeros shifted in.
fn or_shifted_right(src: &[u64], out: &mut [u64], d: usize) {
    let (q, r) = (d / 64, d % 64);
    let n = src.len();
    for k in 0..n.saturating_sub(q) {
        let lo = src[k + q] >> r;
        let hi = if r != 0 && k + q + 1 < n { src[k + q + 1] << (64 - r) } else { 0 };
        out[k] |= lo | hi;
    }
}

/// `out |= src shifted so that bit x takes bit x - d` (d >= 1), zeros shifted in.
fn or_shifted_left(src: &[u64], out: &mut [u64], d: usize) {
    let (q, r) = (d / 64, d % 64);
    let n = src.len();
    for k in q..n {
        let hi = src[k - q] << r;
        let lo = if r != 0 && k > q { src[k - q - 1] >> (64 - r) } else { 0 };
        out[k] |= hi | lo;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn pack_magic_all_bytes() {
        for b in 0..=255u64 {
            let mut v = 0u64;
            for i in 0..8 {
                v |= ((b >> i) & 1) << (8 * i);
            }
            assert_eq!(v.wrapping_mul(PACK_MAGIC) >> 56, b, "pattern {b:08b}");
            assert_eq!(UNPACK_LUT[b as usize], v);
        }
    }

    #[test]
    fn kernels_match_opencv_documented_shapes() {
        let m = |s, k| StructuringElement::new(s, k).unwrap().to_matrix();
        assert_eq!(m(KernelShape::Ellipse, 3), vec![0, 1, 0, 1, 1, 1, 0, 1, 0]);
        #[rustfmt::skip]
        let e5 = vec![0,0,1,0,0, 1,1,1,1,1, 1,1,1,1,1, 1,1,1,1,1, 0,0,1,0,0];
        assert_eq!(m(KernelShape::Ellipse, 5), e5);
        #[rustfmt::skip]
        let e7 = vec![0,0,0,1,0,0,0, 0,1,1,1,1,1,0, 1,1,1,1,1,1,1, 1,1,1,1,1,1,1, 1,1,1,1,1,1,1,
                      0,1,1,1,1,1,0, 0,0,0,1,0,0,0];
        assert_eq!(m(KernelShape::Ellipse, 7), e7);
        assert_eq!(m(KernelShape::Cross, 3), vec![0, 1, 0, 1, 1, 1, 0, 1, 0]);
        assert_eq!(m(KernelShape::Rect, 3), vec![1; 9]);
        assert_eq!(m(KernelShape::Ellipse, 1), vec![1]);
    }

    #[test]
    fn even_and_zero_sizes_are_rejected() {
        for k in [0, 2, 4, 10] {
            assert_eq!(
                StructuringElement::new(KernelShape::Rect, k),
                Err(PostprocessError::KernelSize { what: "structuring element", size: k })
            );
        }
    }

    #[test]
    fn closing_does_not_erode_at_border_and_closes_gaps() {
        // A 1-px vertical gap at column 2 of an all-brick 6x4 image closes with a 3x3 rect,
        // and the border pixels stay 1 (outside is neutral for the erosion).
        let (w, h) = (6, 4);
        let mut src = vec![1u8; w * h];
        for y in 0..h {
            src[y * w + 2] = 0;
        }
        let se = StructuringElement::new(KernelShape::Rect, 3).unwrap();
        let mut dst = vec![9u8; w * h];
        MorphWorkspace::new().close(&se, w, h, &src, &mut dst).unwrap();
        assert_eq!(dst, vec![1u8; w * h]);
        let mut r = vec![9u8; w * h];
        close_reference(&se, w, h, &src, &mut r).unwrap();
        assert_eq!(r, dst);
    }

    #[test]
    fn non_binary_and_wrong_sizes_are_errors() {
        let se = StructuringElement::new(KernelShape::Rect, 3).unwrap();
        let mut ws = MorphWorkspace::new();
        let mut src = vec![0u8; 12];
        src[7] = 2;
        let mut dst = vec![0u8; 12];
        let e = ws.close(&se, 4, 3, &src, &mut dst).unwrap_err();
        assert!(matches!(e, PostprocessError::NonBinary { x: 3, y: 1, value: 2, .. }), "{e}");
        let e = ws.close(&se, 4, 3, &src[..11], &mut dst).unwrap_err();
        assert!(matches!(e, PostprocessError::BufferSize { len: 11, expected: 12, .. }), "{e}");
    }

    fn mask_strategy() -> impl Strategy<Value = (usize, usize, Vec<u8>)> {
        (1usize..150, 1usize..40, 0u8..4).prop_flat_map(|(w, h, density)| {
            // density picks how often a pixel is brick: 1/4 .. 4/4 of a coin, so both sparse
            // specks and near-solid masks with holes occur.
            let p = match density {
                0 => 0.1,
                1 => 0.5,
                2 => 0.8,
                _ => 0.95,
            };
            (Just(w), Just(h), proptest::collection::vec(proptest::bool::weighted(p), w * h))
                .prop_map(|(w, h, v)| (w, h, v.into_iter().map(u8::from).collect()))
        })
    }

    fn shape_strategy() -> impl Strategy<Value = KernelShape> {
        prop_oneof![Just(KernelShape::Rect), Just(KernelShape::Ellipse), Just(KernelShape::Cross)]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        #[test]
        fn packed_matches_reference(
            (w, h, src) in mask_strategy(),
            shape in shape_strategy(),
            half in 0usize..6,
            long in proptest::bool::weighted(0.05),
        ) {
            // Occasionally a kernel wider than one 64-bit word, to exercise multi-word shifts.
            let k = if long { 2 * (33 + half) + 1 } else { 2 * half + 1 };
            let se = StructuringElement::new(shape, k).unwrap();
            let mut ws = MorphWorkspace::new();
            let n = w * h;
            let (mut fast, mut slow) = (vec![0u8; n], vec![0u8; n]);
            ws.dilate(&se, w, h, &src, &mut fast).unwrap();
            dilate_reference(&se, w, h, &src, &mut slow).unwrap();
            prop_assert_eq!(&fast, &slow, "dilate");
            ws.erode(&se, w, h, &src, &mut fast).unwrap();
            erode_reference(&se, w, h, &src, &mut slow).unwrap();
            prop_assert_eq!(&fast, &slow, "erode");
            ws.close(&se, w, h, &src, &mut fast).unwrap();
            close_reference(&se, w, h, &src, &mut slow).unwrap();
            prop_assert_eq!(&fast, &slow, "close");
            let mut inplace = src.clone();
            ws.close_in_place(&se, w, h, &mut inplace).unwrap();
            prop_assert_eq!(&inplace, &slow, "close in place");
        }
    }
}
