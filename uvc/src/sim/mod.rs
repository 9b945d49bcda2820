//! A simulated D435 that answers like the firmware, so the whole configure-and-stream path runs
//! in tests without a camera.
//!
//! What it models, and where each behaviour comes from:
//! - descriptors of the real D435 ([`d435_descriptors`], from the USB 3.2 `lsusb -v` dump);
//!   string descriptors; USB 2 variant (inferred, see that module);
//! - `uvcvideo` bound to the video interfaces: claiming or sending class requests to one before
//!   `detach_kernel_driver` fails with `Busy`, as usbfs does;
//! - UVC probe/commit on the three VideoStreaming interfaces, validated against the
//!   descriptors (an unknown format/frame/interval STALLs, like a real UVC device);
//! - the depth XU: HWMONITOR tunnel (reply length at byte 1020), emitter, exposure (GET_MIN /
//!   GET_MAX 1..165000 µs), laser power, temperatures (valid only while streaming);
//! - the hardware monitor over the XU and the vendor bulk pipe: GVD, GETINTCAL 25/32 with CRC,
//!   UAMG, EN_ADV (takes effect at the next reset, persists), GET_ADV/SET_ADV with the depth
//!   table's ranges (VALUE_OUT_OF_RANGE), HWRST (drops off the bus, comes back after
//!   `reenumeration`); unknown opcodes answer WRONG_COMMAND. Advanced-mode tables return to
//!   their defaults at a reset (inferred from users having to reload settings after a power
//!   cycle); whether GET_ADV with advanced mode off answers COMMAND_IS_LOCKED is our choice;
//! - bulk streaming: one transfer per frame, header + RealSense metadata + pixels, Z16 depth of
//!   a plane at [`SimOptions::wall_mm`] honouring the depth table's units and clamps, YUYV
//!   colour; optional real-time pacing at the committed frame rate, with frames lost when the
//!   host has no transfer submitted (the `bulk` model, which is what transfers in flight are
//!   for);
//! - injected [`Fault`]s, from Rust or from the command line ([`schedule`]).
//!
//! The firmware's side of the wire is its own ([`wire`], [`d435_descriptors`]): HWM request
//! framing, reply codes, opcodes, group sizes, the depth table and its layout, calibration-table
//! sealing, the probe/commit block, XU selectors, UVC requests, the payload header with its
//! metadata blocks, and its interfaces, formats and frames (the tables its descriptor bytes
//! are written from, never parsed back) are written from `shared/d435-protocol.md` and the
//! lsusb dumps, not taken from the client's `descriptors`, `hwm`, `advanced`, `calib`,
//! `probe`, `xu` and `payload` modules, so a mistake on one side is caught by the other. Two
//! things are not documented and stay the simulator's choice: the depth table's GET_ADV
//! minimum and maximum ([`DEPTH_TABLE_MIN`], [`DEPTH_TABLE_MAX`]; the document's section 10:
//! the firmware's ranges were not found in librealsense, which reads them from the device), and
//! the USB 2 descriptors past the configuration header (the shared USB 2 dump holds only the
//! device descriptor, the configuration header and the first IAD; see [`d435_descriptors`]).

mod bulk;
pub mod d435_descriptors;
pub mod schedule;
pub mod wire;

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crate::descriptors::Link;
use crate::error::{Error, ErrorKind, Result};
use crate::transport::{BulkInQueue, Connector, Setup, Speed, Transport};
use d435_descriptors::Layout;
pub use wire::depth_table::Table as FirmwareDepthTable;
use wire::probe::{self as vs, Negotiated};
use wire::{op, status};

/// Faults to inject.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Fault {
    /// The endpoint halts: every bulk IN answers STALL until `clear_halt`.
    Stall(u8),
    /// The next frame on the endpoint arrives cut short by this many bytes.
    ShortTransfer(u8, usize),
    /// The next frame's header has the ERR bit set.
    ErrBit(u8),
    /// The next frame on the (depth) endpoint carries a Depth Control metadata block of 48
    /// bytes instead of 60, as firmware with other block sizes might send.
    ShortMetadata(u8),
    /// The camera drops off the bus now (cable pulled) and comes back after the
    /// re-enumeration time.
    Disconnect,
    /// The endpoint stops sending until `clear_halt` (what the librealsense watchdog cures).
    Stuck(u8),
    /// The streaming interface is wedged: nothing until the next probe/commit (clearing the
    /// halt is not enough; the watchdog's second stage, reopen, cures it).
    Wedged(u8),
    /// The next frame on the endpoint is this late (its PTS and arrival both shifted).
    Late(u8, Duration),
    /// The device skips this many frames (as when it cannot get them out in time): the frame
    /// counter jumps, which is how a host sees frames lost before they reached it.
    DropFrames(u8, u32),
    /// The camera sends this status packet on the VideoControl interrupt endpoint (raw bytes,
    /// so malformed ones can be sent too).
    Status(Vec<u8>),
    /// The next `n` extension-unit requests STALL (librealsense retries these).
    XuStall(u32),
    /// The next `n` extension-unit requests time out (the firmware slow to answer; librealsense
    /// retries every failed XU request, not only STALLs).
    XuTimeout(u32),
    /// The next probe/commit GET (GET_CUR, GET_MAX, ...) transfers only this many bytes of the
    /// block (librealsense ignores the transferred count).
    ShortProbeReply(usize),
    /// The next HWM command answers this status code (`wire::status`, or any negative code).
    HwmError(i32),
    /// The next SET_ADV answers success but stores nothing (what the read-back check is for).
    LoseSetAdv,
}

