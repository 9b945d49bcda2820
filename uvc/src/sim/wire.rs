//! The simulated firmware's own reading of hardware-monitor requests and writing of replies,
//! from `shared/d435-protocol.md` section 4 (librealsense `src/hw-monitor.cpp`
//! `fill_usb_buffer`, `send`) and the group sizes of section 5.2. It shares no code with the
//! client's `hwm` and `advanced` modules, so a framing mistake made on one side is caught by
//! the other; `tests` below check both against byte vectors written from the document.

/// Opcodes the simulated firmware answers (section 4.3, `enum fw_cmd`).
pub mod op {
    /// Get version data.
    pub const GVD: u32 = 0x10;
    /// Read a calibration table, p1 = table id.
    pub const GETINTCAL: u32 = 0x15;
    /// Hardware reset (no reply).
    pub const HWRST: u32 = 0x20;
    /// Write an advanced-mode group, p1 = group id.
    pub const SET_ADV: u32 = 0x2B;
    /// Read an advanced-mode group, p1 = group id, p2 = 0 value / 1 min / 2 max.
    pub const GET_ADV: u32 = 0x2C;
    /// Enable (p1 = 1) or disable advanced mode, in force after the next reset.
    pub const EN_ADV: u32 = 0x2D;
    /// Is advanced mode on?
    pub const UAMG: u32 = 0x30;
}

/// UVC class requests (bRequest; section 2.1 and the UVC 1.5 specification, table A-8).
pub mod req {
    /// Sets the current value.
    pub const SET_CUR: u8 = 0x01;
    /// Reads the current value.
    pub const GET_CUR: u8 = 0x81;
    /// Reads the minimum.
    pub const GET_MIN: u8 = 0x82;
    /// Reads the maximum.
    pub const GET_MAX: u8 = 0x83;
    /// Reads the resolution (step).
    pub const GET_RES: u8 = 0x84;
    /// Reads the default.
    pub const GET_DEF: u8 = 0x87;
}

/// Depth extension unit selectors the simulated firmware answers (section 3, `ds-private.h`).
pub mod sel {
    /// The HW-monitor tunnel, 1024 bytes.
    pub const HWMONITOR: u8 = 0x01;
    /// u8 emitter mode.
    pub const EMITTER_ENABLED: u8 = 0x02;
    /// u32 depth exposure, µs.
    pub const EXPOSURE: u8 = 0x03;
    /// u16 laser power, mW.
    pub const LASER_POWER: u8 = 0x04;
    /// 4 bytes: projector valid, ASIC valid, projector °C, ASIC °C.
    pub const TEMPERATURES: u8 = 0x09;
    /// u8 depth auto-exposure.
    pub const AUTO_EXPOSURE: u8 = 0x0B;
}

/// Bytes of a request before its payload: length, magic, opcode, four parameters.
pub const REQUEST_HEADER: usize = 24;
/// The tunnel buffer (`HW_MONITOR_BUFFER_SIZE`).
pub const BUFFER: usize = 1024;
/// Where the XU tunnel's GET_CUR buffer holds the reply's length after its 4-byte status
/// (section 3.1: the u32 at bytes 1020..1023, plus 4, is what the host keeps).
pub const REPLY_LENGTH_AT: usize = 1020;

/// Firmware status codes (section 4.2, `d400_hwmon_response`), the ones the simulator answers.
pub mod status {
    /// The opcode is not one this firmware knows.
    pub const WRONG_COMMAND: i32 = -1;
    /// A parameter is outside what the command takes.
    pub const WRONG_PARAMETER: i32 = -6;
    /// The hardware is not ready.
    pub const HW_NOT_READY: i32 = -7;
    /// The payload has the wrong size for the command (`hwm_IllegalSize` in librealsense's
    /// `src/ds/d400/d400-private.h`; the document's list stops short of it).
    pub const ILLEGAL_SIZE: i32 = -15;
    /// Advanced-mode tables are locked (advanced mode off).
    pub const COMMAND_IS_LOCKED: i32 = -27;
    /// No calibration table of that id.
    pub const CALIBRATION_WRONG_TABLE_ID: i32 = -28;
    /// A value outside its range.
    pub const VALUE_OUT_OF_RANGE: i32 = -29;
}

