//! The real-USB [`Transport`] over rusb 0.9 (libusb, built from source by rusb's `vendored`
//! feature so a machine needs only a C compiler).
//!
//! Always through an explicit [`rusb::Context`]: rusb's global-context functions panic on a
//! machine without usbfs, as CI is, while `Context::new()` returns an error
//! (`../shared/rust-crates.md` section 3.1). Control transfers and the HWM's bulk pipe are
//! libusb's synchronous ones; streaming keeps several bulk transfers in flight through libusb's
//! asynchronous API ([`libusb_queue`]), one reader thread per streaming endpoint: the D435 sends
//! a whole frame per bulk transfer (`../shared/d435-protocol.md` section 1.5).
//!
//! Raw descriptors are read with standard GET_DESCRIPTOR requests (USB 3.2 section 9.4.3) so the
//! pure parsers in [`crate::descriptors`] see exactly the device's bytes.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use rusb::UsbContext;

use crate::INTEL_VENDOR_ID;
use crate::error::{Error, ErrorKind, Result};
use crate::transport::libusb_queue::{self, LibusbQueue};
use crate::transport::{BulkInQueue, Connector, Setup, Speed, Transport};

/// Timeout for descriptor reads.
const DESCRIPTOR_TIMEOUT: Duration = Duration::from_millis(1000);
/// Standard request GET_DESCRIPTOR (USB 3.2 table 9-4).
const GET_DESCRIPTOR: u8 = 0x06;

/// Map a rusb error onto our kinds, with libusb's error number as the raw code
/// (`libusb.h` `enum libusb_error`).
pub fn map_error(e: rusb::Error, context: &str) -> Error {
    let raw = match e {
        rusb::Error::Io => -1,
        rusb::Error::InvalidParam => -2,
        rusb::Error::Access => -3,
        rusb::Error::NoDevice => -4,
        rusb::Error::NotFound => -5,
        rusb::Error::Busy => -6,
        rusb::Error::Timeout => -7,
        rusb::Error::Overflow => -8,
        rusb::Error::Pipe => -9,
        rusb::Error::Interrupted => -10,
        rusb::Error::NoMem => -11,
        rusb::Error::NotSupported => -12,
        rusb::Error::BadDescriptor | rusb::Error::Other => -99,
    };
    let kind = match e {
        // rusb's own: libusb has no error number for a descriptor it could not parse.
        rusb::Error::BadDescriptor => ErrorKind::Protocol,
        _ => libusb_queue::error_kind(raw),
    };
    Error::new(kind, format!("{context}: libusb {e}")).with_raw(raw.into())
}

/// A camera seen on the bus.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraInfo {
    /// Bus number.
    pub bus: u8,
    /// Device address on the bus (changes on re-enumeration).
    pub address: u8,
    /// Port path from the root hub (stable across re-enumeration on the same port).
    pub ports: Vec<u8>,
    /// `idProduct`.
    pub product_id: u16,
    /// Model name.
    pub model: &'static str,
    /// Link speed.
    pub speed: Speed,
}

pub use crate::product::model_name;

fn speed_of(s: rusb::Speed) -> Speed {
    match s {
        rusb::Speed::Low => Speed::Low,
        rusb::Speed::Full => Speed::Full,
        rusb::Speed::High => Speed::High,
        rusb::Speed::Super | rusb::Speed::SuperPlus => Speed::Super,
        _ => Speed::Unknown,
    }
}

/// A libusb context for camera discovery.
pub struct Usb {
    context: rusb::Context,
}

impl Usb {
    /// Create a libusb context. Fails (without panicking) where there is no USB, e.g. CI.
    pub fn new() -> Result<Usb> {
        Ok(Usb { context: rusb::Context::new().map_err(|e| map_error(e, "libusb init"))? })
    }

