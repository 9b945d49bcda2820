//! `uvc`: the Intel RealSense D435 over raw USB.
//!
//! This crate knows USB descriptors, UVC probe/commit and payloads, the D4xx depth extension
//! unit, the hardware-monitor (HWM) command tunnel, calibration tables and advanced mode. It
//! knows nothing of pipelines, frames pools or segmentation: `brickseg` depends on it, never the
//! other way round.
//!
//! Modules (facts and their sources are in `../shared/d435-protocol.md`; quirks seen or inferred
//! on real hardware in `firmware_notes/`):
//!
//! | module | owns | depends on |
//! |---|---|---|
//! | `error` | `Error` (kind + context + raw code), `ParseError` (what, where, why) | - |
//! | `transport` | the `Transport`, `Connector` and `BulkInQueue` traits | error |
//! | `transport::rusb` | real USB over rusb (explicit `Context`, vendored libusb), discovery | transport, descriptors |
//! | `transport::libusb_queue` | bulk transfers in flight on libusb's asynchronous API | transport |
//! | `transport::trace` | `--usb-trace`: every transfer logged with its setup packet and data | transport |
//! | `descriptors` | pure parsers: device/config/IAD/interface/endpoint, UVC VC and VS | error |
//! | `probe` | UVC probe/commit blocks (26/34/48 bytes) and the negotiation | transport |
//! | `payload` | payload header, RealSense metadata, frame validation | error |
//! | `status` | UVC status packets from the VideoControl interrupt endpoint | error |
//! | `pool` | fixed per-stream frame-buffer pool (no allocation per frame) | - |
//! | `hwm` | hardware-monitor framing, status codes, GVD, both transports | transport, xu |
//! | `xu` | UVC request codes, depth extension unit controls | hwm, descriptors |
//! | `calib` | calibration tables 25/32 with CRC, intrinsics, extrinsics | error |
//! | `advanced` | advanced mode, groups, presets, the depth table, `DepthConfig` | hwm |
//! | `device` | `Camera`: descriptors parsed, interfaces claimed, info, configure | all of the above |
//! | `stream` | profiles, reader threads with transfers in flight, lost-frame counts, watchdog, reconnect, pairing | device, probe, payload |
//! | `sim` | a simulated D435 implementing `Transport`, with injectable faults; its bulk schedule loses frames no transfer was submitted for | everything it answers for |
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
pub mod pool;
pub mod probe;
pub mod sim;
pub mod status;
pub mod stream;
pub mod transport;
pub mod viewer_json;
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
