//! Frame and stream types shared by every stage: what a camera or a capture file delivers.
//!
//! Conventions, kept everywhere in brickseg:
//! - depth is Z16 (`u16`), **0 = invalid**; the size of one step is carried as
//!   [`StreamDescription::depth_units_um`] and never assumed;
//! - masks are `u8`: [`MASK_BRICK`] = 1, [`MASK_MORTAR`] = 0, [`MASK_IGNORE`] = 255;
//! - images are row-major, tightly packed (no row padding);
//! - intrinsics and extrinsics follow librealsense (`rs2_intrinsics`, `rs2_extrinsics`), except
//!   that the rotation is stored **row-major** here (see [`Extrinsics`]).

use std::fmt;

use serde::{Deserialize, Serialize};

/// Mask value of a brick pixel (the positive class).
pub const MASK_BRICK: u8 = 1;
/// Mask value of a mortar pixel.
pub const MASK_MORTAR: u8 = 0;
/// Mask value of a pixel left out of training and scoring.
pub const MASK_IGNORE: u8 = 255;

/// Focal length of a photo's nominal intrinsics ([`StreamDescription::photo`]), pixels.
pub const PHOTO_FOCAL_PX: f32 = 600.0;

/// Result flag: at least one model was disabled or failed and votes brick, or the result is
/// the fail-safe (all brick). Set by the stages, sent as bit 0 of the result message's flags
/// (`src/output/PROTOCOL.md`).
pub const FLAG_DEGRADED: u32 = 1 << 0;
/// Result flag: a confidence map follows the mask (set by the output layer per client).
pub const FLAG_CONFIDENCE: u32 = 1 << 1;
/// Result flag: the wall is outside the working range the disparity shift allows.
pub const FLAG_OUT_OF_RANGE: u32 = 1 << 2;

/// Largest width or height brickseg accepts for any stream. The D435 tops out at 1920x1080
/// (colour); the cap keeps a crafted header from asking for gigabytes.
pub const MAX_DIMENSION: u32 = 4096;

/// Pixel formats of the streams brickseg handles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum PixelFormat {
    /// 16-bit depth, little-endian, one `u16` per pixel.
    Z16,
    /// 8-bit RGB, three bytes per pixel.
    Rgb8,
    /// YUY2 4:2:2, two bytes per pixel (the D435's native colour format over UVC).
    Yuyv,
}

impl PixelFormat {
    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            PixelFormat::Z16 | PixelFormat::Yuyv => 2,
            PixelFormat::Rgb8 => 3,
        }
    }

    /// A stable numeric code, as stored in capture files.
    pub const fn code(self) -> u8 {
        match self {
            PixelFormat::Z16 => 1,
            PixelFormat::Rgb8 => 2,
            PixelFormat::Yuyv => 3,
        }
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            PixelFormat::Z16 => "Z16",
            PixelFormat::Rgb8 => "RGB8",
            PixelFormat::Yuyv => "YUYV",
        })
    }
}

/// One stream's geometry and format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StreamInfo {
    pub width: u32,
    pub height: u32,
    pub format: PixelFormat,
    /// Nominal frame rate in frames per second.
    pub fps: u32,
}

impl StreamInfo {
    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Bytes of one tightly packed frame.
    pub fn frame_bytes(&self) -> usize {
        self.pixels() * self.format.bytes_per_pixel()
    }
}

/// A stream's intrinsics and distortion model: the camera layer's own types (`uvc::calib`), so
/// what the calibration tables give is what a frame carries, without a conversion.
pub use uvc::calib::{DistortionModel, Intrinsics};

/// A rigid transform from one stream's 3-D frame to another's: `p_to = R * p_from + t`.
///
/// `rotation` is **row-major** (`rotation[3 * row + col]`). librealsense's `rs2_extrinsics`
/// stores the same matrix column-major; [`Extrinsics::from_rs2_column_major`] converts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    pub rotation: [f32; 9],
    /// Translation in metres.
    pub translation: [f32; 3],
}

impl Extrinsics {
    /// The identity transform.
    pub const IDENTITY: Extrinsics =
        Extrinsics { rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], translation: [0.0; 3] };

    /// From librealsense's column-major rotation.
    pub fn from_rs2_column_major(rotation_cm: [f32; 9], translation: [f32; 3]) -> Self {
        let mut rotation = [0.0; 9];
        for row in 0..3 {
            for col in 0..3 {
                rotation[3 * row + col] = rotation_cm[3 * col + row];
            }
        }
        Extrinsics { rotation, translation }
    }

    /// The rotation in librealsense's column-major order.
    pub fn rotation_column_major(&self) -> [f32; 9] {
        let mut cm = [0.0; 9];
        for row in 0..3 {
            for col in 0..3 {
                cm[3 * col + row] = self.rotation[3 * row + col];
            }
        }
        cm
    }

    /// Applies the transform to a point in metres.
    pub fn transform(&self, p: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        let t = &self.translation;
        [
            r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + t[0],
            r[3] * p[0] + r[4] * p[1] + r[5] * p[2] + t[1],
            r[6] * p[0] + r[7] * p[1] + r[8] * p[2] + t[2],
        ]
    }
}

