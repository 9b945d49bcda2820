//! Camera geometry for the generator: rotations, the rig pose, and pixel <-> ray mappings that
//! honour the distortion model of [`Intrinsics`].
//!
//! Distortion semantics follow librealsense's `rsutil.h` and `doc/projection.md`: Brown-Conrady
//! coefficients *distort* when projecting a point to a pixel; **inverse** Brown-Conrady
//! coefficients (what the D435 colour stream reports) *undistort* when deprojecting a pixel to
//! a ray, so the polynomial is applied in the pixel-to-ray direction and projection needs an
//! iterative inverse. The polynomial is the same in both cases:
//! `r2 = x^2 + y^2`, `f = 1 + k1 r2 + k2 r2^2 + k3 r2^3`,
//! `x' = x f + 2 p1 x y + p2 (r2 + 2 x^2)`, `y' = y f + 2 p2 x y + p1 (r2 + 2 y^2)`
//! (librealsense's `pointcloud::pre_compute_x_y_map`, coefficient order k1 k2 p1 p2 k3).
//!
//! Note for consumers: librealsense's SSE align path ignores inverse Brown-Conrady coefficients
//! (`../shared/reference/README.md`); the generator renders with them, so an aligner that drops
//! them misplaces depth by up to tens of pixels in the colour image's corners with the
//! paper's coefficients. Use [`project`] to map points into the colour image exactly.

use super::detmath::{cos, sin};
use crate::frame::{DistortionModel, Intrinsics};

/// Row-major 3x3 matrix.
pub type Mat3 = [[f64; 3]; 3];

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    m
}

