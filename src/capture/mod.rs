//! Capture files: brickseg's recorded or generated sessions, and the camera's stand-in.
//!
//! The format is specified in `captures/FORMAT.md`. [`CaptureWriter`] appends frames
//! crash-safely; [`CaptureReader`] streams them in constant memory; [`IndexedReader`] gives
//! random access through the footer index, rebuilt by scanning when the writer never
//! finished. [`replay`] turns a capture into a [`crate::source::FrameSource`].

pub mod bag;
pub mod format;
pub mod images;
pub mod reader;
pub mod replay;
pub mod writer;

pub use format::{CaptureError, Codec, IndexEntry};
pub use reader::{CaptureReader, Ending, IndexSource, IndexedReader};
pub use replay::{CaptureSource, Pacing, ReplayOptions};
pub use writer::{CaptureWriter, WriterOptions, write_rendered};

/// Reads `bytes` as a capture with both readers, as far as they go, and returns how many
/// frames each delivered. For the fuzz target (tests/fuzz) and the mutation property test:
/// whatever the bytes, this returns; it never panics.
pub fn exercise_readers(bytes: &[u8]) -> (u64, u64) {
    use std::io::Cursor;
    let mut frame = crate::frame::Frame::default();
    let mut streamed = 0;
    if let Ok(mut r) = CaptureReader::new(Cursor::new(bytes)) {
        // A CRC error lets the reader go on; bound the attempts by what the bytes could hold.
        for _ in 0..bytes.len() / format::RECORD_PREFIX + 1 {
            match r.next_frame(&mut frame) {
                Ok(true) => streamed += 1,
                Ok(false) => break,
                Err(_) if r.ending() == Ending::Broken => break,
                Err(_) => {}
            }
        }
    }
    let mut indexed = 0;
    if let Ok(mut r) = IndexedReader::new(Cursor::new(bytes)) {
        for i in 0..r.len() {
            if r.read_frame(i, &mut frame).is_ok() {
                indexed += 1;
            }
        }
    }
    (streamed, indexed)
}
