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
    pub const SET_CUR: u8 = 0x01;
    pub const GET_CUR: u8 = 0x81;
    pub const GET_MIN: u8 = 0x82;
    pub const GET_MAX: u8 = 0x83;
    pub const GET_RES: u8 = 0x84;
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
    pub opcode: u32,
    pub params: [u32; 4],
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
        pub format_index: u8,
        pub frame_index: u8,
        /// 100 ns units.
        pub frame_interval: u32,
        pub max_video_frame_size: u32,
        pub max_payload_transfer_size: u32,
    }

    /// The device's clock (dwClockFrequency), 48 MHz (`shared/d435-protocol.md` 1.3).
    pub const CLOCK_HZ: u32 = 48_000_000;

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
    use crate::advanced::DepthTable;

    /// The group id.
    pub const GROUP: u32 = 9;

    /// The 20 bytes of `t`.
    pub fn bytes(t: &DepthTable) -> Vec<u8> {
        let mut b = Vec::with_capacity(20);
        b.extend_from_slice(&t.depth_units.to_le_bytes());
        b.extend_from_slice(&t.depth_clamp_min.to_le_bytes());
        b.extend_from_slice(&t.depth_clamp_max.to_le_bytes());
        b.extend_from_slice(&t.disparity_mode.to_le_bytes());
        b.extend_from_slice(&t.disparity_shift.to_le_bytes());
        b
    }

    /// The table in 20 bytes (`None` for any other length).
    pub fn read(b: &[u8]) -> Option<DepthTable> {
        if b.len() != 20 {
            return None;
        }
        let w = |i: usize| [b[4 * i], b[4 * i + 1], b[4 * i + 2], b[4 * i + 3]];
        Some(DepthTable {
            depth_units: u32::from_le_bytes(w(0)),
            depth_clamp_min: i32::from_le_bytes(w(1)),
            depth_clamp_max: i32::from_le_bytes(w(2)),
            disparity_mode: u32::from_le_bytes(w(3)),
            disparity_shift: i32::from_le_bytes(w(4)),
        })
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
    fn the_depth_table_is_laid_out_as_section_5_3_says() {
        let t = crate::advanced::DepthTable {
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
