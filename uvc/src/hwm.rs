//! The hardware monitor (HWM): the D4xx firmware's command channel, used for firmware version
//! and serial (GVD), calibration tables, advanced mode and reset.
//!
//! Framing (`../shared/d435-protocol.md` section 4.1, from librealsense `src/hw-monitor.cpp`):
//! a request is `[u16 size][u16 magic 0xCDAB][u32 opcode][u32 p1..p4][data]`, little-endian,
//! where `size` counts the bytes after itself and the magic (20 + data), and the whole request
//! fits the 1024-byte HWM buffer. A reply starts with a u32: the opcode echoed on success, or a
//! negative status (section 4.2, table [`HwmStatus`]); the payload follows.
//!
//! Two transports carry the same bytes (section 3.1):
//! - the depth extension unit's control 1 (`DS5_HWMONITOR`): SET_CUR with the request padded to
//!   1024 bytes, then GET_CUR of 1024 bytes whose last u32 (offset 1020) is the payload length
//!   after the 4-byte status;
//! - the vendor-specific bulk interface (5 on the D435): bulk OUT the exact request, bulk IN up
//!   to 1024 bytes; the reply is what arrived.
//!
//! Commands are serialised: the firmware has one HWM buffer (librealsense `locked_transfer`).

use std::fmt;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::error::{Error, ErrorKind, ParseError, ParseProblem, Reader, Result};
use crate::transport::Transport;
use crate::xu::{self, xu_get, xu_set};

/// The HWM buffer size (librealsense `HW_MONITOR_BUFFER_SIZE`).
pub const BUFFER_SIZE: usize = 1024;
/// Request header size without data (`size_of_command_without_data`).
pub const HEADER_SIZE: usize = 24;
/// Largest data payload of a request: 1024 - 24 (librealsense caps it at 1000,
/// `HW_MONITOR_COMMAND_SIZE`, which is the same number).
pub const MAX_DATA: usize = BUFFER_SIZE - HEADER_SIZE;
/// The magic after the size field, stored little-endian as `AB CD`.
pub const MAGIC: u16 = 0xCDAB;
/// Offset of the reply-length word in an XU-tunnel reply (`HW_MONITOR_DATA_SIZE_OFFSET`).
pub const XU_REPLY_LENGTH_OFFSET: usize = 1020;
/// Bulk-interface reply timeout (librealsense `command_transfer_usb`: 5000 ms).
pub const BULK_TIMEOUT: Duration = Duration::from_millis(5000);

/// Opcodes (`../shared/d435-protocol.md` section 4.3, librealsense `src/ds/ds-private.h` `fw_cmd`).
pub mod opcode {
    /// Read registers p1..p2.
    pub const MRD: u32 = 0x01;
    /// Get version data: firmware version, serials, capabilities.
    pub const GVD: u32 = 0x10;
    /// Read a calibration table, p1 = table id.
    pub const GETINTCAL: u32 = 0x15;
    /// Hardware reset; no reply (the device drops off the bus).
    pub const HWRST: u32 = 0x20;
    /// Get ASIC temperature.
    pub const GTEMP: u32 = 0x2A;
    /// Write an advanced-mode group, p1 = group id, data = the group struct.
    pub const SET_ADV: u32 = 0x2B;
    /// Read an advanced-mode group, p1 = group id, p2 = 0 current / 1 min / 2 max.
    pub const GET_ADV: u32 = 0x2C;
    /// Enable (p1 = 1) or disable (p1 = 0) advanced mode; takes effect after HWRST.
    pub const EN_ADV: u32 = 0x2D;
    /// Query advanced mode: first payload byte non-zero = enabled.
    pub const UAMG: u32 = 0x30;
}

pub use crate::error::HwmStatus;

/// A hardware-monitor request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Command {
    /// The opcode (an 8-bit `fw_cmd` value, zero-extended).
    pub opcode: u32,
    /// Parameters 1..4.
    pub params: [u32; 4],
    /// Data after the header (at most [`MAX_DATA`] bytes).
    pub data: Vec<u8>,
}

