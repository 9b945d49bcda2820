//! The append-only capture writer.
//!
//! Crash safety comes from the layout, not from luck: the header goes out first, then each
//! frame as one self-contained record with its own CRC, and the index only at
//! [`CaptureWriter::finish`]. A process killed at any moment leaves a file whose complete
//! records are all readable; the reader reports where the cut is and rebuilds the index by
//! scanning. Each record is handed to the OS with one `write_all` followed by `flush`, so a
//! record either reaches the kernel whole or is cut at its end; `sync_every` adds `fsync`
//! for power loss.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use super::format::{
    CaptureError, Codec, Encoder, FILE_MAGIC, FORMAT_VERSION, IndexEntry, MIN_READABLE_VERSION,
    PayloadLayout, Result, check_frame, encode_footer, encode_header_body,
};
use crate::frame::{Frame, StreamDescription};

/// Options of a [`CaptureWriter`].
#[derive(Debug, Clone, Copy)]
pub struct WriterOptions {
    /// Payload codec; [`Codec::Lz4Planes`] by default.
    pub codec: Codec,
    /// `fsync` after every N frames (files only); `None` leaves it to the OS.
    pub sync_every: Option<u32>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions { codec: Codec::Lz4Planes, sync_every: None }
    }
}

/// Something the writer can flush to stable storage.
pub trait SyncData {
    /// Makes written bytes durable (fsync for files; nothing for memory).
    fn sync_data(&mut self) -> std::io::Result<()>;
}

impl SyncData for Vec<u8> {
    fn sync_data(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl SyncData for BufWriter<File> {
    fn sync_data(&mut self) -> std::io::Result<()> {
        self.flush()?;
        self.get_ref().sync_data()
    }
}

impl SyncData for File {
    fn sync_data(&mut self) -> std::io::Result<()> {
        File::sync_data(self)
    }
}

/// Writes a capture: header at creation, then frames, then the index at [`finish`].
///
/// [`finish`]: CaptureWriter::finish
pub struct CaptureWriter<W: Write + SyncData> {
    out: W,
    layout: PayloadLayout,
    options: WriterOptions,
    encoder: Encoder,
    index: Vec<IndexEntry>,
    position: u64,
    since_sync: u32,
}

impl CaptureWriter<BufWriter<File>> {
    /// Creates (or truncates) a capture file.
    pub fn create(path: &Path, desc: &StreamDescription, options: WriterOptions) -> Result<Self> {
        let file = File::create(path).map_err(|source| CaptureError::Io { offset: 0, source })?;
        CaptureWriter::new(BufWriter::with_capacity(1 << 20, file), desc, options)
    }
}

impl<W: Write + SyncData> CaptureWriter<W> {
    /// Starts a capture on `out`, writing the file header.
    pub fn new(mut out: W, desc: &StreamDescription, options: WriterOptions) -> Result<Self> {
        let body = encode_header_body(desc)?;
        let mut header = Vec::with_capacity(body.len() + 20);
        header.extend_from_slice(&FILE_MAGIC);
        header.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        header.extend_from_slice(&MIN_READABLE_VERSION.to_le_bytes());
        header.extend_from_slice(&(body.len() as u32).to_le_bytes());
        header.extend_from_slice(&body);
        let crc = crc32fast::hash(&header);
        header.extend_from_slice(&crc.to_le_bytes());
        let io = |source| CaptureError::Io { offset: 0, source };
        out.write_all(&header).map_err(io)?;
        out.flush().map_err(io)?;
        Ok(CaptureWriter {
            out,
            layout: PayloadLayout::of(desc),
            options,
            encoder: Encoder::default(),
            index: Vec::new(),
            position: header.len() as u64,
            since_sync: 0,
        })
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.index.len() as u64
    }

    /// Bytes written so far.
    pub fn bytes_written(&self) -> u64 {
        self.position
    }

    /// Appends one frame. Its buffers must match the stream description.
    pub fn write_frame(&mut self, frame: &Frame) -> Result<()> {
        let index = self.index.len() as u64;
        check_frame(&self.layout, frame, index)?;
        let record = self.encoder.encode(&self.layout, frame, self.options.codec);
        let offset = self.position;
        let io = |source| CaptureError::Io { offset, source };
        self.out.write_all(record).map_err(io)?;
        self.out.flush().map_err(io)?;
        self.position += record.len() as u64;
        self.index.push(IndexEntry {
            offset,
            counter: frame.counter,
            device_timestamp_us: frame.device_timestamp_us,
        });
        if let Some(every) = self.options.sync_every {
            self.since_sync += 1;
            if self.since_sync >= every.max(1) {
                self.out.sync_data().map_err(io)?;
                self.since_sync = 0;
            }
        }
        Ok(())
    }

    /// Writes the index and trailer, makes the file durable and returns the output.
    pub fn finish(mut self) -> Result<W> {
        let footer = encode_footer(&self.index, self.position);
        let offset = self.position;
        let io = |source| CaptureError::Io { offset, source };
        self.out.write_all(&footer).map_err(io)?;
        self.out.flush().map_err(io)?;
        self.out.sync_data().map_err(io)?;
        Ok(self.out)
    }

    /// Stops without writing the index and returns the output: exactly what a crash leaves
    /// behind. Readers still get every frame and rebuild the index by scanning.
    pub fn abandon(mut self) -> W {
        // Records are flushed as they are written; a failure here changes nothing for readers.
        let _ = self.out.flush();
        self.out
    }
}

/// Writes frames `0..frames`, each made by `render(k, frame)` into one reused frame, as a capture
/// of `desc` to `out` (header, frames, index); returns `out` and the bytes written before the
/// index. `brickseg synth` writes its recordings with it, rendering with `synth::Generator`:
/// the same generator and seed give the same bytes on every machine.
pub fn write_rendered<W: Write + SyncData>(
    out: W,
    desc: &StreamDescription,
    options: WriterOptions,
    frames: u32,
    mut render: impl FnMut(u32, &mut Frame),
) -> Result<(W, u64)> {
    let mut writer = CaptureWriter::new(out, desc, options)?;
    let mut frame = Frame::default();
    for k in 0..frames {
        render(k, &mut frame);
        writer.write_frame(&frame)?;
    }
    let bytes = writer.bytes_written();
    Ok((writer.finish()?, bytes))
}
