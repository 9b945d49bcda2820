//! Capture files: brickseg's recorded or generated sessions, and the camera's stand-in.
//!
//! The format is specified in `captures/FORMAT.md`. [`CaptureWriter`] appends frames
//! crash-safely; [`CaptureReader`] streams them in constant memory; [`IndexedReader`] gives
//! random access through the footer index, rebuilt by scanning when the writer never
//! finished. [`replay`] turns a capture into a [`crate::source::FrameSource`].

pub mod format;
pub mod reader;
pub mod replay;
pub mod writer;

pub use format::{CaptureError, Codec, IndexEntry};
pub use reader::{CaptureReader, Ending, IndexSource, IndexedReader};
pub use replay::{CaptureSource, Pacing, ReplayOptions};
pub use writer::{CaptureWriter, WriterOptions};