/// How the simulated camera is set up.
#[derive(Debug, Clone)]
pub struct SimOptions {
    /// USB 3 or USB 2 link.
    pub link: Link,
    /// Advanced mode enabled at power-up (many units ship with it on, issue #7399).
    pub advanced_mode: bool,
    /// Pace frames at the committed rate (real time) or deliver them as fast as read.
    pub realtime: bool,
    /// Time off the bus after a reset or disconnect.
    pub reenumeration: Duration,
    /// How long the device holds a due frame for a transfer to put it in (real-time mode);
    /// after that the frame is lost. Not published for the D435: a guess, see
    /// `firmware_notes/quirks.md`.
    pub device_hold: Duration,
    /// Distance of the simulated wall, mm.
    pub wall_mm: f64,
    /// Serial number (GVD and string descriptor 3): 12 hex digits.
    pub serial: String,
    /// idProduct to report (the descriptors stay the D435's): lets tests check identity
    /// handling with other product ids.
    pub product_id: u16,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            link: Link::Usb3,
            advanced_mode: true,
            realtime: false,
            reenumeration: Duration::from_millis(100),
            device_hold: Duration::from_millis(2),
            wall_mm: 180.0,
            serial: "012345678901".into(),
            product_id: d435_descriptors::PRODUCT_ID,
        }
    }
}

/// Firmware version the simulator reports (the dump's bcdDevice 50.e0 suggests 5.14.0).
pub const SIM_FIRMWARE: [u8; 4] = [5, 14, 0, 0];

/// The depth table at power-up (presets.cpp `default_430`: units 1000, clamps 0..65536).
pub const DEFAULT_DEPTH_TABLE: FirmwareDepthTable = FirmwareDepthTable {
    depth_units: 1000,
    depth_clamp_min: 0,
    depth_clamp_max: 65536,
    disparity_mode: 0,
    disparity_shift: 0,
};
/// Depth-table minimum the simulator reports (GET_ADV mode 1).
pub const DEPTH_TABLE_MIN: FirmwareDepthTable = FirmwareDepthTable {
    depth_units: 1,
    depth_clamp_min: 0,
    depth_clamp_max: 0,
    disparity_mode: 0,
    disparity_shift: 0,
};
/// Depth-table maximum the simulator reports (GET_ADV mode 2). The 511 disparity-shift bound
/// is a value users quote (`../shared/d435-protocol.md` section 10, unverified).
pub const DEPTH_TABLE_MAX: FirmwareDepthTable = FirmwareDepthTable {
    depth_units: 100_000,
    depth_clamp_min: 65536,
    depth_clamp_max: 65536,
    disparity_mode: 1,
    disparity_shift: 511,
};

/// Depth XU exposure range the simulator reports, µs (D435 depth exposure 1..165000).
pub const EXPOSURE_RANGE: (u32, u32) = (1, 165_000);
/// Laser power range (mW) the simulator reports: the kernel's D4xx driver documents 0..360.
pub const LASER_POWER_RANGE: (u16, u16) = (0, 360);

#[derive(Debug, Clone)]
struct StreamState {
    probe: Negotiated,
    committed: Option<Negotiated>,
    width: u16,
    height: u16,
    bpp: u8,
    depth: bool,
    frame: u32,
    started: Option<Instant>,
    /// A late frame (non-real-time mode) is not sent before this.
    not_before: Option<Instant>,
    /// Frames the device could not send since the commit (no transfer submitted in time, or
    /// injected).
    lost: u32,
    halted: bool,
    stuck: bool,
    wedged: bool,
    pending: VecDeque<Fault>,
    base: Vec<u8>,
}

struct State {
    options: SimOptions,
    device: Vec<u8>,
    config: Vec<u8>,
    layout: Layout,
    /// Bumped at every reset/disconnect; transports of older generations are dead.
    generation: u64,
    /// The camera is off the bus until then.
    absent_until: Option<Instant>,
    kernel_bound: HashSet<u8>,
    claimed: HashSet<u8>,
    advanced_enabled: bool,
    advanced_after_reset: bool,
    depth_table: FirmwareDepthTable,
    groups: HashMap<u32, Vec<u8>>,
    emitter: u8,
    exposure: u32,
    laser_power: u16,
    auto_exposure: u8,
    xu_reply: Option<Vec<u8>>,
    bulk_reply: Option<Vec<u8>>,
    streams: HashMap<u8, StreamState>,
    xu_stalls: u32,
    xu_timeouts: u32,
    /// Interrupt IN requests on the status endpoint in progress now.
    status_requests: u32,
    /// HWM commands that arrived with no status request pending (librealsense keeps one).
    hwm_unpowered: u32,
    short_probe_reply: Option<usize>,
    hwm_fault: Option<i32>,
    lose_set_adv: bool,
    /// Status packets waiting for an interrupt IN transfer on the VideoControl endpoint.
    status_packets: VecDeque<Vec<u8>>,
    clock_start: Instant,
    log: Vec<String>,
}

/// A simulated camera. Cloning shares the device.
#[derive(Clone)]
pub struct SimD435 {
    state: Arc<Mutex<State>>,
}

fn stall(what: impl Into<String>) -> Error {
    Error::new(ErrorKind::Stall, what).with_raw(-9)
}

