//! From ROS messages to brickseg's frame types: intrinsics, the depth-to-colour transform,
//! depth and colour pixels, preset and USB names.

use super::*;

/// Maps librealsense's `rs2_distortion_to_string` names (and ROS's `plumb_bob`, which is the
/// same five-coefficient Brown-Conrady model) to brickseg's models.
pub fn parse_distortion_model(name: &str) -> Option<DistortionModel> {
    Some(match name {
        "None" | "none" | "" => DistortionModel::None,
        "Brown Conrady" | "plumb_bob" => DistortionModel::BrownConrady,
        "Modified Brown Conrady" => DistortionModel::ModifiedBrownConrady,
        "Inverse Brown Conrady" => DistortionModel::InverseBrownConrady,
        _ => return None,
    })
}

/// Converts a CameraInfo to brickseg intrinsics: `fx = K[0]`, `fy = K[4]`, `ppx = K[2]`,
/// `ppy = K[5]`, coefficients `D[0..5]` (missing ones are 0; more than 5 is an error).
pub fn intrinsics_from_camera_info(ci: &RosCameraInfo<'_>) -> std::result::Result<Intrinsics, String> {
    let model = parse_distortion_model(ci.distortion_model)
        .ok_or_else(|| format!("distortion model {:?} is not supported", ci.distortion_model))?;
    if ci.d.len() > 5 {
        return Err(format!("{} distortion coefficients, brickseg's models take 5", ci.d.len()));
    }
    let mut coeffs = [0.0f32; 5];
    for (c, d) in coeffs.iter_mut().zip(&ci.d) {
        *c = *d as f32;
    }
    Ok(Intrinsics {
        width: ci.width,
        height: ci.height,
        fx: ci.k[0] as f32,
        fy: ci.k[4] as f32,
        ppx: ci.k[2] as f32,
        ppy: ci.k[5] as f32,
        model,
        coeffs,
    })
}

/// Row-major rotation matrix of a unit quaternion `(x, y, z, w)` (normalised first; the standard
/// formula, the same one librealsense's `quat2rot` writes column-major).
pub fn quaternion_to_rotation(q: [f64; 4]) -> std::result::Result<[f64; 9], String> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    // A recorded unit quaternion is off by float rounding only; 1e-3 catches garbage.
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return Err(format!("quaternion {q:?} has norm {n}, not 1"));
    }
    let [x, y, z, w] = [q[0] / n, q[1] / n, q[2] / n, q[3] / n];
    Ok([
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    ])
}

/// A rigid transform in f64 (row-major rotation, translation in metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Rigid {
    pub(super) r: [f64; 9],
    pub(super) t: [f64; 3],
}

impl Rigid {
    pub(super) fn from_ros(tf: &RosTransform) -> std::result::Result<Self, String> {
        if tf.translation.iter().any(|v| !v.is_finite()) {
            return Err(format!("translation {:?} is not finite", tf.translation));
        }
        Ok(Rigid { r: quaternion_to_rotation(tf.rotation)?, t: tf.translation })
    }

    pub(super) fn inverse(&self) -> Rigid {
        let r = &self.r;
        let rt = [r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]];
        let t = [
            -(rt[0] * self.t[0] + rt[1] * self.t[1] + rt[2] * self.t[2]),
            -(rt[3] * self.t[0] + rt[4] * self.t[1] + rt[5] * self.t[2]),
            -(rt[6] * self.t[0] + rt[7] * self.t[1] + rt[8] * self.t[2]),
        ];
        Rigid { r: rt, t }
    }

    /// `self ∘ other`: apply `other`, then `self`.
    pub(super) fn compose(&self, other: &Rigid) -> Rigid {
        let (a, b) = (&self.r, &other.r);
        let mut r = [0.0; 9];
        for i in 0..3 {
            for j in 0..3 {
                r[3 * i + j] = (0..3).map(|k| a[3 * i + k] * b[3 * k + j]).sum();
            }
        }
        let mut t = [0.0; 3];
        for (i, ti) in t.iter_mut().enumerate() {
            *ti = (0..3).map(|k| a[3 * i + k] * other.t[k]).sum::<f64>() + self.t[i];
        }
        Rigid { r, t }
    }

    pub(super) fn to_extrinsics(self) -> Extrinsics {
        Extrinsics { rotation: self.r.map(|v| v as f32), translation: self.t.map(|v| v as f32) }
    }
}

/// Depth-to-colour extrinsics from the two streams' `tf/<ref>` transforms, each from the
/// reference stream to that stream: `T(ref->colour) * T(ref->depth)^-1`.
pub fn depth_to_color_from_tf(
    depth_tf: &RosTransform,
    color_tf: &RosTransform,
) -> std::result::Result<Extrinsics, String> {
    let d = Rigid::from_ros(depth_tf).map_err(|e| format!("depth tf: {e}"))?;
    let c = Rigid::from_ros(color_tf).map_err(|e| format!("colour tf: {e}"))?;
    Ok(c.compose(&d.inverse()).to_extrinsics())
}

