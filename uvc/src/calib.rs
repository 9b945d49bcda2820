//! Calibration tables read with GETINTCAL (`../shared/d435-protocol.md` section 4.5; layouts
//! from librealsense `src/ds/d400/d400-private.h`, packed, little-endian except the header's
//! version word):
//!
//! - every table starts with a 16-byte header: u16 version (big-endian), u16 table type,
//!   u32 table size (bytes after the header), u32 param, u32 CRC-32 of every byte after the
//!   header. The CRC is the standard reflected CRC-32 (zlib's, `crc32fast`);
//! - table 25 ("coefficients", 576 bytes): stereo baseline and the rectified depth intrinsics
//!   for 16 resolutions;
//! - table 32 ("RGB calibration", 256 bytes): colour intrinsics, distortion and the rectified
//!   depth-to-colour rotation and translation.
//!
//! This crate has its own small intrinsics/extrinsics structs so it depends on nothing above
//! it; brickseg converts them into its frame types.

use serde::{Deserialize, Serialize};

use crate::error::{ParseError, ParseProblem, Reader};

/// Table id of the coefficients (depth) table.
pub const COEFFICIENTS_TABLE_ID: u32 = 25;
/// Table id of the RGB calibration table.
pub const RGB_TABLE_ID: u32 = 32;
/// Header size.
pub const HEADER_LEN: usize = 16;
/// Coefficients table size, header included.
pub const COEFFICIENTS_LEN: usize = 576;
/// RGB table size, header included.
pub const RGB_LEN: usize = 256;

/// The common table header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TableHeader {
    /// Version (stored big-endian: 0x0203 = 2.3).
    pub version: u16,
    /// Table type.
    pub table_type: u16,
    /// Bytes after the header.
    pub table_size: u32,
    /// Table parameter.
    pub param: u32,
    /// CRC-32 of the bytes after the header.
    pub crc32: u32,
}

/// Check a raw table: header present, size inside the reply, CRC right. Returns the header.
pub fn check_table(raw: &[u8], what: &'static str) -> Result<TableHeader, ParseError> {
    let r = Reader::new(raw, what, 0);
    r.need(HEADER_LEN)?;
    let h = TableHeader {
        version: u16::from_be_bytes([raw[0], raw[1]]),
        table_type: r.u16(2)?,
        table_size: r.u32(4)?,
        param: r.u32(8)?,
        crc32: r.u32(12)?,
    };
    if h.table_size as usize > raw.len() - HEADER_LEN {
        return Err(r.err(
            4,
            ParseProblem::BadLength {
                field: "table_size",
                value: h.table_size as usize,
                expected: format!("<= {} (bytes after the header)", raw.len() - HEADER_LEN),
            },
        ));
    }
    let computed = crc32fast::hash(&raw[HEADER_LEN..]);
    if computed != h.crc32 {
        return Err(r.err(12, ParseProblem::BadCrc { stored: h.crc32, computed }));
    }
    Ok(h)
}

/// Write a header with the right size and CRC in front of `body` (simulator and tests).
pub fn seal_table(version: u16, table_type: u16, body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(HEADER_LEN + body.len());
    out.extend(version.to_be_bytes());
    out.extend(table_type.to_le_bytes());
    out.extend((body.len() as u32).to_le_bytes());
    out.extend(0u32.to_le_bytes());
    out.extend(crc32fast::hash(body).to_le_bytes());
    out.extend(body);
    out
}

/// Lens distortion models, as librealsense names them (`rs2_distortion`). brickseg's frames and
/// capture files use this type too (`brickseg::frame` re-exports it; the snake-case names are
/// those of a capture's description).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// Rectilinear: the coefficients are ignored.
    None,
    /// Brown-Conrady: distorts projected points (k1, k2, p1, p2, k3). The D435's depth stream
    /// reports it, rectified, with all coefficients zero.
    BrownConrady,
    /// librealsense's "modified" Brown-Conrady (tangential terms on the radially distorted point).
    ModifiedBrownConrady,
    /// The inverse model: undistorts deprojected points. The D435 colour stream reports this one.
    InverseBrownConrady,
}

/// Pinhole intrinsics of one stream at one resolution, with a distortion model and its five
/// coefficients: what the calibration tables give, and what brickseg's frames carry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point x, pixels (as in librealsense, pixel centres are at integer
    /// coordinates).
    pub ppx: f32,
    /// Principal point y, pixels.
    pub ppy: f32,
    /// Distortion model.
    pub model: DistortionModel,
    /// Coefficients k1, k2, p1, p2, k3.
    pub coeffs: [f32; 5],
}

