//! Safety margin: grow the bricks (shrink the mortar) by a distance in millimetres.
//!
//! Calling brick "mortar" sends the mill into a brick (paper-method.md), so the controller can ask
//! for a margin: every mortar pixel within `margin_mm` of a brick edge becomes brick.
//!
//! **Millimetres to pixels.** By the pinhole model a length `L` on a fronto-parallel surface at
//! depth `z` spans `L * f / z` pixels, so the margin is `margin_mm * fx / z_mm` pixels across and
//! `margin_mm * fy / z_mm` pixels down ([`margin_radius_px`]). E.g. 1 mm at the paper's working
//! distance of ~180 mm with fx ~600 px is ~3.3 px. The wall is taken as locally fronto-parallel
//! (the reference scene tilts it by 5 degrees, which changes lengths by under 0.4 %).
//!
//! **Definition.** A brick pixel is an *edge* pixel when one of its 8 neighbours inside the image
//! is mortar. Mortar pixel `p` becomes brick when for some edge pixel `q`
//! `(dx * z_q / fx)^2 + (dy * z_q / fy)^2 <= margin_mm^2`, with `(dx, dy) = p - q` in pixels and
//! `z_q` the depth at `q` in millimetres: the distance on the wall, measured at the brick's depth
//! (the brick face is what the mill must not touch; mortar lies deeper). With
//! [`MarginDepth::Constant`] (e.g. the median wall depth) every `z_q` is that value. With
//! [`MarginDepth::PerPixel`] (Z16 depth aligned to the mask), an edge pixel without depth (0)
//! uses the median of the valid depths in the frame, and the report counts how many did.
//!
//! **Fast path vs reference.** [`grow_bricks`] paints each edge pixel's ellipse as row spans
//! (computed once per distinct depth);
//! [`grow_bricks_reference`] asks, for each mortar pixel, whether any edge pixel reaches it. Both
//! evaluate the same predicate, so they agree exactly (property test).

use super::morphology::{KernelShape, MorphWorkspace, StructuringElement};
use super::{PostprocessError, check_binary, check_len};
use crate::frame::Intrinsics;

/// Largest margin accepted: half the 54 mm height of a brick's visible face (paper-method.md).
/// A larger margin would grow neighbouring courses into each other across the bed joint.
pub const MAX_MARGIN_MM: f32 = 27.0;

/// Where the margin's depth comes from.
#[derive(Debug, Clone, Copy)]
pub enum MarginDepth<'a> {
    /// One distance for the whole wall, in millimetres.
    Constant { z_mm: f32 },
    /// Z16 depth aligned to the mask (same size), with micrometres per unit; 0 = no depth.
    PerPixel { depth: &'a [u16], depth_units_um: f32 },
}

/// What [`grow_bricks`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MarginReport {
    /// Mortar pixels turned into brick.
    pub grown_pixels: usize,
    /// Largest horizontal and vertical reach used, in pixels.
    pub max_radius_x_px: f64,
    pub max_radius_y_px: f64,
    /// Edge pixels that had no depth and used the frame's median.
    pub edge_pixels_without_depth: usize,
}

/// `margin_mm * focal_px / z_mm`: pixels spanned by `margin_mm` at depth `z_mm`.
pub fn margin_radius_px(margin_mm: f64, focal_px: f64, z_mm: f64) -> f64 {
    margin_mm * focal_px / z_mm
}

/// Median of the non-zero Z16 values, in millimetres; `None` if there are none.
pub fn median_depth_mm(depth: &[u16], depth_units_um: f32) -> Option<f64> {
    median_depth_mm_with(depth, depth_units_um, &mut Vec::new())
}

/// [`median_depth_mm`] with a caller's scratch buffer.
fn median_depth_mm_with(depth: &[u16], depth_units_um: f32, v: &mut Vec<u16>) -> Option<f64> {
    v.clear();
    v.extend(depth.iter().copied().filter(|&d| d != 0));
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable(mid);
    Some(*m as f64 * depth_units_um as f64 / 1000.0)
}

