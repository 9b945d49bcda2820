//! The on-disk layout of a capture file: constants, the header and record codecs, and the
//! errors. `captures/FORMAT.md` is the specification; this file is its implementation and the
//! two must change together.
//!
//! Everything is little-endian. Every length read from a file is checked against a cap before
//! anything is allocated for it, so a crafted file cannot ask for gigabytes.

use std::io;

use thiserror::Error;

use crate::frame::{Frame, PixelFormat, StreamDescription};

/// First bytes of every capture file.
pub const FILE_MAGIC: [u8; 8] = *b"BRKSGCAP";
/// Last bytes of a capture file whose writer finished cleanly.
pub const TRAILER_MAGIC: [u8; 8] = *b"BRKSGEND";
/// Tag of a frame record.
pub const FRAME_TAG: [u8; 4] = *b"FRME";
/// Tag of the index record written by [`super::CaptureWriter::finish`].
pub const INDEX_TAG: [u8; 4] = *b"INDX";

/// The version this code writes.
pub const FORMAT_VERSION: u16 = 1;
/// The oldest reader that can read what this code writes. Raise it only for a change that old
/// readers would misread; additions they can skip keep it.
pub const MIN_READABLE_VERSION: u16 = 1;
const _: () = assert!(MIN_READABLE_VERSION <= FORMAT_VERSION);

/// Fixed part of the file header: magic, version, min version, header length.
pub const FILE_HEADER_FIXED: usize = 16;
/// Largest header body accepted. A real one is about 2 KiB; provenance may grow it.
pub const MAX_HEADER_BYTES: u32 = 1 << 20;
/// Tag + length, before a record body.
pub const RECORD_PREFIX: usize = 8;
/// CRC-32 after every header and record.
pub const CRC_BYTES: usize = 4;
/// Fixed fields at the start of a frame record body.
pub const FRAME_FIXED: usize = 40;
/// Largest metadata blob per frame. RealSense UVC metadata is under 256 bytes per frame
/// (d435-protocol.md section 2.7); the cap leaves room for other devices.
pub const MAX_METADATA_BYTES: u32 = 64 * 1024;
/// The trailer: index record offset (u64) and [`TRAILER_MAGIC`].
pub const TRAILER_BYTES: usize = 16;
/// One index entry: record offset, frame counter, device timestamp.
pub const INDEX_ENTRY_BYTES: usize = 24;

/// Flag bit: the record carries a ground-truth mask.
pub const FLAG_MASK: u32 = 1 << 0;
/// Flag bit: the record carries raw UVC metadata.
pub const FLAG_METADATA: u32 = 1 << 1;
const KNOWN_FLAGS: u32 = FLAG_MASK | FLAG_METADATA;

/// How a record's payload is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Codec {
    /// The payload bytes as they are.
    Raw,
    /// Depth delta-coded along rows and split into low/high byte planes, then the whole payload
    /// LZ4-block compressed (lz4_flex). The delta and plane split make noisy Z16 compressible:
    /// neighbouring depths differ by a few steps, so the high-byte plane is nearly constant.
    Lz4Planes,
}

impl Codec {
    /// The code stored in the record.
    pub const fn code(self) -> u8 {
        match self {
            Codec::Raw => 0,
            Codec::Lz4Planes => 1,
        }
    }

    fn from_code(code: u8) -> Option<Codec> {
        match code {
            0 => Some(Codec::Raw),
            1 => Some(Codec::Lz4Planes),
            _ => None,
        }
    }
}

