//! UVC probe/commit (UVC 1.5 section 4.3.1.1, table 4-75) and the negotiation sequence
//! librealsense uses (`../shared/d435-protocol.md` sections 2.2 and 2.3).
//!
//! The block is 26 bytes for UVC 1.0, 34 for 1.1 and 48 for 1.5 (the D435's bcdUVC is 1.50).
//! The host sends bmHint = 1 (keep the frame interval), the format and frame index and the
//! exact interval from the frame descriptor, with dwMaxVideoFrameSize and
//! dwMaxPayloadTransferSize zero; the device fills them in on GET_CUR.

use std::time::Duration;

use crate::error::{Error, ParseError, ParseProblem, Reader, Result};
use crate::transport::{CLASS_INTERFACE_IN, CLASS_INTERFACE_OUT, Setup, Transport};
use crate::xu::{GET_CUR, GET_MAX, SET_CUR};

/// VS_PROBE_CONTROL selector.
pub const VS_PROBE_CONTROL: u8 = 0x01;
/// VS_COMMIT_CONTROL selector.
pub const VS_COMMIT_CONTROL: u8 = 0x02;
/// Attempts per probe/commit request (librealsense: up to 6).
pub const ATTEMPTS: u32 = 6;
/// Timeout of a probe/commit request. librealsense waits forever (0); we bound it.
pub const TIMEOUT: Duration = Duration::from_millis(1000);

/// Probe/commit block length for a `bcdUVC`.
pub fn block_len(bcd_uvc: u16) -> usize {
    match bcd_uvc {
        0x0110 => 34,
        0x0150 => 48,
        _ => 26,
    }
}

/// The probe/commit block. Fields beyond the block's length are zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[allow(missing_docs)]
pub struct ProbeCommit {
    pub hint: u16,
    pub format_index: u8,
    pub frame_index: u8,
    /// 100 ns units.
    pub frame_interval: u32,
    pub key_frame_rate: u16,
    pub p_frame_rate: u16,
    pub comp_quality: u16,
    pub comp_window_size: u16,
    pub delay: u16,
    pub max_video_frame_size: u32,
    pub max_payload_transfer_size: u32,
    pub clock_frequency: u32,
    pub framing_info: u8,
    pub preferred_version: u8,
    pub min_version: u8,
    pub max_version: u8,
    pub usage: u8,
    pub bit_depth_luma: u8,
    pub settings: u8,
    pub max_ref_frames_plus1: u8,
    pub rate_control_modes: u16,
    pub layout_per_stream: u64,
}

impl ProbeCommit {
    /// Parse a 26-, 34- or 48-byte block.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "probe/commit block", 0);
        if ![26, 34, 48].contains(&buf.len()) {
            return Err(r.err(
                0,
                ParseProblem::BadLength { field: "block", value: buf.len(), expected: "26, 34 or 48".into() },
            ));
        }
        let mut p = ProbeCommit {
            hint: r.u16(0)?,
            format_index: r.u8(2)?,
            frame_index: r.u8(3)?,
            frame_interval: r.u32(4)?,
            key_frame_rate: r.u16(8)?,
            p_frame_rate: r.u16(10)?,
            comp_quality: r.u16(12)?,
            comp_window_size: r.u16(14)?,
            delay: r.u16(16)?,
            max_video_frame_size: r.u32(18)?,
            max_payload_transfer_size: r.u32(22)?,
            ..Default::default()
        };
        if buf.len() >= 34 {
            p.clock_frequency = r.u32(26)?;
            p.framing_info = r.u8(30)?;
            p.preferred_version = r.u8(31)?;
            p.min_version = r.u8(32)?;
            p.max_version = r.u8(33)?;
        }
        if buf.len() == 48 {
            p.usage = r.u8(34)?;
            p.bit_depth_luma = r.u8(35)?;
            p.settings = r.u8(36)?;
            p.max_ref_frames_plus1 = r.u8(37)?;
            p.rate_control_modes = r.u16(38)?;
            p.layout_per_stream = u64::from_le_bytes(r.array(40)?);
        }
        Ok(p)
    }

    /// Encode to `len` bytes (26, 34 or 48).
    pub fn encode(&self, len: usize) -> Vec<u8> {
        let mut b = Vec::with_capacity(48);
        b.extend(self.hint.to_le_bytes());
        b.extend([self.format_index, self.frame_index]);
        b.extend(self.frame_interval.to_le_bytes());
        for v in
            [self.key_frame_rate, self.p_frame_rate, self.comp_quality, self.comp_window_size, self.delay]
        {
            b.extend(v.to_le_bytes());
        }
        b.extend(self.max_video_frame_size.to_le_bytes());
        b.extend(self.max_payload_transfer_size.to_le_bytes());
        b.extend(self.clock_frequency.to_le_bytes());
        b.extend([self.framing_info, self.preferred_version, self.min_version, self.max_version]);
        b.extend([self.usage, self.bit_depth_luma, self.settings, self.max_ref_frames_plus1]);
        b.extend(self.rate_control_modes.to_le_bytes());
        b.extend(self.layout_per_stream.to_le_bytes());
        b.truncate(len);
        b
    }
}