impl Command {
    /// A command with parameters and no data.
    pub fn new(opcode: u32, params: [u32; 4]) -> Self {
        Command { opcode, params, data: Vec::new() }
    }

    /// Encode the request bytes.
    pub fn encode(&self) -> Result<Vec<u8>> {
        if self.data.len() > MAX_DATA {
            return Err(Error::invalid(format!(
                "HWM opcode {:#04x}: {} data bytes, at most {MAX_DATA}",
                self.opcode,
                self.data.len()
            )));
        }
        let mut out = Vec::with_capacity(HEADER_SIZE + self.data.len());
        out.extend(((HEADER_SIZE - 4 + self.data.len()) as u16).to_le_bytes());
        out.extend(MAGIC.to_le_bytes());
        out.extend(self.opcode.to_le_bytes());
        for p in self.params {
            out.extend(p.to_le_bytes());
        }
        out.extend(&self.data);
        Ok(out)
    }

    /// Parse request bytes (what the firmware, or the simulator, receives). Trailing zero
    /// padding (the XU tunnel's 1024-byte buffer) is allowed after `size + 4` bytes.
    pub fn parse(buf: &[u8]) -> Result<Command, ParseError> {
        let r = Reader::new(buf, "HWM request", 0);
        r.need(HEADER_SIZE)?;
        let size = r.u16(0)? as usize;
        let magic = r.u16(2)?;
        if magic != MAGIC {
            return Err(r.err(
                2,
                ParseProblem::BadType { field: "magic", value: magic.into(), expected: "0xcdab".into() },
            ));
        }
        if size < HEADER_SIZE - 4 || size + 4 > BUFFER_SIZE {
            return Err(r.err(
                0,
                ParseProblem::BadLength {
                    field: "size",
                    value: size,
                    expected: format!("{}..={}", HEADER_SIZE - 4, BUFFER_SIZE - 4),
                },
            ));
        }
        r.need(size + 4)?;
        let params = [r.u32(8)?, r.u32(12)?, r.u32(16)?, r.u32(20)?];
        Ok(Command {
            opcode: r.u32(4)?,
            params,
            data: r.bytes(HEADER_SIZE, size + 4 - HEADER_SIZE)?.to_vec(),
        })
    }
}

/// Check a reply: the opcode echo gives the payload; a negative status gives a typed
/// `Device` error with the raw code.
pub fn parse_reply(opcode: u32, reply: &[u8]) -> Result<&[u8]> {
    if reply.len() < 4 {
        return Err(Error::protocol(format!(
            "HWM opcode {opcode:#04x}: reply of {} bytes, shorter than the 4-byte status",
            reply.len()
        )));
    }
    let word = u32::from_le_bytes([reply[0], reply[1], reply[2], reply[3]]);
    if word == opcode {
        return Ok(&reply[4..]);
    }
    let code = word as i32;
    if code < 0 {
        let status = HwmStatus::from_code(code);
        return Err(
            Error::new(ErrorKind::Device(status), format!("HWM opcode {opcode:#04x}")).with_raw(code.into())
        );
    }
    Err(Error::protocol(format!(
        "HWM opcode {opcode:#04x}: reply starts with {word:#x}, neither the opcode nor an error status"
    ))
    .with_raw(word.into()))
}

/// Encode a reply (firmware side; used by the simulator): the status word then the payload.
pub fn encode_reply(status: std::result::Result<u32, HwmStatus>, payload: &[u8]) -> Vec<u8> {
    let word = match status {
        Ok(opcode) => opcode,
        Err(s) => s.code() as u32,
    };
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend(word.to_le_bytes());
    out.extend(payload);
    out
}

/// Cut an XU-tunnel GET_CUR buffer down to the reply: the u32 at offset 1020 is the number of
/// bytes after the 4-byte status.
pub fn xu_reply(buf: &[u8]) -> Result<&[u8], ParseError> {
    let r = Reader::new(buf, "HWM XU reply", 0);
    r.need(BUFFER_SIZE)?;
    let n = r.u32(XU_REPLY_LENGTH_OFFSET)? as usize;
    if n > XU_REPLY_LENGTH_OFFSET - 4 {
        return Err(r.err(
            XU_REPLY_LENGTH_OFFSET,
            ParseProblem::BadLength {
                field: "reply length",
                value: n,
                expected: format!("<= {}", XU_REPLY_LENGTH_OFFSET - 4),
            },
        ));
    }
    Ok(&buf[..n + 4])
}

