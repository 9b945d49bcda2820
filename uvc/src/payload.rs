//! UVC payloads from the D435's bulk endpoints: the payload header (UVC 1.5 section 2.4.3.3)
//! and the RealSense metadata blocks after it (`../shared/d435-protocol.md` sections 1.5, 2.6,
//! 2.7; librealsense `src/metadata.h`; kernel `pixfmt-meta-d4xx.rst`).
//!
//! One bulk transfer carries one whole frame: `[header (bHeaderLength bytes, at most 255)]
//! [pixels]`. A frame is good when the transfer is exactly header + dwMaxVideoFrameSize long
//! and the header's ERR bit is clear (librealsense `uvc-streamer.cpp`). The metadata is walked
//! block by block by (id, size), not at fixed offsets, since block sizes change with firmware.

use crate::error::{ParseError, ParseProblem, Reader};

/// bmHeaderInfo bits (UVC 1.5 table 2-5).
pub mod info {
    /// Frame id, toggles per frame.
    pub const FID: u8 = 0x01;
    /// End of frame.
    pub const EOF: u8 = 0x02;
    /// dwPresentationTime present.
    pub const PTS: u8 = 0x04;
    /// Source clock reference present.
    pub const SCR: u8 = 0x08;
    /// Still image.
    pub const STI: u8 = 0x20;
    /// Error in this payload.
    pub const ERR: u8 = 0x40;
    /// End of header.
    pub const EOH: u8 = 0x80;
}

/// Metadata block ids.
pub mod block {
    /// Intel Depth Control.
    pub const DEPTH_CONTROL: u32 = 0x8000_0000;
    /// Intel Capture Timing.
    pub const CAPTURE_TIMING: u32 = 0x8000_0001;
    /// Intel Configuration.
    pub const CONFIGURATION: u32 = 0x8000_0002;
    /// Intel RGB control.
    pub const RGB_CONTROL: u32 = 0x8000_0005;
    /// Microsoft capture stats.
    pub const CAPTURE_STATS: u32 = 0x0000_0003;
}

/// The standard payload header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PayloadHeader {
    /// bHeaderLength: standard header plus metadata.
    pub length: u8,
    /// bmHeaderInfo.
    pub info: u8,
    /// dwPresentationTime: the frame timestamp, µs of device clock (section 2.8).
    pub pts: Option<u32>,
    /// SCR: source time clock and 1 kHz SOF counter.
    pub scr: Option<(u32, u16)>,
    /// Where the metadata blocks start.
    pub metadata_offset: u8,
}

impl PayloadHeader {
    /// Parse the header at the start of a payload.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "UVC payload header", 0);
        r.need(2)?;
        let length = r.u8(0)?;
        let info = r.u8(1)?;
        let mut off = 2usize;
        let pts = if info & info::PTS != 0 {
            off += 4;
            Some(r.u32(2)?)
        } else {
            None
        };
        let scr = if info & info::SCR != 0 {
            let v = (r.u32(off)?, r.u16(off + 4)?);
            off += 6;
            Some(v)
        } else {
            None
        };
        if (length as usize) < off {
            return Err(r.err(
                0,
                ParseProblem::BadLength {
                    field: "bHeaderLength",
                    value: length as usize,
                    expected: format!(">= {off} (PTS/SCR flags)"),
                },
            ));
        }
        r.need(length as usize)?;
        Ok(PayloadHeader { length, info, pts, scr, metadata_offset: off as u8 })
    }

    /// True when the ERR bit is set.
    pub fn error(&self) -> bool {
        self.info & info::ERR != 0
    }
}

/// Per-frame metadata brickseg uses. Fields are `None` when the block or its flag is absent, or
/// the block is shorter than its layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Metadata {
    /// Known blocks shorter than the layout the parser knows (newer or older firmware): their
    /// fields are `None`.
    pub short_blocks: u8,
    /// Capture Timing frame counter.
    pub frame_counter: Option<u32>,
    /// Capture Timing sensor_timestamp: on D4xx the exposure/2 offset; PTS minus it is the
    /// middle of exposure (section 2.8).
    pub sensor_timestamp_offset: Option<u32>,
    /// Exposure, µs.
    pub exposure_us: Option<u32>,
    /// Frame interval, µs.
    pub frame_interval_us: Option<u32>,
    /// Depth control: laser power.
    pub laser_power: Option<u32>,
    /// Depth control: gain.
    pub gain: Option<u32>,
    /// Configuration: width, height, fps.
    pub configuration: Option<(u16, u16, u16)>,
    /// Capture stats hardware timestamp.
    pub hw_timestamp: Option<u32>,
}