/// Everything that can go wrong reading or writing a capture. Offsets are byte offsets from
/// the start of the file; `frame` is the 0-based position of the record in the file.
#[derive(Debug, Error)]
pub enum CaptureError {
    #[error("I/O error at byte {offset}")]
    Io {
        offset: u64,
        #[source]
        source: io::Error,
    },
    #[error("not a brickseg capture: the file starts with {found:02x?}, expected \"BRKSGCAP\"")]
    BadMagic { found: Vec<u8> },
    #[error(
        "capture format version {version} needs a reader of at least version {min_readable}; this is version {FORMAT_VERSION}"
    )]
    UnsupportedVersion { version: u16, min_readable: u16 },
    #[error("header claims {len} bytes, more than the {MAX_HEADER_BYTES}-byte limit")]
    HeaderTooLarge { len: u32 },
    #[error("header CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    HeaderCrc { stored: u32, computed: u32 },
    #[error("invalid header: {0}")]
    Header(String),
    #[error("truncated in the file header: the file ends at byte {at}")]
    TruncatedHeader { at: u64 },
    #[error("truncated in frame {frame} at byte {at} (the record starts at byte {offset})")]
    Truncated { frame: u64, offset: u64, at: u64 },
    #[error("frame {frame} at byte {offset}: expected a record tag, found {found:02x?}")]
    BadRecordTag { frame: u64, offset: u64, found: [u8; 4] },
    #[error("frame {frame} at byte {offset}: record length {len} exceeds the {max} bytes this stream allows")]
    RecordTooLarge { frame: u64, offset: u64, len: u64, max: u64 },
    #[error("frame {frame} at byte {offset}: CRC mismatch, stored {stored:#010x}, computed {computed:#010x}")]
    RecordCrc { frame: u64, offset: u64, stored: u32, computed: u32 },
    #[error("frame {frame} at byte {offset}: {what}")]
    Corrupt { frame: u64, offset: u64, what: String },
    #[error("index record at byte {offset}: {what}")]
    BadIndex { offset: u64, what: String },
    #[error("frame index {index} is out of range: the capture holds {count} frames")]
    NoSuchFrame { index: u64, count: u64 },
    #[error("cannot write frame {frame}: {what}")]
    FrameMismatch { frame: u64, what: String },
    #[error("no readable frame in {records} frame records{}", first_problem.as_ref().map(|p| format!(" (the first problem: {p})")).unwrap_or_default())]
    NoReadableFrame { records: u64, first_problem: Option<String> },
}

impl CaptureError {
    /// A damaged record the reader has stepped over: reading can go on with the next frame.
    pub fn is_skippable(&self) -> bool {
        matches!(self, CaptureError::RecordCrc { .. } | CaptureError::Corrupt { .. })
    }
}

impl From<CaptureError> for crate::source::SourceError {
    fn from(e: CaptureError) -> Self {
        let recoverable = e.is_skippable();
        crate::source::SourceError::Recording { source: Box::new(e), recoverable }
    }
}

/// Result alias for capture operations.
pub type Result<T, E = CaptureError> = std::result::Result<T, E>;

/// Per-stream byte sizes of one frame's payload, derived from the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PayloadLayout {
    pub depth_pixels: usize,
    pub depth_width: usize,
    pub color_bytes: usize,
    pub mask_bytes: usize,
}

impl PayloadLayout {
    /// The layout a (validated) description implies.
    pub fn of(desc: &StreamDescription) -> Self {
        PayloadLayout {
            depth_pixels: desc.depth.pixels(),
            depth_width: desc.depth.width as usize,
            color_bytes: desc.color.frame_bytes(),
            mask_bytes: desc.color.pixels(),
        }
    }

    /// Raw payload bytes of a frame with the given optional parts.
    pub fn raw_len(&self, has_mask: bool, metadata_len: usize) -> usize {
        self.depth_pixels * 2 + self.color_bytes + if has_mask { self.mask_bytes } else { 0 } + metadata_len
    }

    /// The largest record body any frame of this stream can need: a bound on the length field.
    pub fn max_body_len(&self) -> u64 {
        let raw = self.raw_len(true, MAX_METADATA_BYTES as usize);
        (FRAME_FIXED + lz4_flex::block::get_maximum_output_size(raw).max(raw)) as u64
    }
}

/// Encodes the header body: the description as TOML (human-readable with `strings`, and
/// tolerant of fields added by later versions).
pub fn encode_header_body(desc: &StreamDescription) -> Result<Vec<u8>> {
    desc.validate().map_err(CaptureError::Header)?;
    let text = toml::to_string(desc).map_err(|e| CaptureError::Header(e.to_string()))?;
    if text.len() > MAX_HEADER_BYTES as usize {
        return Err(CaptureError::HeaderTooLarge { len: text.len() as u32 });
    }
    Ok(text.into_bytes())
}

