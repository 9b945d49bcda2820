//! A frame's geometry drawn on its colour image (`brickseg segment`'s `FRAME.joints.png`):
//! each brick face's outline in blue, each joint's centre line in yellow, its corridor's two
//! edges in green; every 3-D point projected back through the colour intrinsics
//! ([`pixel_of`], the inverse of [`super::pixel_ray`]).

use super::WallGeometry;
#[cfg(test)]
use super::pixel_ray;
use crate::frame::{DistortionModel, Intrinsics};
use crate::preprocess::align::project_point_to_pixel;

const FACE: [u8; 3] = [40, 120, 255];
const CENTRE: [u8; 3] = [255, 230, 0];
const CORRIDOR: [u8; 3] = [0, 230, 60];

/// The pixel of point `p` (mm, z > 0): for inverse Brown-Conrady the pixel whose
/// [`super::pixel_ray`] is p's ray (`synth::camera::project`, the exact inverse of the deprojection
/// `pixel_ray` uses), otherwise librealsense's `rs2_project_point_to_pixel`.
pub fn pixel_of(intr: &Intrinsics, p: [f32; 3]) -> [f32; 2] {
    if intr.model != DistortionModel::InverseBrownConrady {
        return project_point_to_pixel(intr, p);
    }
    crate::synth::camera::project(intr, p.map(|v| v as f64)).map(|v| v as f32)
}

/// `rgb` (RGB8, `intr`'s size) with `geo` drawn on it.
pub fn draw(rgb: &[u8], intr: &Intrinsics, geo: &WallGeometry) -> Vec<u8> {
    let (w, h) = (intr.width as usize, intr.height as usize);
    let mut out = rgb.to_vec();
    let mut line = |a: [f32; 2], b: [f32; 2], c: [u8; 3]| {
        let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).clamp(1, 4 * (w + h));
        for k in 0..=n {
            let t = k as f32 / n as f32;
            let (x, y) = ((a[0] + t * (b[0] - a[0])).round(), (a[1] + t * (b[1] - a[1])).round());
            if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                let i = 3 * (y as usize * w + x as usize);
                out[i..i + 3].copy_from_slice(&c);
            }
        }
    };
    for f in &geo.faces {
        for k in 0..4 {
            line(f.corners_px[k], f.corners_px[(k + 1) % 4], FACE);
        }
    }
    for j in &geo.joints {
        for pair in geo.samples_of(j).windows(2) {
            line(pixel_of(intr, pair[0].centre), pixel_of(intr, pair[1].centre), CENTRE);
            if let (Some(a), Some(b)) = (pair[0].corridor, pair[1].corridor) {
                for side in 0..2 {
                    line(pixel_of(intr, a[side]), pixel_of(intr, b[side]), CORRIDOR);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_of_inverts_pixel_ray() {
        // Away from the corners' outermost pixels, where the paper's distortion polynomial folds
        // over and two pixels share a ray (`synth::fold_mask`).
        let ci = crate::synth::color_intrinsics();
        for (u, v) in
            [(40.0f32, 30.0f32), (421.0, 244.0), (807.0, 449.0), (100.5, 300.25), (800.0, 40.0), (0.0, 244.0)]
        {
            let r = pixel_ray(&ci, [u, v]);
            let back = pixel_of(&ci, [r[0] * 180.0, r[1] * 180.0, 180.0]);
            assert!((back[0] - u).abs() < 0.01 && (back[1] - v).abs() < 0.01, "({u}, {v}) -> {back:?}");
        }
    }
}