/// Firmware version `major.minor.patch.build`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct FirmwareVersion(pub [u8; 4]);

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [a, b, c, d] = self.0;
        write!(f, "{a}.{b}.{c}.{d}")
    }
}

/// Minimum firmware librealsense accepts for the D435/D415 (`d400_device_to_fw_min_version`,
/// `../shared/d435-protocol.md` section 1.1).
pub const MIN_FIRMWARE_D435: FirmwareVersion = FirmwareVersion([5, 8, 15, 0]);
/// librealsense's minimum firmware for the D435i (`../shared/d435-protocol.md` section 1.1;
/// `firmware_notes/firmware-versions.md`).
pub const MIN_FIRMWARE_D435I: FirmwareVersion = FirmwareVersion([5, 12, 7, 100]);

/// The GVD structure version from which the IR-filter flag at offset 164 is present.
pub const GVD_IR_FILTER_SINCE: u8 = 4;
/// Offset of the IR-filter flag (1 on the D435f, which shares the D435's product id).
pub const GVD_IR_FILTER_OFFSET: usize = 164;

/// The parts of the GVD reply brickseg uses (`../shared/d435-protocol.md` section 4.4;
/// offsets count from the first payload byte after the opcode echo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Gvd {
    /// GVD structure version (offset 2).
    pub gvd_version: u8,
    /// Firmware version (offsets 12..16, stored build-first).
    pub firmware: FirmwareVersion,
    /// "Camera locked" flag (offset 25).
    pub camera_locked: bool,
    /// Optic module serial: 6 bytes at 48 as 12 lowercase hex digits (the serial librealsense
    /// reports for the camera).
    pub serial: String,
    /// ASIC serial: 6 bytes at 64, same encoding.
    pub asic_serial: String,
    /// IR-filter flag (offset 164, GVD version 4 and later; `None` before, or when the reply
    /// is too short to hold it): set on the D435f.
    pub ir_filter: Option<bool>,
}

impl Gvd {
    /// Bytes needed for the fields above.
    pub const MIN_LEN: usize = 70;

    /// Parse a GVD payload.
    pub fn parse(payload: &[u8]) -> Result<Gvd, ParseError> {
        let r = Reader::new(payload, "GVD reply", 0);
        r.need(Self::MIN_LEN)?;
        let v = r.array::<4>(12)?;
        let hex = |b: &[u8]| b.iter().map(|x| format!("{x:02x}")).collect::<String>();
        let mut gvd = Gvd {
            gvd_version: r.u8(2)?,
            firmware: FirmwareVersion([v[3], v[2], v[1], v[0]]),
            camera_locked: r.u8(25)? != 0,
            serial: hex(r.bytes(48, 6)?),
            asic_serial: hex(r.bytes(64, 6)?),
            ir_filter: None,
        };
        if gvd.gvd_version >= GVD_IR_FILTER_SINCE && payload.len() > GVD_IR_FILTER_OFFSET {
            gvd.ir_filter = Some(r.u8(GVD_IR_FILTER_OFFSET)? == 1);
        }
        if gvd.firmware.0[0] == 0 {
            return Err(r.err(
                15,
                ParseProblem::BadValue {
                    field: "firmware major",
                    value: 0,
                    reason: "no D4xx firmware has major version 0",
                },
            ));
        }
        Ok(gvd)
    }
}

/// Which pipe carries HWM commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// The depth XU's control 1 on VideoControl `interface`, unit `unit`.
    Xu {
        /// VideoControl interface number.
        interface: u8,
        /// Extension unit id.
        unit: u8,
    },
    /// The vendor interface's bulk endpoints.
    Bulk {
        /// Interface number.
        interface: u8,
        /// Bulk OUT endpoint.
        out_ep: u8,
        /// Bulk IN endpoint.
        in_ep: u8,
    },
}