fn gone() -> Error {
    Error::new(ErrorKind::Disconnected, "simulated D435 is off the bus").with_raw(-4)
}

impl SimD435 {
    /// A camera on the bus.
    pub fn new(options: SimOptions) -> Self {
        let (device, config) = match options.link {
            Link::Usb3 => (d435_descriptors::device_usb3(), d435_descriptors::config_usb3()),
            Link::Usb2 => (d435_descriptors::device_usb2(), d435_descriptors::config_usb2()),
        };
        let mut device = device;
        device[10..12].copy_from_slice(&options.product_id.to_le_bytes());
        let layout = Layout { usb3: options.link == Link::Usb3 };
        let advanced = options.advanced_mode;
        let mut s = State {
            options,
            device,
            config,
            layout,
            generation: 0,
            absent_until: None,
            kernel_bound: HashSet::new(),
            claimed: HashSet::new(),
            advanced_enabled: advanced,
            advanced_after_reset: advanced,
            depth_table: DEFAULT_DEPTH_TABLE,
            groups: HashMap::new(),
            emitter: 1,
            exposure: 8500,
            laser_power: 150,
            auto_exposure: 1,
            xu_reply: None,
            bulk_reply: None,
            streams: HashMap::new(),
            xu_stalls: 0,
            xu_timeouts: 0,
            status_requests: 0,
            hwm_unpowered: 0,
            short_probe_reply: None,
            hwm_fault: None,
            lose_set_adv: false,
            status_packets: VecDeque::new(),
            clock_start: Instant::now(),
            log: Vec::new(),
        };
        s.power_up();
        SimD435 { state: Arc::new(Mutex::new(s)) }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Inject a fault.
    pub fn inject(&self, fault: Fault) {
        let mut s = self.lock();
        s.log.push(format!("inject {fault:?}"));
        match fault {
            Fault::Disconnect => s.drop_off_bus(),
            Fault::XuStall(n) => s.xu_stalls += n,
            Fault::XuTimeout(n) => s.xu_timeouts += n,
            Fault::ShortProbeReply(n) => s.short_probe_reply = Some(n),
            Fault::HwmError(st) => s.hwm_fault = Some(st),
            Fault::LoseSetAdv => s.lose_set_adv = true,
            Fault::Status(bytes) => s.status_packets.push_back(bytes),
            Fault::Stall(ep)
            | Fault::Stuck(ep)
            | Fault::Wedged(ep)
            | Fault::ErrBit(ep)
            | Fault::ShortMetadata(ep)
            | Fault::ShortTransfer(ep, _)
            | Fault::Late(ep, _)
            | Fault::DropFrames(ep, _) => {
                let Some(st) = s.streams.get_mut(&ep) else { return };
                match fault {
                    Fault::Stall(_) => st.halted = true,
                    Fault::Stuck(_) => st.stuck = true,
                    Fault::Wedged(_) => st.wedged = true,
                    other => st.pending.push_back(other),
                }
            }
        }
    }

    /// Advanced mode as the running firmware reports it.
    pub fn advanced_mode(&self) -> bool {
        self.lock().advanced_enabled
    }

    /// The depth table in force.
    pub fn depth_table(&self) -> FirmwareDepthTable {
        self.lock().depth_table
    }

    /// Hardware-monitor commands that arrived while no interrupt request was pending on the
    /// status endpoint (librealsense powers the function around each: `invoke_powered`).
    pub fn hwm_commands_unpowered(&self) -> u32 {
        self.lock().hwm_unpowered
    }

    /// Whether the host's kernel driver (`uvcvideo`) holds `interface`.
    pub fn kernel_bound(&self, interface: u8) -> bool {
        self.lock().kernel_bound.contains(&interface)
    }

    /// How many resets / disconnects happened.
    pub fn generation(&self) -> u64 {
        self.lock().generation
    }

    /// What the simulated firmware did, one line per event (commands, commits, faults).
    pub fn log(&self) -> Vec<String> {
        self.lock().log.clone()
    }

    /// Frames delivered on `endpoint` since the last commit.
    pub fn frames_sent(&self, endpoint: u8) -> u32 {
        self.lock().streams.get(&endpoint).map_or(0, |s| s.frame - s.lost)
    }

    /// Frames the device could not send on `endpoint` since the last commit: no transfer was
    /// submitted in time, or [`Fault::DropFrames`].
    pub fn frames_lost(&self, endpoint: u8) -> u32 {
        self.lock().streams.get(&endpoint).map_or(0, |s| s.lost)
    }

    /// A connector that opens this camera (failing with `NotFound` while it re-enumerates).
    pub fn connector(&self) -> SimConnector {
        SimConnector { sim: self.clone() }
    }

    /// Open a transport now.
    pub fn open(&self) -> Result<SimTransport> {
        let s = self.lock();
        if s.absent_until.is_some_and(|t| Instant::now() < t) {
            return Err(Error::new(ErrorKind::NotFound, "simulated D435 is re-enumerating"));
        }
        Ok(SimTransport { sim: self.clone(), generation: s.generation })
    }
}

impl State {
    fn power_up(&mut self) {
        self.kernel_bound = self.layout.video_interfaces().collect();
        self.claimed.clear();
        self.advanced_enabled = self.advanced_after_reset;
        self.depth_table = DEFAULT_DEPTH_TABLE;
        self.groups.clear();
        self.xu_reply = None;
        self.bulk_reply = None;
        self.streams.clear();
        for vs in &d435_descriptors::STREAMING {
            let ep = vs.endpoint;
            let depth = vs.formats.iter().any(|f| f.0 == d435_descriptors::Z16);
            self.streams.insert(
                ep,
                StreamState {
                    probe: Negotiated::default(),
                    committed: None,
                    width: 0,
                    height: 0,
                    bpp: 0,
                    depth,
                    frame: 0,
                    started: None,
                    not_before: None,
                    lost: 0,
                    halted: false,
                    stuck: false,
                    wedged: false,
                    pending: VecDeque::new(),
                    base: Vec::new(),
                },
            );
        }
    }