#[inline]
pub fn apply(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

pub fn transpose(a: &Mat3) -> Mat3 {
    [[a[0][0], a[1][0], a[2][0]], [a[0][1], a[1][1], a[2][1]], [a[0][2], a[1][2], a[2][2]]]
}

/// Rotation about x (pitch), radians.
pub fn rot_x(a: f64) -> Mat3 {
    let (s, c) = (sin(a), cos(a));
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about y (yaw), radians.
pub fn rot_y(a: f64) -> Mat3 {
    let (s, c) = (sin(a), cos(a));
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Rotation about z (roll), radians.
pub fn rot_z(a: f64) -> Mat3 {
    let (s, c) = (sin(a), cos(a));
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// The Brown-Conrady polynomial on normalised coordinates.
#[inline]
fn poly(c: &[f64; 5], x: f64, y: f64) -> [f64; 2] {
    let r2 = x * x + y * y;
    let f = 1.0 + r2 * (c[0] + r2 * (c[1] + r2 * c[4]));
    [
        x * f + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x),
        y * f + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y),
    ]
}

/// Solves `poly(p) = target` by Newton's method with a numerical Jacobian (12 iterations from
/// the target itself; converges to ~1e-12 within the D435 fields of view).
fn poly_inverse(c: &[f64; 5], target: [f64; 2]) -> [f64; 2] {
    let mut p = target;
    for _ in 0..12 {
        let f = poly(c, p[0], p[1]);
        let rx = f[0] - target[0];
        let ry = f[1] - target[1];
        if rx.abs() < 1e-14 && ry.abs() < 1e-14 {
            break;
        }
        let h = 1e-7;
        let fx = poly(c, p[0] + h, p[1]);
        let fy = poly(c, p[0], p[1] + h);
        let (j00, j10) = ((fx[0] - f[0]) / h, (fx[1] - f[1]) / h);
        let (j01, j11) = ((fy[0] - f[0]) / h, (fy[1] - f[1]) / h);
        let det = j00 * j11 - j01 * j10;
        if det.abs() < 1e-12 {
            break;
        }
        p[0] -= (j11 * rx - j01 * ry) / det;
        p[1] -= (-j10 * rx + j00 * ry) / det;
    }
    p
}

fn coeffs(intr: &Intrinsics) -> [f64; 5] {
    intr.coeffs.map(|v| v as f64)
}

/// Pixel (x, y) to the normalised ray (X/Z, Y/Z), honouring the distortion model.
/// Pixel centres are at integer coordinates (librealsense convention).
pub fn deproject(intr: &Intrinsics, pixel: [f64; 2]) -> [f64; 2] {
    let x = (pixel[0] - intr.ppx as f64) / intr.fx as f64;
    let y = (pixel[1] - intr.ppy as f64) / intr.fy as f64;
    let c = coeffs(intr);
    match intr.model {
        DistortionModel::None => [x, y],
        DistortionModel::InverseBrownConrady => poly(&c, x, y),
        DistortionModel::BrownConrady | DistortionModel::ModifiedBrownConrady => poly_inverse(&c, [x, y]),
    }
}

/// A point in the camera's frame (any unit, `z > 0`) to its pixel, honouring the distortion
/// model (the exact inverse of [`deproject`]).
pub fn project(intr: &Intrinsics, point: [f64; 3]) -> [f64; 2] {
    let x = point[0] / point[2];
    let y = point[1] / point[2];
    let c = coeffs(intr);
    let [xd, yd] = match intr.model {
        DistortionModel::None => [x, y],
        DistortionModel::InverseBrownConrady => poly_inverse(&c, [x, y]),
        DistortionModel::BrownConrady | DistortionModel::ModifiedBrownConrady => poly(&c, x, y),
    };
    [xd * intr.fx as f64 + intr.ppx as f64, yd * intr.fy as f64 + intr.ppy as f64]
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn colour() -> Intrinsics {
        super::super::color_intrinsics()
    }

    proptest! {
        #[test]
        fn project_inverts_deproject(u in -0.5f64..847.5, v in -0.5f64..479.5) {
            // Inside the region where the paper's polynomial is monotonic: r^2 < 0.6 for the
            // inverse model (outside, see `fold_mask`), r^2 < 0.45 for the forward model (whose
            // image of the plane ends at r_d^2 ~ 0.52).
            let c = colour();
            let xn = (u - c.ppx as f64) / c.fx as f64;
            let yn = (v - c.ppy as f64) / c.fy as f64;
            let r2 = xn * xn + yn * yn;
            let mut models = vec![];
            if r2 < 0.6 {
                models.push(c);
            }
            if r2 < 0.45 {
                models.push(Intrinsics { model: DistortionModel::BrownConrady, ..c });
            }
            for intr in models {
                let r = deproject(&intr, [u, v]);
                let p = project(&intr, [r[0] * 2.0, r[1] * 2.0, 2.0]);
                prop_assert!((p[0] - u).abs() < 1e-6 && (p[1] - v).abs() < 1e-6, "{:?} vs {} {}", p, u, v);
            }
        }
    }

    #[test]
    fn the_paper_distortion_is_substantial_at_the_corners() {
        // With the author's coefficients the corner ray moves by tens of pixels against a
        // pinhole: the distortion is really rendered, not a no-op.
        let intr = colour();
        let r = deproject(&intr, [0.0, 0.0]);
        let pin = [(0.0 - intr.ppx as f64) / intr.fx as f64, (0.0 - intr.ppy as f64) / intr.fy as f64];
        let shift_px = ((r[0] - pin[0]) * intr.fx as f64).hypot((r[1] - pin[1]) * intr.fy as f64);
        assert!(shift_px > 20.0, "corner moves only {shift_px} px");
        // At the principal point nothing moves.
        let c = deproject(&intr, [intr.ppx as f64, intr.ppy as f64]);
        assert!(c[0].abs() < 1e-12 && c[1].abs() < 1e-12);
    }

    #[test]
    fn rotations_are_orthonormal() {
        let r = mul(&rot_y(0.1), &mul(&rot_x(-0.05), &rot_z(0.02)));
        let i = mul(&r, &transpose(&r));
        for (a, row) in i.iter().enumerate() {
            for (b, v) in row.iter().enumerate() {
                assert!((v - if a == b { 1.0 } else { 0.0 }).abs() < 1e-12);
            }
        }
    }
}