/// Decodes and validates a header body.
pub fn decode_header_body(bytes: &[u8]) -> Result<StreamDescription> {
    let text = std::str::from_utf8(bytes).map_err(|e| CaptureError::Header(format!("not UTF-8: {e}")))?;
    let desc: StreamDescription = toml::from_str(text).map_err(|e| CaptureError::Header(e.to_string()))?;
    desc.validate().map_err(CaptureError::Header)?;
    if !color_format_supported(desc.color.format) {
        return Err(CaptureError::Header(format!("colour format {} cannot be stored", desc.color.format)));
    }
    Ok(desc)
}

/// Checks that a frame's buffers match the stream description before it is written.
pub fn check_frame(layout: &PayloadLayout, frame: &Frame, index: u64) -> Result<()> {
    let mismatch = |what: String| Err(CaptureError::FrameMismatch { frame: index, what });
    if frame.depth.len() != layout.depth_pixels {
        return mismatch(format!(
            "depth has {} pixels, the stream {}",
            frame.depth.len(),
            layout.depth_pixels
        ));
    }
    if frame.color.len() != layout.color_bytes {
        return mismatch(format!(
            "colour has {} bytes, the stream {}",
            frame.color.len(),
            layout.color_bytes
        ));
    }
    if let Some(mask) = &frame.mask
        && mask.len() != layout.mask_bytes
    {
        return mismatch(format!("mask has {} pixels, the colour stream {}", mask.len(), layout.mask_bytes));
    }
    if let Some(meta) = &frame.metadata
        && meta.len() > MAX_METADATA_BYTES as usize
    {
        return mismatch(format!("metadata is {} bytes, the limit {MAX_METADATA_BYTES}", meta.len()));
    }
    Ok(())
}

/// Reusable buffers for encoding records, so writing allocates nothing once warm.
#[derive(Default)]
pub struct Encoder {
    raw: Vec<u8>,
    record: Vec<u8>,
}

impl Encoder {
    /// Encodes `frame` as a complete record (tag, length, body, CRC) and returns its bytes.
    pub fn encode(&mut self, layout: &PayloadLayout, frame: &Frame, codec: Codec) -> &[u8] {
        let meta = frame.metadata.as_deref().unwrap_or(&[]);
        let raw_len = layout.raw_len(frame.mask.is_some(), meta.len());
        self.raw.clear();
        self.raw.resize(raw_len, 0);
        let depth_bytes = layout.depth_pixels * 2;
        match codec {
            Codec::Raw => {
                for (out, d) in self.raw[..depth_bytes].chunks_exact_mut(2).zip(&frame.depth) {
                    out.copy_from_slice(&d.to_le_bytes());
                }
            }
            Codec::Lz4Planes => {
                split_depth_planes(&frame.depth, layout.depth_width, &mut self.raw[..depth_bytes])
            }
        }
        let mut at = depth_bytes;
        self.raw[at..at + layout.color_bytes].copy_from_slice(&frame.color);
        at += layout.color_bytes;
        if let Some(mask) = &frame.mask {
            self.raw[at..at + mask.len()].copy_from_slice(mask);
            at += mask.len();
        }
        self.raw[at..].copy_from_slice(meta);

        let mut flags = 0;
        if frame.mask.is_some() {
            flags |= FLAG_MASK;
        }
        if frame.metadata.is_some() {
            flags |= FLAG_METADATA;
        }
        let r = &mut self.record;
        r.clear();
        r.extend_from_slice(&FRAME_TAG);
        r.extend_from_slice(&[0; 4]); // body length, filled below
        r.extend_from_slice(&frame.counter.to_le_bytes());
        r.extend_from_slice(&frame.device_timestamp_us.to_le_bytes());
        r.extend_from_slice(&frame.host_timestamp_us.to_le_bytes());
        r.extend_from_slice(&flags.to_le_bytes());
        r.extend_from_slice(&[codec.code(), 0, 0, 0]);
        r.extend_from_slice(&(meta.len() as u32).to_le_bytes());
        r.extend_from_slice(&(raw_len as u32).to_le_bytes());
        match codec {
            Codec::Raw => r.extend_from_slice(&self.raw),
            Codec::Lz4Planes => {
                let start = r.len();
                r.resize(start + lz4_flex::block::get_maximum_output_size(raw_len), 0);
                let n = lz4_flex::block::compress_into(&self.raw, &mut r[start..])
                    .expect("the output holds lz4's worst case");
                r.truncate(start + n);
            }
        }
        let body_len = (r.len() - RECORD_PREFIX) as u32;
        r[4..8].copy_from_slice(&body_len.to_le_bytes());
        let crc = crc32fast::hash(r);
        r.extend_from_slice(&crc.to_le_bytes());
        &self.record
    }
}