    fn drop_off_bus(&mut self) {
        self.generation += 1;
        self.absent_until = Some(Instant::now() + self.options.reenumeration);
        self.power_up();
    }

    fn alive(&mut self, generation: u64) -> Result<()> {
        if generation != self.generation {
            return Err(gone());
        }
        Ok(())
    }

    fn interface_usable(&self, iface: u8) -> Result<()> {
        if self.kernel_bound.contains(&iface) {
            return Err(
                Error::new(ErrorKind::Busy, format!("interface {iface} is bound to uvcvideo")).with_raw(-6)
            );
        }
        if !self.claimed.contains(&iface) {
            return Err(Error::new(ErrorKind::Busy, format!("interface {iface} not claimed")).with_raw(-6));
        }
        Ok(())
    }

    fn stream_by_interface(&self, iface: u8) -> Option<(u8, &'static d435_descriptors::StreamingInterface)> {
        self.layout.streaming(iface).map(|vs| (vs.endpoint, vs))
    }

    fn hwm(&mut self, request: &[u8]) -> Option<Vec<u8>> {
        if self.status_requests == 0 {
            self.hwm_unpowered += 1;
        }
        let cmd = match wire::read_request(request) {
            Ok(c) => c,
            Err(e) => {
                self.log.push(format!("HWM: bad request: {e}"));
                return Some(wire::failure(status::WRONG_COMMAND));
            }
        };
        self.log.push(format!("HWM opcode {:#04x} params {:?}", cmd.opcode, cmd.params));
        if let Some(code) = self.hwm_fault.take() {
            return Some(wire::failure(code));
        }
        let ok = |payload: Vec<u8>| Some(wire::success(cmd.opcode, &payload));
        let err = |code: i32| Some(wire::failure(code));
        match cmd.opcode {
            op::GVD => ok(self.gvd()),
            op::GETINTCAL => match cmd.params[0] {
                wire::table::COEFFICIENTS_ID => ok(coefficients_table()),
                wire::table::RGB_ID => ok(rgb_table()),
                _ => err(status::CALIBRATION_WRONG_TABLE_ID),
            },
            op::UAMG => ok(vec![u8::from(self.advanced_enabled), 0, 0, 0]),
            op::EN_ADV => {
                if cmd.params[0] > 1 {
                    return err(status::WRONG_PARAMETER);
                }
                self.advanced_after_reset = cmd.params[0] == 1;
                ok(Vec::new())
            }
            op::HWRST => {
                self.drop_off_bus();
                None
            }
            op::GET_ADV => {
                if !self.advanced_enabled {
                    return err(status::COMMAND_IS_LOCKED);
                }
                let (group, mode) = (cmd.params[0], cmd.params[1]);
                let Some(size) = wire::group_len(group).filter(|_| mode <= 2) else {
                    return err(status::WRONG_PARAMETER);
                };
                if group == wire::depth_table::GROUP {
                    let t = [self.depth_table, DEPTH_TABLE_MIN, DEPTH_TABLE_MAX][mode as usize];
                    return ok(wire::depth_table::bytes(&t));
                }
                ok(self.groups.get(&group).cloned().unwrap_or_else(|| vec![0; size]))
            }
            op::SET_ADV => {
                if !self.advanced_enabled {
                    return err(status::COMMAND_IS_LOCKED);
                }
                let group = cmd.params[0];
                match wire::group_len(group) {
                    None => return err(status::WRONG_PARAMETER),
                    Some(n) if n != cmd.data.len() => return err(status::ILLEGAL_SIZE),
                    Some(_) => {}
                }
                if std::mem::take(&mut self.lose_set_adv) {
                    return ok(Vec::new());
                }
                if group == wire::depth_table::GROUP {
                    let t = wire::depth_table::read(&cmd.data).expect("length checked");
                    let (lo, hi) = (DEPTH_TABLE_MIN, DEPTH_TABLE_MAX);
                    let inside = (lo.depth_units..=hi.depth_units).contains(&t.depth_units)
                        && (lo.depth_clamp_min..=hi.depth_clamp_min).contains(&t.depth_clamp_min)
                        && (lo.depth_clamp_max..=hi.depth_clamp_max).contains(&t.depth_clamp_max)
                        && (lo.disparity_mode..=hi.disparity_mode).contains(&t.disparity_mode)
                        && (lo.disparity_shift..=hi.disparity_shift).contains(&t.disparity_shift)
                        && t.depth_clamp_min <= t.depth_clamp_max;
                    if !inside {
                        return err(status::VALUE_OUT_OF_RANGE);
                    }
                    self.depth_table = t;
                } else {
                    self.groups.insert(group, cmd.data.clone());
                }
                ok(Vec::new())
            }
            _ => err(status::WRONG_COMMAND),
        }
    }