impl Intrinsics {
    /// A distortion-free pinhole.
    pub fn pinhole(width: u32, height: u32, fx: f32, fy: f32, ppx: f32, ppy: f32) -> Self {
        Intrinsics { width, height, fx, fy, ppx, ppy, model: DistortionModel::None, coeffs: [0.0; 5] }
    }
}

/// A rigid transform `p' = R p + t`, R stored column-major as librealsense's `rs2_extrinsics`
/// (`R(i, j) = rotation[j * 3 + i]`), t in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extrinsics {
    /// Rotation, column-major.
    pub rotation: [f32; 9],
    /// Translation, metres.
    pub translation: [f32; 3],
}

impl Extrinsics {
    /// Apply to a point.
    pub fn transform(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            *o = r[i] * p[0] + r[3 + i] * p[1] + r[6 + i] * p[2] + self.translation[i];
        }
        out
    }

    /// The inverse transform: `R' = R^T`, `t' = -R^T t`.
    pub fn inverse(&self) -> Extrinsics {
        let r = &self.rotation;
        // Transposing a column-major matrix: element (i, j) of R^T is R(j, i) = r[i * 3 + j].
        let mut rt = [0.0f32; 9];
        for i in 0..3 {
            for j in 0..3 {
                rt[j * 3 + i] = r[i * 3 + j];
            }
        }
        let t = self.translation;
        let mut nt = [0.0f32; 3];
        for (i, o) in nt.iter_mut().enumerate() {
            *o = -(rt[i] * t[0] + rt[3 + i] * t[1] + rt[6 + i] * t[2]);
        }
        Extrinsics { rotation: rt, translation: nt }
    }
}

/// Resolutions of the coefficients table's `rect_params` array, in index order
/// (`ds_rect_resolutions`; entries 10 and 11 reserved).
pub const RECT_RESOLUTIONS: [(u32, u32); 16] = [
    (1920, 1080),
    (1280, 720),
    (640, 480),
    (848, 480),
    (640, 360),
    (424, 240),
    (320, 240),
    (480, 270),
    (1280, 800),
    (960, 540),
    (0, 0),
    (0, 0),
    (640, 400),
    (576, 576),
    (720, 720),
    (1152, 1152),
];

/// The coefficients table (id 25).
#[derive(Debug, Clone, PartialEq)]
pub struct CoefficientsTable {
    /// The table header (id, version, size, CRC).
    pub header: TableHeader,
    /// Stereo baseline in mm, as stored (its sign may be negative; use `abs`).
    pub baseline_mm: f32,
    /// `brown_model` (0 DS model, 1 Brown).
    pub brown_model: u32,
    /// `rect_params`: fx, fy, ppx, ppy in pixels per [`RECT_RESOLUTIONS`] entry.
    pub rect_params: [[f32; 4]; 16],
}

impl CoefficientsTable {
    /// Parse and CRC-check a table-25 reply.
    pub fn parse(raw: &[u8]) -> Result<Self, ParseError> {
        let header = check_table(raw, "coefficients table")?;
        let r = Reader::new(raw, "coefficients table", 0);
        r.need(COEFFICIENTS_LEN)?;
        let mut rect_params = [[0f32; 4]; 16];
        for (i, p) in rect_params.iter_mut().enumerate() {
            for (k, v) in p.iter_mut().enumerate() {
                *v = r.f32(256 + i * 16 + k * 4)?;
            }
        }
        let baseline_mm = r.f32(160)?;
        if !baseline_mm.is_finite() || baseline_mm == 0.0 {
            return Err(r.err(
                160,
                ParseProblem::BadValue {
                    field: "baseline",
                    value: baseline_mm as i64,
                    reason: "zero or not finite",
                },
            ));
        }
        Ok(CoefficientsTable { header, baseline_mm, brown_model: r.u32(164)?, rect_params })
    }

    /// Depth intrinsics at `width` x `height`: the table entry when listed, else the 1920x1080
    /// entry scaled, as librealsense does (848x100 uses the 848x480 entry with ppy - 190).
    pub fn depth_intrinsics(&self, width: u32, height: u32) -> Intrinsics {
        let make = |p: [f32; 4]| Intrinsics {
            width,
            height,
            fx: p[0],
            fy: p[1],
            ppx: p[2],
            ppy: p[3],
            model: DistortionModel::BrownConrady,
            coeffs: [0.0; 5],
        };
        if let Some(i) = RECT_RESOLUTIONS.iter().position(|&r| r == (width, height) && r != (0, 0)) {
            return make(self.rect_params[i]);
        }
        if (width, height) == (848, 100) {
            let mut p = self.rect_params[3];
            p[3] -= 190.0;
            return make(p);
        }
        let p = self.rect_params[0];
        let (sx, sy) = (width as f32 / 1920.0, height as f32 / 1080.0);
        make([p[0] * sx, p[1] * sy, p[2] * sx, p[3] * sy])
    }
}