fn request(
    t: &dyn Transport,
    interface: u8,
    selector: u8,
    req: u8,
    block: Option<&[u8]>,
    len: usize,
) -> Result<Vec<u8>> {
    let mut last = None;
    for _ in 0..ATTEMPTS {
        let r = match block {
            Some(data) => {
                let setup = Setup {
                    request_type: CLASS_INTERFACE_OUT,
                    request: req,
                    value: u16::from(selector) << 8,
                    index: u16::from(interface),
                };
                t.control_out(setup, data, TIMEOUT).map(|_| Vec::new())
            }
            None => {
                let setup = Setup {
                    request_type: CLASS_INTERFACE_IN,
                    request: req,
                    value: u16::from(selector) << 8,
                    index: u16::from(interface),
                };
                let mut buf = vec![0u8; len];
                t.control_in(setup, &mut buf, TIMEOUT).map(|n| {
                    buf.truncate(n);
                    buf
                })
            }
        };
        match r {
            Ok(v) => return Ok(v),
            Err(e) if e.is_transient() => last = Some(e),
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| Error::protocol("probe/commit: no attempt made")))
}

/// Bytes of a probe/commit reply brickseg needs: through dwMaxVideoFrameSize (offset 18, 4
/// bytes). The format, frame and interval the device chose and the frame size are read from
/// GET_CUR; the fields beyond are only echoed back.
pub const USED_REPLY_BYTES: usize = 22;

/// A probe/commit GET reply as a whole `len`-byte block. librealsense reads the block into a
/// zeroed struct and ignores how many bytes came, so a short reply that holds the fields
/// brickseg uses ([`USED_REPLY_BYTES`]) is taken with the rest zero and a warning; a shorter one
/// is an error naming the request and the counts.
fn whole_block(what: &str, interface: u8, mut reply: Vec<u8>, len: usize) -> Result<Vec<u8>> {
    if reply.len() < USED_REPLY_BYTES {
        return Err(Error::protocol(format!(
            "{what} on interface {interface}: {} bytes, fewer than the {USED_REPLY_BYTES} holding the fields used (of a {len}-byte block)",
            reply.len()
        )));
    }
    if reply.len() < len {
        tracing::warn!(
            interface,
            request = what,
            got = reply.len(),
            block = len,
            "short probe/commit reply: the missing fields are taken as 0"
        );
        reply.resize(len, 0);
    }
    Ok(reply)
}

/// Negotiate and commit `format_index`/`frame_index`/`interval` on VideoStreaming
/// `interface`: GET_MAX, SET_CUR probe, GET_CUR probe, check, SET_CUR commit (both SET_CURs
/// with dwMaxVideoFrameSize and dwMaxPayloadTransferSize zero, as librealsense sends them).
/// Returns the block the device settled on (with its dwMaxVideoFrameSize).
pub fn negotiate(
    t: &dyn Transport,
    interface: u8,
    bcd_uvc: u16,
    format_index: u8,
    frame_index: u8,
    interval: u32,
) -> Result<ProbeCommit> {
    let len = block_len(bcd_uvc);
    let ctx = |e: Error| e.within(&format!("probe/commit on interface {interface}"));
    let max = request(t, interface, VS_PROBE_CONTROL, GET_MAX, None, len).map_err(ctx)?;
    let max = whole_block("GET_MAX probe", interface, max, len)?;
    let mut p = ProbeCommit::parse(&max).map_err(|e| Error::parse("GET_MAX probe", e))?;
    p.hint = 1;
    p.format_index = format_index;
    p.frame_index = frame_index;
    p.frame_interval = interval;
    p.max_video_frame_size = 0;
    p.max_payload_transfer_size = 0;
    request(t, interface, VS_PROBE_CONTROL, SET_CUR, Some(&p.encode(len)), len).map_err(ctx)?;
    let cur = request(t, interface, VS_PROBE_CONTROL, GET_CUR, None, len).map_err(ctx)?;
    let cur = whole_block("GET_CUR probe", interface, cur, len)?;
    let got = ProbeCommit::parse(&cur).map_err(|e| Error::parse("GET_CUR probe", e))?;
    if (got.format_index, got.frame_index, got.frame_interval) != (format_index, frame_index, interval) {
        return Err(Error::protocol(format!(
            "probe on interface {interface}: asked format {format_index} frame {frame_index} interval {interval}, device chose {} {} {}",
            got.format_index, got.frame_index, got.frame_interval
        )));
    }
    if got.max_video_frame_size == 0 {
        return Err(Error::protocol(format!("probe on interface {interface}: dwMaxVideoFrameSize 0")));
    }
    // The commit carries the probe the device settled on with its two size fields zeroed, as
    // librealsense writes every probe/commit SET_CUR (bytes 18..25 as 0: src/uvc/uvc-device.cpp,
    // ../shared/d435-protocol.md section 2.2); both forms are legal UVC, but the camera is only
    // known to accept librealsense's.
    let commit = ProbeCommit { max_video_frame_size: 0, max_payload_transfer_size: 0, ..got };
    request(t, interface, VS_COMMIT_CONTROL, SET_CUR, Some(&commit.encode(len)), len).map_err(ctx)?;
    Ok(got)
}
