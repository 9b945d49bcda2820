//! The frame-source trait: what the pipeline pulls frames from. The live D435 (over the `uvc`
//! crate) and capture replay ([`crate::capture::CaptureSource`]) both implement it, so every
//! test, benchmark and offline command runs the same stages the daemon runs on the robot.

use std::time::{Duration, Instant};

use thiserror::Error;

use crate::capture::CaptureError;
use crate::frame::{Frame, StreamDescription};

/// Why a source could not deliver a frame.
#[derive(Debug, Error)]
pub enum SourceError {
    #[error("capture: {0}")]
    Capture(#[from] CaptureError),
    #[error("the source was not started")]
    NotStarted,
    #[error("camera: {0}")]
    Camera(String),
}

impl SourceError {
    /// True when the source can go on after this error (one damaged frame), false when the
    /// stream has ended for good (truncation, I/O failure).
    pub fn is_recoverable(&self) -> bool {
        matches!(self, SourceError::Capture(CaptureError::RecordCrc { .. } | CaptureError::Corrupt { .. }))
    }
}

/// A stream of depth + colour frames.
///
/// Lifecycle: `start`, then `next_frame` until it returns `Ok(false)` (end of stream) or an
/// error that is not [`SourceError::is_recoverable`], then `stop`. `next_frame` fills the
/// caller's frame in place so the steady state allocates nothing.
pub trait FrameSource: Send {
    /// What the frames are: sizes, formats, intrinsics, depth units.
    fn description(&self) -> &StreamDescription;
    /// Starts streaming.
    fn start(&mut self) -> Result<(), SourceError>;
    /// Blocks until the next frame is ready and writes it into `frame`; `Ok(false)` at the end.
    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError>;
    /// Stops streaming; `start` may be called again.
    fn stop(&mut self) -> Result<(), SourceError>;
}

/// Time as a source sees it, injectable so that paced replay is testable and deterministic.
pub trait Clock: Send {
    /// Monotonic time since an arbitrary origin.
    fn now(&self) -> Duration;
    /// Waits for `d` (a test clock just advances).
    fn sleep(&mut self, d: Duration);
}

/// The real monotonic clock.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    origin: Instant,
}

impl Default for SystemClock {
    fn default() -> Self {
        SystemClock { origin: Instant::now() }
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Duration {
        self.origin.elapsed()
    }

    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// A clock that only moves when slept on: for tests.
#[derive(Debug, Clone, Default)]
pub struct ManualClock {
    pub now: Duration,
    /// Every sleep requested, in order.
    pub sleeps: Vec<Duration>,
}

impl Clock for ManualClock {
    fn now(&self) -> Duration {
        self.now
    }

    fn sleep(&mut self, d: Duration) {
        self.sleeps.push(d);
        self.now += d;
    }
}