/// The RGB calibration table (id 32).
#[derive(Debug, Clone, PartialEq)]
pub struct RgbTable {
    /// The table header (id, version, size, CRC).
    pub header: TableHeader,
    /// Intrinsic 3x3, normalised to [-1, 1] (indices 0 fx, 4 fy, 2 ppx, 5 ppy).
    pub intrinsic: [f32; 9],
    /// Distortion k1, k2, p1, p2, k3.
    pub distortion: [f32; 5],
    /// Calibrated width and height.
    pub calib_size: (u16, u16),
    /// Rectification rotation, 9 floats as stored (offset 184).
    pub rotation_rect: [f32; 9],
    /// Rectification translation, mm (offset 220).
    pub translation_rect_mm: [f32; 3],
}

impl RgbTable {
    /// Parse and CRC-check a table-32 reply.
    pub fn parse(raw: &[u8]) -> Result<Self, ParseError> {
        let header = check_table(raw, "RGB calibration table")?;
        let r = Reader::new(raw, "RGB calibration table", 0);
        r.need(RGB_LEN)?;
        let floats = |off: usize, out: &mut [f32]| -> Result<(), ParseError> {
            for (k, v) in out.iter_mut().enumerate() {
                *v = r.f32(off + 4 * k)?;
            }
            Ok(())
        };
        let mut t = RgbTable {
            header,
            intrinsic: [0.0; 9],
            distortion: [0.0; 5],
            calib_size: (r.u16(144)?, r.u16(146)?),
            rotation_rect: [0.0; 9],
            translation_rect_mm: [0.0; 3],
        };
        floats(16, &mut t.intrinsic)?;
        floats(52, &mut t.distortion)?;
        floats(184, &mut t.rotation_rect)?;
        floats(220, &mut t.translation_rect_mm)?;
        if let Some(k) = t
            .intrinsic
            .iter()
            .chain(&t.rotation_rect)
            .chain(&t.translation_rect_mm)
            .position(|v| !v.is_finite())
        {
            return Err(r.err(
                16,
                ParseProblem::BadValue { field: "float field", value: k as i64, reason: "not finite" },
            ));
        }
        Ok(t)
    }

    /// Colour intrinsics for output `width` x `height` (librealsense
    /// `get_d400_color_stream_intrinsic`: aspect-corrected normalised matrix, then pixels).
    pub fn color_intrinsics(&self, width: u32, height: u32) -> Intrinsics {
        let mut m = self.intrinsic;
        let (cw, ch) = self.calib_size;
        let calib_aspect = if cw == 0 || ch == 0 { 9.0 / 16.0 } else { f32::from(ch) / f32::from(cw) };
        let actual = height as f32 / width as f32;
        if actual < calib_aspect {
            m[4] *= calib_aspect / actual;
            m[5] *= calib_aspect / actual;
        } else {
            m[0] *= actual / calib_aspect;
            m[2] *= actual / calib_aspect;
        }
        let (w, h) = (width as f32, height as f32);
        Intrinsics {
            width,
            height,
            fx: m[0] * w / 2.0,
            fy: m[4] * h / 2.0,
            ppx: (1.0 + m[2]) * w / 2.0,
            ppy: (1.0 + m[5]) * h / 2.0,
            model: DistortionModel::InverseBrownConrady,
            coeffs: self.distortion,
        }
    }

    /// Colour-to-depth extrinsics as librealsense registers them: rotation = the 9 stored
    /// floats, translation = -0.001 * translation_rect (mm to m).
    pub fn color_to_depth(&self) -> Extrinsics {
        let t = self.translation_rect_mm;
        Extrinsics {
            rotation: self.rotation_rect,
            translation: [-0.001 * t[0], -0.001 * t[1], -0.001 * t[2]],
        }
    }

    /// Depth-to-colour extrinsics: the inverse of [`RgbTable::color_to_depth`].
    pub fn depth_to_color(&self) -> Extrinsics {
        self.color_to_depth().inverse()
    }
}
