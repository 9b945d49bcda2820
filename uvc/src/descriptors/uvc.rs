//! UVC class-specific descriptors (UVC 1.5, section 3.7 VideoControl, section 3.9
//! VideoStreaming; payload-format documents "Uncompressed Payload" 1.5 section 3.1 and
//! "Frame Based Payload" 1.5 section 3.1). The D435 uses only the frame-based format for depth,
//! IR and colour (`../shared/d435-lsusb/README.md`), but the uncompressed ones are parsed too
//! since other D4xx firmware or UVC cameras may send them.

use std::fmt;

use crate::error::{ParseError, ParseProblem, Reader};

/// `bDescriptorSubtype` of VideoControl descriptors (UVC 1.5 table A-5).
pub mod vc_subtype {
    /// VC_HEADER.
    pub const HEADER: u8 = 0x01;
    /// VC_INPUT_TERMINAL.
    pub const INPUT_TERMINAL: u8 = 0x02;
    /// VC_OUTPUT_TERMINAL.
    pub const OUTPUT_TERMINAL: u8 = 0x03;
    /// VC_SELECTOR_UNIT.
    pub const SELECTOR_UNIT: u8 = 0x04;
    /// VC_PROCESSING_UNIT.
    pub const PROCESSING_UNIT: u8 = 0x05;
    /// VC_EXTENSION_UNIT.
    pub const EXTENSION_UNIT: u8 = 0x06;
    /// VC_ENCODING_UNIT (UVC 1.5).
    pub const ENCODING_UNIT: u8 = 0x07;
}

/// `bDescriptorSubtype` of VideoStreaming descriptors (UVC 1.5 table A-6).
pub mod vs_subtype {
    /// VS_INPUT_HEADER.
    pub const INPUT_HEADER: u8 = 0x01;
    /// VS_OUTPUT_HEADER.
    pub const OUTPUT_HEADER: u8 = 0x02;
    /// VS_STILL_IMAGE_FRAME.
    pub const STILL_IMAGE_FRAME: u8 = 0x03;
    /// VS_FORMAT_UNCOMPRESSED.
    pub const FORMAT_UNCOMPRESSED: u8 = 0x04;
    /// VS_FRAME_UNCOMPRESSED.
    pub const FRAME_UNCOMPRESSED: u8 = 0x05;
    /// VS_FORMAT_MJPEG.
    pub const FORMAT_MJPEG: u8 = 0x06;
    /// VS_FRAME_MJPEG.
    pub const FRAME_MJPEG: u8 = 0x07;
    /// VS_COLORFORMAT.
    pub const COLORFORMAT: u8 = 0x0D;
    /// VS_FORMAT_FRAME_BASED.
    pub const FORMAT_FRAME_BASED: u8 = 0x10;
    /// VS_FRAME_FRAME_BASED.
    pub const FRAME_FRAME_BASED: u8 = 0x11;
}

/// Terminal type of a camera sensor input terminal (UVC 1.5 table B-2, ITT_CAMERA).
pub const ITT_CAMERA: u16 = 0x0201;
/// Terminal type of a USB streaming output terminal (UVC 1.5 table B-1, TT_STREAMING).
pub const TT_STREAMING: u16 = 0x0101;

/// A 16-byte GUID as it travels on the wire (the order lsusb of that era prints:
/// `../shared/d435-lsusb/README.md`, "GUIDs"). `Display` gives the canonical form, whose first
/// three groups are the little-endian reading of bytes 0..4, 4..6 and 6..8.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Guid(pub [u8; 16]);

impl Guid {
    /// The D4xx depth extension unit, canonical {C9606CCB-594C-4D25-AF47-CCC496435995}
    /// (`../shared/d435-protocol.md` section 3; raw bytes from the D435 dump's
    /// `guidExtensionCode {cb6c60c9-4c59-254d-af47-ccc496435995}`).
    pub const DEPTH_XU: Guid = Guid([
        0xcb, 0x6c, 0x60, 0xc9, 0x4c, 0x59, 0x25, 0x4d, 0xaf, 0x47, 0xcc, 0xc4, 0x96, 0x43, 0x59, 0x95,
    ]);
    /// The colour extension unit of the D435 (unit 8 in the dump), canonical
    /// {B8EC416E-A3AC-4580-8D5C-0BEE1597E43D}. Not used by brickseg.
    pub const COLOR_XU: Guid = Guid([
        0x6e, 0x41, 0xec, 0xb8, 0xac, 0xa3, 0x80, 0x45, 0x8d, 0x5c, 0x0b, 0xee, 0x15, 0x97, 0xe4, 0x3d,
    ]);
    /// Depth format "Z16 " (`guidFormat {5a313620-0000-1000-8000-00aa00389b71}`, D435 dump,
    /// interface 1 format 1).
    pub const Z16: Guid = Guid::fourcc(*b"Z16 ");
    /// Depth format D16 (D3DFMT_D16 = 80, `{50000000-...}`, interface 1 format 2); librealsense
    /// maps it to Z16 (`../shared/d435-protocol.md` section 2.3).
    pub const D16: Guid = Guid::fourcc([0x50, 0, 0, 0]);
    /// Colour format YUY2 = YUYV (`{59555932-...}`, interface 4 format 1).
    pub const YUY2: Guid = Guid::fourcc(*b"YUY2");