    fn gvd(&self) -> Vec<u8> {
        let mut g = vec![0u8; 256];
        g[2] = 5; // GVD structure version
        let [a, b, c, d] = SIM_FIRMWARE;
        g[12..16].copy_from_slice(&[d, c, b, a]);
        let serial = hex_bytes(&self.options.serial);
        g[48..54].copy_from_slice(&serial);
        g[64..70].copy_from_slice(&[0xa1, 0xb2, 0xc3, 0xd4, 0xe5, 0xf6]);
        g[166] = 2; // global shutter
        g[170] = 1; // active projector
        g[174] = 1; // RGB sensor
        g
    }

    fn control(&mut self, setup: Setup, data: &mut [u8], out: bool) -> Result<usize> {
        let iface = (setup.index & 0xFF) as u8;
        let unit = (setup.index >> 8) as u8;
        let selector = (setup.value >> 8) as u8;
        if setup.request_type & 0x60 != 0x20 || setup.request_type & 0x1F != 1 {
            return Err(stall(format!("unsupported request {setup}")));
        }
        self.interface_usable(iface)?;
        if let Some((ep, _)) = self.stream_by_interface(iface) {
            return self.probe_commit(ep, iface, selector, setup.request, data, out);
        }
        if iface != d435_descriptors::DEPTH_CONTROL_INTERFACE || unit != d435_descriptors::DEPTH_XU_UNIT {
            return Err(stall(format!("unit {unit} on interface {iface} not simulated")));
        }
        if self.xu_stalls > 0 {
            self.xu_stalls -= 1;
            return Err(stall("injected XU stall"));
        }
        if self.xu_timeouts > 0 {
            self.xu_timeouts -= 1;
            // libusb's LIBUSB_ERROR_TIMEOUT.
            return Err(Error::new(ErrorKind::Timeout, "injected XU timeout").with_raw(-7));
        }
        self.xu(selector, setup.request, data, out)
    }

    fn xu(&mut self, selector: u8, request: u8, data: &mut [u8], out: bool) -> Result<usize> {
        let fixed = |data: &mut [u8], value: &[u8]| -> Result<usize> {
            if data.len() != value.len() {
                return Err(stall(format!(
                    "XU control {selector}: length {} instead of {}",
                    data.len(),
                    value.len()
                )));
            }
            data.copy_from_slice(value);
            Ok(value.len())
        };
        match (selector, out) {
            (wire::sel::HWMONITOR, true) => {
                if data.len() != wire::BUFFER {
                    return Err(stall("HWMONITOR SET_CUR must be 1024 bytes"));
                }
                let reply = self.hwm(data);
                self.xu_reply = reply.map(|r| {
                    let mut buf = vec![0u8; wire::BUFFER];
                    let n = r.len().min(wire::REPLY_LENGTH_AT);
                    buf[..n].copy_from_slice(&r[..n]);
                    buf[wire::REPLY_LENGTH_AT..].copy_from_slice(&((n - 4) as u32).to_le_bytes());
                    buf
                });
                Ok(data.len())
            }
            (wire::sel::HWMONITOR, false) if request == wire::req::GET_CUR => {
                let r = self.xu_reply.take().ok_or_else(|| stall("HWMONITOR GET_CUR without a command"))?;
                fixed(data, &r)
            }
            (wire::sel::EMITTER_ENABLED, true) => {
                if data.len() != 1 || data[0] > 3 {
                    return Err(stall("emitter value"));
                }
                self.emitter = data[0];
                Ok(1)
            }
            (wire::sel::EMITTER_ENABLED, false) => fixed(data, &[self.emitter]),
            (wire::sel::EXPOSURE, true) => {
                let v = u32::from_le_bytes(data.try_into().map_err(|_| stall("exposure length"))?);
                if !(EXPOSURE_RANGE.0..=EXPOSURE_RANGE.1).contains(&v) {
                    return Err(stall("exposure out of range"));
                }
                self.exposure = v;
                Ok(4)
            }
            (wire::sel::EXPOSURE, false) => {
                let v = match request {
                    wire::req::GET_MIN => EXPOSURE_RANGE.0,
                    wire::req::GET_MAX => EXPOSURE_RANGE.1,
                    wire::req::GET_DEF => 8500,
                    wire::req::GET_RES => 1,
                    _ => self.exposure,
                };
                fixed(data, &v.to_le_bytes())
            }
            (wire::sel::LASER_POWER, true) => {
                let v = u16::from_le_bytes(data.try_into().map_err(|_| stall("laser power length"))?);
                if !(LASER_POWER_RANGE.0..=LASER_POWER_RANGE.1).contains(&v) {
                    return Err(stall("laser power out of range"));
                }
                self.laser_power = v;
                Ok(2)
            }
            (wire::sel::LASER_POWER, false) => {
                let v = match request {
                    wire::req::GET_MIN => LASER_POWER_RANGE.0,
                    wire::req::GET_MAX => LASER_POWER_RANGE.1,
                    wire::req::GET_DEF => 150,
                    wire::req::GET_RES => 30,
                    _ => self.laser_power,
                };
                fixed(data, &v.to_le_bytes())
            }
            (wire::sel::AUTO_EXPOSURE, true) => {
                if data.len() != 1 || data[0] > 1 {
                    return Err(stall("auto-exposure value"));
                }
                self.auto_exposure = data[0];
                Ok(1)
            }
            (wire::sel::AUTO_EXPOSURE, false) => fixed(data, &[self.auto_exposure]),
            (wire::sel::TEMPERATURES, false) => {
                let streaming = self.streams.values().any(|s| s.started.is_some());
                fixed(data, &[u8::from(streaming), u8::from(streaming), 38, 41])
            }
            _ => Err(stall(format!("XU control {selector} request {request:#x} not simulated"))),
        }
    }