/// A request as the firmware reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// The HWM command (`GET_ADV`, `SET_ADV`, `GVD`, ...).
    pub opcode: u32,
    /// Its four parameters, in order.
    pub params: [u32; 4],
    /// The data after the parameters (a `SET_ADV` table, say).
    pub data: Vec<u8>,
}

/// Why a request was not read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Malformed {
    /// Fewer bytes than the header.
    Short(usize),
    /// Bytes 2..4 are not `AB CD`.
    Magic([u8; 2]),
    /// The length field (total - 4) points outside the bytes given or below the header.
    Length(u16),
}

impl std::fmt::Display for Malformed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Malformed::Short(n) => write!(f, "{n} bytes, shorter than the {REQUEST_HEADER}-byte header"),
            Malformed::Magic(m) => write!(f, "magic bytes {m:02x?}, expected [ab, cd]"),
            Malformed::Length(l) => {
                write!(f, "length field {l} outside {}..={}", REQUEST_HEADER - 4, BUFFER - 4)
            }
        }
    }
}

fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

/// Reads a request from what the host sent: the exact command (bulk) or the zero-padded
/// 1024-byte tunnel buffer (XU); the length field says where the payload ends.
pub fn read_request(bytes: &[u8]) -> Result<Request, Malformed> {
    if bytes.len() < REQUEST_HEADER {
        return Err(Malformed::Short(bytes.len()));
    }
    if bytes[2..4] != [0xAB, 0xCD] {
        return Err(Malformed::Magic([bytes[2], bytes[3]]));
    }
    let length = u16::from_le_bytes([bytes[0], bytes[1]]);
    let total = usize::from(length) + 4;
    if !(REQUEST_HEADER..=BUFFER).contains(&total) || total > bytes.len() {
        return Err(Malformed::Length(length));
    }
    Ok(Request {
        opcode: le32(bytes, 4),
        params: [le32(bytes, 8), le32(bytes, 12), le32(bytes, 16), le32(bytes, 20)],
        data: bytes[REQUEST_HEADER..total].to_vec(),
    })
}

/// A success reply: the opcode echoed, then the payload.
pub fn success(opcode: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = opcode.to_le_bytes().to_vec();
    out.extend_from_slice(payload);
    out
}

/// A failure reply: the negative status code in place of the opcode, nothing after it.
pub fn failure(code: i32) -> Vec<u8> {
    code.to_le_bytes().to_vec()
}

/// Bytes of advanced-mode group `id` (section 5.2: every field is 4 bytes; group 12 is the
/// amplitude factor, one f32). `None` for an id the firmware does not have.
pub fn group_len(id: u32) -> Option<usize> {
    let fields = match id {
        0 => 10, // STDepthControlGroup
        1 => 4,  // STRsm
        2 => 8,  // STRauSupportVectorControl
        3 => 5,  // STColorControl
        4 => 3,  // STRauColorThresholdsControl
        5 => 3,  // STSloColorThresholdsControl
        6 => 6,  // STSloPenaltyControl
        7 => 3,  // STHdad
        8 => 12, // STColorCorrection
        9 => 5,  // STDepthTableControl
        10 => 1, // STAEControl
        11 => 2, // STCensusRadius
        12 => 1, // STAFactor
        _ => return None,
    };
    Some(4 * fields)
}

/// Calibration tables as the firmware keeps them (section 4.5, `table_header`).
pub mod table {
    /// GETINTCAL p1 of the coefficients table (depth rectification, baseline).
    pub const COEFFICIENTS_ID: u32 = 25;
    /// GETINTCAL p1 of the RGB table (colour intrinsics, depth-colour extrinsics).
    pub const RGB_ID: u32 = 32;
    /// The common header: u16 version (big-endian), u16 type, u32 size, u32 param, u32 CRC.
    pub const HEADER: usize = 16;
    /// The coefficients table, header included.
    pub const COEFFICIENTS_BYTES: usize = 576;
    /// The RGB table, header included.
    pub const RGB_BYTES: usize = 256;
    /// `ds_rect_resolutions`: the `rect_params` slots of the coefficients table (0x0 reserved).
    pub const RECT_SLOTS: [(u32, u32); 16] = [
        (1920, 1080),
        (1280, 720),
        (640, 480),
        (848, 480),
        (640, 360),
        (424, 240),
        (320, 240),
        (480, 270),
        (1280, 800),
        (960, 540),
        (0, 0),
        (0, 0),
        (640, 400),
        (576, 576),
        (720, 720),
        (1152, 1152),
    ];

