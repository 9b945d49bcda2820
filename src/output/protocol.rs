//! The wire protocol between brickseg and the motion controller, version 1. The specification
//! is `src/output/PROTOCOL.md`; this file implements it and the two change together.
//!
//! Pure functions: [`encode_result`] writes a message into a caller's buffer (no allocation
//! once the buffer has grown), [`decode_message`] parses one from bytes and rejects anything
//! malformed with a typed error.

use thiserror::Error;

use crate::frame::{DistortionModel, Intrinsics};

/// First bytes of every server-to-client message.
pub const SERVER_MAGIC: [u8; 4] = *b"BSGS";
/// First bytes of every client-to-server message.
pub const CLIENT_MAGIC: [u8; 4] = *b"BSGC";
/// Protocol version.
pub const PROTOCOL_VERSION: u16 = 1;
/// Magic, version, type, body length.
pub const MESSAGE_HEADER: usize = 12;
/// Largest body accepted from a server: a 4096x4096 mask and confidence map with room to
/// spare. Clients never need to allocate more for a crafted length.
pub const MAX_SERVER_BODY: u32 = 4096 * 4096 * 2 + 4096;
/// Largest body accepted from a client: its messages are a few bytes.
pub const MAX_CLIENT_BODY: u32 = 64;

/// Bytes of a result body before the mask data (see PROTOCOL.md).
pub const RESULT_FIXED_BODY: usize = 98;

/// Message types, server to client.
pub const MSG_HELLO: u16 = 1;
pub const MSG_RESULT: u16 = 2;
/// Message types, client to server.
pub const MSG_SUBSCRIBE: u16 = 0x101;
pub const MSG_PING: u16 = 0x102;

/// The result flags, defined with the frame types the stages set them on.
pub use crate::frame::{FLAG_CONFIDENCE, FLAG_DEGRADED, FLAG_OUT_OF_RANGE};
const KNOWN_FLAGS: u32 = FLAG_DEGRADED | FLAG_CONFIDENCE | FLAG_OUT_OF_RANGE;

/// Subscribe option: send the confidence map with every result.
pub const SUB_CONFIDENCE: u32 = 1 << 0;

/// How the mask is packed in a result.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MaskEncoding {
    /// One bit per pixel, rows padded to whole bytes, most significant bit first; 1 = brick.
    BitPacked,
    /// Run lengths in raster order as LEB128 varints, alternating mortar and brick, starting
    /// with mortar (a first run of 0 when the image starts with brick).
    RunLength,
}

/// One segmented frame, as the controller receives it.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultMessage {
    pub header: ResultHeader,
    /// 1 = brick, 0 = mortar, one byte per pixel, `intrinsics.width * height`.
    pub mask: Vec<u8>,
    /// 0..255 fused confidence that the pixel is brick, when [`FLAG_CONFIDENCE`] is set.
    pub confidence: Option<Vec<u8>>,
}

/// Messages either side may send.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// First message from the server: the protocol version it speaks and its frame size.
    Hello {
        width: u32,
        height: u32,
    },
    Result(Box<ResultMessage>),
    /// From a client: which options it wants.
    Subscribe {
        options: u32,
    },
    /// From a client: keep-alive; the server ignores it.
    Ping,
}

/// What is wrong with a message.
#[derive(Debug, Error, PartialEq)]
pub enum ProtocolError {
    #[error("bad magic {found:02x?}")]
    BadMagic { found: [u8; 4] },
    #[error("unsupported protocol version {0}")]
    Version(u16),
    #[error("unknown message type {0:#x}")]
    UnknownType(u16),
    #[error("message body of {len} bytes exceeds the {max}-byte limit")]
    TooLarge { len: u32, max: u32 },
    #[error("message needs {needed} bytes, only {have} available")]
    Short { needed: usize, have: usize },
    #[error("CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    Crc { stored: u32, computed: u32 },
    #[error("malformed {what}")]
    Malformed { what: String },
}

fn malformed<T>(what: impl Into<String>) -> Result<T, ProtocolError> {
    Err(ProtocolError::Malformed { what: what.into() })
}

/// Writes the 12-byte header with a placeholder length; returns where the body starts.
fn begin(out: &mut Vec<u8>, magic: [u8; 4], kind: u16) -> usize {
    out.clear();
    out.extend_from_slice(&magic);
    out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
    out.extend_from_slice(&kind.to_le_bytes());
    out.extend_from_slice(&[0; 4]);
    out.len()
}