    /// The standard video GUID for a FOURCC: the code, then the fixed tail
    /// `00 00 10 00 80 00 00 aa 00 38 9b 71` (UVC 1.5 Uncompressed Payload, table 2-1).
    pub const fn fourcc(code: [u8; 4]) -> Guid {
        Guid([
            code[0], code[1], code[2], code[3], 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xaa, 0x00, 0x38,
            0x9b, 0x71,
        ])
    }

    /// The FOURCC in the first four bytes, when the rest is the standard tail.
    pub fn as_fourcc(&self) -> Option<[u8; 4]> {
        let code = [self.0[0], self.0[1], self.0[2], self.0[3]];
        (Guid::fourcc(code) == *self).then_some(code)
    }
}

impl fmt::Display for Guid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = &self.0;
        write!(
            f,
            "{:08X}-{:04X}-{:04X}-{:02X}{:02X}-{:02X}{:02X}{:02X}{:02X}{:02X}{:02X}",
            u32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            u16::from_le_bytes([b[4], b[5]]),
            u16::from_le_bytes([b[6], b[7]]),
            b[8],
            b[9],
            b[10],
            b[11],
            b[12],
            b[13],
            b[14],
            b[15]
        )
    }
}

impl fmt::Debug for Guid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Guid({self})")
    }
}

fn cs_header(r: &Reader<'_>, min: usize, subtype: u8) -> Result<usize, ParseError> {
    r.need(3)?;
    let len = r.u8(0)? as usize;
    if len < min {
        return Err(r.err(
            0,
            ParseProblem::BadLength { field: "bLength", value: len, expected: format!(">= {min}") },
        ));
    }
    r.need(len)?;
    if r.u8(1)? != 0x24 {
        return Err(r.err(
            1,
            ParseProblem::BadType {
                field: "bDescriptorType",
                value: r.u8(1)?.into(),
                expected: "0x24 (CS_INTERFACE)".into(),
            },
        ));
    }
    if r.u8(2)? != subtype {
        return Err(r.err(
            2,
            ParseProblem::BadType {
                field: "bDescriptorSubtype",
                value: r.u8(2)?.into(),
                expected: format!("{subtype:#x}"),
            },
        ));
    }
    Ok(len)
}

fn exact_len(r: &Reader<'_>, len: usize, expected: usize, why: &str) -> Result<(), ParseError> {
    if len != expected {
        return Err(r.err(
            0,
            ParseProblem::BadLength { field: "bLength", value: len, expected: format!("{expected} ({why})") },
        ));
    }
    Ok(())
}

/// The VideoControl interface header (UVC 1.5 section 3.7.2, table 3-3).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VcHeader {
    /// `bcdUVC`: 0x0150 on the D435; decides the probe/commit block length.
    pub bcd_uvc: u16,
    /// `wTotalLength`: this header plus every unit and terminal descriptor after it.
    pub total_length: u16,
    /// `dwClockFrequency` in Hz (48 MHz on the D435; deprecated in UVC 1.5).
    pub clock_frequency: u32,
    /// `baInterfaceNr`: the VideoStreaming interfaces of this function.
    pub interfaces: Vec<u8>,
}

impl VcHeader {
    /// Parse a VC header.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "VC header descriptor", base);
        let len = cs_header(&r, 12, vc_subtype::HEADER)?;
        let n = r.u8(11)? as usize;
        exact_len(&r, len, 12 + n, "12 + bInCollection")?;
        let bcd_uvc = r.u16(3)?;
        if !(0x0100..0x0200).contains(&bcd_uvc) {
            return Err(r.err(
                3,
                ParseProblem::BadValue {
                    field: "bcdUVC",
                    value: bcd_uvc.into(),
                    reason: "not a UVC 1.x version",
                },
            ));
        }
        Ok(VcHeader {
            bcd_uvc,
            total_length: r.u16(5)?,
            clock_frequency: r.u32(7)?,
            interfaces: r.bytes(12, n)?.to_vec(),
        })
    }
}

