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
//! | `error` | `Error` (kind + context + raw code), `ParseError` (what, where, why), the hardware monitor's status codes (`HwmStatus`) | - |
//! | `descriptors` | pure parsers: device/config/IAD/interface/endpoint, UVC VC and VS; the link `Speed` they are read at | error |
//! | `transport` | the `Transport`, `Connector` and `BulkInQueue` traits | error, descriptors |
//! | `transport::rusb` | real USB over rusb (explicit `Context`, vendored libusb), discovery | descriptors, error |
//! | `transport::libusb_queue` | bulk transfers in flight on libusb's asynchronous API | error |
//! | `transport::trace` | `--usb-trace`: every transfer logged with its setup packet and data | error |
//! | `xu` | UVC request codes, depth extension unit controls and their transfers (with librealsense's retries), the temperature control | descriptors, error, transport |
//! | `probe` | UVC probe/commit blocks (26/34/48 bytes) and the negotiation | error, transport, xu |
//! | `payload` | payload header, RealSense metadata, frame validation | error |
//! | `status` | UVC status packets from the VideoControl interrupt endpoint | error |
//! | `pool` | fixed per-stream frame-buffer pool (no allocation per frame) | - |
//! | `hwm` | hardware-monitor framing, GVD, both transports (XU tunnel and bulk) | error, transport, xu |
//! | `calib` | calibration tables 25/32 with CRC, intrinsics (the type brickseg's frames carry), extrinsics | error |
//! | `advanced` | advanced mode, groups, presets, the depth table | error, hwm, transport |
//! | `viewer_json` | the RealSense Viewer's advanced-mode JSON: parsed, checked, written | advanced, error, hwm, xu |
//! | `depth_config` | `DepthConfig`, what brickseg writes at start-up: preset, Viewer JSON, then the depth table (disparity shift 86) | advanced, error, hwm, viewer_json, xu |
//! | `device` | `Camera`: descriptors parsed, interfaces claimed, info, configure | advanced, calib, depth_config, descriptors, error, hwm, transport, viewer_json, xu |
//! | `stream` | profiles, reader threads with transfers in flight, lost-frame counts, watchdog, reconnect, pairing | depth_config, descriptors, device, error, payload, pool, probe, status, transport, xu |
//! | `sim` | a simulated D435 implementing `Transport`, with injectable faults, answering from its own implementation of the firmware (`sim::d435_descriptors`, `sim::wire`); its bulk schedule loses frames no transfer was submitted for | descriptors (the link speed), error, transport (the trait it implements) |
//!
//! Each row lists the modules its code names (`tests/layers.rs` in brickseg checks it, and
//! that no circle runs through them); items at the crate root (`product`, `INTEL_VENDOR_ID`)
//! are for everyone.
//!
//! Errors are typed ([`Error`] with an [`ErrorKind`], [`ParseError`] for the byte parsers): see
//! `error`.

// Every public item says what it is: the crate is the one place the D435's protocol is
// written down in code, and its users (brickseg, the simulator's tests) read it from the docs.
#![warn(missing_docs)]

pub mod advanced;
pub mod calib;
pub mod depth_config;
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

    /// The model name for a product id brickseg accepts.
    pub fn model_name(product_id: u16) -> Option<&'static str> {
        match product_id {
            D435 => Some("Intel RealSense D435"),
            D435I => Some("Intel RealSense D435i"),
            D415 => Some("Intel RealSense D415"),
            _ => None,
        }
    }
}

/// The disparity shift brickseg runs with: it moves the D435's valid depth range to about
/// 100..246 mm, the robot's working distance (paper-method.md, "Camera").
pub const DISPARITY_SHIFT: u32 = 86;