    fn probe_commit(
        &mut self,
        ep: u8,
        iface: u8,
        selector: u8,
        request: u8,
        data: &mut [u8],
        out: bool,
    ) -> Result<usize> {
        let len = vs::block_len(d435_descriptors::BCD_UVC);
        if data.len() != len {
            return Err(stall(format!("probe/commit block of {} bytes, expected {len}", data.len())));
        }
        if selector != vs::PROBE && selector != vs::COMMIT {
            return Err(stall(format!("VS selector {selector}")));
        }
        let (_, vs) = self.stream_by_interface(iface).expect("interface checked");
        let layout = self.layout;
        let st = self.streams.get_mut(&ep).expect("stream per VS interface");
        if !out {
            let p = match request {
                wire::req::GET_CUR => {
                    if selector == vs::PROBE {
                        st.probe
                    } else {
                        st.committed.unwrap_or(st.probe)
                    }
                }
                wire::req::GET_MIN | wire::req::GET_MAX | wire::req::GET_DEF => {
                    vs::limits(request, vs.formats.iter().map(|f| (f.1, layout.frames(f))))
                }
                _ => return Err(stall(format!("VS request {request:#x}"))),
            };
            data.copy_from_slice(&p.block(len));
            if let Some(n) = self.short_probe_reply.take() {
                let n = n.min(len);
                data[n..].fill(0);
                return Ok(n);
            }
            return Ok(len);
        }
        if request != wire::req::SET_CUR {
            return Err(stall("VS OUT request other than SET_CUR"));
        }
        let mut p = Negotiated::from_set(data).ok_or_else(|| stall("probe/commit block too short"))?;
        // Indices are 1-based positions in the interface's and the format's lists.
        let format = usize::from(p.format_index)
            .checked_sub(1)
            .and_then(|i| vs.formats.get(i))
            .ok_or_else(|| stall(format!("format {}", p.format_index)))?;
        let (width, height, _, intervals) = usize::from(p.frame_index)
            .checked_sub(1)
            .and_then(|i| layout.frames(format).get(i).copied())
            .ok_or_else(|| stall(format!("frame {}", p.frame_index)))?;
        if !intervals.contains(&p.frame_interval) {
            return Err(stall(format!("interval {}", p.frame_interval)));
        }
        let bpp = format.1;
        (p.max_video_frame_size, p.max_payload_transfer_size) = vs::sizes(width, height, bpp);
        if selector == vs::PROBE {
            st.probe = p;
        } else {
            if (p.format_index, p.frame_index, p.frame_interval)
                != (st.probe.format_index, st.probe.frame_index, st.probe.frame_interval)
            {
                return Err(stall("commit differs from the last probe"));
            }
            st.committed = Some(p);
            st.wedged = false;
            st.width = width;
            st.height = height;
            st.bpp = bpp;
            st.frame = 0;
            st.lost = 0;
            st.started = None;
            st.not_before = None;
            st.base = Vec::new();
            self.log.push(format!("commit ep {ep:#04x}: {width}x{height} interval {}", p.frame_interval));
        }
        Ok(len)
    }

    fn depth_pixels(&self, st: &StreamState) -> Vec<u8> {
        let t = self.depth_table;
        let units_mm = f64::from(t.depth_units) / 1000.0;
        let (w, h) = (usize::from(st.width), usize::from(st.height));
        let mut out = Vec::with_capacity(w * h * 2);
        for y in 0..h {
            for x in 0..w {
                // A wall at wall_mm with a 2 mm deep groove (mortar joint) every 70 rows.
                let mm = self.options.wall_mm + if y % 70 < 10 { 2.0 } else { 0.0 } + (x as f64) * 0.001;
                let raw = (mm / units_mm).round() as i64;
                let v = if raw < i64::from(t.depth_clamp_min) || raw > i64::from(t.depth_clamp_max) {
                    0
                } else {
                    raw.clamp(0, 65535) as u16
                };
                out.extend(v.to_le_bytes());
            }
        }
        out
    }