/// The Capture Stats flag bit that marks `hw_timestamp` valid (librealsense `src/metadata.h`,
/// `md_capture_stat_attributes::hw_timestamp_attribute = 1 << 11`).
pub const CAPTURE_STATS_HW_TIMESTAMP_BIT: u32 = 11;

fn flagged(flags: u32, bit: u32, r: &Reader<'_>, off: usize) -> Result<Option<u32>, ParseError> {
    Ok(if flags & (1 << bit) != 0 { Some(r.u32(off)?) } else { None })
}

/// Walk the metadata blocks in `blob` (the bytes between the standard header and
/// bHeaderLength). Each block is `u32 id, u32 size (including those 8 bytes)`; a known block
/// shorter than its layout is counted in [`Metadata::short_blocks`] and its fields left unset,
/// unknown ids are skipped. A size that runs past the blob or under 8 is an error.
pub fn parse_metadata(blob: &[u8], base: usize) -> Result<Metadata, ParseError> {
    let mut md = Metadata::default();
    let mut off = 0usize;
    while off < blob.len() {
        let r = Reader::new(&blob[off..], "metadata block", base + off);
        r.need(8)?;
        let id = r.u32(0)?;
        let size = r.u32(4)? as usize;
        if size < 8 || size > blob.len() - off {
            return Err(r.err(
                4,
                ParseProblem::BadLength {
                    field: "size",
                    value: size,
                    expected: format!("8..={}", blob.len() - off),
                },
            ));
        }
        let r = Reader::new(&blob[off..off + size], "metadata block", base + off);
        // A known block shorter than its layout (block sizes change with firmware) leaves its
        // fields unset and is counted; the frame is kept.
        let short = |min: usize| size < min;
        match id {
            block::CAPTURE_TIMING | block::CONFIGURATION if short(40) => {
                md.short_blocks = md.short_blocks.saturating_add(1)
            }
            block::DEPTH_CONTROL if short(56) => md.short_blocks = md.short_blocks.saturating_add(1),
            block::CAPTURE_STATS if short(16) => md.short_blocks = md.short_blocks.saturating_add(1),
            block::CAPTURE_TIMING => {
                let flags = r.u32(12)?;
                md.frame_counter = flagged(flags, 0, &r, 16)?;
                md.sensor_timestamp_offset = flagged(flags, 1, &r, 20)?;
                md.exposure_us = flagged(flags, 3, &r, 28)?;
                md.frame_interval_us = flagged(flags, 4, &r, 32)?;
            }
            block::DEPTH_CONTROL => {
                // 56 bytes on older firmware (kernel doc), 60 with emitter/LED fields.
                let flags = r.u32(12)?;
                md.gain = flagged(flags, 0, &r, 16)?;
                md.exposure_us = md.exposure_us.or(flagged(flags, 1, &r, 20)?);
                md.laser_power = flagged(flags, 2, &r, 24)?;
            }
            block::CONFIGURATION => {
                let flags = r.u32(12)?;
                // Flag bits 0..10: hw_type, sku, cookie, format, width, height, fps, ...
                if flags & (0b111 << 4) == 0b111 << 4 {
                    md.configuration = Some((r.u16(24)?, r.u16(26)?, r.u16(28)?));
                }
            }
            block::CAPTURE_STATS => {
                // Flag bits 0..10 mark exposure, compensation, ISO, focus, lens, white balance,
                // flash, flash power, zoom, scene mode and sensor frame rate; bit 11 the hardware
                // timestamp (librealsense src/metadata.h, md_capture_stat_attributes).
                md.hw_timestamp = flagged(r.u32(8)?, CAPTURE_STATS_HW_TIMESTAMP_BIT, &r, 12)?;
            }
            _ => {}
        }
        off += size;
    }
    Ok(md)
}

/// Why a bulk transfer is not a usable frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The transfer is not header + dwMaxVideoFrameSize bytes long.
    #[error("transfer of {got} bytes, expected header {header} + {frame} frame bytes")]
    WrongLength {
        /// Bytes received.
        got: usize,
        /// Header length.
        header: usize,
        /// Frame size from the committed probe.
        frame: usize,
    },
    /// The header's ERR bit is set.
    #[error("payload header ERR bit set")]
    ErrBit,
    /// The header or metadata is malformed.
    #[error("bad payload header: {0}")]
    Header(#[from] ParseError),
}