    /// Every D435 / D435i / D415 on the bus.
    pub fn list(&self) -> Result<Vec<CameraInfo>> {
        let mut out = Vec::new();
        for dev in self.context.devices().map_err(|e| map_error(e, "list devices"))?.iter() {
            let Ok(d) = dev.device_descriptor() else { continue };
            if d.vendor_id() != INTEL_VENDOR_ID {
                continue;
            }
            let Some(model) = model_name(d.product_id()) else { continue };
            out.push(CameraInfo {
                bus: dev.bus_number(),
                address: dev.address(),
                ports: dev.port_numbers().unwrap_or_default(),
                product_id: d.product_id(),
                model,
                speed: speed_of(dev.speed()),
            });
        }
        Ok(out)
    }

    /// Open the camera at `info`'s bus and address.
    pub fn open(&self, info: &CameraInfo) -> Result<RusbTransport> {
        for dev in self.context.devices().map_err(|e| map_error(e, "list devices"))?.iter() {
            if dev.bus_number() == info.bus && dev.address() == info.address {
                let handle = dev.open().map_err(|e| map_error(e, "open camera"))?;
                return Ok(RusbTransport {
                    handle: Arc::new(handle),
                    speed: speed_of(dev.speed()),
                    claimed: Mutex::new(Vec::new()),
                });
            }
        }
        Err(Error::new(ErrorKind::NotFound, format!("camera on bus {} address {}", info.bus, info.address)))
    }

    /// A connector that reopens the camera with this serial number (or the first camera when
    /// `serial` is `None`) after it re-enumerates.
    pub fn connector(self, serial: Option<String>) -> RusbConnector {
        RusbConnector { usb: self, serial }
    }
}

/// An open camera.
pub struct RusbTransport {
    /// Shared with the bulk queues, which must not outlive it.
    handle: Arc<rusb::DeviceHandle<rusb::Context>>,
    speed: Speed,
    claimed: Mutex<Vec<u8>>,
}

impl RusbTransport {
    fn read_descriptor(&self, ty: u8, len: usize) -> Result<Vec<u8>> {
        let mut buf = vec![0u8; len];
        let n = self
            .handle
            .read_control(0x80, GET_DESCRIPTOR, u16::from(ty) << 8, 0, &mut buf, DESCRIPTOR_TIMEOUT)
            .map_err(|e| map_error(e, "GET_DESCRIPTOR"))?;
        buf.truncate(n);
        Ok(buf)
    }
}

impl Transport for RusbTransport {
    fn device_descriptor(&self) -> Result<Vec<u8>> {
        self.read_descriptor(1, 18)
    }

    fn config_descriptor(&self) -> Result<Vec<u8>> {
        let head = self.read_descriptor(2, 9)?;
        if head.len() < 4 {
            return Err(Error::protocol(format!("configuration descriptor header of {} bytes", head.len())));
        }
        let total = u16::from_le_bytes([head[2], head[3]]) as usize;
        self.read_descriptor(2, total)
    }

    fn read_string(&self, index: u8) -> Result<String> {
        self.handle.read_string_descriptor_ascii(index).map_err(|e| map_error(e, "read string descriptor"))
    }

    fn speed(&self) -> Speed {
        self.speed
    }

    fn control_in(&self, setup: Setup, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        self.handle
            .read_control(setup.request_type, setup.request, setup.value, setup.index, buf, timeout)
            .map_err(|e| map_error(e, &format!("control IN {setup}")))
    }

    fn control_out(&self, setup: Setup, data: &[u8], timeout: Duration) -> Result<usize> {
        self.handle
            .write_control(setup.request_type, setup.request, setup.value, setup.index, data, timeout)
            .map_err(|e| map_error(e, &format!("control OUT {setup}")))
    }

