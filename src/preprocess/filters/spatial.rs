//! Spatial edge-preserving filter (librealsense `src/proc/spatial-filter.h/.cpp`).
//!
//! A recursive 1-D exponential moving average run left->right, right->left, top->bottom and
//! bottom->top (one "iteration" = one horizontal and one vertical pass; `magnitude` iterations),
//! after Gastal & Oliveira's domain transform (SIGGRAPH 2011): a neighbour is blended in only when
//! it differs by less than `delta`, so real edges survive. librealsense has two code paths and
//! they are *not* the same algorithm; both are reproduced with their quirks:
//!
//! - **DISPARITY32 (`f32`)**, the path used in the recommended chain: a two-state machine per line
//!   ("valid" = the float's bits read as `i32` are `> 0`). In the valid state a valid sample `cur`
//!   with `|prev - cur| < delta` (`prev` = the previous *raw* sample) becomes
//!   `cur * alpha + state * (1 - alpha)`, else it re-seeds `state = cur`; an invalid sample
//!   switches to the invalid state, and the next valid one re-seeds. Hole filling (modes 1..5,
//!   radius 2, 4, 8, 16, 255) runs once after all iterations, left->right then right->left per row,
//!   filling at most `radius - 1` pixels of a run (`intertial_holes_fill`). Quirk kept: the
//!   right->left fill of a row's last pixel copies the *next row's first pixel* (librealsense reads
//!   past the row; on the last row it would read past the frame, which we skip).
//! - **Z16 (`u16`)**: left->right over pixels 1..w-2 only, blending when `1 <= |b - a| <= delta`
//!   and rounding `+0.5`; right->left with `a > 1` (a value of 1 counts as a hole) and
//!   `|b - a| <= delta`; hole filling inline in every horizontal pass; the top->bottom pass has
//!   **no validity test** (`|above - cur| < delta` alone), the bottom->top pass requires both
//!   values `>= 1`.
//!
//! Options (librealsense ranges): alpha 0.25..=1 (default 0.5), delta 1..=50 (default 20, raw
//! units of the frame), magnitude 1..=5 (default 2), holes_fill 0..=5 (default 0).
//!
//! Fast path ([`SpatialFilter::process_disparity`]): the float state machine rewritten as one
//! compare and select per sample (derivation at `FastKernel`), run over whole rows at a time
//! with per-column state vectors (so it vectorises); the horizontal pass runs that way on strips
//! of 16 rows copied transposed into a small tile (rows become the lanes; the tile stays in
//! cache, where [`SpatialFilter::process_disparity_transposed`], kept for comparison, transposes
//! the whole frame). The Z16 fast path interleaves eight rows in its horizontal pass and runs
//! its vertical pass with selects instead of branches. Both are also built for AVX2
//! (`#[target_feature]`, chosen at run time; no FMA, so the arithmetic is the same) and the
//! property tests run both builds.
//! [`SpatialFilter::process_disparity_reference`] is the plain state machine, line by line and
//! column by column as librealsense runs it, and [`SpatialFilter::process_z16_reference`] the
//! plain Z16 loops; property tests (with zeros, ones, negatives, NaN and signed zeros in the
//! input, all hole-filling modes) check each pair agrees bit for bit.

use serde::{Deserialize, Serialize};

use super::DepthSample;
use crate::preprocess::{PreprocessError, Result, check_len, check_range};

/// Spatial filter parameters, as librealsense's options.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpatialParams {
    /// FILTER_SMOOTH_ALPHA, weight of the current pixel, 0.25..=1.
    pub alpha: f32,
    /// FILTER_SMOOTH_DELTA, edge threshold in raw units of the frame, 1..=50.
    pub delta: u8,
    /// FILTER_MAGNITUDE, number of iterations, 1..=5.
    pub magnitude: u8,
    /// HOLES_FILL, 0 = off, 1..=4 = radius 2^mode, 5 = radius 255.
    #[serde(default)]
    pub holes_fill: u8,
}

