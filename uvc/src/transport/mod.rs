//! The `Transport` trait: the few USB operations the D435 needs, behind one small interface so
//! that the same configure-and-stream code runs against the real camera (`transport::rusb`) and
//! the simulated one (`sim`).
//!
//! Why a trait of our own: neither rusb nor nusb offers a mockable device handle
//! (`../shared/rust-crates.md` section 3.3). The operations are those librealsense's libusb backend
//! uses (`../shared/d435-protocol.md` sections 1.4 and 1.5): control transfers for UVC class
//! requests, blocking bulk transfers (one whole frame per transfer), claim/release, detaching the
//! kernel's `uvcvideo`, clear halt (start/stop/watchdog) and a port reset.
//!
//! Streaming uses [`BulkInQueue`]: several bulk IN transfers kept submitted on one endpoint, so
//! the device always has a transfer to fill while the host is busy with the last frame
//! (librealsense keeps 2 per stream, `../shared/d435-protocol.md` section 1.5). rusb has no
//! asynchronous transfers, so `transport::rusb` builds the queue on libusb's asynchronous API
//! (`rusb::ffi`, which is libusb1-sys).
//!
//! Every method takes `&self` so one transport can be shared (`Arc<dyn Transport>`) between the
//! control path and one reader thread per streaming endpoint; implementations synchronise
//! internally.

#[cfg(feature = "rusb")]
pub mod libusb_queue;
#[cfg(feature = "rusb")]
pub mod rusb;
pub mod trace;

use std::fmt;
use std::time::Duration;

use crate::error::Result;

/// Direction bit of `bmRequestType` (USB 2.0 section 9.3.1).
pub const DIR_IN: u8 = 0x80;
/// `bmRequestType` for a class request to an interface, host to device (0x21).
pub const CLASS_INTERFACE_OUT: u8 = 0x21;
/// `bmRequestType` for a class request to an interface, device to host (0xA1).
pub const CLASS_INTERFACE_IN: u8 = 0xA1;

/// A control transfer's setup packet (USB 2.0 section 9.3), without `wLength`: the data buffer's
/// length is `wLength`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Setup {
    /// `bmRequestType`: direction, type (standard/class/vendor), recipient.
    pub request_type: u8,
    /// `bRequest`.
    pub request: u8,
    /// `wValue`.
    pub value: u16,
    /// `wIndex`.
    pub index: u16,
}

impl Setup {
    /// True when the data stage goes device to host.
    pub fn is_in(&self) -> bool {
        self.request_type & DIR_IN != 0
    }
}

impl fmt::Display for Setup {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "bmRequestType {:#04x} bRequest {:#04x} wValue {:#06x} wIndex {:#06x}",
            self.request_type, self.request, self.value, self.index
        )
    }
}

/// The link speed, a property of the descriptors' meaning (defined with their parsers).
pub use crate::descriptors::Speed;

/// The USB operations the camera code needs. See the module docs.
///
/// Errors carry an [`ErrorKind`](crate::ErrorKind): `Disconnected` once the device has gone
/// (every later call fails the same way: open a new transport), `Stall` when the device refused
/// a request or an endpoint halted, `Timeout` when nothing arrived in time.
pub trait Transport: Send + Sync {
    /// The 18-byte device descriptor, as the device sent it.
    fn device_descriptor(&self) -> Result<Vec<u8>>;

    /// The active configuration descriptor with everything under it (`wTotalLength` bytes).
    fn config_descriptor(&self) -> Result<Vec<u8>>;

    /// String descriptor `index` in US English (language 0x0409), decoded from UTF-16LE.
    fn read_string(&self, index: u8) -> Result<String>;

    /// The speed the device enumerated at, as the host controller reports it.
    fn speed(&self) -> Speed;

    /// A control transfer with a device-to-host data stage; returns the bytes received.
    fn control_in(&self, setup: Setup, buf: &mut [u8], timeout: Duration) -> Result<usize>;

    /// A control transfer with a host-to-device data stage; returns the bytes sent.
    fn control_out(&self, setup: Setup, data: &[u8], timeout: Duration) -> Result<usize>;

    /// One bulk IN transfer on `endpoint` (address with bit 7 set) into `buf`; returns the bytes
    /// received, which may be fewer than `buf.len()` (a short packet ends the transfer).
    fn bulk_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize>;