    /// A table as GETINTCAL returns it: the header (size = the bytes after it, param 0, the
    /// CRC-32 of those bytes), then `body`.
    pub fn seal(version: u16, table_type: u16, body: &[u8]) -> Vec<u8> {
        let mut out = Vec::with_capacity(HEADER + body.len());
        out.extend_from_slice(&version.to_be_bytes());
        out.extend_from_slice(&table_type.to_le_bytes());
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(&[0; 4]);
        let mut crc = crc32fast::Hasher::new();
        crc.update(body);
        out.extend_from_slice(&crc.finalize().to_le_bytes());
        out.extend_from_slice(body);
        out
    }
}

/// The streaming interface's probe/commit block (section 2.2) as the firmware keeps it: the
/// fields the simulator negotiates; the others are answered zero.
pub mod probe {
    /// VS_PROBE_CONTROL.
    pub const PROBE: u8 = 0x01;
    /// VS_COMMIT_CONTROL.
    pub const COMMIT: u8 = 0x02;

    /// Block bytes for the VideoControl header's bcdUVC: 1.1 -> 34, 1.5 -> 48, else 26.
    pub fn block_len(bcd_uvc: u16) -> usize {
        match bcd_uvc {
            0x0110 => 34,
            0x0150 => 48,
            _ => 26,
        }
    }

    /// What the firmware negotiated for one stream.
    #[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
    pub struct Negotiated {
        /// `bFormatIndex`, 1-based.
        pub format_index: u8,
        /// `bFrameIndex`, 1-based.
        pub frame_index: u8,
        /// 100 ns units.
        pub frame_interval: u32,
        /// `dwMaxVideoFrameSize`, bytes.
        pub max_video_frame_size: u32,
        /// `dwMaxPayloadTransferSize`, bytes.
        pub max_payload_transfer_size: u32,
    }

    /// The device's clock (dwClockFrequency), 48 MHz (`shared/d435-protocol.md` 1.3).
    pub const CLOCK_HZ: u32 = 48_000_000;

    /// A frame's pixel bytes and the payload transfer that carries it (the header's 255 bytes
    /// at most on top).
    pub fn sizes(width: u16, height: u16, bpp: u8) -> (u32, u32) {
        let size = u32::from(width) * u32::from(height) * u32::from(bpp) / 8;
        (size, size + 255)
    }

    /// The block GET_DEF, GET_MIN or GET_MAX answers for a streaming interface whose formats
    /// are `formats` (bits per pixel, frames in index order). UVC 1.5 (section 4.3.1.1) has
    /// these return each negotiable field's default, smallest and largest value; what a D435
    /// puts in the fields it does not negotiate is not in the document, so they stay 0 (the
    /// host copies wKeyFrameRate..wDelay from GET_MAX, section 2.2: zero for these formats).
    pub fn limits(
        request: u8,
        formats: impl Iterator<Item = (u8, Vec<crate::sim::d435_descriptors::FrameSpec>)>,
    ) -> Negotiated {
        let formats: Vec<_> = formats.collect();
        let frames = || formats.iter().flat_map(|(bpp, frames)| frames.iter().map(move |f| (*bpp, f)));
        let size = |(bpp, f): (u8, &crate::sim::d435_descriptors::FrameSpec)| sizes(f.0, f.1, bpp);
        match request {
            super::req::GET_DEF => {
                // Format 1 and its bDefaultFrameIndex (1 for every D435 format), that frame's
                // default interval.
                let (bpp, frames) = &formats[0];
                let (max_video_frame_size, max_payload_transfer_size) = size((*bpp, &frames[0]));
                Negotiated {
                    format_index: 1,
                    frame_index: 1,
                    frame_interval: frames[0].2,
                    max_video_frame_size,
                    max_payload_transfer_size,
                }
            }
            super::req::GET_MIN => {
                let smallest = frames().map(size).min().unwrap_or_default();
                Negotiated {
                    format_index: 1,
                    frame_index: 1,
                    frame_interval: frames().flat_map(|(_, f)| f.3.iter().copied()).min().unwrap_or(0),
                    max_video_frame_size: smallest.0,
                    max_payload_transfer_size: smallest.1,
                }
            }
            _ => {
                let largest = frames().map(size).max().unwrap_or_default();
                Negotiated {
                    format_index: formats.len() as u8,
                    frame_index: formats.iter().map(|(_, f)| f.len()).max().unwrap_or(0) as u8,
                    frame_interval: frames().flat_map(|(_, f)| f.3.iter().copied()).max().unwrap_or(0),
                    max_video_frame_size: largest.0,
                    max_payload_transfer_size: largest.1,
                }
            }
        }
    }