/// Depth image bytes to Z16 values (`mono16` / `16UC1`), honouring `step` and `is_bigendian`.
pub(super) fn check_depth_encoding(img: &RosImage<'_>) -> std::result::Result<(), &'static str> {
    if img.encoding != "mono16" && img.encoding != "16UC1" {
        return Err("depth must be mono16 or 16UC1");
    }
    if (img.step as u64) < 2 * img.width as u64 {
        return Err("step is shorter than one 16-bit row");
    }
    Ok(())
}

pub(super) fn depth_from_image(img: &RosImage<'_>) -> std::result::Result<Vec<u16>, &'static str> {
    check_depth_encoding(img)?;
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let mut out = Vec::with_capacity(w * h);
    for row in img.data.chunks_exact(step).take(h) {
        let px = row[..2 * w].chunks_exact(2);
        if img.is_bigendian {
            out.extend(px.map(|b| u16::from_be_bytes([b[0], b[1]])));
        } else {
            out.extend(px.map(|b| u16::from_le_bytes([b[0], b[1]])));
        }
    }
    Ok(out)
}

/// Colour image bytes to tightly packed RGB8 (see the module docs for the encodings).
/// Bytes per pixel of a supported colour encoding, after checking step and width.
pub(super) fn check_color_encoding(img: &RosImage<'_>) -> std::result::Result<usize, &'static str> {
    let (w, step) = (img.width as usize, img.step as usize);
    let bpp = match img.encoding {
        "rgb8" | "bgr8" => 3,
        "rgba8" | "bgra8" => 4,
        "YUYV" | "yuv422" | "UYVY" => 2,
        _ => return Err("colour must be rgb8, bgr8, rgba8, bgra8, YUYV or yuv422/UYVY"),
    };
    if step < bpp * w {
        return Err("step is shorter than one row");
    }
    if bpp == 2 && !w.is_multiple_of(2) {
        return Err("4:2:2 colour needs an even width");
    }
    Ok(bpp)
}

pub(super) fn rgb_from_image(img: &RosImage<'_>) -> std::result::Result<Vec<u8>, &'static str> {
    let bpp = check_color_encoding(img)?;
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let mut out = vec![0u8; 3 * w * h];
    for (row, dst) in img.data.chunks_exact(step).take(h).zip(out.chunks_exact_mut(3 * w)) {
        let src = &row[..bpp * w];
        match img.encoding {
            "rgb8" => dst.copy_from_slice(src),
            "bgr8" => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(3)) {
                    d.copy_from_slice(&[s[2], s[1], s[0]]);
                }
            }
            "rgba8" => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                    d.copy_from_slice(&s[..3]);
                }
            }
            "bgra8" => {
                for (d, s) in dst.chunks_exact_mut(3).zip(src.chunks_exact(4)) {
                    d.copy_from_slice(&[s[2], s[1], s[0]]);
                }
            }
            "YUYV" => yuyv_to_rgb(src, w, 1, dst).map_err(|_| "4:2:2 colour needs an even width")?,
            _ => {
                // UYVY: swap each byte pair into YUYV order, then convert.
                let yuyv: Vec<u8> = src.chunks_exact(2).flat_map(|p| [p[1], p[0]]).collect();
                yuyv_to_rgb(&yuyv, w, 1, dst).map_err(|_| "4:2:2 colour needs an even width")?;
            }
        }
    }
    Ok(out)
}

/// librealsense's `rs2_rs400_visual_preset` names (rs_option.h; d435-protocol.md section 6).
pub(super) fn preset_name(v: f32) -> String {
    const NAMES: [&str; 7] =
        ["Custom", "Default", "Hand", "High Accuracy", "High Density", "Medium Density", "Remove IR Pattern"];
    if v >= 0.0 && v.fract() == 0.0 && (v as usize) < NAMES.len() {
        NAMES[v as usize].to_string()
    } else {
        format!("preset {v}")
    }
}

/// `Usb Type Descriptor` ("2.1", "3.2", ...) to a link speed: a D435 is a 5 Gbit/s device, so a
/// 3.x descriptor means SuperSpeed.
pub(super) fn usb_speed(descriptor: Option<&str>) -> UsbSpeed {
    match descriptor.and_then(|d| d.split('.').next()) {
        Some("2") => UsbSpeed::High,
        Some("3") => UsbSpeed::Super,
        _ => UsbSpeed::Unknown,
    }
}

pub(super) fn ns_to_us(ns: u64) -> u64 {
    ns.saturating_add(500) / 1000
}