impl Route {
    /// The route through the depth extension unit `xu` (its control 1, `DS5_HWMONITOR`).
    pub fn through(xu: &xu::DepthXu) -> Route {
        Route::Xu { interface: xu.interface, unit: xu.unit }
    }
}

/// The hardware monitor of one camera.
pub struct HwMonitor {
    transport: Arc<dyn Transport>,
    route: Route,
    lock: Mutex<()>,
}

impl HwMonitor {
    /// A monitor over `route`.
    pub fn new(transport: Arc<dyn Transport>, route: Route) -> Self {
        HwMonitor { transport, route, lock: Mutex::new(()) }
    }

    /// The route in use.
    pub fn route(&self) -> Route {
        self.route
    }

    /// Send `cmd` and return the reply payload after the opcode echo.
    pub fn execute(&self, cmd: &Command) -> Result<Vec<u8>> {
        let request = cmd.encode()?;
        let _guard = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        let ctx = |e: Error| e.within(&format!("HWM opcode {:#04x}", cmd.opcode));
        let reply = match self.route {
            Route::Xu { interface, unit } => {
                let mut buf = vec![0u8; BUFFER_SIZE];
                buf[..request.len()].copy_from_slice(&request);
                xu_set(&*self.transport, interface, unit, xu::HWMONITOR, &buf).map_err(ctx)?;
                let n = xu_get(&*self.transport, interface, unit, xu::HWMONITOR, xu::GET_CUR, &mut buf)
                    .map_err(ctx)?;
                if n != BUFFER_SIZE {
                    return Err(Error::protocol(format!(
                        "HWM opcode {:#04x}: XU reply of {n} bytes, expected {BUFFER_SIZE}",
                        cmd.opcode
                    )));
                }
                xu_reply(&buf)?.to_vec()
            }
            Route::Bulk { out_ep, in_ep, .. } => {
                let sent = self.transport.bulk_out(out_ep, &request, BULK_TIMEOUT).map_err(ctx)?;
                if sent != request.len() {
                    return Err(Error::protocol(format!(
                        "HWM opcode {:#04x}: sent {sent} of {} bytes",
                        cmd.opcode,
                        request.len()
                    )));
                }
                let mut buf = vec![0u8; BUFFER_SIZE];
                let n = self.transport.bulk_in(in_ep, &mut buf, BULK_TIMEOUT).map_err(ctx)?;
                buf.truncate(n);
                buf
            }
        };
        Ok(parse_reply(cmd.opcode, &reply)?.to_vec())
    }

    /// Send `cmd` without reading a reply (HWRST: the device resets before it could answer).
    pub fn send_only(&self, cmd: &Command) -> Result<()> {
        let request = cmd.encode()?;
        let _guard = self.lock.lock().unwrap_or_else(|p| p.into_inner());
        match self.route {
            Route::Xu { interface, unit } => {
                let mut buf = vec![0u8; BUFFER_SIZE];
                buf[..request.len()].copy_from_slice(&request);
                xu_set(&*self.transport, interface, unit, xu::HWMONITOR, &buf)
            }
            Route::Bulk { out_ep, .. } => self.transport.bulk_out(out_ep, &request, BULK_TIMEOUT).map(|_| ()),
        }
    }

    /// Firmware version, serials (GVD).
    pub fn gvd(&self) -> Result<Gvd> {
        let payload = self.execute(&Command::new(opcode::GVD, [0; 4]))?;
        Gvd::parse(&payload).map_err(|e| Error::parse("GVD", e))
    }

    /// Read calibration table `id` (header and body, CRC checked by [`crate::calib`]).
    pub fn calibration_table(&self, id: u32) -> Result<Vec<u8>> {
        self.execute(&Command::new(opcode::GETINTCAL, [id, 0, 0, 0]))
    }

    /// Reset the camera. It drops off the bus and re-enumerates; every transport to it is then
    /// `Disconnected`.
    pub fn hardware_reset(&self) -> Result<()> {
        self.send_only(&Command::new(opcode::HWRST, [0; 4]))
    }
}