/// Fills in the body length and appends the CRC-32 of everything before it.
fn end(out: &mut Vec<u8>, body_start: usize) {
    let len = (out.len() - body_start) as u32;
    out[8..12].copy_from_slice(&len.to_le_bytes());
    let crc = crc32fast::hash(out);
    out.extend_from_slice(&crc.to_le_bytes());
}

/// Encodes the server's hello.
pub fn encode_hello(out: &mut Vec<u8>, width: u32, height: u32) {
    let start = begin(out, SERVER_MAGIC, MSG_HELLO);
    out.extend_from_slice(&width.to_le_bytes());
    out.extend_from_slice(&height.to_le_bytes());
    end(out, start);
}

/// Encodes a client message.
pub fn encode_client(out: &mut Vec<u8>, msg: &Message) {
    match msg {
        Message::Subscribe { options } => {
            let start = begin(out, CLIENT_MAGIC, MSG_SUBSCRIBE);
            out.extend_from_slice(&options.to_le_bytes());
            end(out, start);
        }
        Message::Ping => {
            let start = begin(out, CLIENT_MAGIC, MSG_PING);
            end(out, start);
        }
        Message::Hello { .. } | Message::Result(_) => unreachable!("server messages are not sent by clients"),
    }
}

fn model_code(m: DistortionModel) -> u8 {
    match m {
        DistortionModel::None => 0,
        DistortionModel::BrownConrady => 1,
        DistortionModel::ModifiedBrownConrady => 2,
        DistortionModel::InverseBrownConrady => 3,
    }
}

fn model_from(code: u8) -> Option<DistortionModel> {
    Some(match code {
        0 => DistortionModel::None,
        1 => DistortionModel::BrownConrady,
        2 => DistortionModel::ModifiedBrownConrady,
        3 => DistortionModel::InverseBrownConrady,
        _ => return None,
    })
}

/// Encodes a result. `mask` is one byte per pixel (non-zero = brick); the smaller of the two
/// mask encodings is chosen. `confidence`, when given, is sent as is.
pub fn encode_result(out: &mut Vec<u8>, header: &ResultHeader, mask: &[u8], confidence: Option<&[u8]>) {
    let i = &header.intrinsics;
    let start = begin(out, SERVER_MAGIC, MSG_RESULT);
    out.extend_from_slice(&header.sequence.to_le_bytes());
    out.extend_from_slice(&header.device_timestamp_us.to_le_bytes());
    out.extend_from_slice(&header.host_timestamp_us.to_le_bytes());
    out.extend_from_slice(&header.latency_us.to_le_bytes());
    let flags = (header.flags & !FLAG_CONFIDENCE) | if confidence.is_some() { FLAG_CONFIDENCE } else { 0 };
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&header.dropped.to_le_bytes());
    out.extend_from_slice(&header.failed_models.to_le_bytes());
    out.extend_from_slice(&i.width.to_le_bytes());
    out.extend_from_slice(&i.height.to_le_bytes());
    for v in [i.fx, i.fy, i.ppx, i.ppy] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.push(model_code(i.model));
    for c in i.coeffs {
        out.extend_from_slice(&c.to_le_bytes());
    }
    out.extend_from_slice(&header.depth_units_um.to_le_bytes());
    out.extend_from_slice(&header.wall_distance_mm.to_le_bytes());
    // Mask: encode run-length after a placeholder; fall back to bit-packed if that is smaller.
    let width = i.width as usize;
    let packed_len = mask.len().div_ceil(width.max(1)) * width.div_ceil(8);
    let enc_at = out.len();
    out.push(1);
    out.extend_from_slice(&[0; 4]);
    let data_at = out.len();
    encode_runs(mask, out);
    if out.len() - data_at > packed_len {
        out.truncate(data_at);
        out[enc_at] = 0;
        pack_bits(mask, width, out);
    }
    let mask_len = (out.len() - data_at) as u32;
    out[enc_at + 1..enc_at + 5].copy_from_slice(&mask_len.to_le_bytes());
    if let Some(conf) = confidence {
        out.extend_from_slice(conf);
    }
    end(out, start);
}