    fn bulk_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        self.handle
            .read_bulk(endpoint, buf, timeout)
            .map_err(|e| map_error(e, &format!("bulk IN {endpoint:#04x}")))
    }

    fn interrupt_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        self.handle
            .read_interrupt(endpoint, buf, timeout)
            .map_err(|e| map_error(e, &format!("interrupt IN {endpoint:#04x}")))
    }

    fn bulk_in_queue(&self, endpoint: u8, size: usize, depth: usize) -> Result<Box<dyn BulkInQueue>> {
        Ok(Box::new(LibusbQueue::open(self.handle.clone(), endpoint, size, depth)?))
    }

    fn bulk_out(&self, endpoint: u8, data: &[u8], timeout: Duration) -> Result<usize> {
        self.handle
            .write_bulk(endpoint, data, timeout)
            .map_err(|e| map_error(e, &format!("bulk OUT {endpoint:#04x}")))
    }

    fn claim_interface(&self, interface: u8) -> Result<()> {
        self.handle
            .claim_interface(interface)
            .map_err(|e| map_error(e, &format!("claim interface {interface}")))?;
        self.claimed.lock().unwrap_or_else(|p| p.into_inner()).push(interface);
        Ok(())
    }

    fn release_interface(&self, interface: u8) -> Result<()> {
        self.claimed.lock().unwrap_or_else(|p| p.into_inner()).retain(|&i| i != interface);
        self.handle
            .release_interface(interface)
            .map_err(|e| map_error(e, &format!("release interface {interface}")))
    }

    fn detach_kernel_driver(&self, interface: u8) -> Result<bool> {
        match self.handle.kernel_driver_active(interface) {
            Ok(true) => self
                .handle
                .detach_kernel_driver(interface)
                .map(|()| true)
                .map_err(|e| map_error(e, &format!("detach kernel driver from interface {interface}"))),
            Ok(false) | Err(rusb::Error::NotSupported) => Ok(false),
            Err(e) => Err(map_error(e, &format!("query kernel driver on interface {interface}"))),
        }
    }

    fn attach_kernel_driver(&self, interface: u8) -> Result<()> {
        self.handle
            .attach_kernel_driver(interface)
            .map_err(|e| map_error(e, &format!("attach kernel driver to interface {interface}")))
    }

    fn clear_halt(&self, endpoint: u8) -> Result<()> {
        self.handle.clear_halt(endpoint).map_err(|e| map_error(e, &format!("clear halt {endpoint:#04x}")))
    }

    fn reset(&self) -> Result<()> {
        match self.handle.reset() {
            // libusb reports NotFound when the device re-enumerated with new descriptors.
            Ok(()) | Err(rusb::Error::NotFound) => Ok(()),
            Err(e) => Err(map_error(e, "reset")),
        }
    }
}

impl Drop for RusbTransport {
    fn drop(&mut self) {
        let claimed = std::mem::take(&mut *self.claimed.lock().unwrap_or_else(|p| p.into_inner()));
        for i in claimed {
            let _ = self.handle.release_interface(i);
        }
    }
}

/// Reopens one camera (by serial number) after it re-enumerated.
pub struct RusbConnector {
    usb: Usb,
    serial: Option<String>,
}

impl Connector for RusbConnector {
    fn open(&self) -> Result<Box<dyn Transport>> {
        for info in self.usb.list()? {
            let t = match self.usb.open(&info) {
                Ok(t) => t,
                Err(e) if e.kind() == ErrorKind::Access => return Err(e),
                Err(_) => continue,
            };
            match &self.serial {
                None => return Ok(Box::new(t)),
                Some(want) => {
                    let d = crate::descriptors::DeviceDescriptor::parse(&t.device_descriptor()?)?;
                    if d.i_serial != 0 && t.read_string(d.i_serial).is_ok_and(|s| s.trim() == want) {
                        return Ok(Box::new(t));
                    }
                }
            }
        }
        Err(Error::new(
            ErrorKind::NotFound,
            match &self.serial {
                Some(s) => format!("RealSense camera with serial {s}"),
                None => "RealSense camera (8086:0b07/0b3a/0ad3)".to_string(),
            },
        ))
    }
}
