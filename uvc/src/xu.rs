//! UVC class request codes and the D4xx depth extension unit's control selectors
//! (`../shared/d435-protocol.md` sections 2.1 and 3; librealsense `src/ds/ds-private.h`).
//!
//! The unit id and the VideoControl interface are never assumed: [`DepthXu::find`] takes them
//! from the parsed descriptors by the XU's GUID (unit 3 on interface 0 in the D435 dump).

use std::sync::Arc;

use crate::descriptors::{Configuration, Guid};
use crate::error::{Error, ErrorKind, ParseError, ParseProblem, Reader, Result};
use std::time::Duration;

use crate::transport::{CLASS_INTERFACE_IN, CLASS_INTERFACE_OUT, Setup, Transport};

/// SET_CUR (UVC 1.5 table A-8).
pub const SET_CUR: u8 = 0x01;
/// GET_CUR.
pub const GET_CUR: u8 = 0x81;
/// GET_MIN.
pub const GET_MIN: u8 = 0x82;
/// GET_MAX.
pub const GET_MAX: u8 = 0x83;
/// GET_RES.
pub const GET_RES: u8 = 0x84;
/// GET_LEN.
pub const GET_LEN: u8 = 0x85;
/// GET_INFO.
pub const GET_INFO: u8 = 0x86;
/// GET_DEF.
pub const GET_DEF: u8 = 0x87;

/// `DS5_HWMONITOR`: the HWM tunnel, 1024 bytes.
pub const HWMONITOR: u8 = 0x01;
/// `DS5_DEPTH_EMITTER_ENABLED`: u8, 0 off, 1 laser, 2 laser auto, 3 LED.
pub const EMITTER_ENABLED: u8 = 0x02;
/// `DS5_EXPOSURE`: u32, depth exposure in µs.
pub const EXPOSURE: u8 = 0x03;
/// `DS5_LASER_POWER`: u16, mW.
pub const LASER_POWER: u8 = 0x04;
/// `DS5_ERROR_REPORTING`: u8 error code, polled by librealsense once a second.
pub const ERROR_REPORTING: u8 = 0x07;
/// `DS5_ASIC_AND_PROJECTOR_TEMPERATURES`: 4 bytes.
pub const TEMPERATURES: u8 = 0x09;
/// `DS5_ENABLE_AUTO_EXPOSURE`: u8.
pub const AUTO_EXPOSURE: u8 = 0x0B;

/// The depth extension unit's projector and ASIC temperatures (XU control 0x09:
/// u8 projector valid, u8 ASIC valid, i8 projector °C, i8 ASIC °C;
/// `../shared/d435-protocol.md` section 3). Only valid while streaming.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Temperatures {
    /// Projector temperature in °C, when the firmware marks it valid.
    pub projector_c: Option<i8>,
    /// ASIC temperature in °C, when valid.
    pub asic_c: Option<i8>,
}

impl Temperatures {
    /// Parse the 4-byte control value.
    pub fn parse(buf: &[u8]) -> Result<Temperatures, ParseError> {
        let r = Reader::new(buf, "temperature control", 0);
        r.need(4)?;
        if buf.len() != 4 {
            return Err(r.err(
                0,
                ParseProblem::BadLength { field: "control length", value: buf.len(), expected: "4".into() },
            ));
        }
        Ok(Temperatures {
            projector_c: (r.u8(0)? != 0).then_some(r.u8(2)? as i8),
            asic_c: (r.u8(1)? != 0).then_some(r.u8(3)? as i8),
        })
    }
}

/// Tries of an XU request that fails, and the pause between them: librealsense wraps every XU
/// access in up to 100 tries 10 ms apart whatever the failure (`retry_controls_work_around`,
/// src/platform/uvc-device.h; `../shared/d435-protocol.md` section 2.1). See `retry` for the
/// failures no retry can cure, which fail at once here.
pub const XU_RETRIES: u32 = 100;
/// Pause between XU retries.
pub const XU_RETRY_DELAY: Duration = Duration::from_millis(10);
/// Timeout of one XU control transfer (librealsense: 100 ms).
pub const XU_TIMEOUT: Duration = Duration::from_millis(100);

/// Send a class request to an extension unit control, retrying failures (see `retry`).
pub fn xu_set(t: &dyn Transport, interface: u8, unit: u8, selector: u8, data: &[u8]) -> Result<()> {
    let setup = Setup {
        request_type: CLASS_INTERFACE_OUT,
        request: SET_CUR,
        value: u16::from(selector) << 8,
        index: (u16::from(unit) << 8) | u16::from(interface),
    };
    retry(|| t.control_out(setup, data, XU_TIMEOUT).map(|_| ()))
}

/// Read an extension unit control with `request` (GET_CUR, GET_MIN, ...), retrying failures (see
/// `retry`).
pub fn xu_get(
    t: &dyn Transport,
    interface: u8,
    unit: u8,
    selector: u8,
    request: u8,
    buf: &mut [u8],
) -> Result<usize> {
    let setup = Setup {
        request_type: CLASS_INTERFACE_IN,
        request,
        value: u16::from(selector) << 8,
        index: (u16::from(unit) << 8) | u16::from(interface),
    };
    retry(|| t.control_in(setup, buf, XU_TIMEOUT))
}