/// Delta-codes each row (the first pixel against 0) and writes the low bytes of all deltas,
/// then the high bytes.
pub fn split_depth_planes(depth: &[u16], width: usize, out: &mut [u8]) {
    let n = depth.len();
    let (low, high) = out.split_at_mut(n);
    for (row_i, row) in depth.chunks_exact(width).enumerate() {
        let mut prev = 0u16;
        for (x, &d) in row.iter().enumerate() {
            let delta = d.wrapping_sub(prev);
            prev = d;
            low[row_i * width + x] = delta as u8;
            high[row_i * width + x] = (delta >> 8) as u8;
        }
    }
}

/// Inverse of [`split_depth_planes`].
pub fn join_depth_planes(planes: &[u8], width: usize, depth: &mut [u16]) {
    let n = depth.len();
    let (low, high) = planes.split_at(n);
    for (row_i, row) in depth.chunks_exact_mut(width).enumerate() {
        let mut prev = 0u16;
        for (x, d) in row.iter_mut().enumerate() {
            let i = row_i * width + x;
            prev = prev.wrapping_add(u16::from(low[i]) | (u16::from(high[i]) << 8));
            *d = prev;
        }
    }
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// Decodes a frame record body (after tag and length, CRC already checked) into `frame`,
/// reusing its buffers. `scratch` holds the decompressed payload between calls.
pub fn decode_frame_body(
    layout: &PayloadLayout,
    body: &[u8],
    frame: &mut Frame,
    scratch: &mut Vec<u8>,
    index: u64,
    offset: u64,
) -> Result<()> {
    let corrupt = |what: String| Err(CaptureError::Corrupt { frame: index, offset, what });
    if body.len() < FRAME_FIXED {
        return corrupt(format!(
            "record body of {} bytes is shorter than its {FRAME_FIXED} fixed bytes",
            body.len()
        ));
    }
    let flags = u32_at(body, 24);
    if flags & !KNOWN_FLAGS != 0 {
        return corrupt(format!("unknown flag bits {:#x}", flags & !KNOWN_FLAGS));
    }
    let Some(codec) = Codec::from_code(body[28]) else {
        return corrupt(format!("unknown codec {}", body[28]));
    };
    let meta_len = u32_at(body, 32);
    let raw_len = u32_at(body, 36) as usize;
    let has_mask = flags & FLAG_MASK != 0;
    let has_meta = flags & FLAG_METADATA != 0;
    if meta_len > MAX_METADATA_BYTES || (!has_meta && meta_len != 0) {
        return corrupt(format!("metadata length {meta_len} is invalid"));
    }
    let expected = layout.raw_len(has_mask, meta_len as usize);
    if raw_len != expected {
        return corrupt(format!(
            "payload length {raw_len} differs from the {expected} bytes the header implies"
        ));
    }
    let stored = &body[FRAME_FIXED..];
    let raw: &[u8] = match codec {
        Codec::Raw => {
            if stored.len() != raw_len {
                return corrupt(format!("raw payload is {} bytes, expected {raw_len}", stored.len()));
            }
            stored
        }
        Codec::Lz4Planes => {
            scratch.clear();
            scratch.resize(raw_len, 0);
            match lz4_flex::block::decompress_into(stored, scratch) {
                Ok(n) if n == raw_len => {}
                Ok(n) => {
                    return corrupt(format!("LZ4 payload decompressed to {n} bytes, expected {raw_len}"));
                }
                Err(e) => return corrupt(format!("LZ4 payload does not decompress: {e}")),
            }
            scratch
        }
    };
    frame.counter = u64_at(body, 0);
    frame.device_timestamp_us = u64_at(body, 8);
    frame.host_timestamp_us = u64_at(body, 16);
    let depth_bytes = layout.depth_pixels * 2;
    frame.depth.resize(layout.depth_pixels, 0);
    match codec {
        Codec::Raw => {
            for (d, b) in frame.depth.iter_mut().zip(raw[..depth_bytes].chunks_exact(2)) {
                *d = u16::from_le_bytes([b[0], b[1]]);
            }
        }
        Codec::Lz4Planes => join_depth_planes(&raw[..depth_bytes], layout.depth_width, &mut frame.depth),
    }
    let mut at = depth_bytes;
    frame.color.clear();
    frame.color.extend_from_slice(&raw[at..at + layout.color_bytes]);
    at += layout.color_bytes;
    fill_optional(&mut frame.mask, has_mask.then(|| &raw[at..at + layout.mask_bytes]));
    if has_mask {
        at += layout.mask_bytes;
    }
    fill_optional(&mut frame.metadata, has_meta.then(|| &raw[at..]));
    Ok(())
}

/// Sets an optional buffer, keeping its allocation where the new value fits.
fn fill_optional(slot: &mut Option<Vec<u8>>, value: Option<&[u8]>) {
    match value {
        Some(bytes) => {
            let buf = slot.get_or_insert_with(Vec::new);
            buf.clear();
            buf.extend_from_slice(bytes);
        }
        None => *slot = None,
    }
}

/// Checks that the colour stream's format is one a capture can hold.
pub fn color_format_supported(format: PixelFormat) -> bool {
    matches!(format, PixelFormat::Rgb8 | PixelFormat::Yuyv)
}

/// One entry of the footer index.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexEntry {
    /// Byte offset of the frame record.
    pub offset: u64,
    pub counter: u64,
    pub device_timestamp_us: u64,
}