/// An input terminal (UVC 1.5 section 3.7.2.1; camera terminal, table 3-6).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InputTerminal {
    /// `bTerminalID`.
    pub id: u8,
    /// `wTerminalType` (0x0201 camera sensor).
    pub terminal_type: u16,
    /// `bAssocTerminal`.
    pub assoc_terminal: u8,
    /// `iTerminal`.
    pub i_terminal: u8,
    /// Camera terminal fields: focal lengths (min, max, ocular).
    pub focal_lengths: Option<(u16, u16, u16)>,
    /// Camera terminal `bmControls`, `bControlSize` bytes, little-endian bitmap.
    pub controls: Vec<u8>,
}

impl InputTerminal {
    /// Parse an input terminal.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "input terminal descriptor", base);
        let len = cs_header(&r, 8, vc_subtype::INPUT_TERMINAL)?;
        let id = r.u8(3)?;
        if id == 0 {
            return Err(
                r.err(3, ParseProblem::BadValue { field: "bTerminalID", value: 0, reason: "0 is reserved" })
            );
        }
        let terminal_type = r.u16(4)?;
        let mut t = InputTerminal {
            id,
            terminal_type,
            assoc_terminal: r.u8(6)?,
            i_terminal: r.u8(7)?,
            focal_lengths: None,
            controls: Vec::new(),
        };
        if terminal_type == ITT_CAMERA {
            if len < 15 {
                return Err(r.err(
                    0,
                    ParseProblem::BadLength {
                        field: "bLength",
                        value: len,
                        expected: ">= 15 (camera terminal)".into(),
                    },
                ));
            }
            let n = r.u8(14)? as usize;
            exact_len(&r, len, 15 + n, "15 + bControlSize")?;
            t.focal_lengths = Some((r.u16(8)?, r.u16(10)?, r.u16(12)?));
            t.controls = r.bytes(15, n)?.to_vec();
        }
        Ok(t)
    }
}

/// An output terminal (UVC 1.5 section 3.7.2.2, table 3-5).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputTerminal {
    /// `bTerminalID`.
    pub id: u8,
    /// `wTerminalType` (0x0101 USB streaming).
    pub terminal_type: u16,
    /// `bAssocTerminal`.
    pub assoc_terminal: u8,
    /// `bSourceID`.
    pub source_id: u8,
    /// `iTerminal`.
    pub i_terminal: u8,
}

impl OutputTerminal {
    /// Parse an output terminal.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "output terminal descriptor", base);
        let len = cs_header(&r, 9, vc_subtype::OUTPUT_TERMINAL)?;
        exact_len(&r, len, 9, "output terminal")?;
        let id = r.u8(3)?;
        if id == 0 {
            return Err(
                r.err(3, ParseProblem::BadValue { field: "bTerminalID", value: 0, reason: "0 is reserved" })
            );
        }
        Ok(OutputTerminal {
            id,
            terminal_type: r.u16(4)?,
            assoc_terminal: r.u8(6)?,
            source_id: r.u8(7)?,
            i_terminal: r.u8(8)?,
        })
    }
}

/// A processing unit (UVC 1.5 section 3.7.2.5, table 3-8).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessingUnit {
    /// `bUnitID`.
    pub id: u8,
    /// `bSourceID`.
    pub source_id: u8,
    /// `wMaxMultiplier`.
    pub max_multiplier: u16,
    /// `bmControls` (`bControlSize` bytes; bit 9 = Gain).
    pub controls: Vec<u8>,
    /// `iProcessing`.
    pub i_processing: u8,
    /// `bmVideoStandards` (UVC 1.1 and later).
    pub video_standards: Option<u8>,
}

impl ProcessingUnit {
    /// Parse a processing unit.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "processing unit descriptor", base);
        let len = cs_header(&r, 9, vc_subtype::PROCESSING_UNIT)?;
        let n = r.u8(7)? as usize;
        // UVC 1.0 has no bmVideoStandards (8 + n + 1); 1.1 and later add it (10 + n).
        let video_standards = if len == 10 + n {
            Some(r.u8(9 + n)?)
        } else if len == 9 + n {
            None
        } else {
            return Err(r.err(
                0,
                ParseProblem::BadLength {
                    field: "bLength",
                    value: len,
                    expected: format!("{} or {} (bControlSize {n})", 9 + n, 10 + n),
                },
            ));
        };
        Ok(ProcessingUnit {
            id: r.u8(3)?,
            source_id: r.u8(4)?,
            max_multiplier: r.u16(5)?,
            controls: r.bytes(8, n)?.to_vec(),
            i_processing: r.u8(8 + n)?,
            video_standards,
        })
    }

    /// True when the Gain control (bit 9 of `bmControls`) is present.
    pub fn has_gain(&self) -> bool {
        self.controls.get(1).is_some_and(|b| b & 0x02 != 0)
    }
}