impl SpatialParams {
    /// librealsense's defaults (spatial-filter.cpp): 0.5, 20, 2, 0.
    pub const LIBREALSENSE_DEFAULT: SpatialParams =
        SpatialParams { alpha: 0.5, delta: 20, magnitude: 2, holes_fill: 0 };
    /// The paper author's settings: 0.7, 10, 2, 0.
    pub const AUTHOR: SpatialParams = SpatialParams { alpha: 0.7, delta: 10, magnitude: 2, holes_fill: 0 };

    /// Checks every option against librealsense's range.
    pub fn validate(&self) -> Result<()> {
        check_range("spatial alpha", f64::from(self.alpha), 0.25, 1.0)?;
        check_range("spatial delta", f64::from(self.delta), 1.0, 50.0)?;
        check_range("spatial magnitude", f64::from(self.magnitude), 1.0, 5.0)?;
        check_range("spatial holes_fill", f64::from(self.holes_fill), 0.0, 5.0)
    }

    /// The hole-filling radius of `holes_fill` (spatial-filter.cpp `on_set`).
    pub fn holes_radius(&self) -> usize {
        match self.holes_fill {
            0 => 0,
            5 => 255,
            m => 1 << m,
        }
    }
}

/// The spatial filter, with scratch rows for the float vertical pass.
#[derive(Debug, Clone)]
pub struct SpatialFilter {
    params: SpatialParams,
    cols: ColumnState,
    /// The frame transposed, for the horizontal pass of the fast path.
    transposed: Vec<f32>,
}

/// The branch-free form of the float recursion, used by the fast path.
///
/// Reading the state machine of `LineState::step` case by case: the next "valid" flag is always
/// the validity of `cur`; `prev` is always `cur` afterwards (it is only read in the valid state,
/// which `cur` then decides); `state` matters only while valid, and is the blend when
/// `valid && cur valid && |prev - cur| < delta`, else `cur`; and the pixel is rewritten with that
/// same value (rewriting `cur` itself leaves its bits unchanged). So one step is a compare and a
/// select, without branches, and independent lines can be interleaved.
#[derive(Debug, Clone, Copy)]
struct FastKernel {
    alpha: f32,
    oma: f32,
    delta: f32,
}

impl FastKernel {
    fn new(alpha: f32, delta: f32) -> Self {
        FastKernel { alpha, oma: 1.0f32 - alpha, delta }
    }

    #[inline(always)]
    fn step(&self, cur: f32, state: &mut f32, prev: &mut f32, valid: &mut bool) -> f32 {
        let cv = fp_valid(cur);
        let d = *prev - cur;
        let take = *valid & cv & (d < self.delta) & (d > -self.delta);
        let f = cur * self.alpha + *state * self.oma;
        let s = if take { f } else { cur };
        *state = s;
        *prev = cur;
        *valid = cv;
        s
    }
}

/// Per-column state of the vertical pass, structure of arrays so a row is one straight loop.
#[derive(Debug, Clone, Default)]
struct ColumnState {
    state: Vec<f32>,
    prev: Vec<f32>,
    valid: Vec<bool>,
}

impl ColumnState {
    fn resize(&mut self, width: usize) {
        self.state.resize(width, 0.0);
        self.prev.resize(width, 0.0);
        self.valid.resize(width, false);
    }

    #[inline(always)]
    fn seed(&mut self, row: &[f32]) {
        self.state.copy_from_slice(row);
        self.prev.copy_from_slice(row);
        for (v, &x) in self.valid.iter_mut().zip(row) {
            *v = fp_valid(x);
        }
    }

    #[inline(always)]
    fn step_row(&mut self, row: &mut [f32], k: &FastKernel) {
        let it =
            row.iter_mut().zip(self.state.iter_mut()).zip(self.prev.iter_mut()).zip(self.valid.iter_mut());
        for (((px, st), pv), vl) in it {
            *px = k.step(*px, st, pv, vl);
        }
    }
}

/// Rows per strip of the fast horizontal pass: 16 lanes are two AVX2 vectors per step, two
/// independent recursions to hide the multiply-add latency; the tile (16 x width floats, 54 KB
/// at 848) stays in the L1/L2 cache.
const STRIP: usize = 16;

/// Per-lane state of the horizontal pass over a strip's tile.
#[derive(Clone, Copy)]
struct Lanes {
    state: [f32; STRIP],
    prev: [f32; STRIP],
    valid: [bool; STRIP],
}