    fn color_pixels(st: &StreamState) -> Vec<u8> {
        let (w, h) = (usize::from(st.width), usize::from(st.height));
        let mut out = Vec::with_capacity(w * h * 2);
        for y in 0..h {
            for x in (0..w).step_by(2) {
                let luma = if y % 70 < 10 { 60 } else { 150 } as u8;
                out.extend([luma, 110, luma.wrapping_add((x % 3) as u8), 160]);
            }
        }
        out
    }
}

fn hex_bytes(s: &str) -> [u8; 6] {
    let mut out = [0u8; 6];
    for (i, o) in out.iter_mut().enumerate() {
        *o = s.get(2 * i..2 * i + 2).and_then(|h| u8::from_str_radix(h, 16).ok()).unwrap_or(0);
    }
    out
}

/// Depth intrinsics of the simulated unit at 848x480: one real D435 (issue #11511: fx = fy =
/// 427.26, ppx 422.36, ppy 233.81); other resolutions scaled from it.
pub const SIM_DEPTH_848: [f32; 4] = [427.26, 427.26, 422.36, 233.81];
/// Stereo baseline of the simulated unit, mm, stored negative as some units do.
pub const SIM_BASELINE_MM: f32 = -50.02;

/// The simulated coefficients table (id 25), sealed with its CRC.
pub fn coefficients_table() -> Vec<u8> {
    let mut body = vec![0u8; wire::table::COEFFICIENTS_BYTES - wire::table::HEADER];
    let at = |off: usize| off - wire::table::HEADER;
    body[at(160)..at(164)].copy_from_slice(&SIM_BASELINE_MM.to_le_bytes());
    body[at(164)..at(168)].copy_from_slice(&1u32.to_le_bytes());
    for (i, &(w, h)) in wire::table::RECT_SLOTS.iter().enumerate() {
        if w == 0 {
            continue;
        }
        let s = w as f32 / 848.0;
        let p = [
            SIM_DEPTH_848[0] * s,
            SIM_DEPTH_848[1] * s,
            (w as f32 - 1.0) / 2.0 - 1.14 * s,
            (h as f32 - 1.0) / 2.0 - 5.69 * s,
        ];
        let p = if (w, h) == (848, 480) { SIM_DEPTH_848 } else { p };
        for (k, v) in p.iter().enumerate() {
            let off = at(256 + i * 16 + k * 4);
            body[off..off + 4].copy_from_slice(&v.to_le_bytes());
        }
    }
    wire::table::seal(0x0203, 25, &body)
}

/// `translation_rect` of the simulated unit, mm: the colour imager about 15 mm along +x of the
/// left imager (depth origin), so depth-to-colour comes out near +0.0148 m in x, the figure
/// D435 units report; a plausible value, not one unit's.
pub const SIM_RGB_TRANSLATION_MM: [f32; 3] = [14.8, 0.08, 0.35];

/// The simulated RGB table (id 32), sealed with its CRC: calibrated at 1920x1080, fx 1380 px.
pub fn rgb_table() -> Vec<u8> {
    let mut body = vec![0u8; wire::table::RGB_BYTES - wire::table::HEADER];
    let put = |body: &mut Vec<u8>, off: usize, vals: &[f32]| {
        for (k, v) in vals.iter().enumerate() {
            let o = off - wire::table::HEADER + 4 * k;
            body[o..o + 4].copy_from_slice(&v.to_le_bytes());
        }
    };
    // Normalised intrinsics: fx_n = fx / (w/2), ppx_n = ppx / (w/2) - 1.
    let (fx, fy, ppx, ppy) = (1380.0f32, 1380.0f32, 965.0f32, 545.0f32);
    put(
        &mut body,
        16,
        &[fx / 960.0, 0.0, ppx / 960.0 - 1.0, 0.0, fy / 540.0, ppy / 540.0 - 1.0, 0.0, 0.0, 1.0],
    );
    let o = 144 - wire::table::HEADER;
    body[o..o + 2].copy_from_slice(&1920u16.to_le_bytes());
    body[o + 2..o + 4].copy_from_slice(&1080u16.to_le_bytes());
    // A small rotation about y (0.5 degree), column-major.
    let (c, s) = (0.5f32.to_radians().cos(), 0.5f32.to_radians().sin());
    put(&mut body, 184, &[c, 0.0, -s, 0.0, 1.0, 0.0, s, 0.0, c]);
    put(&mut body, 220, &SIM_RGB_TRANSLATION_MM);
    wire::table::seal(0x0203, 32, &body)
}

/// A transport to the simulated camera.
pub struct SimTransport {
    sim: SimD435,
    generation: u64,
}

impl SimTransport {
    fn state(&self) -> Result<MutexGuard<'_, State>> {
        let mut s = self.sim.lock();
        s.alive(self.generation)?;
        Ok(s)
    }

    /// One interrupt IN request on the status endpoint: a queued status packet, or a timeout.
    fn status_request(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let deadline = Instant::now() + timeout;
        loop {
            {
                let mut s = self.state()?;
                if endpoint != d435_descriptors::STATUS_ENDPOINT {
                    return Err(Error::new(
                        ErrorKind::NotFound,
                        format!("interrupt endpoint {endpoint:#04x}"),
                    )
                    .with_raw(-5));
                }
                let vc = d435_descriptors::DEPTH_CONTROL_INTERFACE;
                if !s.claimed.contains(&vc) {
                    return Err(
                        Error::new(ErrorKind::NotFound, format!("interface {vc} not claimed")).with_raw(-5)
                    );
                }
                if let Some(p) = s.status_packets.pop_front() {
                    let n = p.len().min(buf.len());
                    buf[..n].copy_from_slice(&p[..n]);
                    s.log.push(format!("status packet on {endpoint:#04x}: {p:02x?}"));
                    return Ok(n);
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(
                    Error::new(ErrorKind::Timeout, format!("interrupt IN {endpoint:#04x}")).with_raw(-7)
                );
            }
            std::thread::sleep((deadline - now).min(Duration::from_millis(5)));
        }
    }
}

impl Transport for SimTransport {
    fn device_descriptor(&self) -> Result<Vec<u8>> {
        Ok(self.state()?.device.clone())
    }

    fn config_descriptor(&self) -> Result<Vec<u8>> {
        Ok(self.state()?.config.clone())
    }