/// An extension unit (UVC 1.5 section 3.7.2.7, table 3-10).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExtensionUnit {
    /// `bUnitID`: 3 for the D435's depth XU, but always take it from here.
    pub id: u8,
    /// `guidExtensionCode`.
    pub guid: Guid,
    /// `bNumControls`.
    pub num_controls: u8,
    /// `baSourceID`.
    pub sources: Vec<u8>,
    /// `bmControls` (`bControlSize` bytes): bit n-1 set = control selector n exists.
    pub controls: Vec<u8>,
    /// `iExtension`.
    pub i_extension: u8,
}

impl ExtensionUnit {
    /// Parse an extension unit.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "extension unit descriptor", base);
        let len = cs_header(&r, 24, vc_subtype::EXTENSION_UNIT)?;
        let p = r.u8(21)? as usize;
        let n = r.u8(22 + p)? as usize;
        exact_len(&r, len, 24 + p + n, "24 + bNrInPins + bControlSize")?;
        let controls = r.bytes(23 + p, n)?.to_vec();
        let num_controls = r.u8(20)?;
        let set_bits: u32 = controls.iter().map(|b| b.count_ones()).sum();
        if set_bits > u32::from(num_controls) {
            return Err(r.err(
                20,
                ParseProblem::BadValue {
                    field: "bNumControls",
                    value: num_controls.into(),
                    reason: "fewer than the bits set in bmControls",
                },
            ));
        }
        Ok(ExtensionUnit {
            id: r.u8(3)?,
            guid: Guid(r.array(4)?),
            num_controls,
            sources: r.bytes(22, p)?.to_vec(),
            controls,
            i_extension: r.u8(23 + p + n)?,
        })
    }

    /// True when control `selector` (1-based) is advertised in `bmControls`.
    pub fn has_control(&self, selector: u8) -> bool {
        let bit = usize::from(selector.saturating_sub(1));
        selector > 0 && self.controls.get(bit / 8).is_some_and(|b| b & (1 << (bit % 8)) != 0)
    }
}

/// One unit or terminal after the VC header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VcUnit {
    /// Input terminal.
    InputTerminal(InputTerminal),
    /// Output terminal.
    OutputTerminal(OutputTerminal),
    /// Processing unit.
    ProcessingUnit(ProcessingUnit),
    /// Extension unit.
    ExtensionUnit(ExtensionUnit),
    /// A selector or encoding unit, kept raw (the D435 has none).
    Other {
        /// `bDescriptorSubtype`.
        subtype: u8,
        /// The whole descriptor, from `bLength` on.
        bytes: Vec<u8>,
    },
}

impl VcUnit {
    /// The unit or terminal id.
    pub fn id(&self) -> u8 {
        match self {
            VcUnit::InputTerminal(t) => t.id,
            VcUnit::OutputTerminal(t) => t.id,
            VcUnit::ProcessingUnit(u) => u.id,
            VcUnit::ExtensionUnit(u) => u.id,
            VcUnit::Other { bytes, .. } => bytes.get(3).copied().unwrap_or(0),
        }
    }
}

/// A VideoControl interface's class-specific content.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoControl {
    /// The header.
    pub header: VcHeader,
    /// Units and terminals in descriptor order.
    pub units: Vec<VcUnit>,
}

impl VideoControl {
    /// The extension unit with this GUID.
    pub fn extension_unit(&self, guid: &Guid) -> Option<&ExtensionUnit> {
        self.units.iter().find_map(|u| match u {
            VcUnit::ExtensionUnit(x) if x.guid == *guid => Some(x),
            _ => None,
        })
    }

    /// The first processing unit.
    pub fn processing_unit(&self) -> Option<&ProcessingUnit> {
        self.units.iter().find_map(|u| match u {
            VcUnit::ProcessingUnit(p) => Some(p),
            _ => None,
        })
    }

    /// The output terminal with `id`.
    pub fn output_terminal(&self, id: u8) -> Option<&OutputTerminal> {
        self.units.iter().find_map(|u| match u {
            VcUnit::OutputTerminal(t) if t.id == id => Some(t),
            _ => None,
        })
    }
}

