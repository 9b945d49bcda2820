//! The frame-source trait: what the pipeline pulls frames from. The live D435 (over the `uvc`
//! crate) and capture replay ([`crate::capture::CaptureSource`]) both implement it, so every
//! test, benchmark and offline command runs the same stages the daemon runs on the robot.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::frame::{Frame, StreamDescription};

/// Why a source could not deliver a frame.
#[derive(Debug, Error)]
pub enum SourceError {
    /// A recording could not be read (for capture replay: a `capture::CaptureError`, which
    /// converts into this). `recoverable` when only one frame was damaged and the next can be
    /// read.
    #[error("capture: {source}")]
    Recording {
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
        recoverable: bool,
    },
    #[error("the source was not started")]
    NotStarted,
    #[error("camera: {0}")]
    Camera(String),
}

impl SourceError {
    /// True when the source can go on after this error (one damaged frame), false when the
    /// stream has ended for good (truncation, I/O failure).
    pub fn is_recoverable(&self) -> bool {
        matches!(self, SourceError::Recording { recoverable: true, .. })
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
    /// The live camera's state for the health line; `None` for sources without one (replay).
    /// Taken before the source moves into the pipeline; the source keeps it current.
    fn camera_status(&self) -> Option<Arc<CameraStatus>> {
        None
    }
}

/// What a live camera reports, shared between its source and the health line.
#[derive(Debug)]
pub struct CameraStatus {
    state: AtomicU8,
    /// Projector and ASIC temperature in °C; `i32::MIN` while unknown or marked invalid.
    projector_c: AtomicI32,
    asic_c: AtomicI32,
    /// Reconnects since the start.
    pub reconnects: AtomicU64,
    /// Transfers that were not usable frames (`uvc`'s FrameDropped events).
    pub dropped_transfers: AtomicU64,
    /// Frames the camera never sent, from frame-counter gaps (`uvc`'s FramesLost events):
    /// what says whether more USB transfers in flight are needed.
    pub lost_frames: AtomicU64,
}

/// The camera's stream state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraState {
    Starting,
    Streaming,
    Reconnecting,
    Disconnected,
}

impl CameraState {
    pub fn name(self) -> &'static str {
        match self {
            CameraState::Starting => "starting",
            CameraState::Streaming => "streaming",
            CameraState::Reconnecting => "reconnecting",
            CameraState::Disconnected => "disconnected",
        }
    }
}

const UNKNOWN_C: i32 = i32::MIN;

impl Default for CameraStatus {
    fn default() -> Self {
        CameraStatus {
            state: AtomicU8::new(CameraState::Starting as u8),
            projector_c: AtomicI32::new(UNKNOWN_C),
            asic_c: AtomicI32::new(UNKNOWN_C),
            reconnects: AtomicU64::new(0),
            dropped_transfers: AtomicU64::new(0),
            lost_frames: AtomicU64::new(0),
        }
    }
}

impl CameraStatus {
    pub fn state(&self) -> CameraState {
        match self.state.load(Ordering::Relaxed) {
            0 => CameraState::Starting,
            1 => CameraState::Streaming,
            2 => CameraState::Reconnecting,
            _ => CameraState::Disconnected,
        }
    }

    pub fn set_state(&self, s: CameraState) {
        self.state.store(s as u8, Ordering::Relaxed);
    }

    /// (projector, ASIC) in °C, each `None` until the camera reported a valid reading.
    pub fn temperatures_c(&self) -> (Option<i32>, Option<i32>) {
        let get = |a: &AtomicI32| Some(a.load(Ordering::Relaxed)).filter(|&v| v != UNKNOWN_C);
        (get(&self.projector_c), get(&self.asic_c))
    }

    pub fn set_temperatures_c(&self, projector: Option<i32>, asic: Option<i32>) {
        self.projector_c.store(projector.unwrap_or(UNKNOWN_C), Ordering::Relaxed);
        self.asic_c.store(asic.unwrap_or(UNKNOWN_C), Ordering::Relaxed);
    }

    /// One phrase for the health line, e.g. `camera streaming, projector 38 C, ASIC 41 C,
    /// reconnects 0, dropped transfers 2, lost frames 0`.
    pub fn summary(&self) -> String {
        let c = |v: Option<i32>| v.map_or("?".to_string(), |v| format!("{v} C"));
        let (p, a) = self.temperatures_c();
        format!(
            "camera {}, projector {}, ASIC {}, reconnects {}, dropped transfers {}, lost frames {}",
            self.state().name(),
            c(p),
            c(a),
            self.reconnects.load(Ordering::Relaxed),
            self.dropped_transfers.load(Ordering::Relaxed),
            self.lost_frames.load(Ordering::Relaxed)
        )
    }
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