    impl Negotiated {
        /// Reads the fields a host's SET_CUR sets (bFormatIndex, bFrameIndex,
        /// dwFrameInterval); `None` when `block` is shorter than 8 bytes.
        pub fn from_set(block: &[u8]) -> Option<Negotiated> {
            let b = block.get(..8)?;
            Some(Negotiated {
                format_index: b[2],
                frame_index: b[3],
                frame_interval: u32::from_le_bytes([b[4], b[5], b[6], b[7]]),
                ..Negotiated::default()
            })
        }

        /// The block of `len` bytes a GET answers: these fields, the clock frequency where
        /// the block has room for it, zero elsewhere.
        pub fn block(&self, len: usize) -> Vec<u8> {
            let mut b = vec![0u8; len];
            b[2] = self.format_index;
            b[3] = self.frame_index;
            b[4..8].copy_from_slice(&self.frame_interval.to_le_bytes());
            b[18..22].copy_from_slice(&self.max_video_frame_size.to_le_bytes());
            b[22..26].copy_from_slice(&self.max_payload_transfer_size.to_le_bytes());
            if len >= 30 {
                b[26..30].copy_from_slice(&CLOCK_HZ.to_le_bytes());
            }
            b
        }
    }
}

/// STDepthTableControl (group 9, section 5.3): u32 depthUnits, i32 clampMin, i32 clampMax,
/// u32 disparityMode, i32 disparityShift, little-endian, in that order.
pub mod depth_table {
    /// The group id.
    pub const GROUP: u32 = 9;

    /// The depth table as the firmware holds it (the field names are the document's).
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub struct Table {
        /// µm per Z16 step.
        pub depth_units: u32,
        /// In depth units.
        pub depth_clamp_min: i32,
        /// In depth units.
        pub depth_clamp_max: i32,
        /// 0 depth, 1 disparity in the Z16 stream.
        pub disparity_mode: u32,
        /// Pixels.
        pub disparity_shift: i32,
    }

    /// The 20 bytes of `t`.
    pub fn bytes(t: &Table) -> Vec<u8> {
        let mut b = Vec::with_capacity(20);
        b.extend_from_slice(&t.depth_units.to_le_bytes());
        b.extend_from_slice(&t.depth_clamp_min.to_le_bytes());
        b.extend_from_slice(&t.depth_clamp_max.to_le_bytes());
        b.extend_from_slice(&t.disparity_mode.to_le_bytes());
        b.extend_from_slice(&t.disparity_shift.to_le_bytes());
        b
    }

    /// The table in 20 bytes (`None` for any other length).
    pub fn read(b: &[u8]) -> Option<Table> {
        if b.len() != 20 {
            return None;
        }
        let w = |i: usize| [b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]];
        Some(Table {
            depth_units: u32::from_le_bytes(w(0)),
            depth_clamp_min: i32::from_le_bytes(w(1)),
            depth_clamp_max: i32::from_le_bytes(w(2)),
            disparity_mode: u32::from_le_bytes(w(3)),
            disparity_shift: i32::from_le_bytes(w(4)),
        })
    }
}

/// The UVC payload header the firmware puts before every frame (section 2.6) with its
/// RealSense metadata blocks (section 2.7), in the depth-frame layout librealsense reads at
/// fixed offsets: UVC header 12, Capture Timing 40, Capture Stats 80, Depth Control 60 (RGB
/// Control 72 on colour frames), Configuration 40.
pub mod payload {
    /// bmHeaderInfo bits (UVC 1.5 section 2.4.3.3). Frame id, toggled per frame.
    pub const FID: u8 = 1 << 0;
    /// End of frame.
    pub const EOF: u8 = 1 << 1;
    /// A presentation timestamp follows.
    pub const PTS: u8 = 1 << 2;
    /// A source clock reference follows.
    pub const SCR: u8 = 1 << 3;
    /// The device reports an error on this frame.
    pub const ERR: u8 = 1 << 6;
    /// End of header (always set).
    pub const EOH: u8 = 1 << 7;

