//! Capture readers: streaming ([`CaptureReader`], constant memory, any `Read`) and random
//! access ([`IndexedReader`], `Read + Seek`, through the footer index or, when the writer
//! never finished, an index rebuilt by scanning).
//!
//! A damaged record is reported with its position in the file and the reader stays usable
//! where the damage allows: after a CRC mismatch the record's length was intact, so
//! the next call reads the next record; after a truncation or a broken record tag there is
//! nothing sound to resynchronise on, and every later call returns the same end.

use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use super::format::{
    CRC_BYTES, CaptureError, FILE_HEADER_FIXED, FILE_MAGIC, FORMAT_VERSION, FRAME_TAG, INDEX_ENTRY_BYTES,
    INDEX_TAG, IndexEntry, MAX_HEADER_BYTES, PayloadLayout, RECORD_PREFIX, Result, TRAILER_BYTES,
    TRAILER_MAGIC, decode_frame_body, decode_header_body, decode_index_body,
};
use crate::frame::{Frame, StreamDescription};

/// Largest step by which a record buffer grows while it is read: a frame of 848x480 is read in
/// two or three steps, and a lying length field costs at most this much beyond the file's data.
const READ_STEP: usize = 1 << 20;

/// What the reader found after the last frame record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Not reached yet.
    NotYet,
    /// A valid index and trailer: the writer finished.
    Finished,
    /// The file ends cleanly after a record, with no index: the writer stopped without
    /// finishing (a crash or a kill), but no frame was cut.
    NoIndex,
    /// The index record or trailer is present but cut or damaged; every frame is intact.
    DamagedIndex,
    /// The file ends inside a frame record, or a record tag is broken: see the error returned.
    Broken,
}

/// Streams the frames of a capture in file order.
pub struct CaptureReader<R: Read> {
    input: R,
    desc: StreamDescription,
    layout: PayloadLayout,
    version: u16,
    header_len: u64,
    pos: u64,
    next_frame: u64,
    ending: Ending,
    body: Vec<u8>,
    scratch: Vec<u8>,
}

impl CaptureReader<BufReader<File>> {
    /// Opens a capture file for streaming.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|source| CaptureError::Io { offset: 0, source })?;
        CaptureReader::new(BufReader::with_capacity(1 << 20, file))
    }
}