/// Parse the class-specific descriptors of a VideoControl interface (offsets absolute).
pub(crate) fn parse_video_control(
    descs: &[(usize, &[u8])],
    iface_offset: usize,
) -> Result<VideoControl, ParseError> {
    let Some(&(h_off, h)) = descs.first() else {
        return Err(ParseError::new(
            "VideoControl interface",
            iface_offset,
            ParseProblem::Missing { what: "VC header".into() },
        ));
    };
    let header = VcHeader::parse_at(h, h_off)?;
    let mut units = Vec::new();
    let mut total = h.len();
    for &(off, d) in &descs[1..] {
        total += d.len();
        let unit = match d.get(2).copied().unwrap_or(0) {
            vc_subtype::INPUT_TERMINAL => VcUnit::InputTerminal(InputTerminal::parse_at(d, off)?),
            vc_subtype::OUTPUT_TERMINAL => VcUnit::OutputTerminal(OutputTerminal::parse_at(d, off)?),
            vc_subtype::PROCESSING_UNIT => VcUnit::ProcessingUnit(ProcessingUnit::parse_at(d, off)?),
            vc_subtype::EXTENSION_UNIT => VcUnit::ExtensionUnit(ExtensionUnit::parse_at(d, off)?),
            vc_subtype::HEADER => {
                return Err(ParseError::new(
                    "VC header descriptor",
                    off,
                    ParseProblem::BadValue {
                        field: "bDescriptorSubtype",
                        value: 1,
                        reason: "second VC header",
                    },
                ));
            }
            subtype => VcUnit::Other { subtype, bytes: d.to_vec() },
        };
        if unit.id() != 0 && units.iter().any(|u: &VcUnit| u.id() == unit.id()) {
            return Err(ParseError::new(
                "VideoControl unit",
                off + 3,
                ParseProblem::BadValue {
                    field: "bUnitID",
                    value: unit.id().into(),
                    reason: "duplicate unit/terminal id",
                },
            ));
        }
        units.push(unit);
    }
    if header.total_length as usize != total {
        return Err(ParseError::new(
            "VC header descriptor",
            h_off + 5,
            ParseProblem::BadLength {
                field: "wTotalLength",
                value: header.total_length as usize,
                expected: format!("{total} (class descriptors present)"),
            },
        ));
    }
    Ok(VideoControl { header, units })
}

/// The VideoStreaming input header (UVC 1.5 section 3.9.2.1, table 3-14).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VsInputHeader {
    /// `bNumFormats`.
    pub num_formats: u8,
    /// `wTotalLength`: this header plus all format and frame descriptors.
    pub total_length: u16,
    /// `bEndpointAddress`: the streaming endpoint (0x82 depth on the D435).
    pub endpoint_address: u8,
    /// `bmInfo`.
    pub info: u8,
    /// `bTerminalLink`: the output terminal feeding this interface.
    pub terminal_link: u8,
    /// `bStillCaptureMethod`.
    pub still_capture_method: u8,
    /// `bTriggerSupport`.
    pub trigger_support: u8,
    /// `bTriggerUsage`.
    pub trigger_usage: u8,
    /// `bmaControls`: `bControlSize` bytes per format.
    pub controls: Vec<Vec<u8>>,
}

impl VsInputHeader {
    /// Parse an input header.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "VS input header descriptor", base);
        let len = cs_header(&r, 13, vs_subtype::INPUT_HEADER)?;
        let p = r.u8(3)? as usize;
        let n = r.u8(12)? as usize;
        exact_len(&r, len, 13 + p * n, "13 + bNumFormats * bControlSize")?;
        let endpoint_address = r.u8(6)?;
        if endpoint_address & 0x80 == 0 {
            return Err(r.err(
                6,
                ParseProblem::BadValue {
                    field: "bEndpointAddress",
                    value: endpoint_address.into(),
                    reason: "an input header's endpoint is IN",
                },
            ));
        }
        let controls =
            (0..p).map(|i| r.bytes(13 + i * n, n).map(<[u8]>::to_vec)).collect::<Result<_, _>>()?;
        Ok(VsInputHeader {
            num_formats: p as u8,
            total_length: r.u16(4)?,
            endpoint_address,
            info: r.u8(7)?,
            terminal_link: r.u8(8)?,
            still_capture_method: r.u8(9)?,
            trigger_support: r.u8(10)?,
            trigger_usage: r.u8(11)?,
            controls,
        })
    }
}

/// Which payload format a format descriptor belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FormatKind {
    /// VS_FORMAT_UNCOMPRESSED.
    Uncompressed,
    /// VS_FORMAT_FRAME_BASED (every D435 format).
    FrameBased,
}

/// Frame intervals, in 100 ns units.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FrameIntervals {
    /// `bFrameIntervalType` n > 0: the listed intervals.
    Discrete(Vec<u32>),
    /// `bFrameIntervalType` 0: every interval from `min` to `max` in steps of `step`.
    Continuous {
        /// `dwMinFrameInterval`.
        min: u32,
        /// `dwMaxFrameInterval`.
        max: u32,
        /// `dwFrameIntervalStep`.
        step: u32,
    },
}