/// The margin's geometry, validated.
struct Geometry<'a> {
    m2: f64,
    fx: f64,
    fy: f64,
    margin: f64,
    /// Per-pixel depth in mm (None = constant `z_const`).
    depth: Option<(&'a [u16], f64)>,
    z_const: f64,
}

impl Geometry<'_> {
    /// Depth at pixel `i` in mm, and whether it was a fallback.
    fn z(&self, i: usize) -> (f64, bool) {
        match self.depth {
            Some((d, scale)) if d[i] != 0 => (d[i] as f64 * scale, false),
            Some(_) => (self.z_const, true),
            None => (self.z_const, false),
        }
    }

    /// Half-widths of the margin ellipse at depth `z`: `spans[dy]` is the largest `d` with
    /// `within(d, dy, z)`, for every `dy >= 0` with `within(0, dy, z)`. `within` is monotone in
    /// `|dx|` and `|dy|` (IEEE products, quotients and sums are monotone), so each row is one
    /// interval; the estimate from the real-valued ellipse is corrected by `within` itself, which
    /// keeps the result identical to testing every pixel.
    fn spans(&self, z: f64, spans: &mut Vec<u32>) {
        spans.clear();
        let rx = margin_radius_px(self.margin, self.fx, z);
        let mut dy = 0isize;
        while self.within(0, dy, z) {
            let ey = dy as f64 * z / self.fy;
            let est = ((self.m2 - ey * ey).max(0.0).sqrt() * self.fx / z).floor().min(rx.floor()) as isize;
            let mut d = est.max(0);
            while self.within(d + 1, dy, z) {
                d += 1;
            }
            while d > 0 && !self.within(d, dy, z) {
                d -= 1;
            }
            spans.push(d as u32);
            dy += 1;
        }
    }

    /// The margin predicate for offset (dx, dy) from an edge pixel at depth z.
    fn within(&self, dx: isize, dy: isize, z: f64) -> bool {
        let ex = dx as f64 * z / self.fx;
        let ey = dy as f64 * z / self.fy;
        ex * ex + ey * ey <= self.m2
    }
}

fn geometry<'a>(
    scratch: &mut Vec<u16>,
    width: usize,
    height: usize,
    margin_mm: f32,
    intrinsics: &Intrinsics,
    depth: MarginDepth<'a>,
) -> Result<Geometry<'a>, PostprocessError> {
    if !(margin_mm.is_finite() && (0.0..=MAX_MARGIN_MM).contains(&margin_mm)) {
        return Err(PostprocessError::Config {
            what: "safety margin".to_string(),
            reason: format!("{margin_mm} mm is not in 0..={MAX_MARGIN_MM} mm"),
        });
    }
    if intrinsics.width as usize != width || intrinsics.height as usize != height {
        return Err(PostprocessError::Config {
            what: "safety margin intrinsics".to_string(),
            reason: format!(
                "are for {}x{} but the mask is {width}x{height}",
                intrinsics.width, intrinsics.height
            ),
        });
    }
    if !(intrinsics.fx.is_finite() && intrinsics.fy.is_finite() && intrinsics.fx > 0.0 && intrinsics.fy > 0.0)
    {
        return Err(PostprocessError::Config {
            what: "safety margin intrinsics".to_string(),
            reason: format!("focal lengths {} {} are not positive", intrinsics.fx, intrinsics.fy),
        });
    }
    let (depth, z_const) = match depth {
        MarginDepth::Constant { z_mm } => {
            if !(z_mm.is_finite() && z_mm > 0.0) {
                return Err(PostprocessError::Config {
                    what: "safety margin depth".to_string(),
                    reason: format!("{z_mm} mm is not a positive distance"),
                });
            }
            (None, z_mm as f64)
        }
        MarginDepth::PerPixel { depth, depth_units_um } => {
            check_len("safety margin depth", depth.len(), width, height)?;
            if !(depth_units_um.is_finite() && depth_units_um > 0.0) {
                return Err(PostprocessError::Config {
                    what: "safety margin depth units".to_string(),
                    reason: format!("{depth_units_um} um is not positive"),
                });
            }
            let median = median_depth_mm_with(depth, depth_units_um, scratch).ok_or_else(|| {
                PostprocessError::Config {
                    what: "safety margin depth".to_string(),
                    reason: "the depth frame has no valid (non-zero) pixel".to_string(),
                }
            })?;
            (Some((depth, depth_units_um as f64 / 1000.0)), median)
        }
    };
    let margin = margin_mm as f64;
    Ok(Geometry {
        m2: margin * margin,
        fx: intrinsics.fx as f64,
        fy: intrinsics.fy as f64,
        margin,
        depth,
        z_const,
    })
}