/// The fields of a result other than its images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ResultHeader {
    pub sequence: u64,
    pub device_timestamp_us: u64,
    pub host_timestamp_us: u64,
    /// From frame arrival to the message being queued, microseconds.
    pub latency_us: u32,
    pub flags: u32,
    /// Frames dropped by the pipeline since the previous message to this client.
    pub dropped: u32,
    /// Bit i set: model i was degraded or failed for this frame.
    pub failed_models: u32,
    /// Intrinsics and depth units of the output frame, so the controller can deproject.
    pub intrinsics: Intrinsics,
    pub depth_units_um: f32,
    /// The wall distance the pipeline measured, millimetres (0 when unknown).
    pub wall_distance_mm: f32,
}

/// Appends one LEB128 varint.
fn push_varint(out: &mut Vec<u8>, mut v: u32) {
    loop {
        let byte = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(byte);
            return;
        }
        out.push(byte | 0x80);
    }
}

/// Run-length codes a mask (non-zero = brick), starting with a mortar run.
pub fn encode_runs(mask: &[u8], out: &mut Vec<u8>) {
    let mut current = false;
    let mut run = 0u32;
    for &m in mask {
        let brick = m != 0;
        if brick != current {
            push_varint(out, run);
            current = brick;
            run = 0;
        }
        run += 1;
    }
    push_varint(out, run);
}

/// Packs a mask (non-zero = brick) one bit per pixel, rows padded to bytes, MSB first.
pub fn pack_bits(mask: &[u8], width: usize, out: &mut Vec<u8>) {
    for row in mask.chunks(width.max(1)) {
        for chunk in row.chunks(8) {
            let mut byte = 0u8;
            for (k, &m) in chunk.iter().enumerate() {
                if m != 0 {
                    byte |= 0x80 >> k;
                }
            }
            out.push(byte);
        }
    }
}

/// Inverse of [`encode_runs`] into `mask` (0/1); errors if the runs do not cover it exactly.
pub fn decode_runs(bytes: &[u8], mask: &mut [u8]) -> Result<(), ProtocolError> {
    let mut at = 0usize;
    let mut pos = 0usize;
    let mut value = 0u8;
    while pos < bytes.len() {
        let mut run = 0u64;
        let mut shift = 0;
        loop {
            let Some(&b) = bytes.get(pos) else { return malformed("run-length mask: varint cut short") };
            pos += 1;
            if shift > 28 {
                return malformed("run-length mask: varint too long");
            }
            run |= u64::from(b & 0x7f) << shift;
            shift += 7;
            if b & 0x80 == 0 {
                break;
            }
        }
        let end = at as u64 + run;
        if end > mask.len() as u64 {
            return malformed(format!("run-length mask: runs exceed the {} pixels", mask.len()));
        }
        mask[at..end as usize].fill(value);
        at = end as usize;
        value ^= 1;
    }
    if at != mask.len() {
        return malformed(format!("run-length mask: runs cover {at} of {} pixels", mask.len()));
    }
    Ok(())
}

/// Inverse of [`pack_bits`].
pub fn unpack_bits(bytes: &[u8], width: usize, mask: &mut [u8]) -> Result<(), ProtocolError> {
    let row_bytes = width.div_ceil(8);
    let rows = mask.len() / width.max(1);
    if bytes.len() != rows * row_bytes {
        return malformed(format!("bit-packed mask is {} bytes, expected {}", bytes.len(), rows * row_bytes));
    }
    for (row, packed) in mask.chunks_mut(width).zip(bytes.chunks(row_bytes)) {
        for (x, m) in row.iter_mut().enumerate() {
            *m = (packed[x / 8] >> (7 - x % 8)) & 1;
        }
    }
    Ok(())
}

/// A little-endian cursor over a message body.
struct Fields<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Fields<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtocolError> {
        let have = self.bytes.len() - self.at;
        if n > have {
            return Err(ProtocolError::Short { needed: n, have });
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, ProtocolError> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32, ProtocolError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self) -> Result<u64, ProtocolError> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn f32(&mut self) -> Result<f32, ProtocolError> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
}