/// A frame descriptor (uncompressed: Uncompressed Payload 1.5 table 3-3; frame based: Frame
/// Based Payload 1.5 table 3-2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// `bFrameIndex` (1-based within its format).
    pub index: u8,
    /// `bmCapabilities`.
    pub capabilities: u8,
    /// `wWidth`.
    pub width: u16,
    /// `wHeight`.
    pub height: u16,
    /// `dwMinBitRate`.
    pub min_bit_rate: u32,
    /// `dwMaxBitRate`.
    pub max_bit_rate: u32,
    /// `dwMaxVideoFrameBufferSize` (uncompressed only; deprecated).
    pub max_frame_buffer_size: Option<u32>,
    /// `dwDefaultFrameInterval`.
    pub default_interval: u32,
    /// `dwBytesPerLine` (frame based only).
    pub bytes_per_line: Option<u32>,
    /// The supported intervals.
    pub intervals: FrameIntervals,
}

impl Frame {
    /// The exact descriptor interval whose integer rate `10_000_000 / interval` equals `fps`, as
    /// librealsense matches them (`../shared/d435-protocol.md` section 2.3: 90 fps = 111111).
    pub fn interval_for_fps(&self, fps: u32) -> Option<u32> {
        match &self.intervals {
            FrameIntervals::Discrete(list) => list.iter().copied().find(|&i| i != 0 && 10_000_000 / i == fps),
            FrameIntervals::Continuous { min, max, step } => {
                let want = 10_000_000u32.checked_div(fps)?;
                let ok = want >= *min && want <= *max && (*step == 0 || (want - min) % step == 0);
                ok.then_some(want)
            }
        }
    }

    /// Frame rates offered, in integer fps.
    pub fn fps_list(&self) -> Vec<u32> {
        match &self.intervals {
            FrameIntervals::Discrete(list) => {
                list.iter().filter(|&&i| i != 0).map(|i| 10_000_000 / i).collect()
            }
            FrameIntervals::Continuous { min, max, .. } => {
                [*min, *max].iter().filter(|&&i| i != 0).map(|i| 10_000_000 / i).collect()
            }
        }
    }

    pub(crate) fn parse_at(buf: &[u8], base: usize, kind: FormatKind) -> Result<Self, ParseError> {
        let (what, subtype) = match kind {
            FormatKind::Uncompressed => ("uncompressed frame descriptor", vs_subtype::FRAME_UNCOMPRESSED),
            FormatKind::FrameBased => ("frame-based frame descriptor", vs_subtype::FRAME_FRAME_BASED),
        };
        let r = Reader::new(buf, what, base);
        let len = cs_header(&r, 26, subtype)?;
        // Layouts differ after dwMaxBitRate: uncompressed has dwMaxVideoFrameBufferSize then
        // dwDefaultFrameInterval and bFrameIntervalType; frame based has dwDefaultFrameInterval,
        // bFrameIntervalType, dwBytesPerLine. Both put the intervals at byte 26.
        let (max_frame_buffer_size, default_interval, ty, bytes_per_line) = match kind {
            FormatKind::Uncompressed => (Some(r.u32(17)?), r.u32(21)?, r.u8(25)?, None),
            FormatKind::FrameBased => (None, r.u32(17)?, r.u8(21)?, Some(r.u32(22)?)),
        };
        let intervals = if ty == 0 {
            exact_len(&r, len, 38, "continuous intervals: 26 + 12")?;
            let (min, max, step) = (r.u32(26)?, r.u32(30)?, r.u32(34)?);
            if min == 0 || min > max {
                return Err(r.err(
                    26,
                    ParseProblem::BadValue {
                        field: "dwMinFrameInterval",
                        value: min.into(),
                        reason: "zero or above dwMaxFrameInterval",
                    },
                ));
            }
            FrameIntervals::Continuous { min, max, step }
        } else {
            let n = ty as usize;
            exact_len(&r, len, 26 + 4 * n, "26 + 4 * bFrameIntervalType")?;
            let list = (0..n).map(|i| r.u32(26 + 4 * i)).collect::<Result<Vec<_>, _>>()?;
            if let Some(pos) = list.iter().position(|&i| i == 0) {
                return Err(r.err(
                    26 + 4 * pos,
                    ParseProblem::BadValue { field: "dwFrameInterval", value: 0, reason: "a zero interval" },
                ));
            }
            FrameIntervals::Discrete(list)
        };
        let width = r.u16(5)?;
        let height = r.u16(7)?;
        if width == 0 || height == 0 {
            return Err(r.err(
                5,
                ParseProblem::BadValue { field: "wWidth/wHeight", value: 0, reason: "an empty frame" },
            ));
        }
        let frame = Frame {
            index: r.u8(3)?,
            capabilities: r.u8(4)?,
            width,
            height,
            min_bit_rate: r.u32(9)?,
            max_bit_rate: r.u32(13)?,
            max_frame_buffer_size,
            default_interval,
            bytes_per_line,
            intervals,
        };
        if frame.min_bit_rate > frame.max_bit_rate {
            return Err(r.err(
                9,
                ParseProblem::BadValue {
                    field: "dwMinBitRate",
                    value: frame.min_bit_rate.into(),
                    reason: "above dwMaxBitRate",
                },
            ));
        }
        Ok(frame)
    }
}