/// Is brick pixel (x, y) next to mortar (8-neighbourhood, inside the image)?
fn is_edge(width: usize, height: usize, mask: &[u8], x: usize, y: usize) -> bool {
    for ny in y.saturating_sub(1)..=(y + 1).min(height - 1) {
        for nx in x.saturating_sub(1)..=(x + 1).min(width - 1) {
            if mask[ny * width + nx] == 0 {
                return true;
            }
        }
    }
    false
}

/// Grows the bricks of the 0/1 `mask` by `margin_mm` into `out` (see the module docs), with a
/// temporary [`MarginWorkspace`].
pub fn grow_bricks(
    width: usize,
    height: usize,
    mask: &[u8],
    out: &mut [u8],
    margin_mm: f32,
    intrinsics: &Intrinsics,
    depth: MarginDepth<'_>,
) -> Result<MarginReport, PostprocessError> {
    MarginWorkspace::new().grow_bricks(width, height, mask, out, margin_mm, intrinsics, depth)
}

/// Reusable buffers for [`MarginWorkspace::grow_bricks`]; after the first frame of a size it
/// allocates nothing.
#[derive(Debug, Default, Clone)]
pub struct MarginWorkspace {
    morph: MorphWorkspace,
    eroded: Vec<u8>,
    spans: Vec<u32>,
    depth_scratch: Vec<u16>,
    /// The 3x3 square for the edge test, built on first use.
    k3: Option<StructuringElement>,
}

impl MarginWorkspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Grows the bricks of the 0/1 `mask` by `margin_mm` into `out` (see the module docs).
    #[allow(clippy::too_many_arguments)] // image size, input, output and the three margin inputs
    pub fn grow_bricks(
        &mut self,
        width: usize,
        height: usize,
        mask: &[u8],
        out: &mut [u8],
        margin_mm: f32,
        intrinsics: &Intrinsics,
        depth: MarginDepth<'_>,
    ) -> Result<MarginReport, PostprocessError> {
        check_binary("safety margin input", width, height, mask)?;
        check_len("safety margin output", out.len(), width, height)?;
        let g = geometry(&mut self.depth_scratch, width, height, margin_mm, intrinsics, depth)?;
        // Edge pixels = brick minus its 3x3 erosion with the outside ignored (the erosion's
        // neutral border), which is exactly "a brick pixel with an in-image mortar neighbour".
        self.eroded.resize(mask.len(), 0);
        if self.k3.is_none() {
            self.k3 = Some(StructuringElement::new(KernelShape::Rect, 3)?);
        }
        if let Some(k3) = &self.k3 {
            self.morph.erode(k3, width, height, mask, &mut self.eroded)?;
        }
        out.copy_from_slice(mask);
        let mut report = MarginReport::default();
        let mut span_z = f64::NAN;
        for y in 0..height {
            let (row, er) = (&mask[y * width..(y + 1) * width], &self.eroded[y * width..(y + 1) * width]);
            for x in 0..width {
                if row[x] == er[x] {
                    continue; // mortar, or brick away from any mortar
                }
                let (z, fallback) = g.z(y * width + x);
                report.edge_pixels_without_depth += fallback as usize;
                if z != span_z {
                    g.spans(z, &mut self.spans);
                    span_z = z;
                    report.max_radius_x_px = report.max_radius_x_px.max(margin_radius_px(g.margin, g.fx, z));
                    report.max_radius_y_px = report.max_radius_y_px.max(margin_radius_px(g.margin, g.fy, z));
                }
                // Paint the ellipse row by row: rows y - dy and y + dy get x - d ..= x + d.
                for (dy, &d) in self.spans.iter().enumerate() {
                    let d = d as usize;
                    let (x0, x1) = (x.saturating_sub(d), (x + d).min(width - 1));
                    let below = if dy == 0 { None } else { Some(y + dy).filter(|&py| py < height) };
                    for py in [y.checked_sub(dy), below].into_iter().flatten() {
                        for v in &mut out[py * width + x0..=py * width + x1] {
                            report.grown_pixels += (*v == 0) as usize;
                            *v = 1;
                        }
                    }
                }
            }
        }
        Ok(report)
    }
}