impl<R: Read> CaptureReader<R> {
    /// Reads and checks the file header.
    pub fn new(mut input: R) -> Result<Self> {
        let mut fixed = [0u8; FILE_HEADER_FIXED];
        let n = read_full(&mut input, &mut fixed, 0)?;
        if n < FILE_MAGIC.len() || fixed[..FILE_MAGIC.len()] != FILE_MAGIC {
            if n >= FILE_MAGIC.len() || !FILE_MAGIC.starts_with(&fixed[..n]) {
                return Err(CaptureError::BadMagic { found: fixed[..n.min(8)].to_vec() });
            }
            return Err(CaptureError::TruncatedHeader { at: n as u64 });
        }
        if n < FILE_HEADER_FIXED {
            return Err(CaptureError::TruncatedHeader { at: n as u64 });
        }
        let version = u16::from_le_bytes([fixed[8], fixed[9]]);
        let min_readable = u16::from_le_bytes([fixed[10], fixed[11]]);
        if min_readable > FORMAT_VERSION || min_readable > version {
            return Err(CaptureError::UnsupportedVersion { version, min_readable });
        }
        let len = u32::from_le_bytes(fixed[12..16].try_into().expect("4 bytes"));
        if len > MAX_HEADER_BYTES {
            return Err(CaptureError::HeaderTooLarge { len });
        }
        let mut rest = vec![0u8; len as usize + CRC_BYTES];
        let got = read_full(&mut input, &mut rest, FILE_HEADER_FIXED as u64)?;
        if got < rest.len() {
            return Err(CaptureError::TruncatedHeader { at: (FILE_HEADER_FIXED + got) as u64 });
        }
        let (body, crc) = rest.split_at(len as usize);
        let stored = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&fixed);
        hasher.update(body);
        let computed = hasher.finalize();
        if stored != computed {
            return Err(CaptureError::HeaderCrc { stored, computed });
        }
        let desc = decode_header_body(body)?;
        let header_len = (FILE_HEADER_FIXED + rest.len()) as u64;
        Ok(CaptureReader {
            input,
            layout: PayloadLayout::of(&desc),
            desc,
            version,
            header_len,
            pos: header_len,
            next_frame: 0,
            ending: Ending::NotYet,
            body: Vec::new(),
            scratch: Vec::new(),
        })
    }

    /// The stream description from the header.
    pub fn description(&self) -> &StreamDescription {
        &self.desc
    }

    /// The format version the file was written with.
    pub fn version(&self) -> u16 {
        self.version
    }

    /// How the file ended, once the last frame has been read.
    pub fn ending(&self) -> Ending {
        self.ending
    }

    /// Number of frame records read so far (including damaged ones that were reported).
    pub fn frames_read(&self) -> u64 {
        self.next_frame
    }

    /// Reads the next frame into `frame`, reusing its buffers. `Ok(false)` at the end.
    pub fn next_frame(&mut self, frame: &mut Frame) -> Result<bool> {
        match self.read_record(Some(frame))? {
            Some(_) => Ok(true),
            None => Ok(false),
        }
    }

    /// Reads the record at the current position. With `frame` = None only the CRC is checked
    /// (for scanning). Returns the record's offset and its counter and timestamp.
    fn read_record(&mut self, frame: Option<&mut Frame>) -> Result<Option<IndexEntry>> {
        if self.ending != Ending::NotYet {
            return Ok(None);
        }
        let offset = self.pos;
        let index = self.next_frame;
        let mut prefix = [0u8; RECORD_PREFIX];
        let n = read_full(&mut self.input, &mut prefix, offset)?;
        if n == 0 {
            self.ending = Ending::NoIndex;
            return Ok(None);
        }
        if INDEX_TAG.starts_with(&prefix[..n.min(4)]) {
            self.pos += n as u64;
            self.ending = self.check_footer(&prefix[..n], offset);
            return Ok(None);
        }
        if n < RECORD_PREFIX {
            return self.broken(CaptureError::Truncated { frame: index, offset, at: offset + n as u64 });
        }
        let tag: [u8; 4] = prefix[..4].try_into().expect("4 bytes");
        if tag != FRAME_TAG {
            return self.broken(CaptureError::BadRecordTag { frame: index, offset, found: tag });
        }
        let len = u64::from(u32::from_le_bytes(prefix[4..8].try_into().expect("4 bytes")));
        let max = self.layout.max_body_len();
        if len > max {
            return self.broken(CaptureError::RecordTooLarge { frame: index, offset, len, max });
        }
        let total = len as usize + CRC_BYTES;
        // Grow the buffer only as far as the data really goes, so a length field that lies
        // (within the stream's cap) costs no more memory than the file holds.
        self.body.clear();
        while self.body.len() < total {
            let start = self.body.len();
            self.body.resize((start + READ_STEP).min(total), 0);
            let got =
                read_full(&mut self.input, &mut self.body[start..], offset + (RECORD_PREFIX + start) as u64)?;
            if start + got < self.body.len() {
                let at = offset + (RECORD_PREFIX + start + got) as u64;
                return self.broken(CaptureError::Truncated { frame: index, offset, at });
            }
        }
        self.pos = offset + (RECORD_PREFIX + total) as u64;
        self.next_frame += 1;
        let (body, crc) = self.body.split_at(len as usize);
        let stored = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&prefix);
        hasher.update(body);
        let computed = hasher.finalize();
        if stored != computed {
            return Err(CaptureError::RecordCrc { frame: index, offset, stored, computed });
        }
        if body.len() < 16 {
            return Err(CaptureError::Corrupt { frame: index, offset, what: "record body too short".into() });
        }
        let entry = IndexEntry {
            offset,
            counter: u64::from_le_bytes(body[0..8].try_into().expect("8 bytes")),
            device_timestamp_us: u64::from_le_bytes(body[8..16].try_into().expect("8 bytes")),
        };
        if let Some(frame) = frame {
            decode_frame_body(&self.layout, body, frame, &mut self.scratch, index, offset)?;
        }
        Ok(Some(entry))
    }

    fn broken(&mut self, err: CaptureError) -> Result<Option<IndexEntry>> {
        self.ending = Ending::Broken;
        Err(err)
    }

    /// Reads what follows an index tag to the end of the file and says whether it is a sound
    /// footer. Reads at most the index's own declared size, capped by the frame count seen.
    fn check_footer(&mut self, prefix: &[u8], offset: u64) -> Ending {
        if prefix.len() < RECORD_PREFIX {
            return Ending::DamagedIndex;
        }
        let len = u64::from(u32::from_le_bytes(prefix[4..8].try_into().expect("4 bytes")));
        if len != 8 + self.next_frame * INDEX_ENTRY_BYTES as u64 {
            return Ending::DamagedIndex;
        }
        let mut rest = vec![0u8; len as usize + CRC_BYTES + TRAILER_BYTES];
        match read_full(&mut self.input, &mut rest, self.pos) {
            Ok(n) if n == rest.len() => {}
            _ => return Ending::DamagedIndex,
        }
        self.pos += rest.len() as u64;
        let (body, tail) = rest.split_at(len as usize);
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(prefix);
        hasher.update(body);
        let crc_ok = hasher.finalize() == u32::from_le_bytes(tail[..4].try_into().expect("4 bytes"));
        let trailer_ok = tail[4..12] == offset.to_le_bytes() && tail[12..20] == TRAILER_MAGIC;
        if crc_ok && trailer_ok && decode_index_body(body, offset).is_ok() {
            Ending::Finished
        } else {
            Ending::DamagedIndex
        }
    }
}

