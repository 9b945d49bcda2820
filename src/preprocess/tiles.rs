//! Image transformations: resize, crop, overlapping tiles and stitching (for the UNet).
//!
//! Conventions (OpenCV's, so tensors match what the paper's Python produced):
//! - **Nearest** (masks, depth): destination pixel `dx` reads source `floor(dx * sw / dw)`
//!   (`INTER_NEAREST`), in exact integer arithmetic.
//! - **Bilinear** (images): half-pixel centres, `sx = (dx + 0.5) * sw / dw - 0.5` clamped to the
//!   image (`INTER_LINEAR`), computed in `f32`, rounded to nearest for `u8`.
//! - **Tiles**: a [`TileGrid`] covers a `w x h` image with `tile x tile` windows that overlap by at
//!   least `overlap` pixels; the last window in each direction is shifted back to end at the image
//!   edge, so every tile is full size. Stitching gives each output pixel the value of the tile in
//!   which it is most interior (ownership changes half-way across each overlap), which discards
//!   the UNet's unreliable border predictions; `stitch(slice(x)) == x` always.
//!
//! All functions are generic over the pixel type and channel count (`ch` interleaved values per
//! pixel) and write into caller buffers.

use super::{PreprocessError, Result, check_len};

/// A rectangle in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: usize,
    pub y: usize,
    pub width: usize,
    pub height: usize,
}

fn nonzero(what: &'static str, width: usize, height: usize) -> Result<()> {
    if width == 0 || height == 0 {
        return Err(PreprocessError::Dimensions { what, width, height, reason: "empty" });
    }
    Ok(())
}

/// Nearest-neighbour resize of `src` (`sw x sh x ch`) into `dst` (`dw x dh x ch`).
pub fn resize_nearest<T: Copy>(
    src: &[T],
    (sw, sh): (usize, usize),
    dst: &mut [T],
    (dw, dh): (usize, usize),
    ch: usize,
) -> Result<()> {
    nonzero("resize source", sw, sh)?;
    nonzero("resize destination", dw, dh)?;
    check_len("resize source", src.len(), sw, sh, ch)?;
    check_len("resize destination", dst.len(), dw, dh, ch)?;
    for dy in 0..dh {
        let sy = dy * sh / dh;
        for dx in 0..dw {
            let sx = dx * sw / dw;
            let (s, d) = ((sy * sw + sx) * ch, (dy * dw + dx) * ch);
            dst[d..d + ch].copy_from_slice(&src[s..s + ch]);
        }
    }
    Ok(())
}

/// A value bilinear interpolation can work on.
pub trait Interpolate: Copy {
    fn to_f32(self) -> f32;
    fn from_f32(v: f32) -> Self;
}

impl Interpolate for u8 {
    fn to_f32(self) -> f32 {
        f32::from(self)
    }
    fn from_f32(v: f32) -> Self {
        (v + 0.5).clamp(0.0, 255.0) as u8
    }
}

impl Interpolate for f32 {
    fn to_f32(self) -> f32 {
        self
    }
    fn from_f32(v: f32) -> Self {
        v
    }
}

/// Source index pair and weight of the second for one destination coordinate.
fn taps(d: usize, s_len: usize, d_len: usize) -> (usize, usize, f32) {
    let scale = s_len as f32 / d_len as f32;
    let s = ((d as f32 + 0.5) * scale - 0.5).max(0.0);
    let i0 = (s.floor() as usize).min(s_len - 1);
    let i1 = (i0 + 1).min(s_len - 1);
    (i0, i1, s - i0 as f32)
}