    /// Metadata block ids. Depth Control: exposure, gain, laser, preset (depth frames).
    pub const DEPTH_CONTROL: u32 = 0x8000_0000;
    /// Capture Timing: frame counter, timestamps.
    pub const CAPTURE_TIMING: u32 = 0x8000_0001;
    /// Configuration: the stream's format and size.
    pub const CONFIGURATION: u32 = 0x8000_0002;
    /// RGB Control (colour frames).
    pub const RGB_CONTROL: u32 = 0x8000_0005;
    /// Capture Stats: exposure time and frame interval.
    pub const CAPTURE_STATS: u32 = 0x0000_0003;

    /// Offset of the Depth Control block in a depth frame's header.
    pub const DEPTH_CONTROL_AT: usize = 12 + 40 + 80;
    /// Depth Control's size with the emitter and LED fields (older firmware: 56).
    pub const DEPTH_CONTROL_SIZE: usize = 60;

    /// What one frame's header says.
    #[derive(Debug, Clone, Copy)]
    pub struct Header {
        /// Frame id: toggles from frame to frame.
        pub fid: bool,
        /// The UVC error bit.
        pub err: bool,
        /// Device clock at the frame, µs (PTS, SCR and the hardware timestamp).
        pub pts_us: u32,
        /// The stream's frame counter.
        pub frame_counter: u32,
        /// Exposure time, µs.
        pub exposure_us: u32,
        /// Frame interval, µs.
        pub frame_interval_us: u32,
        /// Frame width in pixels.
        pub width: u16,
        /// Frame height in pixels.
        pub height: u16,
        /// Frame rate.
        pub fps: u16,
        /// Depth frame (Depth Control) or colour (RGB Control).
        pub depth: bool,
    }

    fn block(out: &mut Vec<u8>, id: u32, size: usize, body: &[u8]) {
        out.extend_from_slice(&id.to_le_bytes());
        out.extend_from_slice(&(size as u32).to_le_bytes());
        out.extend_from_slice(body);
        out.resize(out.len() + size - 8 - body.len(), 0);
    }

