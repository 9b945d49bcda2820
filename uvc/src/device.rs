//! One open camera: descriptors parsed, interfaces claimed, the depth XU and hardware monitor
//! located. Everything is found from the descriptors (the XU by GUID, the HWM pipe by class
//! 0xFF, the streams by format GUID), never by hard-coded numbers.
//!
//! Opening follows librealsense's libusb backend (`../shared/d435-protocol.md` section 1.4):
//! detach `uvcvideo` and claim each VideoControl interface with its VideoStreaming interfaces,
//! retrying a `Busy` claim twice after 10 ms.

use std::sync::Arc;
use std::time::Duration;

use crate::INTEL_VENDOR_ID;
use crate::advanced::{self, DepthTable, Query};
use crate::calib::{self, CoefficientsTable, RgbTable};
use crate::depth_config::{self, DepthConfig};
use crate::descriptors::{Configuration, DeviceDescriptor, Link, class};
use crate::error::{Error, ErrorKind, Result};
use crate::hwm::{FirmwareVersion, HwMonitor, Route};
use crate::product;
use crate::transport::{Connector, Transport};
use crate::xu::DepthXu;

/// Which pipe to send HWM commands through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HwmPipe {
    /// The depth XU (librealsense's default, `HWM_OVER_XU` on; works on USB 2 too).
    #[default]
    Xu,
    /// The vendor bulk interface where there is one, else the XU.
    BulkIfPresent,
}

/// Claim retries on `Busy` and their spacing (librealsense: twice, 10 ms).
const CLAIM_RETRIES: u32 = 2;
const CLAIM_RETRY_DELAY: Duration = Duration::from_millis(10);

/// What `brickseg devices` shows.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraInfo {
    /// Model name.
    pub model: &'static str,
    /// USB product id.
    pub product_id: u16,
    /// Serial (GVD optic module serial).
    pub serial: String,
    /// Firmware version (GVD).
    pub firmware: FirmwareVersion,
    /// USB link.
    pub link: Link,
    /// Advanced mode on?
    pub advanced_mode: bool,
    /// The depth table, when advanced mode is on.
    pub depth_table: Option<DepthTable>,
    /// HWM route in use.
    pub hwm_route: Route,
}

/// An open, claimed camera.
pub struct Camera {
    transport: Arc<dyn Transport>,
    /// The device descriptor.
    pub device: DeviceDescriptor,
    /// The configuration.
    pub config: Configuration,
    /// The link.
    pub link: Link,
    xu: DepthXu,
    hwm: HwMonitor,
    /// Claimed interfaces, and whether a kernel driver was detached from each.
    claimed: Vec<(u8, bool)>,
}

/// The model name with what the GVD adds: the D435f (a D435 with an IR-pass filter) has the
/// D435's product id and says so in its GVD's IR-filter flag.
pub fn model_for(product_id: u16, gvd: &crate::hwm::Gvd) -> Option<&'static str> {
    match (product_id, gvd.ir_filter) {
        (product::D435, Some(true)) => Some("Intel RealSense D435f"),
        _ => crate::product::model_name(product_id),
    }
}

/// librealsense's minimum firmware for the product (D435i: 5.12.7.100; D435, D435f, D415:
/// 5.8.15.0).
pub fn min_firmware(product_id: u16) -> crate::hwm::FirmwareVersion {
    match product_id {
        product::D435I => crate::hwm::MIN_FIRMWARE_D435I,
        _ => crate::hwm::MIN_FIRMWARE_D435,
    }
}

/// Claims `iface`, detaching its kernel driver first; true when there was one to detach.
fn claim(t: &dyn Transport, iface: u8) -> Result<bool> {
    let detached = t.detach_kernel_driver(iface)?;
    let mut tries = 0;
    loop {
        match t.claim_interface(iface) {
            Err(e) if e.kind() == ErrorKind::Busy && tries < CLAIM_RETRIES => {
                tries += 1;
                std::thread::sleep(CLAIM_RETRY_DELAY);
            }
            other => return other.map(|()| detached),
        }
    }
}

impl Camera {
    /// Parse, check identity, claim the video interfaces (and the vendor one if used).
    pub fn open(transport: Box<dyn Transport>, pipe: HwmPipe) -> Result<Camera> {
        let transport: Arc<dyn Transport> = Arc::from(transport);
        let device = DeviceDescriptor::parse(&transport.device_descriptor()?)
            .map_err(|e| Error::parse("device descriptor", e))?;
        if device.vendor_id != INTEL_VENDOR_ID || crate::product::model_name(device.product_id).is_none() {
            return Err(Error::new(
                ErrorKind::NotFound,
                format!("{:04x}:{:04x} is not a D435/D435i/D415", device.vendor_id, device.product_id),
            ));
        }
        let config = Configuration::parse(&transport.config_descriptor()?)
            .map_err(|e| Error::parse("configuration descriptor", e))?;
        let link = Link::detect(&device, transport.speed());
        if link == Link::Usb2 {
            tracing::warn!("{}", link.describe());
        }
        let mut claimed = Vec::new();
        for (vc_iface, vc) in config.video_controls() {
            for iface in std::iter::once(vc_iface.number()).chain(vc.header.interfaces.iter().copied()) {
                let detached = claim(&*transport, iface).map_err(|e| e.within("open camera"))?;
                claimed.push((iface, detached));
            }
        }
        let xu = DepthXu::find(transport.clone(), &config)?;
        let route = match (pipe, config.hwm_bulk_interface()) {
            (HwmPipe::BulkIfPresent, Some((interface, out_ep, in_ep))) => {
                let detached = claim(&*transport, interface)?;
                claimed.push((interface, detached));
                Route::Bulk { interface, out_ep, in_ep }
            }
            _ => Route::through(&xu),
        };
        let hwm = HwMonitor::new(transport.clone(), route);
        Ok(Camera { transport, device, config, link, xu, hwm, claimed })
    }