/// USB link speed, as the camera enumerated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UsbSpeed {
    Unknown,
    /// USB 2 high speed (480 Mbit/s): no 848x480 depth on a D435.
    High,
    /// USB 3 SuperSpeed (5 Gbit/s).
    Super,
    /// USB 3.1+ SuperSpeed+ (10 Gbit/s and up).
    SuperPlus,
}

/// The camera (or generator) that produced a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// e.g. "Intel RealSense D435", or "brickseg synth" for generated captures.
    pub model: String,
    pub serial: String,
    pub firmware: String,
    pub usb_speed: UsbSpeed,
}

/// The depth table of the D435's advanced mode (d435-protocol.md section 5.3), as set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DepthTable {
    /// Micrometres per Z16 step.
    pub depth_units_um: u32,
    /// Depth clamp in Z16 steps.
    pub depth_clamp_min: i32,
    pub depth_clamp_max: i32,
    /// Disparity shift in pixels (brickseg uses 86).
    pub disparity_shift: u32,
}

impl DepthTable {
    /// The depths the camera reports with this table, millimetres: its clamp in depth units
    /// (nearer and farther come as holes). brickseg's table (`[camera.depth]`, 1000..2460 at
    /// 100 um, with the disparity shift of 86 that moves the stereo range to about 99.8..246.1
    /// mm) gives 100..246 mm; the output flags a wall outside it, and the raw-depth models'
    /// lookup table spans it.
    pub fn working_range_mm(&self) -> (f32, f32) {
        // In f64, so whole millimetres come out whole (1000 steps of 100 um: 100.0, not 99.99999).
        let mm = |steps: i32| (f64::from(steps) * f64::from(self.depth_units_um) / 1000.0) as f32;
        (mm(self.depth_clamp_min), mm(self.depth_clamp_max))
    }
}

/// Camera settings in force while a session was recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraSettings {
    /// Visual preset name, e.g. "High Accuracy", or "synthetic".
    pub preset: String,
    pub depth_table: DepthTable,
    /// Laser power in milliwatts, when known.
    pub laser_power_mw: Option<f32>,
}

/// Everything a consumer needs to interpret the frames of one session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamDescription {
    pub device: DeviceInfo,
    pub depth: StreamInfo,
    pub color: StreamInfo,
    /// Micrometres per Z16 step (100 for brickseg's camera setting, 1000 for the D435 default).
    pub depth_units_um: f32,
    pub depth_intrinsics: Intrinsics,
    pub color_intrinsics: Intrinsics,
    pub depth_to_color: Extrinsics,
    /// Stereo baseline in millimetres.
    pub baseline_mm: f32,
    pub settings: CameraSettings,
    /// Free-form provenance: generator and seed, source file, tool versions.
    pub provenance: Vec<(String, String)>,
}

impl StreamDescription {
    /// A bare RGB8 description of a `width` x `height` photo (no camera behind it). Its
    /// intrinsics are nominal: a focal length of [`PHOTO_FOCAL_PX`] and the centre in the middle;
    /// nothing reads them (photos skip the depth stages and colour models see only pixel
    /// colours), they only have to be valid.
    pub fn photo(width: u32, height: u32) -> StreamDescription {
        let i = Intrinsics::pinhole(
            width,
            height,
            PHOTO_FOCAL_PX,
            PHOTO_FOCAL_PX,
            (width as f32 - 1.0) / 2.0,
            (height as f32 - 1.0) / 2.0,
        );
        StreamDescription::bare(i, i, PixelFormat::Rgb8, Extrinsics::IDENTITY, 100.0)
    }

    /// A description of bare streams with no camera behind them (tools, tests, benchmarks):
    /// sizes from the intrinsics, 30 fps, RGB8 or YUYV colour, 50 mm baseline, no device
    /// identity, and brickseg's disparity shift with an open clamp in the depth table.
    pub fn bare(
        depth_intrinsics: Intrinsics,
        color_intrinsics: Intrinsics,
        color_format: PixelFormat,
        depth_to_color: Extrinsics,
        depth_units_um: f32,
    ) -> StreamDescription {
        let stream =
            |i: &Intrinsics, format| StreamInfo { width: i.width, height: i.height, format, fps: 30 };
        StreamDescription {
            device: DeviceInfo {
                model: "none".into(),
                serial: String::new(),
                firmware: String::new(),
                usb_speed: UsbSpeed::Unknown,
            },
            depth: stream(&depth_intrinsics, PixelFormat::Z16),
            color: stream(&color_intrinsics, color_format),
            depth_units_um,
            depth_intrinsics,
            color_intrinsics,
            depth_to_color,
            baseline_mm: 50.0,
            settings: CameraSettings {
                preset: "none".into(),
                depth_table: DepthTable {
                    depth_units_um: depth_units_um.round() as u32,
                    depth_clamp_min: 0,
                    depth_clamp_max: 65535,
                    disparity_shift: uvc::DISPARITY_SHIFT,
                },
                laser_power_mw: None,
            },
            provenance: Vec::new(),
        }
    }