/// Bilinear resize of `src` (`sw x sh x ch`) into `dst` (`dw x dh x ch`).
pub fn resize_bilinear<T: Interpolate>(
    src: &[T],
    (sw, sh): (usize, usize),
    dst: &mut [T],
    (dw, dh): (usize, usize),
    ch: usize,
) -> Result<()> {
    nonzero("resize source", sw, sh)?;
    nonzero("resize destination", dw, dh)?;
    check_len("resize source", src.len(), sw, sh, ch)?;
    check_len("resize destination", dst.len(), dw, dh, ch)?;
    for dy in 0..dh {
        let (y0, y1, fy) = taps(dy, sh, dh);
        for dx in 0..dw {
            let (x0, x1, fx) = taps(dx, sw, dw);
            for c in 0..ch {
                let p = |x: usize, y: usize| src[(y * sw + x) * ch + c].to_f32();
                let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * fx;
                let bot = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * fx;
                dst[(dy * dw + dx) * ch + c] = T::from_f32(top + (bot - top) * fy);
            }
        }
    }
    Ok(())
}

/// [`resize_bilinear`] for one fixed pair of sizes, as the UNet shrinks and enlarges every
/// frame: the taps are computed once, and each source row is interpolated along x once and
/// kept while destination rows use it (an x4 enlarge uses each row pair four times). The
/// arithmetic is `resize_bilinear`'s, operation for operation, so the output is the same to the
/// bit (a property test holds them equal).
#[derive(Debug, Clone)]
pub struct BilinearResizer {
    src: (usize, usize),
    dst: (usize, usize),
    ch: usize,
    xs: Vec<(usize, usize, f32)>,
    ys: Vec<(usize, usize, f32)>,
    /// Source rows interpolated along x (`dw x ch` each), and which source row each holds.
    rows: [Vec<f32>; 2],
    held: [Option<usize>; 2],
}

impl BilinearResizer {
    /// A resizer from `sw x sh` to `dw x dh`, `ch` interleaved channels.
    pub fn new((sw, sh): (usize, usize), (dw, dh): (usize, usize), ch: usize) -> Result<Self> {
        nonzero("resize source", sw, sh)?;
        nonzero("resize destination", dw, dh)?;
        if ch == 0 {
            return Err(PreprocessError::Dimensions {
                what: "resize channels",
                width: 0,
                height: 0,
                reason: "must be at least 1",
            });
        }
        Ok(BilinearResizer {
            src: (sw, sh),
            dst: (dw, dh),
            ch,
            xs: (0..dw).map(|d| taps(d, sw, dw)).collect(),
            ys: (0..dh).map(|d| taps(d, sh, dh)).collect(),
            rows: [vec![0.0; dw * ch], vec![0.0; dw * ch]],
            held: [None, None],
        })
    }

    /// Resize `src` into `dst`; both must have this resizer's sizes.
    pub fn resize<T: Interpolate>(&mut self, src: &[T], dst: &mut [T]) -> Result<()> {
        let ((sw, sh), (dw, dh), ch) = (self.src, self.dst, self.ch);
        check_len("resize source", src.len(), sw, sh, ch)?;
        check_len("resize destination", dst.len(), dw, dh, ch)?;
        // The rows cached by a previous call came from another image.
        self.held = [None, None];
        let line = |y: usize| &src[y * sw * ch..(y + 1) * sw * ch];
        for (dy, &(y0, y1, fy)) in self.ys.iter().enumerate() {
            // Slot 0 holds row y0, slot 1 row y1. Moving down, the last y1 is the next y0.
            if self.held[0] != Some(y0) {
                if self.held[1] == Some(y0) {
                    self.rows.swap(0, 1);
                    self.held.swap(0, 1);
                } else {
                    interpolate_row(line(y0), &self.xs, ch, &mut self.rows[0]);
                    self.held[0] = Some(y0);
                }
            }
            if self.held[1] != Some(y1) {
                interpolate_row(line(y1), &self.xs, ch, &mut self.rows[1]);
                self.held[1] = Some(y1);
            }
            let out = &mut dst[dy * dw * ch..(dy + 1) * dw * ch];
            for ((o, &top), &bot) in out.iter_mut().zip(&self.rows[0]).zip(&self.rows[1]) {
                *o = T::from_f32(top + (bot - top) * fy);
            }
        }
        Ok(())
    }
}