    /// One interrupt IN transfer on `endpoint` (the VideoControl status endpoint) into `buf`;
    /// returns the bytes received.
    fn interrupt_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize>;

    /// Submit `depth` bulk IN transfers of `size` bytes each on `endpoint` and keep them in
    /// flight: see [`BulkInQueue`]. Dropping the queue cancels what is still submitted.
    fn bulk_in_queue(&self, endpoint: u8, size: usize, depth: usize) -> Result<Box<dyn BulkInQueue>>;

    /// One bulk OUT transfer of `data` on `endpoint`; returns the bytes sent.
    fn bulk_out(&self, endpoint: u8, data: &[u8], timeout: Duration) -> Result<usize>;

    /// Claim an interface for this process.
    fn claim_interface(&self, interface: u8) -> Result<()>;

    /// Release a claimed interface.
    fn release_interface(&self, interface: u8) -> Result<()>;

    /// Detach a kernel driver (`uvcvideo`) from an interface, if one is attached; true when
    /// one was. Not an error when none is, or on platforms without kernel drivers to detach.
    fn detach_kernel_driver(&self, interface: u8) -> Result<bool>;

    /// Give a released interface back to the kernel driver detached from it, so the camera
    /// works with other programs (`uvcvideo`, the RealSense Viewer) after brickseg exits.
    fn attach_kernel_driver(&self, interface: u8) -> Result<()>;

    /// Clear a halt (STALL) condition on an endpoint.
    fn clear_halt(&self, endpoint: u8) -> Result<()>;

    /// Reset the USB port. The device may re-enumerate; this transport may then be
    /// `Disconnected`.
    fn reset(&self) -> Result<()>;
}

/// Opens a fresh [`Transport`] to one camera. Needed because the D435 re-enumerates after a
/// hardware reset or an advanced-mode toggle: the old handle is dead and a new one has to be
/// found (by serial number where known) and opened.
pub trait Connector: Send + Sync {
    /// Open the camera, or fail with `NotFound` while it is not on the bus.
    fn open(&self) -> Result<Box<dyn Transport>>;
}

/// Bulk IN transfers kept in flight on one endpoint, completed in the order they were
/// submitted (USB completes a bulk endpoint's transfers in order).
///
/// Contract, the same for every implementation:
/// - `next` first gives back the buffer the previous call returned (it is submitted again),
///   then waits up to `timeout` for the oldest submitted transfer;
/// - a timeout leaves every transfer submitted: the device may still fill them;
/// - any other error cancels every transfer; the next call submits them all again (after a
///   STALL the caller clears the halt first).
pub trait BulkInQueue: Send {
    /// The bytes of the oldest completed transfer (at most `size`; a short packet ends a
    /// transfer early). They stay valid until the next call.
    fn next(&mut self, timeout: Duration) -> Result<&[u8]>;

    /// Transfers submitted to the device now.
    fn in_flight(&self) -> usize;

    /// Transfers this queue keeps (its `depth`).
    fn depth(&self) -> usize;
}

/// Checks shared by every queue's constructor: a depth of 1 to [`MAX_IN_FLIGHT`] and a size
/// that is not zero.
pub fn check_queue(endpoint: u8, size: usize, depth: usize) -> Result<()> {
    use crate::error::{Error, ErrorKind};
    if endpoint & DIR_IN == 0 {
        return Err(Error::new(
            ErrorKind::InvalidArgument,
            format!("endpoint {endpoint:#04x} is not an IN endpoint"),
        ));
    }
    if !(1..=MAX_IN_FLIGHT).contains(&depth) {
        return Err(Error::new(
            ErrorKind::InvalidArgument,
            format!("{depth} transfers in flight on {endpoint:#04x}: 1 to {MAX_IN_FLIGHT} allowed"),
        ));
    }
    if size == 0 {
        return Err(Error::new(
            ErrorKind::InvalidArgument,
            format!("bulk IN queue on {endpoint:#04x} with 0-byte transfers"),
        ));
    }
    Ok(())
}

/// Most transfers one queue may keep. Linux limits what usbfs may pin to
/// `usbcore.usbfs_memory_mb` (16 MB by default): 8 transfers of an 848x480 frame (815 KB) on
/// each of two streams is 13 MB.
pub const MAX_IN_FLIGHT: usize = 8;