    /// Metres per Z16 step.
    pub fn depth_scale_m(&self) -> f32 {
        self.depth_units_um * 1e-6
    }

    /// Looks up a provenance entry.
    pub fn provenance_value(&self, key: &str) -> Option<&str> {
        self.provenance.iter().find(|(k, _)| k == key).map(|(_, v)| v.as_str())
    }

    /// Checks the description is self-consistent and within brickseg's limits.
    pub fn validate(&self) -> Result<(), String> {
        for (name, s, want) in
            [("depth", &self.depth, PixelFormat::Z16), ("colour", &self.color, PixelFormat::Rgb8)]
        {
            if s.width == 0 || s.height == 0 || s.width > MAX_DIMENSION || s.height > MAX_DIMENSION {
                return Err(format!(
                    "{name} stream is {}x{}: each side must be 1..={MAX_DIMENSION}",
                    s.width, s.height
                ));
            }
            if name == "depth" && s.format != want {
                return Err(format!("depth stream format is {}, expected Z16", s.format));
            }
            if name == "colour" && s.format == PixelFormat::Z16 {
                return Err("colour stream format is Z16".to_string());
            }
        }
        if self.color.format == PixelFormat::Yuyv && !self.color.width.is_multiple_of(2) {
            return Err(format!("YUYV colour width {} is odd", self.color.width));
        }
        for (name, s, i) in
            [("depth", &self.depth, &self.depth_intrinsics), ("colour", &self.color, &self.color_intrinsics)]
        {
            if i.width != s.width || i.height != s.height {
                return Err(format!(
                    "{name} intrinsics are for {}x{} but the stream is {}x{}",
                    i.width, i.height, s.width, s.height
                ));
            }
            if !(i.fx.is_finite() && i.fy.is_finite() && i.fx > 0.0 && i.fy > 0.0) {
                return Err(format!("{name} focal lengths {} {} are not positive", i.fx, i.fy));
            }
            if !(i.ppx.is_finite() && i.ppy.is_finite()) || i.coeffs.iter().any(|c| !c.is_finite()) {
                return Err(format!("{name} intrinsics hold a non-finite value"));
            }
        }
        if !(self.depth_units_um.is_finite() && self.depth_units_um > 0.0) {
            return Err(format!("depth units {} um are not positive", self.depth_units_um));
        }
        let e = &self.depth_to_color;
        if e.rotation.iter().chain(e.translation.iter()).any(|v| !v.is_finite()) {
            return Err("depth-to-colour extrinsics hold a non-finite value".to_string());
        }
        Ok(())
    }
}

/// One depth + colour frame pair, with optional ground truth and raw metadata.
///
/// Buffers are reused: readers and sources fill a caller's `Frame` in place, so the steady state
/// allocates nothing once the vectors have grown to size.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// The camera's frame counter (or the generator's frame index).
    pub counter: u64,
    /// Device timestamp in microseconds.
    pub device_timestamp_us: u64,
    /// Host arrival time in microseconds since the Unix epoch (0 when unknown).
    pub host_timestamp_us: u64,
    /// Z16 depth, `depth.width * depth.height` values, row-major.
    pub depth: Vec<u16>,
    /// Colour in the colour stream's format, row-major, tightly packed.
    pub color: Vec<u8>,
    /// Ground truth in the colour frame (1 brick, 0 mortar, 255 ignore), when known.
    pub mask: Option<Vec<u8>>,
    /// Raw UVC payload metadata, when recorded.
    pub metadata: Option<Vec<u8>>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_descriptions_are_valid_and_sized_by_their_intrinsics() {
        let d = Intrinsics::pinhole(64, 48, 32.0, 32.0, 32.0, 24.0);
        let c = Intrinsics::pinhole(80, 60, 40.0, 40.0, 40.0, 30.0);
        let desc = StreamDescription::bare(d, c, PixelFormat::Yuyv, Extrinsics::IDENTITY, 100.0);
        desc.validate().unwrap();
        assert_eq!((desc.depth.width, desc.depth.height, desc.depth.format), (64, 48, PixelFormat::Z16));
        assert_eq!((desc.color.width, desc.color.height, desc.color.format), (80, 60, PixelFormat::Yuyv));
        assert_eq!(desc.settings.depth_table.depth_units_um, 100);
        // An odd YUYV width is refused by validation, as for any other description.
        let odd = Intrinsics::pinhole(81, 60, 40.0, 40.0, 40.0, 30.0);
        assert!(
            StreamDescription::bare(d, odd, PixelFormat::Yuyv, Extrinsics::IDENTITY, 100.0)
                .validate()
                .is_err()
        );
    }
}