/// Up to [`XU_RETRIES`] tries, [`XU_RETRY_DELAY`] apart, of an XU transfer, as librealsense
/// does for any failure (a STALL, a timeout of a slow GET_CUR, an I/O error). Not retried,
/// where librealsense would spend a second on it: the device gone (the streamer's reconnect
/// cures that), no permission, no such interface or endpoint, and a request we built wrong.
fn retry<T>(mut f: impl FnMut() -> Result<T>) -> Result<T> {
    let mut tries = 0;
    loop {
        match f() {
            Err(e) if retryable(e.kind()) && tries + 1 < XU_RETRIES => {
                tries += 1;
                tracing::debug!(tries, error = %e, "XU request failed, retrying");
                std::thread::sleep(XU_RETRY_DELAY);
            }
            other => return other,
        }
    }
}

/// Whether another try of a failed XU transfer can succeed.
fn retryable(kind: ErrorKind) -> bool {
    !matches!(
        kind,
        ErrorKind::Disconnected | ErrorKind::Access | ErrorKind::NotFound | ErrorKind::InvalidArgument
    )
}

/// The depth extension unit of one camera, located from its descriptors.
#[derive(Clone)]
pub struct DepthXu {
    transport: Arc<dyn Transport>,
    /// VideoControl interface number.
    pub interface: u8,
    /// Unit id.
    pub unit: u8,
}

impl DepthXu {
    /// Find the depth XU ([`Guid::DEPTH_XU`]) in `config`.
    pub fn find(transport: Arc<dyn Transport>, config: &Configuration) -> Result<DepthXu> {
        let (iface, xu) = config.find_extension_unit(&Guid::DEPTH_XU).ok_or_else(|| {
            Error::new(ErrorKind::NotFound, format!("depth extension unit {}", Guid::DEPTH_XU))
        })?;
        if !xu.has_control(HWMONITOR) {
            return Err(Error::protocol("depth extension unit does not advertise control 1 (HWMONITOR)"));
        }
        Ok(DepthXu { transport, interface: iface.number(), unit: xu.id })
    }

    /// Write a control.
    pub fn set(&self, selector: u8, data: &[u8]) -> Result<()> {
        xu_set(&*self.transport, self.interface, self.unit, selector, data)
            .map_err(|e| e.within(&format!("XU control {selector:#04x} SET_CUR")))
    }

    /// Read a control (`request` GET_CUR, GET_MIN, GET_MAX, GET_DEF...), exactly `N` bytes.
    pub fn get<const N: usize>(&self, selector: u8, request: u8) -> Result<[u8; N]> {
        let mut buf = [0u8; N];
        let n = xu_get(&*self.transport, self.interface, self.unit, selector, request, &mut buf)
            .map_err(|e| e.within(&format!("XU control {selector:#04x} request {request:#04x}")))?;
        if n != N {
            return Err(Error::protocol(format!("XU control {selector:#04x}: {n} bytes, expected {N}")));
        }
        Ok(buf)
    }

    /// Projector and ASIC temperatures.
    pub fn temperatures(&self) -> Result<Temperatures> {
        let b = self.get::<4>(TEMPERATURES, GET_CUR)?;
        Temperatures::parse(&b).map_err(|e| Error::parse("temperatures", e))
    }

    /// Depth exposure, µs.
    pub fn exposure_us(&self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.get::<4>(EXPOSURE, GET_CUR)?))
    }

    /// Set the depth exposure, µs, after checking it against the device's GET_MIN/GET_MAX.
    pub fn set_exposure_us(&self, us: u32) -> Result<()> {
        let min = u32::from_le_bytes(self.get::<4>(EXPOSURE, GET_MIN)?);
        let max = u32::from_le_bytes(self.get::<4>(EXPOSURE, GET_MAX)?);
        if !(min..=max).contains(&us) {
            return Err(Error::invalid(format!(
                "depth exposure {us} us outside the device range {min}..={max}"
            )));
        }
        self.set(EXPOSURE, &us.to_le_bytes())
    }

    /// Laser power, mW.
    pub fn laser_power(&self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.get::<2>(LASER_POWER, GET_CUR)?))
    }

    /// Set the laser power, mW, after checking it against the device's GET_MIN/GET_MAX.
    pub fn set_laser_power(&self, mw: u16) -> Result<()> {
        let min = u16::from_le_bytes(self.get::<2>(LASER_POWER, GET_MIN)?);
        let max = u16::from_le_bytes(self.get::<2>(LASER_POWER, GET_MAX)?);
        if !(min..=max).contains(&mw) {
            return Err(Error::invalid(format!(
                "laser power {mw} mW outside the device range {min}..={max}"
            )));
        }
        self.set(LASER_POWER, &mw.to_le_bytes())
    }

    /// Depth auto-exposure on?
    pub fn auto_exposure(&self) -> Result<bool> {
        Ok(self.get::<1>(AUTO_EXPOSURE, GET_CUR)?[0] != 0)
    }

    /// Turn depth auto-exposure on or off.
    pub fn set_auto_exposure(&self, on: bool) -> Result<()> {
        self.set(AUTO_EXPOSURE, &[u8::from(on)])
    }

    /// Emitter mode (0 off, 1 laser, 2 laser auto, 3 LED).
    pub fn emitter(&self) -> Result<u8> {
        Ok(self.get::<1>(EMITTER_ENABLED, GET_CUR)?[0])
    }

    /// Set the emitter mode.
    pub fn set_emitter(&self, mode: u8) -> Result<()> {
        if mode > 3 {
            return Err(Error::invalid(format!("emitter mode {mode}: 0 off, 1 laser, 2 laser auto, 3 LED")));
        }
        self.set(EMITTER_ENABLED, &[mode])
    }
}