/// How many bytes the message starting at `bytes` occupies, from its header: `Ok(None)` when
/// fewer than [`MESSAGE_HEADER`] bytes are there yet. `max_body` is the side's limit.
pub fn message_len(bytes: &[u8], magic: [u8; 4], max_body: u32) -> Result<Option<usize>, ProtocolError> {
    if bytes.len() < MESSAGE_HEADER {
        return Ok(None);
    }
    let found: [u8; 4] = bytes[..4].try_into().expect("4 bytes");
    if found != magic {
        return Err(ProtocolError::BadMagic { found });
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != PROTOCOL_VERSION {
        return Err(ProtocolError::Version(version));
    }
    let len = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if len > max_body {
        return Err(ProtocolError::TooLarge { len, max: max_body });
    }
    Ok(Some(MESSAGE_HEADER + len as usize + 4))
}

/// Decodes one complete message (header, body and CRC: exactly `message_len` bytes).
pub fn decode_message(bytes: &[u8], magic: [u8; 4], max_body: u32) -> Result<Message, ProtocolError> {
    let Some(total) = message_len(bytes, magic, max_body)? else {
        return Err(ProtocolError::Short { needed: MESSAGE_HEADER, have: bytes.len() });
    };
    if bytes.len() != total {
        return Err(ProtocolError::Short { needed: total, have: bytes.len() });
    }
    let (content, crc) = bytes.split_at(total - 4);
    let stored = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    let computed = crc32fast::hash(content);
    if stored != computed {
        return Err(ProtocolError::Crc { stored, computed });
    }
    let kind = u16::from_le_bytes([bytes[6], bytes[7]]);
    let mut f = Fields { bytes: &content[MESSAGE_HEADER..], at: 0 };
    let msg = match (magic, kind) {
        (SERVER_MAGIC, MSG_HELLO) => Message::Hello { width: f.u32()?, height: f.u32()? },
        (SERVER_MAGIC, MSG_RESULT) => Message::Result(Box::new(decode_result(&mut f)?)),
        (CLIENT_MAGIC, MSG_SUBSCRIBE) => Message::Subscribe { options: f.u32()? },
        (CLIENT_MAGIC, MSG_PING) => Message::Ping,
        _ => return Err(ProtocolError::UnknownType(kind)),
    };
    if f.at != f.bytes.len() {
        return malformed(format!("{} trailing bytes after the message", f.bytes.len() - f.at));
    }
    Ok(msg)
}

fn decode_result(f: &mut Fields<'_>) -> Result<ResultMessage, ProtocolError> {
    let sequence = f.u64()?;
    let device_timestamp_us = f.u64()?;
    let host_timestamp_us = f.u64()?;
    let latency_us = f.u32()?;
    let flags = f.u32()?;
    if flags & !KNOWN_FLAGS != 0 {
        return malformed(format!("result flags {flags:#x}"));
    }
    let dropped = f.u32()?;
    let failed_models = f.u32()?;
    let (width, height) = (f.u32()?, f.u32()?);
    if width == 0 || height == 0 || width > 4096 || height > 4096 {
        return malformed(format!("frame size {width}x{height}"));
    }
    let (fx, fy, ppx, ppy) = (f.f32()?, f.f32()?, f.f32()?, f.f32()?);
    let Some(model) = model_from(f.u8()?) else { return malformed("distortion model") };
    let mut coeffs = [0f32; 5];
    for c in &mut coeffs {
        *c = f.f32()?;
    }
    let depth_units_um = f.f32()?;
    let wall_distance_mm = f.f32()?;
    let encoding = match f.u8()? {
        0 => MaskEncoding::BitPacked,
        1 => MaskEncoding::RunLength,
        other => return malformed(format!("mask encoding {other}")),
    };
    let mask_len = f.u32()? as usize;
    let mask_bytes = f.take(mask_len)?;
    let pixels = width as usize * height as usize;
    let mut mask = vec![0u8; pixels];
    match encoding {
        MaskEncoding::BitPacked => unpack_bits(mask_bytes, width as usize, &mut mask)?,
        MaskEncoding::RunLength => decode_runs(mask_bytes, &mut mask)?,
    }
    let confidence = if flags & FLAG_CONFIDENCE != 0 { Some(f.take(pixels)?.to_vec()) } else { None };
    Ok(ResultMessage {
        header: ResultHeader {
            sequence,
            device_timestamp_us,
            host_timestamp_us,
            latency_us,
            flags,
            dropped,
            failed_models,
            intrinsics: Intrinsics { width, height, fx, fy, ppx, ppy, model, coeffs },
            depth_units_um,
            wall_distance_mm,
        },
        mask,
        confidence,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn header(width: u32, height: u32) -> ResultHeader {
        ResultHeader {
            sequence: 42,
            device_timestamp_us: 1_000_000,
            host_timestamp_us: 1_765_000_000_000_000,
            latency_us: 8_500,
            flags: FLAG_DEGRADED,
            dropped: 3,
            failed_models: 0b100,
            intrinsics: Intrinsics {
                width,
                height,
                fx: 600.13,
                fy: 599.74,
                ppx: 421.09,
                ppy: 244.27,
                model: DistortionModel::InverseBrownConrady,
                coeffs: [0.10588, -0.03982, -0.00062, 0.00163, -0.58355],
            },
            depth_units_um: 100.0,
            wall_distance_mm: 182.5,
        }
    }

    fn round_trip(width: u32, height: u32, mask: &[u8], confidence: Option<&[u8]>) -> ResultMessage {
        let mut buf = Vec::new();
        encode_result(&mut buf, &header(width, height), mask, confidence);
        match decode_message(&buf, SERVER_MAGIC, MAX_SERVER_BODY).unwrap() {
            Message::Result(r) => *r,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn bricks_pick_run_length_and_noise_picks_bits() {
        // A brick pattern: long runs, so run-length is far smaller than a bit per pixel.
        let (w, h) = (848u32, 480u32);
        let mask: Vec<u8> = (0..w * h).map(|p| u8::from((p % w) % 240 > 12 && (p / w) % 66 > 10)).collect();
        let mut buf = Vec::new();
        encode_result(&mut buf, &header(w, h), &mask, None);
        assert!(buf.len() < 20_000, "{} bytes", buf.len());
        let r = round_trip(w, h, &mask, None);
        assert_eq!(r.mask, mask);
        assert_eq!(r.header.sequence, 42);
        assert_eq!(r.header.flags, FLAG_DEGRADED);
        assert_eq!(r.header.intrinsics, header(w, h).intrinsics);
        // Alternating pixels: bit-packing wins.
        let noisy: Vec<u8> = (0..64 * 8).map(|p| (p % 2) as u8).collect();
        let mut buf = Vec::new();
        encode_result(&mut buf, &header(64, 8), &noisy, None);
        assert_eq!(buf.len(), MESSAGE_HEADER + RESULT_FIXED_BODY + 64 + 4);
        assert_eq!(round_trip(64, 8, &noisy, None).mask, noisy);
    }

    #[test]
    fn confidence_travels_and_sets_its_flag() {
        let mask = vec![1u8; 20];
        let conf: Vec<u8> = (0..20).map(|v| v * 12).collect();
        let r = round_trip(5, 4, &mask, Some(&conf));
        assert_eq!(r.confidence.as_deref(), Some(&conf[..]));
        assert_eq!(r.header.flags, FLAG_DEGRADED | FLAG_CONFIDENCE);
    }

    #[test]
    fn damage_is_detected() {
        let mask = vec![0u8, 1, 1, 0, 1, 0];
        let mut buf = Vec::new();
        encode_result(&mut buf, &header(3, 2), &mask, None);
        for i in 0..buf.len() {
            let mut bad = buf.clone();
            bad[i] ^= 0x10;
            assert!(decode_message(&bad, SERVER_MAGIC, MAX_SERVER_BODY).is_err(), "flip at byte {i}");
        }
        for cut in 0..buf.len() {
            assert!(decode_message(&buf[..cut], SERVER_MAGIC, MAX_SERVER_BODY).is_err(), "cut at {cut}");
        }
        let mut huge = buf.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            message_len(&huge, SERVER_MAGIC, MAX_SERVER_BODY),
            Err(ProtocolError::TooLarge { .. })
        ));
    }

    #[test]
    fn client_messages_round_trip() {
        let mut buf = Vec::new();
        for msg in [Message::Subscribe { options: SUB_CONFIDENCE }, Message::Ping] {
            encode_client(&mut buf, &msg);
            assert_eq!(decode_message(&buf, CLIENT_MAGIC, MAX_CLIENT_BODY).unwrap(), msg);
            // A server message is not a client message.
            assert!(decode_message(&buf, SERVER_MAGIC, MAX_SERVER_BODY).is_err());
        }
    }

    proptest! {
        #[test]
        fn any_mask_round_trips(width in 1u32..70, height in 1u32..9, seed in any::<u64>(), density in 0u64..8) {
            let mut s = seed | 1;
            let mask: Vec<u8> = (0..width * height).map(|_| {
                s ^= s << 13; s ^= s >> 7; s ^= s << 17;
                u8::from(s % 8 < density)
            }).collect();
            let r = round_trip(width, height, &mask, None);
            prop_assert_eq!(r.mask, mask);
        }
    }
}