/// One source row interpolated along x at the destination's columns.
fn interpolate_row<T: Interpolate>(line: &[T], xs: &[(usize, usize, f32)], ch: usize, row: &mut [f32]) {
    for (dx, &(x0, x1, fx)) in xs.iter().enumerate() {
        for c in 0..ch {
            let a = line[x0 * ch + c].to_f32();
            let b = line[x1 * ch + c].to_f32();
            row[dx * ch + c] = a + (b - a) * fx;
        }
    }
}

/// Copies `rect` of `src` (`width x height x ch`) into `dst` (`rect.width x rect.height x ch`).
pub fn crop<T: Copy>(
    src: &[T],
    width: usize,
    height: usize,
    ch: usize,
    rect: Rect,
    dst: &mut [T],
) -> Result<()> {
    check_len("crop source", src.len(), width, height, ch)?;
    check_len("crop destination", dst.len(), rect.width, rect.height, ch)?;
    if rect.x + rect.width > width || rect.y + rect.height > height {
        return Err(PreprocessError::Dimensions {
            what: "crop rectangle",
            width: rect.x + rect.width,
            height: rect.y + rect.height,
            reason: "extends past the image",
        });
    }
    let row = rect.width * ch;
    for r in 0..rect.height {
        let s = ((rect.y + r) * width + rect.x) * ch;
        dst[r * row..(r + 1) * row].copy_from_slice(&src[s..s + row]);
    }
    Ok(())
}

/// Origins of tiles of `tile` along a side of `len` with at least `overlap` shared pixels.
fn origins(len: usize, tile: usize, overlap: usize) -> Vec<usize> {
    let step = tile - overlap;
    let mut v = vec![0];
    while v[v.len() - 1] + tile < len {
        let next = (v[v.len() - 1] + step).min(len - tile);
        v.push(next);
    }
    v
}

/// For each coordinate, the index of the tile that owns it (the one it is most interior in).
fn owners(len: usize, tile: usize, starts: &[usize]) -> Vec<usize> {
    let mut own = vec![0usize; len];
    for (p, o) in own.iter_mut().enumerate() {
        // The tile maximising the distance to its nearer border.
        let mut best = (0usize, i64::MIN);
        for (k, &s) in starts.iter().enumerate() {
            if p >= s && p < s + tile {
                let inner = (p - s).min(s + tile - 1 - p) as i64;
                if inner > best.1 {
                    best = (k, inner);
                }
            }
        }
        *o = best.0;
    }
    own
}

/// A grid of overlapping, full-size tiles over an image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TileGrid {
    width: usize,
    height: usize,
    tile: usize,
    xs: Vec<usize>,
    ys: Vec<usize>,
    own_x: Vec<usize>,
    own_y: Vec<usize>,
}

impl TileGrid {
    /// Tiles of `tile x tile` over `width x height`, overlapping by at least `overlap`.
    pub fn new(width: usize, height: usize, tile: usize, overlap: usize) -> Result<Self> {
        nonzero("tiled image", width, height)?;
        if tile == 0 || tile > width || tile > height {
            return Err(PreprocessError::OutOfRange {
                what: "tile size",
                value: tile as f64,
                min: 1.0,
                max: width.min(height) as f64,
            });
        }
        if overlap >= tile {
            return Err(PreprocessError::OutOfRange {
                what: "tile overlap",
                value: overlap as f64,
                min: 0.0,
                max: (tile - 1) as f64,
            });
        }
        let xs = origins(width, tile, overlap);
        let ys = origins(height, tile, overlap);
        let own_x = owners(width, tile, &xs);
        let own_y = owners(height, tile, &ys);
        Ok(TileGrid { width, height, tile, xs, ys, own_x, own_y })
    }

    /// Number of tiles.
    pub fn len(&self) -> usize {
        self.xs.len() * self.ys.len()
    }

    /// Whether there are no tiles (never, for a valid grid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The rectangle of tile `k` (row-major over the grid).
    pub fn rect(&self, k: usize) -> Rect {
        let (ty, tx) = (k / self.xs.len(), k % self.xs.len());
        Rect { x: self.xs[tx], y: self.ys[ty], width: self.tile, height: self.tile }
    }