/// Reads until `buf` is full or the input ends; returns the bytes read.
fn read_full<R: Read>(input: &mut R, buf: &mut [u8], offset: u64) -> Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match input.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(source) => return Err(CaptureError::Io { offset: offset + filled as u64, source }),
        }
    }
    Ok(filled)
}

/// How an [`IndexedReader`] found its index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IndexSource {
    /// From the footer the writer wrote.
    Footer,
    /// Rebuilt by scanning, because the footer was missing or damaged; `stopped` is the error
    /// that ended the scan early, if any (the frames before it are all indexed).
    Scanned { stopped: Option<String> },
}

/// Random access to the frames of a capture.
pub struct IndexedReader<R: Read + Seek> {
    reader: CaptureReader<R>,
    entries: Vec<IndexEntry>,
    source: IndexSource,
}

impl IndexedReader<BufReader<File>> {
    /// Opens a capture file for random access.
    pub fn open(path: &Path) -> Result<Self> {
        let file = File::open(path).map_err(|source| CaptureError::Io { offset: 0, source })?;
        IndexedReader::new(BufReader::with_capacity(1 << 20, file))
    }
}

impl<R: Read + Seek> IndexedReader<R> {
    /// Reads the header and the footer index, or scans the file when there is none.
    pub fn new(input: R) -> Result<Self> {
        let mut reader = CaptureReader::new(input)?;
        let (entries, source) = match read_footer(&mut reader)? {
            Some(entries) => (entries, IndexSource::Footer),
            None => scan(&mut reader)?,
        };
        Ok(IndexedReader { reader, entries, source })
    }

    /// The stream description from the header.
    pub fn description(&self) -> &StreamDescription {
        &self.reader.desc
    }

    /// How the file ended when the index was rebuilt by scanning: [`Ending::NoIndex`] (the
    /// writer did not finish), [`Ending::DamagedIndex`] (it did, and the footer is damaged) or
    /// [`Ending::Broken`]; [`Ending::NotYet`] when the footer was read.
    pub fn scan_ending(&self) -> Ending {
        match self.source {
            IndexSource::Footer => Ending::NotYet,
            IndexSource::Scanned { .. } => self.reader.ending(),
        }
    }

    /// Number of frames in the index.
    pub fn len(&self) -> u64 {
        self.entries.len() as u64
    }

    /// True when the capture holds no frame.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Where the index came from.
    pub fn index_source(&self) -> &IndexSource {
        &self.source
    }

    /// The index entries (offset, counter, device timestamp per frame).
    pub fn entries(&self) -> &[IndexEntry] {
        &self.entries
    }