    /// The shared transport.
    pub fn transport(&self) -> Arc<dyn Transport> {
        self.transport.clone()
    }

    /// The hardware monitor.
    pub fn hwm(&self) -> &HwMonitor {
        &self.hwm
    }

    /// The depth extension unit.
    pub fn xu(&self) -> &DepthXu {
        &self.xu
    }

    /// `bcdUVC` of the VideoControl interface that owns streaming interface `vs`.
    pub fn bcd_uvc_for(&self, vs: u8) -> u16 {
        self.config.control_for_stream(vs).map_or(0x0100, |(_, vc)| vc.header.bcd_uvc)
    }

    /// Model, serial, firmware, link, advanced mode and depth table.
    pub fn info(&self) -> Result<CameraInfo> {
        let gvd = self.hwm.gvd()?;
        let model = model_for(self.device.product_id, &gvd).unwrap_or("unknown");
        let minimum = min_firmware(self.device.product_id);
        if gvd.firmware < minimum {
            tracing::warn!(model, firmware = %gvd.firmware, %minimum, "firmware older than librealsense supports");
        }
        let advanced_mode = advanced::is_enabled(&self.hwm)?;
        let depth_table =
            if advanced_mode { Some(advanced::get::<DepthTable>(&self.hwm, Query::Current)?) } else { None };
        Ok(CameraInfo {
            model,
            product_id: self.device.product_id,
            serial: gvd.serial,
            firmware: gvd.firmware,
            link: self.link,
            advanced_mode,
            depth_table,
            hwm_route: self.hwm.route(),
        })
    }

    /// Depth (table 25) and colour (table 32) calibration, CRC-checked.
    pub fn calibration(&self) -> Result<(CoefficientsTable, RgbTable)> {
        let c = CoefficientsTable::parse(&self.hwm.calibration_table(calib::COEFFICIENTS_TABLE_ID)?)
            .map_err(|e| Error::parse("coefficients table", e))?;
        let r = RgbTable::parse(&self.hwm.calibration_table(calib::RGB_TABLE_ID)?)
            .map_err(|e| Error::parse("RGB table", e))?;
        Ok((c, r))
    }

    /// Enable advanced mode if it is off: the camera resets, and the returned camera is the
    /// re-enumerated one (this one is consumed; its transport is dead).
    pub fn ensure_advanced_mode(
        self,
        connector: &dyn Connector,
        wait: Duration,
        pipe: HwmPipe,
    ) -> Result<Camera> {
        if advanced::is_enabled(&self.hwm)? {
            return Ok(self);
        }
        let t = advanced::enable(&self.hwm, connector, wait)?;
        drop(self);
        let cam = Camera::open(t, pipe)?;
        if !advanced::is_enabled(&cam.hwm)? {
            return Err(Error::protocol("advanced mode still off after EN_ADV and reset"));
        }
        Ok(cam)
    }

    /// Write the depth configuration (preset, then the depth table, verified).
    pub fn configure(&self, cfg: &DepthConfig) -> Result<DepthTable> {
        depth_config::configure(&self.hwm, &self.xu, cfg)
    }

    /// Write an advanced-mode JSON (the RealSense Viewer's): its groups read back and checked,
    /// its depth-sensor controls range-checked ([`crate::viewer_json::apply`]).
    pub fn apply_viewer_json(&self, json: &crate::viewer_json::ViewerJson) -> Result<()> {
        crate::viewer_json::apply(&self.hwm, &self.xu, json)
    }

    /// Reset the camera (it re-enumerates; this camera is then dead).
    pub fn hardware_reset(self) -> Result<()> {
        self.hwm.hardware_reset()
    }

    /// Vendor interface present? (Not on the USB 2 descriptor set, inferred.)
    pub fn has_vendor_interface(&self) -> bool {
        self.config.interfaces.iter().any(|i| i.descriptor.class == class::VENDOR)
    }
}

impl Drop for Camera {
    fn drop(&mut self) {
        for &(i, detached) in &self.claimed {
            let released = self.transport.release_interface(i);
            // The kernel driver gets back what brickseg took from it; a camera that is gone
            // (unplugged, reset) has nothing to give back.
            if !detached || released.as_ref().is_err_and(|e| e.kind() == ErrorKind::Disconnected) {
                continue;
            }
            if let Err(e) = self.transport.attach_kernel_driver(i)
                && e.kind() != ErrorKind::Disconnected
            {
                tracing::warn!(interface = i, error = %e, "giving the interface back to the kernel driver failed");
            }
        }
    }
}