/// Encodes the index record (tag, length, body, CRC) followed by the trailer.
pub fn encode_footer(entries: &[IndexEntry], index_offset: u64) -> Vec<u8> {
    let body_len = 8 + entries.len() * INDEX_ENTRY_BYTES;
    let mut out = Vec::with_capacity(RECORD_PREFIX + body_len + CRC_BYTES + TRAILER_BYTES);
    out.extend_from_slice(&INDEX_TAG);
    out.extend_from_slice(&(body_len as u32).to_le_bytes());
    out.extend_from_slice(&(entries.len() as u64).to_le_bytes());
    for e in entries {
        out.extend_from_slice(&e.offset.to_le_bytes());
        out.extend_from_slice(&e.counter.to_le_bytes());
        out.extend_from_slice(&e.device_timestamp_us.to_le_bytes());
    }
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    out.extend_from_slice(&index_offset.to_le_bytes());
    out.extend_from_slice(&TRAILER_MAGIC);
    out
}

/// Decodes an index record body (CRC checked by the caller).
pub fn decode_index_body(body: &[u8], offset: u64) -> Result<Vec<IndexEntry>> {
    let bad = |what: String| Err(CaptureError::BadIndex { offset, what });
    if body.len() < 8 {
        return bad(format!("body of {} bytes is too short", body.len()));
    }
    let count = u64_at(body, 0);
    if (body.len() - 8) as u64 != count.saturating_mul(INDEX_ENTRY_BYTES as u64) {
        return bad(format!("{count} entries do not fill a body of {} bytes", body.len()));
    }
    let mut entries = Vec::with_capacity(count as usize);
    let mut prev_end = 0;
    for chunk in body[8..].chunks_exact(INDEX_ENTRY_BYTES) {
        let e = IndexEntry {
            offset: u64_at(chunk, 0),
            counter: u64_at(chunk, 8),
            device_timestamp_us: u64_at(chunk, 16),
        };
        if e.offset < prev_end || e.offset >= offset {
            return bad(format!("entry offset {} is out of order or past the index", e.offset));
        }
        prev_end = e.offset + 1;
        entries.push(e);
    }
    Ok(entries)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn depth_planes_round_trip(width in 1usize..40, rows in 1usize..8, seed in any::<u64>()) {
            let mut state = seed;
            let depth: Vec<u16> = (0..width * rows).map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                (state >> 48) as u16
            }).collect();
            let mut planes = vec![0; depth.len() * 2];
            split_depth_planes(&depth, width, &mut planes);
            let mut back = vec![0; depth.len()];
            join_depth_planes(&planes, width, &mut back);
            prop_assert_eq!(back, depth);
        }
    }
}