    fn words(v: &[u32]) -> Vec<u8> {
        v.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    /// The header's bytes (bHeaderLength is the whole header, metadata included).
    pub fn header(h: &Header) -> Vec<u8> {
        let mut info = EOF | PTS | SCR | EOH;
        if h.fid {
            info |= FID;
        }
        if h.err {
            info |= ERR;
        }
        let mut out = vec![0, info];
        out.extend_from_slice(&h.pts_us.to_le_bytes());
        // SCR: the source clock and a 1 kHz start-of-frame count (11 bits).
        out.extend_from_slice(&h.pts_us.to_le_bytes());
        out.extend_from_slice(&(((h.pts_us / 1000) & 0x7FF) as u16).to_le_bytes());
        // Capture Timing: version 1; flags bits 0-5 (counter, sensor timestamp, readout,
        // exposure, interval, pipe latency); the sensor timestamp field holds exposure / 2
        // (section 2.8).
        let timing = [1, 0x3F, h.frame_counter, h.exposure_us / 2, 0, h.exposure_us, h.frame_interval_us, 0];
        block(&mut out, CAPTURE_TIMING, 40, &words(&timing));
        // Capture Stats: only the hardware timestamp, flag bit 11 (librealsense
        // md_capture_stat_attributes::hw_timestamp_attribute).
        block(&mut out, CAPTURE_STATS, 80, &words(&[1 << 11, h.pts_us]));
        if h.depth {
            // Depth Control: version 1, flags gain | exposure | laser power, gain 16 (the
            // firmware's default), exposure, laser power 150 mW.
            block(&mut out, DEPTH_CONTROL, DEPTH_CONTROL_SIZE, &words(&[1, 0b111, 16, h.exposure_us, 150]));
        } else {
            block(&mut out, RGB_CONTROL, 72, &[]);
        }
        // Configuration: version 1, flags width | height | fps (bits 4-6), then hw_type 0
        // (DS5), sku 0, cookie 0, format (1 = Z16 on depth; not flagged), width, height, fps.
        let mut cfg = words(&[1, 0b111 << 4]);
        cfg.extend_from_slice(&[0, 0]);
        cfg.extend_from_slice(&0u32.to_le_bytes());
        cfg.extend_from_slice(&u16::from(h.depth).to_le_bytes());
        for v in [h.width, h.height, h.fps] {
            cfg.extend_from_slice(&v.to_le_bytes());
        }
        block(&mut out, CONFIGURATION, 40, &cfg);
        out[0] = u8::try_from(out.len()).expect("a UVC header is at most 255 bytes");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Section 4.1's example, written out: GVD (0x10), no parameters, no payload.
    const GVD: [u8; 24] =
        [0x14, 0x00, 0xAB, 0xCD, 0x10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];

    #[test]
    fn the_documented_gvd_request_reads() {
        let r = read_request(&GVD).unwrap();
        assert_eq!(r, Request { opcode: 0x10, params: [0; 4], data: Vec::new() });
        // Zero-padded to the tunnel buffer, the same request.
        let mut padded = GVD.to_vec();
        padded.resize(BUFFER, 0);
        assert_eq!(read_request(&padded).unwrap(), r);
    }

    #[test]
    fn a_set_adv_with_a_payload_reads_its_payload_only() {
        // SET_ADV (0x2B) group 9 with a 20-byte depth table: length 20 + 20 = 40 = 0x28.
        let mut b = vec![0x28, 0x00, 0xAB, 0xCD, 0x2B, 0, 0, 0, 9, 0, 0, 0];
        b.extend([0u8; 12]);
        b.extend(1..=20u8);
        b.extend([0xEE; 30]); // padding past the length is not payload
        let r = read_request(&b).unwrap();
        assert_eq!((r.opcode, r.params[0], r.data.len()), (0x2B, 9, 20));
        assert_eq!(r.data, (1..=20u8).collect::<Vec<_>>());
    }

    #[test]
    fn malformed_requests_are_named() {
        assert_eq!(read_request(&GVD[..10]), Err(Malformed::Short(10)));
        let mut m = GVD;
        m[3] = 0xCE;
        assert_eq!(read_request(&m), Err(Malformed::Magic([0xAB, 0xCE])));
        let mut l = GVD;
        l[0] = 0x40; // says 64 + 4 bytes, 24 given
        assert_eq!(read_request(&l), Err(Malformed::Length(0x40)));
        l[0] = 0x10; // below the header
        assert_eq!(read_request(&l), Err(Malformed::Length(0x10)));
    }

    #[test]
    fn replies_are_the_opcode_or_the_code_then_the_payload() {
        assert_eq!(success(0x10, &[1, 2]), vec![0x10, 0, 0, 0, 1, 2]);
        assert_eq!(failure(status::COMMAND_IS_LOCKED), vec![0xE5, 0xFF, 0xFF, 0xFF]);
    }

    #[test]
    fn a_sealed_table_has_the_documented_header() {
        let t = table::seal(0x0203, 25, &[1, 2, 3, 4]);
        // Version big-endian, type and size little-endian, param 0, then the zlib CRC-32 of
        // the body (CRC-32 of 01 02 03 04 is 0xB63CFBCD).
        assert_eq!(&t[..12], &[0x02, 0x03, 25, 0, 4, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(&t[12..16], &0xB63C_FBCDu32.to_le_bytes());
        assert_eq!(&t[16..], &[1, 2, 3, 4]);
    }

    #[test]
    fn probe_blocks_are_laid_out_as_uvc_says() {
        let n = probe::Negotiated {
            format_index: 1,
            frame_index: 7,
            frame_interval: 333_333,
            max_video_frame_size: 814_080,
            max_payload_transfer_size: 814_335,
        };
        let b = n.block(48);
        assert_eq!(&b[2..8], &[1, 7, 0x15, 0x16, 0x05, 0x00]);
        assert_eq!(&b[18..22], &814_080u32.to_le_bytes());
        assert_eq!(&b[26..30], &48_000_000u32.to_le_bytes());
        assert_eq!(n.block(26).len(), 26);
        let set = probe::Negotiated::from_set(&b).unwrap();
        assert_eq!((set.format_index, set.frame_index, set.frame_interval), (1, 7, 333_333));
        assert_eq!(set.max_video_frame_size, 0, "a SET's sizes are not read");
        assert_eq!([0x0100, 0x0110, 0x0150].map(probe::block_len), [26, 34, 48]);
    }

    #[test]
    fn the_payload_header_is_laid_out_as_sections_2_6_and_2_7_say() {
        let h = payload::Header {
            fid: true,
            err: false,
            pts_us: 0x0102_0304,
            frame_counter: 7,
            exposure_us: 8500,
            frame_interval_us: 33_333,
            width: 848,
            height: 480,
            fps: 30,
            depth: true,
        };
        let b = payload::header(&h);
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let u16_at = |i: usize| u16::from_le_bytes([b[i], b[i + 1]]);
        // The fixed offsets of the depth layout (section 2.7's table).
        assert_eq!(b.len(), 232);
        assert_eq!(b[0], 232);
        assert_eq!(b[1], 0b1000_1111, "FID, EOF, PTS, SCR and EOH");
        assert_eq!(u32_at(2), 0x0102_0304, "PTS");
        assert_eq!((u32_at(12), u32_at(16)), (0x8000_0001, 40), "Capture Timing at 12");
        assert_eq!((u32_at(12 + 16), u32_at(12 + 20), u32_at(12 + 28)), (7, 4250, 8500));
        assert_eq!((u32_at(52), u32_at(56)), (3, 80), "Capture Stats at 52");
        assert_eq!((u32_at(52 + 8), u32_at(52 + 12)), (1 << 11, 0x0102_0304));
        assert_eq!((u32_at(132), u32_at(136)), (0x8000_0000, 60), "Depth Control at 132");
        assert_eq!((u32_at(132 + 16), u32_at(132 + 20)), (16, 8500), "gain, exposure");
        assert_eq!((u32_at(192), u32_at(196)), (0x8000_0002, 40), "Configuration at 192");
        assert_eq!((u16_at(192 + 24), u16_at(192 + 26), u16_at(192 + 28)), (848, 480, 30));
        // Colour frames: RGB Control (72 bytes) instead of Depth Control, no ERR unless asked.
        let c = payload::header(&payload::Header { depth: false, err: true, fid: false, ..h });
        assert_eq!((c.len(), c[0] as usize, c[1]), (244, 244, 0b1100_1110));
        assert_eq!(u32::from_le_bytes([c[132], c[133], c[134], c[135]]), 0x8000_0005);
    }

    #[test]
    fn probe_limits_are_the_fields_smallest_default_and_largest() {
        use crate::sim::d435_descriptors::{DEPTH_FORMATS, Layout};
        for usb3 in [true, false] {
            let layout = Layout { usb3 };
            let of = |request| probe::limits(request, DEPTH_FORMATS.iter().map(|f| (f.1, layout.frames(f))));
            let max = of(req::GET_MAX);
            // Z16 and D16; 8 frames at USB 3, 7 without 848x480 at USB 2; 6 fps; 1280x720 Z16.
            // (At USB 2 1280x720 has only 6 fps, so the longest interval is the same.)
            assert_eq!((max.format_index, max.frame_index), (2, if usb3 { 8 } else { 7 }));
            assert_eq!((max.frame_interval, max.max_video_frame_size), (1_666_665, 1280 * 720 * 2));
            let min = of(req::GET_MIN);
            assert_eq!((min.format_index, min.frame_index, min.frame_interval), (1, 1, 33_333));
            assert_eq!(min.max_video_frame_size, 256 * 144 * 2);
            let def = of(req::GET_DEF);
            assert_eq!((def.format_index, def.frame_index, def.frame_interval), (1, 1, 33_333));
            assert_eq!(def.max_payload_transfer_size, 256 * 144 * 2 + 255);
        }
    }

    #[test]
    fn the_depth_table_is_laid_out_as_section_5_3_says() {
        let t = depth_table::Table {
            depth_units: 100,
            depth_clamp_min: 1000,
            depth_clamp_max: 2460,
            disparity_mode: 0,
            disparity_shift: 86,
        };
        let b = depth_table::bytes(&t);
        assert_eq!(b, [100, 0, 0, 0, 0xE8, 3, 0, 0, 0x9C, 9, 0, 0, 0, 0, 0, 0, 86, 0, 0, 0]);
        assert_eq!(depth_table::read(&b), Some(t));
        assert_eq!(depth_table::read(&b[..19]), None);
    }

    #[test]
    fn group_sizes_are_the_documented_ones() {
        let sizes: Vec<Option<usize>> = (0..14).map(group_len).collect();
        assert_eq!(
            sizes,
            [40, 16, 32, 20, 12, 12, 24, 12, 48, 20, 4, 8, 4]
                .map(Some)
                .into_iter()
                .chain([None])
                .collect::<Vec<_>>()
        );
    }
}