/// A format descriptor with its frames.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Format {
    /// `bFormatIndex` (1-based within the interface).
    pub index: u8,
    /// Payload format.
    pub kind: FormatKind,
    /// `guidFormat`.
    pub guid: Guid,
    /// `bBitsPerPixel`.
    pub bits_per_pixel: u8,
    /// `bDefaultFrameIndex`.
    pub default_frame_index: u8,
    /// `bAspectRatioX`, `bAspectRatioY`.
    pub aspect_ratio: (u8, u8),
    /// `bmInterlaceFlags`.
    pub interlace_flags: u8,
    /// `bCopyProtect`.
    pub copy_protect: u8,
    /// `bVariableSize` (frame based only).
    pub variable_size: Option<u8>,
    /// The frame descriptors, in index order.
    pub frames: Vec<Frame>,
    /// The colour-matching descriptor (primaries, transfer, matrix), if one follows.
    pub color_matching: Option<(u8, u8, u8)>,
}

impl Format {
    /// The frame of this size.
    pub fn frame(&self, width: u16, height: u16) -> Option<&Frame> {
        self.frames.iter().find(|f| f.width == width && f.height == height)
    }

    /// Bytes of one frame (width * height * bits per pixel / 8).
    pub fn frame_bytes(&self, frame: &Frame) -> usize {
        usize::from(frame.width) * usize::from(frame.height) * usize::from(self.bits_per_pixel) / 8
    }

    fn parse_at(buf: &[u8], base: usize, kind: FormatKind) -> Result<(Self, u8), ParseError> {
        let (what, subtype, len_expected) = match kind {
            FormatKind::Uncompressed => {
                ("uncompressed format descriptor", vs_subtype::FORMAT_UNCOMPRESSED, 27)
            }
            FormatKind::FrameBased => ("frame-based format descriptor", vs_subtype::FORMAT_FRAME_BASED, 28),
        };
        let r = Reader::new(buf, what, base);
        let len = cs_header(&r, len_expected, subtype)?;
        exact_len(&r, len, len_expected, what)?;
        let bits_per_pixel = r.u8(21)?;
        if bits_per_pixel == 0 {
            return Err(r.err(
                21,
                ParseProblem::BadValue { field: "bBitsPerPixel", value: 0, reason: "zero bits per pixel" },
            ));
        }
        let f = Format {
            index: r.u8(3)?,
            kind,
            guid: Guid(r.array(5)?),
            bits_per_pixel,
            default_frame_index: r.u8(22)?,
            aspect_ratio: (r.u8(23)?, r.u8(24)?),
            interlace_flags: r.u8(25)?,
            copy_protect: r.u8(26)?,
            variable_size: (kind == FormatKind::FrameBased).then(|| r.u8(27)).transpose()?,
            frames: Vec::new(),
            color_matching: None,
        };
        Ok((f, r.u8(4)?))
    }
}

/// A VideoStreaming interface's class-specific content.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VideoStreaming {
    /// The input header.
    pub header: VsInputHeader,
    /// The formats, in index order.
    pub formats: Vec<Format>,
}

impl VideoStreaming {
    /// The format with this GUID.
    pub fn format(&self, guid: &Guid) -> Option<&Format> {
        self.formats.iter().find(|f| f.guid == *guid)
    }

    /// The format with this index.
    pub fn format_by_index(&self, index: u8) -> Option<&Format> {
        self.formats.iter().find(|f| f.index == index)
    }
}

