//! `uvc`: the Intel RealSense D435 over raw USB.
//!
//! This crate knows USB descriptors, UVC probe/commit and payloads, the D4xx depth extension
//! unit, the hardware-monitor (HWM) command tunnel, calibration tables and advanced mode. It
//! knows nothing of pipelines, frames pools or segmentation: `brickseg` depends on it, never the
//! other way round.
//!
//! Module plan (filled by the "D435 USB layer" issue; facts and their sources are in
//! `../shared/d435-protocol.md` and, for quirks seen on real hardware, `firmware_notes/`):
//!
//! | module | owns |
//! |---|---|
//! | `transport` | the `Transport` trait: control, bulk in/out with timeouts, claim/release, clear halt, reset |
//! | `transport::rusb` | the rusb implementation (explicit `Context`, vendored libusb) |
//! | `sim` | a simulated D435 answering like the firmware, with injectable faults |
//! | `descriptors` | pure parsers for device/config/interface/UVC class descriptors |
//! | `probe` | UVC probe/commit blocks (UVC 1.5 section 4.3.1.1) |
//! | `payload` | UVC payload headers and RealSense per-frame metadata |
//! | `hwm` | hardware-monitor framing, opcodes and error codes |
//! | `calib` | calibration tables (intrinsics, extrinsics) with CRC |
//! | `advanced` | advanced mode, presets, the depth table (units, clamps, disparity shift) |
//! | `stream` | streaming: start/stop, bulk readers, frame validation, pairing, watchdog |
//!
//! Errors are typed ([`Error`] with an [`ErrorKind`], [`ParseError`] for the byte parsers): see
//! `error`.

pub mod advanced;
pub mod calib;
pub mod descriptors;
pub mod device;
pub mod error;
pub mod hwm;
pub mod payload;
pub mod probe;
pub mod sim;
pub mod stream;
pub mod transport;
pub mod xu;

pub use error::{Error, ErrorKind, ParseError, ParseProblem, Result};
pub use transport::{Connector, Setup, Speed, Transport};

/// Intel's USB vendor id.
pub const INTEL_VENDOR_ID: u16 = 0x8086;

/// Product ids of the cameras brickseg accepts (d435-protocol.md section 1.1).
pub mod product {
    /// RealSense D415.
    pub const D415: u16 = 0x0AD3;
    /// RealSense D435.
    pub const D435: u16 = 0x0B07;
    /// RealSense D435i.
    pub const D435I: u16 = 0x0B3A;
}

/// The disparity shift brickseg runs with: it moves the D435's valid depth range to about
/// 100..246 mm, the robot's working distance (paper-method.md, "Camera").
pub const DISPARITY_SHIFT: u32 = 86;