impl Lanes {
    #[inline(always)]
    fn seed(col: &[f32; STRIP]) -> Self {
        Lanes { state: *col, prev: *col, valid: col.map(fp_valid) }
    }

    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // four arrays in step, by lane
    fn step(&mut self, col: &mut [f32; STRIP], k: &FastKernel) {
        for j in 0..STRIP {
            col[j] = k.step(col[j], &mut self.state[j], &mut self.prev[j], &mut self.valid[j]);
        }
    }
}

/// Both passes of every iteration, strips for the horizontal one (see `process_disparity`).
#[inline(always)]
fn disparity_passes(f: &mut SpatialFilter, data: &mut [f32], width: usize, height: usize, k: &FastKernel) {
    for _ in 0..f.params.magnitude {
        let tile = &mut f.transposed[..STRIP * width];
        for r0 in (0..height).step_by(STRIP) {
            let n = STRIP.min(height - r0);
            let strip = &mut data[r0 * width..(r0 + n) * width];
            // Lanes past the frame's last row (n < STRIP) hold zeros and are not written back.
            if n < STRIP {
                tile.fill(0.0);
            }
            for (j, row) in strip.chunks_exact(width).enumerate() {
                for (u, &v) in row.iter().enumerate() {
                    tile[u * STRIP + j] = v;
                }
            }
            let (cols, _) = tile.as_chunks_mut::<STRIP>();
            let mut lanes = Lanes::seed(&cols[0]);
            for col in cols[1..].iter_mut() {
                lanes.step(col, k);
            }
            let mut lanes = Lanes::seed(&cols[width - 1]);
            for col in cols[..width - 1].iter_mut().rev() {
                lanes.step(col, k);
            }
            for (j, row) in strip.chunks_exact_mut(width).enumerate() {
                for (u, v) in row.iter_mut().enumerate() {
                    *v = tile[u * STRIP + j];
                }
            }
        }
        // Top to bottom, all columns at once.
        f.cols.seed(&data[..width]);
        for v in 1..height {
            f.cols.step_row(&mut data[v * width..(v + 1) * width], k);
        }
        // Bottom to top.
        f.cols.seed(&data[(height - 1) * width..]);
        for v in (0..height - 1).rev() {
            f.cols.step_row(&mut data[v * width..(v + 1) * width], k);
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn disparity_passes_avx2(
    f: &mut SpatialFilter,
    data: &mut [f32],
    width: usize,
    height: usize,
    k: &FastKernel,
) {
    disparity_passes(f, data, width, height, k);
}

/// Transposes `src` (`width x height`, row-major) into `dst` (`height x width`), in 16x16 blocks.
fn transpose<T: Copy>(src: &[T], width: usize, height: usize, dst: &mut [T]) {
    const B: usize = 16;
    for y0 in (0..height).step_by(B) {
        for x0 in (0..width).step_by(B) {
            for y in y0..(y0 + B).min(height) {
                for x in x0..(x0 + B).min(width) {
                    dst[x * height + y] = src[y * width + x];
                }
            }
        }
    }
}

/// Rows processed together by the Z16 fast path: enough independent chains to hide the latency
/// of the multiply-add recursion.
const INTERLEAVE: usize = 8;

/// Per-line state of the float recursion.
#[derive(Debug, Clone, Copy, Default)]
struct LineState {
    state: f32,
    prev: f32,
    valid: bool,
}

#[inline(always)]
fn fp_valid(x: f32) -> bool {
    (x.to_bits() as i32) > 0
}

impl LineState {
    #[inline(always)]
    fn seed(x: f32) -> Self {
        LineState { state: x, prev: x, valid: fp_valid(x) }
    }

    /// One sample of the float recursion; returns the value to write, if any.
    #[inline(always)]
    fn step(&mut self, cur: f32, alpha: f32, one_minus_alpha: f32, delta: f32) -> Option<f32> {
        if self.valid {
            if fp_valid(cur) {
                let d = self.prev - cur;
                self.prev = cur;
                if d < delta && d > -delta {
                    let f = cur * alpha + self.state * one_minus_alpha;
                    self.state = f;
                    return Some(f);
                }
                self.state = cur;
            } else {
                self.prev = cur;
                self.valid = false;
            }
        } else if fp_valid(cur) {
            self.prev = cur;
            self.state = cur;
            self.valid = true;
        }
        None
    }
}

fn check_frame(what: &'static str, len: usize, width: usize, height: usize) -> Result<()> {
    if width < 2 || height < 2 {
        return Err(PreprocessError::Dimensions { what, width, height, reason: "at least 2x2 needed" });
    }
    check_len(what, len, width, height, 1)
}

impl SpatialFilter {
    /// A filter with validated parameters.
    pub fn new(params: SpatialParams) -> Result<Self> {
        params.validate()?;
        Ok(SpatialFilter { params, cols: ColumnState::default(), transposed: Vec::new() })
    }

    /// Its parameters.
    pub fn params(&self) -> SpatialParams {
        self.params
    }

    /// Filters a Z16 frame in place (fast path: the horizontal pass branch-free, eight rows
    /// interleaved; the vertical pass is row-major in librealsense already).
    pub fn process_z16(&mut self, data: &mut [u16], width: usize, height: usize) -> Result<()> {
        check_frame("spatial z16 frame", data.len(), width, height)?;
        let k = Z16Kernel::new(self.params.alpha, self.params.delta, self.params.holes_radius());
        #[cfg(target_arch = "x86_64")]
        if crate::preprocess::has_avx2() {
            for _ in 0..self.params.magnitude {
                z16_horizontal_fast(data, width, &k);
                // SAFETY: the CPU has AVX2 (checked just above).
                unsafe { z16_vertical_avx2(data, width, height, &k) };
            }
            return Ok(());
        }
        for _ in 0..self.params.magnitude {
            z16_horizontal_fast(data, width, &k);
            z16_vertical_fast(data, width, height, &k);
        }
        Ok(())
    }

    /// The plain version of [`Self::process_z16`]: librealsense's loops, one row at a time.
    pub fn process_z16_reference(&self, data: &mut [u16], width: usize, height: usize) -> Result<()> {
        check_frame("spatial z16 frame", data.len(), width, height)?;
        let alpha = self.params.alpha;
        let delta = u16::from(self.params.delta);
        let radius = self.params.holes_radius();
        for _ in 0..self.params.magnitude {
            for row in data.chunks_exact_mut(width) {
                z16_row(row, alpha, delta, radius);
            }
            z16_vertical(data, width, height, alpha, delta);
        }
        Ok(())
    }

    /// Filters a DISPARITY32 frame in place (fast path: branch-free step over whole rows; the
    /// horizontal pass on strips of [`STRIP`] rows transposed into a small tile, so that the
    /// rows of a strip are the lanes of one vector loop; AVX2 where the CPU has it).
    pub fn process_disparity(&mut self, data: &mut [f32], width: usize, height: usize) -> Result<()> {
        check_frame("spatial disparity frame", data.len(), width, height)?;
        let k = FastKernel::new(self.params.alpha, f32::from(self.params.delta));
        self.transposed.resize(STRIP * width, 0.0);
        self.cols.resize(width);
        #[cfg(target_arch = "x86_64")]
        if crate::preprocess::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked just above).
            unsafe { disparity_passes_avx2(self, data, width, height, &k) };
            fp_holes_fill(data, width, self.params.holes_radius());
            return Ok(());
        }
        disparity_passes(self, data, width, height, &k);
        fp_holes_fill(data, width, self.params.holes_radius());
        Ok(())
    }

    /// [`Self::process_disparity`] with the whole-frame transposes of the first fast path (kept
    /// for the benchmark and the property test; the same results).
    pub fn process_disparity_transposed(
        &mut self,
        data: &mut [f32],
        width: usize,
        height: usize,
    ) -> Result<()> {
        check_frame("spatial disparity frame", data.len(), width, height)?;
        let k = FastKernel::new(self.params.alpha, f32::from(self.params.delta));
        self.transposed.resize(data.len(), 0.0);
        for _ in 0..self.params.magnitude {
            // Horizontal: on the transposed frame, rows become columns, so the pass is the
            // same whole-row loop as the vertical one.
            transpose(data, width, height, &mut self.transposed);
            self.cols.resize(height);
            let t = &mut self.transposed;
            self.cols.seed(&t[..height]);
            for u in 1..width {
                self.cols.step_row(&mut t[u * height..(u + 1) * height], &k);
            }
            self.cols.seed(&t[(width - 1) * height..]);
            for u in (0..width - 1).rev() {
                self.cols.step_row(&mut t[u * height..(u + 1) * height], &k);
            }
            transpose(&self.transposed, height, width, data);
            self.cols.resize(width);
            // Top to bottom, all columns at once.
            self.cols.seed(&data[..width]);
            for v in 1..height {
                self.cols.step_row(&mut data[v * width..(v + 1) * width], &k);
            }
            // Bottom to top.
            self.cols.seed(&data[(height - 1) * width..]);
            for v in (0..height - 1).rev() {
                self.cols.step_row(&mut data[v * width..(v + 1) * width], &k);
            }
        }
        fp_holes_fill(data, width, self.params.holes_radius());
        Ok(())
    }

    /// The plain version of [`Self::process_disparity`]: each column in turn, as librealsense.
    pub fn process_disparity_reference(&self, data: &mut [f32], width: usize, height: usize) -> Result<()> {
        check_frame("spatial disparity frame", data.len(), width, height)?;
        let (alpha, delta) = (self.params.alpha, f32::from(self.params.delta));
        let oma = 1.0f32 - alpha;
        for _ in 0..self.params.magnitude {
            fp_horizontal(data, width, alpha, oma, delta);
            for u in 0..width {
                let mut s = LineState::seed(data[u]);
                for v in 1..height {
                    let i = v * width + u;
                    if let Some(f) = s.step(data[i], alpha, oma, delta) {
                        data[i] = f;
                    }
                }
                let mut s = LineState::seed(data[(height - 1) * width + u]);
                for v in (0..height - 1).rev() {
                    let i = v * width + u;
                    if let Some(f) = s.step(data[i], alpha, oma, delta) {
                        data[i] = f;
                    }
                }
            }
        }
        fp_holes_fill(data, width, self.params.holes_radius());
        Ok(())
    }
}

/// `recursive_filter_horizontal_fp`: every row left->right, then right->left.
fn fp_horizontal(data: &mut [f32], width: usize, alpha: f32, oma: f32, delta: f32) {
    for row in data.chunks_exact_mut(width) {
        let mut s = LineState::seed(row[0]);
        for px in row[1..].iter_mut() {
            if let Some(f) = s.step(*px, alpha, oma, delta) {
                *px = f;
            }
        }
        let mut s = LineState::seed(row[width - 1]);
        for px in row[..width - 1].iter_mut().rev() {
            if let Some(f) = s.step(*px, alpha, oma, delta) {
                *px = f;
            }
        }
    }
}

/// `intertial_holes_fill` of the float path (radius 0 = off).
fn fp_holes_fill(data: &mut [f32], width: usize, radius: usize) {
    if radius == 0 {
        return;
    }
    let height = data.len() / width;
    for j in 0..height {
        let base = j * width;
        let mut cur_fill = 0usize;
        for i in 1..width {
            if data[base + i].is_empty_bits() {
                cur_fill += 1;
                if cur_fill < radius {
                    data[base + i] = data[base + i - 1];
                }
            } else {
                cur_fill = 0;
            }
        }
        cur_fill = 0;
        for i in (1..width).rev() {
            let p = base + i;
            if data[p].is_empty_bits() {
                cur_fill += 1;
                // librealsense reads data[p + 1] even at the row's end (the next row's first
                // pixel); past the frame's end there is nothing to read, so nothing is filled.
                if cur_fill < radius && p + 1 < data.len() {
                    data[p] = data[p + 1];
                }
            } else {
                cur_fill = 0;
            }
        }
    }
}

/// `recursive_filter_horizontal<uint16_t>` on one row.
fn z16_row(row: &mut [u16], alpha: f32, delta: u16, radius: usize) {
    let w = row.len();
    let oma = 1.0f32 - alpha;
    // Left to right over pixels 1..=w-2.
    let mut val0 = row[0];
    let mut cur_fill = 0usize;
    for px in row[1..w - 1].iter_mut() {
        let mut val1 = *px;
        if val0 >= 1 {
            if val1 >= 1 {
                cur_fill = 0;
                let diff = val1.abs_diff(val0);
                if diff >= 1 && diff <= delta {
                    let f = f32::from(val1) * alpha + f32::from(val0) * oma;
                    val1 = (f + 0.5f32) as u16;
                    *px = val1;
                }
            } else if radius != 0 {
                cur_fill += 1;
                if cur_fill < radius {
                    val1 = val0;
                    *px = val1;
                }
            }
        }
        val0 = val1;
    }
    // Right to left over pixels w-2..=0.
    let mut val1 = row[w - 1];
    cur_fill = 0;
    for px in row[..w - 1].iter_mut().rev() {
        let mut val0 = *px;
        if val1 >= 1 {
            if val0 > 1 {
                cur_fill = 0;
                let diff = val1.abs_diff(val0);
                if diff <= delta {
                    let f = f32::from(val0) * alpha + f32::from(val1) * oma;
                    val0 = (f + 0.5f32) as u16;
                    *px = val0;
                }
            } else if radius != 0 {
                cur_fill += 1;
                if cur_fill < radius {
                    val0 = val1;
                    *px = val0;
                }
            }
        }
        val1 = val0;
    }
}

/// Branch-free form of the Z16 horizontal recursion (both directions), for the fast path.
///
/// Left->right, per sample with `a` the previous output and `b` the input: blend when `a >= 1`,
/// `b >= 1` and `1 <= |b - a| <= delta`; otherwise, when `a >= 1`, `b == 0` and holes filling is
/// on, count the run and copy `a` while the run is shorter than the radius; the run counter
/// restarts only at a valid pair. Right->left the same with `a > 1` for the new sample and no
/// lower bound on the difference. Every branch of `z16_row` becomes a select.
#[derive(Debug, Clone, Copy)]
struct Z16Kernel {
    alpha: f32,
    oma: f32,
    delta: u16,
    radius: usize,
}

impl Z16Kernel {
    fn new(alpha: f32, delta: u8, radius: usize) -> Self {
        Z16Kernel { alpha, oma: 1.0f32 - alpha, delta: u16::from(delta), radius }
    }

    /// Left->right: `prev` is the previous output, `cur` the input; returns the output.
    #[inline(always)]
    fn step_lr(&self, prev: u16, cur: u16, fill: &mut usize) -> u16 {
        let (pok, cok) = (prev >= 1, cur >= 1);
        let diff = cur.abs_diff(prev);
        let blend = pok & cok & (diff >= 1) & (diff <= self.delta);
        let f = (f32::from(cur) * self.alpha + f32::from(prev) * self.oma + 0.5f32) as u16;
        let try_fill = pok & !cok & (self.radius != 0);
        let counted = *fill + 1;
        *fill = if pok & cok {
            0
        } else if try_fill {
            counted
        } else {
            *fill
        };
        let do_fill = try_fill & (counted < self.radius);
        if blend {
            f
        } else if do_fill {
            prev
        } else {
            cur
        }
    }

    /// Right->left: `prev` is the output to the right, `cur` the input.
    #[inline(always)]
    fn step_rl(&self, prev: u16, cur: u16, fill: &mut usize) -> u16 {
        let (pok, cok) = (prev >= 1, cur > 1);
        let blend = pok & cok & (prev.abs_diff(cur) <= self.delta);
        let f = (f32::from(cur) * self.alpha + f32::from(prev) * self.oma + 0.5f32) as u16;
        let try_fill = pok & !cok & (self.radius != 0);
        let counted = *fill + 1;
        *fill = if pok & cok {
            0
        } else if try_fill {
            counted
        } else {
            *fill
        };
        let do_fill = try_fill & (counted < self.radius);
        if blend {
            f
        } else if do_fill {
            prev
        } else {
            cur
        }
    }
}

/// The Z16 horizontal pass, `INTERLEAVE` rows at a time.
fn z16_horizontal_fast(data: &mut [u16], width: usize, k: &Z16Kernel) {
    let height = data.len() / width;
    let mut r0 = 0;
    while r0 < height {
        let n = INTERLEAVE.min(height - r0);
        let block = &mut data[r0 * width..(r0 + n) * width];
        let mut prev = [0u16; INTERLEAVE];
        let mut fill = [0usize; INTERLEAVE];
        for j in 0..n {
            prev[j] = block[j * width];
        }
        for u in 1..width - 1 {
            for j in 0..n {
                let px = &mut block[j * width + u];
                let out = k.step_lr(prev[j], *px, &mut fill[j]);
                *px = out;
                prev[j] = out;
            }
        }
        for j in 0..n {
            prev[j] = block[j * width + width - 1];
            fill[j] = 0;
        }
        for u in (0..width - 1).rev() {
            for j in 0..n {
                let px = &mut block[j * width + u];
                let out = k.step_rl(prev[j], *px, &mut fill[j]);
                *px = out;
                prev[j] = out;
            }
        }
        r0 += n;
    }
}

/// `f as u16` (Rust's saturating cast: NaN and negatives to 0, 65536 and above to 65535, else
/// truncation) for every `f`, in a form that vectorises: clamping to 0..=65535 first and
/// truncating gives the same value in each of those cases.
#[inline(always)]
#[allow(clippy::manual_clamp)] // `clamp` keeps NaN, which the conversion must not see
fn round_u16(f: f32) -> u16 {
    // SAFETY: the clamp puts `f` (NaN included: `max` ignores it) in i32's range.
    unsafe { f.max(0.0).min(65535.0).to_int_unchecked::<i32>() as u16 }
}

/// [`z16_vertical`] with its branches as selects, so each row pass vectorises.
#[inline(always)]
fn z16_vertical_fast(data: &mut [u16], width: usize, height: usize, k: &Z16Kernel) {
    for v in 1..height {
        let (above, rest) = data[(v - 1) * width..].split_at_mut(width);
        for (im0, imw) in above.iter().zip(rest[..width].iter_mut()) {
            let f = round_u16(f32::from(*imw) * k.alpha + f32::from(*im0) * k.oma + 0.5f32);
            *imw = if im0.abs_diff(*imw) < k.delta { f } else { *imw };
        }
    }
    for v in (0..height - 1).rev() {
        let (cur, below) = data[v * width..].split_at_mut(width);
        for (im0, imw) in cur.iter_mut().zip(below[..width].iter()) {
            let f = round_u16(f32::from(*im0) * k.alpha + f32::from(*imw) * k.oma + 0.5f32);
            let take = (*im0 >= 1) & (*imw >= 1) & (im0.abs_diff(*imw) < k.delta);
            *im0 = if take { f } else { *im0 };
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn z16_vertical_avx2(data: &mut [u16], width: usize, height: usize, k: &Z16Kernel) {
    z16_vertical_fast(data, width, height, k);
}

/// `recursive_filter_vertical<uint16_t>`: row-major already in librealsense.
fn z16_vertical(data: &mut [u16], width: usize, height: usize, alpha: f32, delta: u16) {
    let oma = 1.0f32 - alpha;
    // Top to bottom: no validity test.
    for v in 1..height {
        let (above, rest) = data[(v - 1) * width..].split_at_mut(width);
        for (im0, imw) in above.iter().zip(rest[..width].iter_mut()) {
            if im0.abs_diff(*imw) < delta {
                let f = f32::from(*imw) * alpha + f32::from(*im0) * oma;
                *imw = (f + 0.5f32) as u16;
            }
        }
    }
    // Bottom to top: both values valid.
    for v in (0..height - 1).rev() {
        let (cur, below) = data[v * width..].split_at_mut(width);
        for (im0, imw) in cur.iter_mut().zip(below[..width].iter()) {
            if *im0 >= 1 && *imw >= 1 && im0.abs_diff(*imw) < delta {
                let f = f32::from(*im0) * alpha + f32::from(*imw) * oma;
                *im0 = (f + 0.5f32) as u16;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn validates_ranges() {
        assert!(SpatialFilter::new(SpatialParams { alpha: 0.2, ..SpatialParams::AUTHOR }).is_err());
        assert!(SpatialFilter::new(SpatialParams { delta: 51, ..SpatialParams::AUTHOR }).is_err());
        assert!(SpatialFilter::new(SpatialParams { magnitude: 0, ..SpatialParams::AUTHOR }).is_err());
        assert!(SpatialFilter::new(SpatialParams { holes_fill: 6, ..SpatialParams::AUTHOR }).is_err());
        let mut f = SpatialFilter::new(SpatialParams::AUTHOR).unwrap();
        assert!(f.process_z16(&mut [0u16; 5], 5, 1).is_err());
        assert!(f.process_disparity(&mut [0f32; 5], 2, 2).is_err());
    }

    #[test]
    fn edge_is_preserved_and_flat_noise_smoothed() {
        let mut f = SpatialFilter::new(SpatialParams::LIBREALSENSE_DEFAULT).unwrap();
        let w = 8;
        let mut d: Vec<u16> =
            (0..w * 4).map(|i| if i % w < 4 { 1000 + (i % 2) as u16 * 6 } else { 1500 }).collect();
        f.process_z16(&mut d, w, 4).unwrap();
        for r in 0..4 {
            assert!(d[r * w..r * w + 4].iter().all(|&v| (1000..=1006).contains(&v)));
            assert!(d[r * w + 4..r * w + 8].iter().all(|&v| v == 1500));
        }
    }

    fn frame() -> impl Strategy<Value = (usize, usize, Vec<f32>)> {
        (2usize..21, 2usize..40).prop_flat_map(|(w, h)| {
            let px = prop_oneof![
                6 => 3000.0f32..3100.0,
                2 => Just(0.0f32),
                1 => Just(-5.0f32),
                1 => Just(-0.0f32),
                1 => Just(f32::NAN),
                1 => Just(f32::from_bits(1)),
                2 => 2000.0f32..4000.0,
            ];
            (Just(w), Just(h), proptest::collection::vec(px, w * h))
        })
    }

    fn z16_frame() -> impl Strategy<Value = (usize, usize, Vec<u16>)> {
        (2usize..21, 2usize..12).prop_flat_map(|(w, h)| {
            let px = prop_oneof![6 => 1780u16..1800, 2 => Just(0u16), 1 => Just(1u16), 1 => Just(2u16), 2 => any::<u16>()];
            (Just(w), Just(h), proptest::collection::vec(px, w * h))
        })
    }

    proptest! {
        #[test]
        fn z16_fast_equals_reference((w, h, data) in z16_frame(), alpha in 0.25f32..1.0,
                                     delta in 1u8..=50, magnitude in 1u8..=5, holes in 0u8..=5) {
            let p = SpatialParams { alpha, delta, magnitude, holes_fill: holes };
            let mut f = SpatialFilter::new(p).unwrap();
            let mut a = data.clone();
            let mut b = data.clone();
            let mut c = data;
            f.process_z16(&mut a, w, h).unwrap();
            f.process_z16_reference(&mut b, w, h).unwrap();
            prop_assert_eq!(&a, &b);
            // The portable build of the fast path too.
            let k = Z16Kernel::new(alpha, delta, p.holes_radius());
            for _ in 0..magnitude {
                z16_horizontal_fast(&mut c, w, &k);
                z16_vertical_fast(&mut c, w, h, &k);
            }
            prop_assert_eq!(c, b);
        }

        #[test]
        fn fast_vertical_equals_reference((w, h, data) in frame(), alpha in 0.25f32..1.0,
                                          delta in 1u8..=50, magnitude in 1u8..=5, holes in 0u8..=5) {
            let p = SpatialParams { alpha, delta, magnitude, holes_fill: holes };
            let mut f = SpatialFilter::new(p).unwrap();
            let mut a = data.clone();
            let mut b = data.clone();
            let mut c = data.clone();
            f.process_disparity(&mut a, w, h).unwrap();
            f.process_disparity_reference(&mut b, w, h).unwrap();
            f.process_disparity_transposed(&mut c, w, h).unwrap();
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<u32>>();
            prop_assert_eq!(bits(&a), bits(&b));
            prop_assert_eq!(bits(&c), bits(&b));
            // The portable build of the strips (no AVX2) too.
            let mut d = data;
            f.cols.resize(w);
            f.transposed.resize(STRIP * w, 0.0);
            let k = FastKernel::new(alpha, f32::from(delta));
            disparity_passes(&mut f, &mut d, w, h, &k);
            fp_holes_fill(&mut d, w, p.holes_radius());
            prop_assert_eq!(bits(&d), bits(&b));
        }
    }
}