    /// Copies every tile of `img` (`w x h x ch`) into `tiles` (`len() * tile * tile * ch`, tile-major).
    pub fn slice<T: Copy>(&self, img: &[T], ch: usize, tiles: &mut [T]) -> Result<()> {
        let per = self.tile * self.tile * ch;
        check_len("tiles buffer", tiles.len(), self.len(), per, 1)?;
        for (k, out) in tiles.chunks_exact_mut(per).enumerate() {
            crop(img, self.width, self.height, ch, self.rect(k), out)?;
        }
        Ok(())
    }

    /// Rebuilds the image from tiles, each pixel from the tile that owns it.
    pub fn stitch<T: Copy>(&self, tiles: &[T], ch: usize, img: &mut [T]) -> Result<()> {
        let per = self.tile * self.tile * ch;
        check_len("tiles buffer", tiles.len(), self.len(), per, 1)?;
        check_len("stitched image", img.len(), self.width, self.height, ch)?;
        for y in 0..self.height {
            let ty = self.own_y[y];
            let ly = y - self.ys[ty];
            for x in 0..self.width {
                let tx = self.own_x[x];
                let lx = x - self.xs[tx];
                let k = ty * self.xs.len() + tx;
                let s = k * per + (ly * self.tile + lx) * ch;
                let d = (y * self.width + x) * ch;
                img[d..d + ch].copy_from_slice(&tiles[s..s + ch]);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn nearest_and_bilinear_basics() {
        let src = [1u8, 2, 3, 4];
        let mut up = [0u8; 16];
        resize_nearest(&src, (2, 2), &mut up, (4, 4), 1).unwrap();
        assert_eq!(up, [1, 1, 2, 2, 1, 1, 2, 2, 3, 3, 4, 4, 3, 3, 4, 4]);
        let mut down = [0u8; 1];
        resize_bilinear(&src, (2, 2), &mut down, (1, 1), 1).unwrap();
        assert_eq!(down, [3]); // (1+2+3+4)/4 = 2.5 rounds to 3
        let flat = [7.5f32; 12];
        let mut out = [0f32; 35];
        resize_bilinear(&flat, (4, 3), &mut out, (7, 5), 1).unwrap();
        assert!(out.iter().all(|&v| v == 7.5));
        assert!(resize_nearest(&src, (2, 2), &mut up, (4, 3), 1).is_err());
        assert!(crop(&src, 2, 2, 1, Rect { x: 1, y: 0, width: 2, height: 1 }, &mut [0u8; 2]).is_err());
    }

    #[test]
    fn grid_shape() {
        let g = TileGrid::new(848, 480, 256, 32).unwrap();
        assert_eq!(g.len(), 4 * 2);
        assert_eq!(g.rect(3), Rect { x: 592, y: 0, width: 256, height: 256 });
        assert_eq!(g.rect(4).y, 224);
        assert!(TileGrid::new(100, 50, 64, 8).is_err());
        assert!(TileGrid::new(100, 100, 64, 64).is_err());
    }

    proptest! {
        #[test]
        fn stitch_of_slice_is_identity(w in 1usize..60, h in 1usize..60, tile_frac in 0.1f64..1.0,
                                       ov_frac in 0.0f64..0.9, ch in 1usize..4) {
            let tile = ((w.min(h) as f64 * tile_frac).ceil() as usize).max(1);
            let overlap = ((tile as f64 * ov_frac) as usize).min(tile - 1);
            let g = TileGrid::new(w, h, tile, overlap).unwrap();
            let img: Vec<u16> = (0..w * h * ch).map(|i| (i * 7919 % 65521) as u16).collect();
            let mut tiles = vec![0u16; g.len() * tile * tile * ch];
            g.slice(&img, ch, &mut tiles).unwrap();
            let mut back = vec![0u16; img.len()];
            g.stitch(&tiles, ch, &mut back).unwrap();
            prop_assert_eq!(back, img);
        }
    }
}