/// A validated frame payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Payload<'a> {
    /// The header.
    pub header: PayloadHeader,
    /// Parsed metadata.
    pub metadata: Metadata,
    /// The pixels.
    pub pixels: &'a [u8],
}

/// Validate one bulk transfer as a frame of `frame_size` pixel bytes.
pub fn validate(transfer: &[u8], frame_size: usize) -> Result<Payload<'_>, FrameError> {
    let header = PayloadHeader::parse(transfer)?;
    if header.error() {
        return Err(FrameError::ErrBit);
    }
    let hl = header.length as usize;
    if transfer.len() != hl + frame_size {
        return Err(FrameError::WrongLength { got: transfer.len(), header: hl, frame: frame_size });
    }
    let metadata =
        parse_metadata(&transfer[header.metadata_offset as usize..hl], header.metadata_offset as usize)?;
    Ok(Payload { header, metadata, pixels: &transfer[hl..] })
}

/// What the simulator puts in a payload header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HeaderSpec {
    /// FID bit value.
    pub fid: bool,
    /// Set ERR.
    pub err: bool,
    /// PTS, µs.
    pub pts: u32,
    /// SCR source clock.
    pub stc: u32,
    /// SCR SOF counter.
    pub sof: u16,
    /// Capture Timing frame counter.
    pub frame_counter: u32,
    /// Exposure, µs.
    pub exposure_us: u32,
    /// Frame interval, µs.
    pub frame_interval_us: u32,
    /// Configuration width, height, fps.
    pub size: (u16, u16, u16),
    /// Depth stream (Depth Control block) or colour (RGB Control block).
    pub depth: bool,
}

/// Encode a D4xx-style header: 12-byte standard header, Capture Timing (40), Capture Stats (80),
/// Depth Control (60) or RGB Control (72), Configuration (40) (section 2.7 layout).
pub fn encode_header(s: &HeaderSpec, out: &mut Vec<u8>) {
    let start = out.len();
    let mut flags = info::EOF | info::PTS | info::SCR | info::EOH;
    if s.fid {
        flags |= info::FID;
    }
    if s.err {
        flags |= info::ERR;
    }
    out.extend([0, flags]);
    out.extend(s.pts.to_le_bytes());
    out.extend(s.stc.to_le_bytes());
    out.extend(s.sof.to_le_bytes());
    let block_start = |out: &mut Vec<u8>, id: u32, size: u32| {
        out.extend(id.to_le_bytes());
        out.extend(size.to_le_bytes());
    };
    // Capture Timing: version 1, flags 0x3f, counter, sensor ts (exposure/2), readout 0,
    // exposure, interval, pipe latency 0.
    block_start(out, block::CAPTURE_TIMING, 40);
    for v in [1, 0x3f, s.frame_counter, s.exposure_us / 2, 0, s.exposure_us, s.frame_interval_us, 0] {
        out.extend(u32::to_le_bytes(v));
    }
    // Capture Stats: only the hw_timestamp flag set, the rest zero.
    block_start(out, block::CAPTURE_STATS, 80);
    out.extend((1u32 << CAPTURE_STATS_HW_TIMESTAMP_BIT).to_le_bytes());
    out.extend(s.pts.to_le_bytes());
    out.extend([0u8; 64]);
    if s.depth {
        // Depth Control: version 1, flags gain|exposure|laser (0b111), gain 16, exposure,
        // laser 150, the rest zero (60 bytes).
        block_start(out, block::DEPTH_CONTROL, 60);
        for v in [1, 0b111, 16, s.exposure_us, 150] {
            out.extend(u32::to_le_bytes(v));
        }
        out.extend([0u8; 32]);
    } else {
        block_start(out, block::RGB_CONTROL, 72);
        out.extend([0u8; 64]);
    }
    // Configuration: version 1, flags width|height|fps (bits 4..6), hw_type 0, sku 0,
    // cookie 0, format 1, width, height, fps, the rest zero (40 bytes).
    block_start(out, block::CONFIGURATION, 40);
    out.extend(1u32.to_le_bytes());
    out.extend((0b111u32 << 4).to_le_bytes());
    out.extend([0, 0]);
    out.extend(0u32.to_le_bytes());
    out.extend(1u16.to_le_bytes());
    out.extend(s.size.0.to_le_bytes());
    out.extend(s.size.1.to_le_bytes());
    out.extend(s.size.2.to_le_bytes());
    out.extend([0u8; 10]);
    let len = out.len() - start;
    debug_assert!(len <= 255);
    out[start] = len as u8;
}