/// Plain per-mortar-pixel search with the same definition as [`grow_bricks`]. Quadratic in the
/// image size: for tests.
pub fn grow_bricks_reference(
    width: usize,
    height: usize,
    mask: &[u8],
    margin_mm: f32,
    intrinsics: &Intrinsics,
    depth: MarginDepth<'_>,
) -> Result<Vec<u8>, PostprocessError> {
    check_binary("safety margin input", width, height, mask)?;
    let g = geometry(&mut Vec::new(), width, height, margin_mm, intrinsics, depth)?;
    let edges: Vec<(usize, usize)> = (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .filter(|&(x, y)| mask[y * width + x] == 1 && is_edge(width, height, mask, x, y))
        .collect();
    let mut out = mask.to_vec();
    for py in 0..height {
        for px in 0..width {
            if mask[py * width + px] == 1 {
                continue;
            }
            let reached = edges.iter().any(|&(qx, qy)| {
                g.within(px as isize - qx as isize, py as isize - qy as isize, g.z(qy * width + qx).0)
            });
            out[py * width + px] = reached as u8;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn intr(w: usize, h: usize, fx: f32, fy: f32) -> Intrinsics {
        Intrinsics::pinhole(w as u32, h as u32, fx, fy, w as f32 / 2.0, h as f32 / 2.0)
    }

    #[test]
    fn radius_conversion() {
        // 1 mm at 180 mm with the paper's colour fx 600.13 px: 600.13 / 180 = 3.33406 px.
        assert!((margin_radius_px(1.0, 600.13, 180.0) - 3.334_055_6).abs() < 1e-6);
        assert_eq!(margin_radius_px(2.0, 600.0, 200.0), 6.0);
    }

    #[test]
    fn single_brick_pixel_grows_a_disc_of_29() {
        // fx = fy = 600, z = 200 mm, 1 mm -> radius 3 px: lattice points with dx^2 + dy^2 <= 9
        // are 7 + 2*5 + 2*5 + 2*1 = 29.
        let (w, h) = (11, 11);
        let mut m = vec![0u8; w * h];
        m[5 * w + 5] = 1;
        let mut out = vec![0u8; w * h];
        let r = grow_bricks(
            w,
            h,
            &m,
            &mut out,
            1.0,
            &intr(w, h, 600.0, 600.0),
            MarginDepth::Constant { z_mm: 200.0 },
        )
        .unwrap();
        assert_eq!(out.iter().filter(|&&v| v == 1).count(), 29);
        assert_eq!(r.grown_pixels, 28);
        assert_eq!((r.max_radius_x_px, r.max_radius_y_px), (3.0, 3.0));
        assert_eq!(out[5 * w + 8], 1); // (3, 0)
        assert_eq!(out[7 * w + 7], 1); // (2, 2): 8 <= 9
        assert_eq!(out[6 * w + 8], 0); // (3, 1): 10 > 9
        // Same with per-pixel Z16 depth: 2000 units of 100 um = 200 mm.
        let depth = vec![2000u16; w * h];
        let mut out2 = vec![0u8; w * h];
        grow_bricks(
            w,
            h,
            &m,
            &mut out2,
            1.0,
            &intr(w, h, 600.0, 600.0),
            MarginDepth::PerPixel { depth: &depth, depth_units_um: 100.0 },
        )
        .unwrap();
        assert_eq!(out2, out);
    }

    #[test]
    fn anisotropic_focal_lengths_give_an_ellipse_of_17() {
        // fx 600, fy 300, z 200, 1 mm -> reach 3 px across, 1.5 px down: dy = 0 gives 7
        // pixels, dy = +-1 needs (dx/3)^2 <= 1 - 1/2.25, dx^2 <= 5, 5 pixels each: 17.
        let (w, h) = (11, 11);
        let mut m = vec![0u8; w * h];
        m[5 * w + 5] = 1;
        let mut out = vec![0u8; w * h];
        grow_bricks(
            w,
            h,
            &m,
            &mut out,
            1.0,
            &intr(w, h, 600.0, 300.0),
            MarginDepth::Constant { z_mm: 200.0 },
        )
        .unwrap();
        assert_eq!(out.iter().filter(|&&v| v == 1).count(), 17);
    }

    #[test]
    fn missing_depth_uses_median_and_bad_inputs_are_errors() {
        // A vertical brick edge at x = 4 | 5; the edge pixels have no depth, the rest is at
        // 100 mm, fx 600: 0.5 mm -> 3 px, so columns 5, 6, 7 become brick.
        let (w, h) = (12, 3);
        let m: Vec<u8> = (0..w * h).map(|i| (i % w < 5) as u8).collect();
        let depth: Vec<u16> = (0..w * h).map(|i| if i % w == 4 { 0 } else { 1000 }).collect();
        let mut out = vec![0u8; w * h];
        let r = grow_bricks(
            w,
            h,
            &m,
            &mut out,
            0.5,
            &intr(w, h, 600.0, 600.0),
            MarginDepth::PerPixel { depth: &depth, depth_units_um: 100.0 },
        )
        .unwrap();
        assert_eq!(r.edge_pixels_without_depth, 3);
        let want: Vec<u8> = (0..w * h).map(|i| (i % w < 8) as u8).collect();
        assert_eq!(out, want);
        let i = intr(w, h, 600.0, 600.0);
        let c = MarginDepth::Constant { z_mm: 100.0 };
        assert!(grow_bricks(w, h, &m, &mut out, -1.0, &i, c).is_err());
        assert!(grow_bricks(w, h, &m, &mut out, 28.0, &i, c).is_err());
        assert!(grow_bricks(w, h, &m, &mut out, 1.0, &i, MarginDepth::Constant { z_mm: 0.0 }).is_err());
        assert!(grow_bricks(w, h, &m, &mut out, 1.0, &intr(w + 1, h, 600.0, 600.0), c).is_err());
        let zeros = vec![0u16; w * h];
        let z = MarginDepth::PerPixel { depth: &zeros, depth_units_um: 100.0 };
        assert!(grow_bricks(w, h, &m, &mut out, 1.0, &i, z).is_err());
        let short = MarginDepth::PerPixel { depth: &zeros[1..], depth_units_um: 100.0 };
        assert!(matches!(
            grow_bricks(w, h, &m, &mut out, 1.0, &i, short),
            Err(PostprocessError::BufferSize { .. })
        ));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]

        #[test]
        fn painting_matches_reference(
            (w, h) in (1usize..24, 1usize..18),
            bits in proptest::collection::vec(proptest::bool::weighted(0.3), 24 * 18),
            depths in proptest::collection::vec(prop_oneof![Just(0u16), 900u16..2500], 24 * 18),
            margin in 0.0f32..3.0,
            fy in 300.0f32..700.0,
        ) {
            let m: Vec<u8> = bits[..w * h].iter().map(|&b| b as u8).collect();
            let d = &depths[..w * h];
            let i = intr(w, h, 600.0, fy);
            let src = MarginDepth::PerPixel { depth: d, depth_units_um: 100.0 };
            let want = match grow_bricks_reference(w, h, &m, margin, &i, src) {
                Ok(v) => v,
                Err(_) => return Ok(()), // all depths zero: both refuse
            };
            let mut got = vec![0u8; w * h];
            grow_bricks(w, h, &m, &mut got, margin, &i, src).unwrap();
            prop_assert_eq!(got, want);
        }
    }
}