    /// Reads frame `index` (0-based, file order) into `frame`.
    pub fn read_frame(&mut self, index: u64, frame: &mut Frame) -> Result<()> {
        let count = self.len();
        let entry = *self.entries.get(index as usize).ok_or(CaptureError::NoSuchFrame { index, count })?;
        seek(&mut self.reader, entry.offset, index)?;
        match self.reader.read_record(Some(frame))? {
            Some(_) => Ok(()),
            None => Err(CaptureError::Corrupt {
                frame: index,
                offset: entry.offset,
                what: "the index points at no frame record".into(),
            }),
        }
    }
}

fn seek<R: Read + Seek>(reader: &mut CaptureReader<R>, offset: u64, frame: u64) -> Result<()> {
    reader.input.seek(SeekFrom::Start(offset)).map_err(|source| CaptureError::Io { offset, source })?;
    reader.pos = offset;
    reader.next_frame = frame;
    reader.ending = Ending::NotYet;
    Ok(())
}

/// Reads the trailer and index. `None` when they are absent or do not check out.
fn read_footer<R: Read + Seek>(reader: &mut CaptureReader<R>) -> Result<Option<Vec<IndexEntry>>> {
    let io = |offset, source| CaptureError::Io { offset, source };
    let end = reader.input.seek(SeekFrom::End(0)).map_err(|e| io(0, e))?;
    let min_footer = (RECORD_PREFIX + 8 + CRC_BYTES + TRAILER_BYTES) as u64;
    if end < reader.header_len + min_footer {
        return Ok(None);
    }
    let trailer_at = end - TRAILER_BYTES as u64;
    reader.input.seek(SeekFrom::Start(trailer_at)).map_err(|e| io(trailer_at, e))?;
    let mut trailer = [0u8; TRAILER_BYTES];
    if read_full(&mut reader.input, &mut trailer, trailer_at)? < TRAILER_BYTES
        || trailer[8..] != TRAILER_MAGIC
    {
        return Ok(None);
    }
    let index_at = u64::from_le_bytes(trailer[..8].try_into().expect("8 bytes"));
    let Some(index_len) = trailer_at.checked_sub(index_at) else { return Ok(None) };
    if index_at < reader.header_len || index_len < (RECORD_PREFIX + 8 + CRC_BYTES) as u64 {
        return Ok(None);
    }
    // The index holds 24 bytes per frame; each frame record is far larger, so an index
    // bigger than the rest of the file is a lie and is never allocated.
    let body_len = index_len - (RECORD_PREFIX + CRC_BYTES) as u64;
    if body_len > index_at {
        return Ok(None);
    }
    reader.input.seek(SeekFrom::Start(index_at)).map_err(|e| io(index_at, e))?;
    let mut record = vec![0u8; index_len as usize];
    if read_full(&mut reader.input, &mut record, index_at)? < record.len() {
        return Ok(None);
    }
    let (head, crc) = record.split_at(record.len() - CRC_BYTES);
    if head[..4] != INDEX_TAG
        || u64::from(u32::from_le_bytes(head[4..8].try_into().expect("4 bytes"))) != body_len
        || crc32fast::hash(head) != u32::from_le_bytes(crc.try_into().expect("4 bytes"))
    {
        return Ok(None);
    }
    let entries = match decode_index_body(&head[RECORD_PREFIX..], index_at) {
        Ok(entries) => entries,
        Err(_) => return Ok(None),
    };
    if entries.first().is_some_and(|e| e.offset != reader.header_len) {
        return Ok(None);
    }
    Ok(Some(entries))
}

/// Rebuilds the index by reading every record from the first; frames with a bad CRC are left
/// out, and the scan stops at the first structural damage.
fn scan<R: Read + Seek>(reader: &mut CaptureReader<R>) -> Result<(Vec<IndexEntry>, IndexSource)> {
    let first = reader.header_len;
    seek(reader, first, 0)?;
    let mut entries = Vec::new();
    let mut stopped = None;
    loop {
        match reader.read_record(None) {
            Ok(Some(entry)) => entries.push(entry),
            Ok(None) => break,
            Err(CaptureError::Io { offset, source }) => return Err(CaptureError::Io { offset, source }),
            Err(err @ (CaptureError::RecordCrc { .. } | CaptureError::Corrupt { .. })) => {
                tracing::warn!(%err, "capture scan: skipping a damaged frame");
            }
            Err(err) => {
                stopped = Some(err.to_string());
                break;
            }
        }
    }
    Ok((entries, IndexSource::Scanned { stopped }))
}