/// Parse the class-specific descriptors of a VideoStreaming interface (offsets absolute).
pub(crate) fn parse_video_streaming(
    descs: &[(usize, &[u8])],
    iface_offset: usize,
) -> Result<VideoStreaming, ParseError> {
    let Some(&(h_off, h)) = descs.first() else {
        return Err(ParseError::new(
            "VideoStreaming interface",
            iface_offset,
            ParseProblem::Missing { what: "VS input header".into() },
        ));
    };
    let header = VsInputHeader::parse_at(h, h_off)?;
    let mut formats: Vec<Format> = Vec::new();
    let mut expected_frames: Vec<(usize, u8)> = Vec::new();
    let mut total = h.len();
    for &(off, d) in &descs[1..] {
        total += d.len();
        let subtype = d.get(2).copied().unwrap_or(0);
        match subtype {
            vs_subtype::FORMAT_UNCOMPRESSED | vs_subtype::FORMAT_FRAME_BASED => {
                let kind = if subtype == vs_subtype::FORMAT_UNCOMPRESSED {
                    FormatKind::Uncompressed
                } else {
                    FormatKind::FrameBased
                };
                let (f, n) = Format::parse_at(d, off, kind)?;
                if f.index as usize != formats.len() + 1 {
                    return Err(ParseError::new(
                        "format descriptor",
                        off + 3,
                        ParseProblem::BadValue {
                            field: "bFormatIndex",
                            value: f.index.into(),
                            reason: "format indices must run 1, 2, ... in order",
                        },
                    ));
                }
                formats.push(f);
                expected_frames.push((off + 4, n));
            }
            vs_subtype::FRAME_UNCOMPRESSED | vs_subtype::FRAME_FRAME_BASED => {
                let Some(f) = formats.last_mut() else {
                    return Err(ParseError::new(
                        "frame descriptor",
                        off,
                        ParseProblem::Missing { what: "a format before it".into() },
                    ));
                };
                let kind = if subtype == vs_subtype::FRAME_UNCOMPRESSED {
                    FormatKind::Uncompressed
                } else {
                    FormatKind::FrameBased
                };
                if kind != f.kind {
                    return Err(ParseError::new(
                        "frame descriptor",
                        off + 2,
                        ParseProblem::BadType {
                            field: "bDescriptorSubtype",
                            value: subtype.into(),
                            expected: format!("the frame subtype of format {}", f.index),
                        },
                    ));
                }
                let frame = Frame::parse_at(d, off, kind)?;
                if frame.index as usize != f.frames.len() + 1 {
                    return Err(ParseError::new(
                        "frame descriptor",
                        off + 3,
                        ParseProblem::BadValue {
                            field: "bFrameIndex",
                            value: frame.index.into(),
                            reason: "frame indices must run 1, 2, ... in order",
                        },
                    ));
                }
                f.frames.push(frame);
            }
            vs_subtype::COLORFORMAT => {
                let r = Reader::new(d, "colour matching descriptor", off);
                let len = cs_header(&r, 6, vs_subtype::COLORFORMAT)?;
                exact_len(&r, len, 6, "colour matching")?;
                if let Some(f) = formats.last_mut() {
                    f.color_matching = Some((r.u8(3)?, r.u8(4)?, r.u8(5)?));
                }
            }
            vs_subtype::INPUT_HEADER | vs_subtype::OUTPUT_HEADER => {
                return Err(ParseError::new(
                    "VS header descriptor",
                    off + 2,
                    ParseProblem::BadValue {
                        field: "bDescriptorSubtype",
                        value: subtype.into(),
                        reason: "second VS header",
                    },
                ));
            }
            // Still-image frames and other payload formats (MJPEG, H.264) are not used on the
            // D435; their bytes still count towards wTotalLength.
            _ => {}
        }
    }
    for (f, &(off, n)) in formats.iter().zip(&expected_frames) {
        if f.frames.len() != n as usize {
            return Err(ParseError::new(
                "format descriptor",
                off,
                ParseProblem::BadLength {
                    field: "bNumFrameDescriptors",
                    value: n as usize,
                    expected: format!("{} (frames present)", f.frames.len()),
                },
            ));
        }
        if f.default_frame_index == 0 || f.default_frame_index as usize > f.frames.len() {
            return Err(ParseError::new(
                "format descriptor",
                off + 18,
                ParseProblem::BadValue {
                    field: "bDefaultFrameIndex",
                    value: f.default_frame_index.into(),
                    reason: "not one of the format's frames",
                },
            ));
        }
    }
    if formats.len() != header.num_formats as usize {
        return Err(ParseError::new(
            "VS input header descriptor",
            h_off + 3,
            ParseProblem::BadLength {
                field: "bNumFormats",
                value: header.num_formats as usize,
                expected: format!("{} (formats present)", formats.len()),
            },
        ));
    }
    if header.total_length as usize != total {
        return Err(ParseError::new(
            "VS input header descriptor",
            h_off + 4,
            ParseProblem::BadLength {
                field: "wTotalLength",
                value: header.total_length as usize,
                expected: format!("{total} (class descriptors present)"),
            },
        ));
    }
    Ok(VideoStreaming { header, formats })
}