    fn read_string(&self, index: u8) -> Result<String> {
        let s = self.state()?;
        if index == 3 && s.layout.usb3 {
            return Ok(s.options.serial.clone());
        }
        s.layout
            .strings()
            .iter()
            .find(|(i, _)| *i == index)
            .map(|(_, t)| t.to_string())
            .ok_or_else(|| stall(format!("string {index}")))
    }

    fn speed(&self) -> Speed {
        match self.sim.lock().options.link {
            Link::Usb3 => Speed::Super,
            Link::Usb2 => Speed::High,
        }
    }

    fn control_in(&self, setup: Setup, buf: &mut [u8], _timeout: Duration) -> Result<usize> {
        self.state()?.control(setup, buf, false)
    }

    fn control_out(&self, setup: Setup, data: &[u8], _timeout: Duration) -> Result<usize> {
        let mut copy = data.to_vec();
        self.state()?.control(setup, &mut copy, true)
    }

    fn bulk_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let mut s = self.state()?;
        if let Some((iface, _, _)) = s.layout.hwm().filter(|&(_, _, in_ep)| in_ep == endpoint) {
            s.interface_usable(iface)?;
            return match s.bulk_reply.take() {
                Some(r) if r.len() <= buf.len() => {
                    buf[..r.len()].copy_from_slice(&r);
                    Ok(r.len())
                }
                Some(_) => {
                    Err(Error::new(ErrorKind::Overflow, "HWM reply larger than the buffer").with_raw(-8))
                }
                None => {
                    drop(s);
                    std::thread::sleep(timeout.min(Duration::from_millis(50)));
                    Err(Error::new(ErrorKind::Timeout, "bulk IN 0x81").with_raw(-7))
                }
            };
        }
        drop(s);
        bulk::read_once(&self.sim, self.generation, endpoint, buf, timeout)
    }

    fn interrupt_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        self.state()?.status_requests += 1;
        let result = self.status_request(endpoint, buf, timeout);
        let mut s = self.sim.lock();
        s.status_requests = s.status_requests.saturating_sub(1);
        result
    }

    fn bulk_in_queue(&self, endpoint: u8, size: usize, depth: usize) -> Result<Box<dyn BulkInQueue>> {
        drop(self.state()?);
        Ok(Box::new(bulk::SimQueue::open(self.sim.clone(), self.generation, endpoint, size, depth)?))
    }

    fn bulk_out(&self, endpoint: u8, data: &[u8], _timeout: Duration) -> Result<usize> {
        let mut s = self.state()?;
        let Some((iface, out_ep, _)) = s.layout.hwm() else {
            return Err(Error::new(ErrorKind::NotFound, format!("endpoint {endpoint:#04x}")).with_raw(-5));
        };
        if endpoint != out_ep {
            return Err(Error::new(ErrorKind::NotFound, format!("endpoint {endpoint:#04x}")).with_raw(-5));
        }
        s.interface_usable(iface)?;
        s.bulk_reply = s.hwm(data);
        Ok(data.len())
    }

    fn claim_interface(&self, interface: u8) -> Result<()> {
        let mut s = self.state()?;
        if !s.layout.interfaces().any(|i| i == interface) {
            return Err(Error::new(ErrorKind::NotFound, format!("interface {interface}")).with_raw(-5));
        }
        if s.kernel_bound.contains(&interface) {
            return Err(Error::new(ErrorKind::Busy, format!("interface {interface} is bound to uvcvideo"))
                .with_raw(-6));
        }
        s.claimed.insert(interface);
        Ok(())
    }

    fn release_interface(&self, interface: u8) -> Result<()> {
        let mut s = self.state()?;
        if !s.claimed.remove(&interface) {
            return Err(
                Error::new(ErrorKind::NotFound, format!("interface {interface} not claimed")).with_raw(-5)
            );
        }
        Ok(())
    }

    fn detach_kernel_driver(&self, interface: u8) -> Result<bool> {
        Ok(self.state()?.kernel_bound.remove(&interface))
    }

    fn attach_kernel_driver(&self, interface: u8) -> Result<()> {
        let mut s = self.state()?;
        // As Linux: a claimed interface is busy; one the driver never had is not its.
        if s.claimed.contains(&interface) {
            return Err(Error::new(ErrorKind::Busy, format!("interface {interface} is claimed")).with_raw(-6));
        }
        if !s.layout.video_interfaces().any(|i| i == interface) {
            return Err(Error::new(
                ErrorKind::NotFound,
                format!("no kernel driver for interface {interface}"),
            )
            .with_raw(-5));
        }
        s.kernel_bound.insert(interface);
        Ok(())
    }

    fn clear_halt(&self, endpoint: u8) -> Result<()> {
        let mut s = self.state()?;
        let st = s.streams.get_mut(&endpoint);
        if let Some(st) = st {
            st.halted = false;
            st.stuck = false;
            st.pending.clear();
            // Frame pacing restarts from now; the frame counter runs on.
            if let Some(p) = st.committed {
                let period = Duration::from_nanos(u64::from(p.frame_interval) * 100);
                st.started = Instant::now().checked_sub(period * st.frame);
            }
        }
        s.log.push(format!("clear halt {endpoint:#04x}"));
        Ok(())
    }

    fn reset(&self) -> Result<()> {
        self.state()?.drop_off_bus();
        Ok(())
    }
}

/// Opens the simulated camera.
pub struct SimConnector {
    sim: SimD435,
}

impl Connector for SimConnector {
    fn open(&self) -> Result<Box<dyn Transport>> {
        Ok(Box::new(self.sim.open()?))
    }
}
