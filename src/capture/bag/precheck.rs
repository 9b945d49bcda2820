//! File-level checks done before the file goes to rosbag: the magic, the chunk section's
//! bounds and every record's claimed size, so a damaged file gets a clear error, not a panic.

use super::*;

pub(super) const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// What [`precheck()`] learns: where the chunk section starts and ends, and where each of its
/// records starts.
pub(super) struct Layout {
    pub(super) index_pos: u64,
    pub(super) record_offsets: Vec<u64>,
}

pub(super) fn read_u32_at(f: &mut File, path: &Path) -> Result<u32> {
    let mut b = [0u8; 4];
    f.read_exact(&mut b).map_err(|source| BagError::Io { path: path.to_path_buf(), source })?;
    Ok(u32::from_le_bytes(b))
}

/// Reads the bag header, checks `index_pos` against the file length (rosbag slices its memory
/// map with it and would panic past the end) and walks the chunk section's record framing
/// (`u32` header length, header, `u32` data length, data) to know each record's offset.
pub(super) fn precheck(path: &Path) -> Result<Layout> {
    let io = |source| BagError::Io { path: path.to_path_buf(), source };
    let not_bag = |reason: String| BagError::NotABag { path: path.to_path_buf(), reason };
    let truncated = |reason: String| BagError::Truncated { path: path.to_path_buf(), reason };
    let mut f = File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut magic = [0u8; 13];
    if len < 13 + 4 {
        return Err(not_bag(format!("only {len} bytes")));
    }
    f.read_exact(&mut magic).map_err(io)?;
    if magic != MAGIC {
        return Err(not_bag(format!(
            "starts with {:?}, expected {:?}",
            String::from_utf8_lossy(&magic),
            "#ROSBAG V2.0"
        )));
    }
    let hlen = read_u32_at(&mut f, path)? as u64;
    // ROS pads the bag header record to 4096 bytes; a few kB is all a header can need.
    if hlen > 64 * 1024 || 17 + hlen > len {
        return Err(not_bag(format!("bag header length {hlen} does not fit a {len}-byte file")));
    }
    let mut header = vec![0u8; hlen as usize];
    f.read_exact(&mut header).map_err(io)?;
    let mut index_pos = None;
    let mut fields = &header[..];
    while fields.len() >= 4 {
        let n = u32::from_le_bytes([fields[0], fields[1], fields[2], fields[3]]) as usize;
        let Some(field) = fields.get(4..4 + n) else { break };
        if let Some(v) = field.strip_prefix(b"index_pos=")
            && let Ok(v) = <[u8; 8]>::try_from(v)
        {
            index_pos = Some(u64::from_le_bytes(v));
        }
        fields = &fields[4 + n..];
    }
    let index_pos = index_pos.ok_or_else(|| not_bag("the bag header has no index_pos".to_string()))?;
    let data_len = read_u32_at(&mut f, path)? as u64;
    let start = 13 + 4 + hlen + 4 + data_len;
    if index_pos == 0 {
        return Err(truncated("index_pos is 0: the recording was never closed".to_string()));
    }
    if index_pos > len {
        return Err(truncated(format!(
            "the header puts the index at byte {index_pos} but the file has {len} bytes"
        )));
    }
    if index_pos < start {
        return Err(not_bag(format!("index_pos {index_pos} lies inside the bag header (ends at {start})")));
    }
    let mut record_offsets = Vec::new();
    let mut pos = start;
    while pos < index_pos {
        record_offsets.push(pos);
        f.seek(SeekFrom::Start(pos)).map_err(io)?;
        if pos + 4 > index_pos {
            break;
        }
        let h = read_u32_at(&mut f, path)? as u64;
        if pos + 8 + h > index_pos || h > 64 * 1024 {
            break; // rosbag reports the damage with this record's index
        }
        let mut header = vec![0u8; h as usize];
        f.read_exact(&mut header).map_err(io)?;
        let d = read_u32_at(&mut f, path)? as u64;
        if let Some(size) = claimed_chunk_size(&header) {
            check_chunk_size(size, d).map_err(|reason| BagError::ChunkSize {
                path: path.to_path_buf(),
                record: record_offsets.len() - 1,
                offset: pos,
                reason,
            })?;
        }
        pos += 8 + h + d;
    }
    Ok(Layout { index_pos, record_offsets })
}

/// The `size` field (decompressed length) of a chunk record header (`op=0x05`), if it is one.
pub(super) fn claimed_chunk_size(header: &[u8]) -> Option<u64> {
    let (mut op, mut size) = (None, None);
    let mut fields = header;
    while fields.len() >= 4 {
        let n = u32::from_le_bytes([fields[0], fields[1], fields[2], fields[3]]) as usize;
        let field = fields.get(4..4 + n)?;
        if let Some(v) = field.strip_prefix(b"op=") {
            op = v.first().copied();
        } else if let Some(v) = field.strip_prefix(b"size=")
            && let Ok(v) = <[u8; 4]>::try_from(v)
        {
            size = Some(u32::from_le_bytes(v) as u64);
        }
        fields = &fields[4 + n..];
    }
    if op == Some(0x05) { size } else { None }
}

/// rosbag reserves a chunk's claimed decompressed size up front; refuse claims no real chunk
/// makes. LZ4 expands at most 255:1 (a run of 0xFF length bytes adds 255 each), and the
/// RealSense writer keeps chunks to a few MB; 1 GiB is a generous absolute cap for bz2 too.
pub(super) fn check_chunk_size(size: u64, compressed: u64) -> std::result::Result<(), String> {
    const CAP: u64 = 1 << 30;
    if size > CAP || size > 256 * compressed + (1 << 20) {
        return Err(format!("it claims {size} decompressed bytes from {compressed} compressed ones"));
    }
    Ok(())
}
