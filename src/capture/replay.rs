//! Capture replay: a [`FrameSource`] that plays a capture file back, at the recorded rate or as
//! fast as possible, optionally looping.
//!
//! When looping, device timestamps and frame counters are offset by the length of the loops
//! already played, so consumers see time and counters that never go backwards, as from a
//! camera that kept running.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::{CaptureError, CaptureReader};
use crate::frame::{Frame, StreamDescription};
use crate::source::{Clock, FrameSource, SourceError, SystemClock};

/// How fast replay delivers frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// Each frame as soon as it is asked for.
    AsFastAsPossible,
    /// At the recorded device timestamps, scaled by `speed` (1.0 = real time).
    Recorded { speed: f64 },
}

/// Options of a [`CaptureSource`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayOptions {
    pub pacing: Pacing,
    /// Start again from the first frame at the end.
    pub looping: bool,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false }
    }
}

/// Plays a capture file back as a frame source.
pub struct CaptureSource<C: Clock = SystemClock> {
    path: PathBuf,
    desc: StreamDescription,
    options: ReplayOptions,
    clock: C,
    reader: Option<CaptureReader<BufReader<File>>>,
    /// Wall time and device time of the first frame delivered in this run.
    anchor: Option<(Duration, u64)>,
    /// Offsets added while looping.
    loop_time_us: u64,
    loop_counter: u64,
    /// Last delivered (offset-free) timestamp and counter, to size the next loop's offset.
    last_ts_us: u64,
    last_counter: u64,
    first_ts_us: Option<u64>,
    frames_this_loop: u64,
    /// A looping replay of a capture that ends in damage says so once, not on every pass.
    broken_end_reported: bool,
}

impl CaptureSource<SystemClock> {
    /// Opens a capture for replay with the system clock.
    pub fn open(path: &Path, options: ReplayOptions) -> Result<Self, CaptureError> {
        CaptureSource::with_clock(path, options, SystemClock::default())
    }
}

impl<C: Clock> CaptureSource<C> {
    /// Opens a capture for replay with an injected clock.
    /// Refuses a capture with no readable frame: a replay of it would send nothing.
    pub fn with_clock(path: &Path, options: ReplayOptions, clock: C) -> Result<Self, CaptureError> {
        let reader = CaptureReader::open(path)?;
        first_readable_frame(path)?;
        Ok(CaptureSource {
            path: path.to_path_buf(),
            desc: reader.description().clone(),
            options,
            clock,
            reader: None,
            anchor: None,
            loop_time_us: 0,
            loop_counter: 0,
            last_ts_us: 0,
            last_counter: 0,
            first_ts_us: None,
            frames_this_loop: 0,
            broken_end_reported: false,
        })
    }

    /// The clock (for tests to inspect).
    pub fn clock(&self) -> &C {
        &self.clock
    }

    /// The period of the paired frames: the slower stream's.
    fn frame_period_us(&self) -> u64 {
        1_000_000 / u64::from(self.desc.depth.fps.min(self.desc.color.fps).max(1))
    }

    fn pace(&mut self, device_ts_us: u64) {
        let Pacing::Recorded { speed } = self.options.pacing else { return };
        let now = self.clock.now();
        let (wall0, ts0) = *self.anchor.get_or_insert((now, device_ts_us));
        let due_us = device_ts_us.saturating_sub(ts0) as f64 / speed.max(1e-6);
        let due = wall0 + Duration::from_micros(due_us as u64);
        if due > now {
            self.clock.sleep(due - now);
        }
    }
}

impl<C: Clock> FrameSource for CaptureSource<C> {
    fn description(&self) -> &StreamDescription {
        &self.desc
    }

    fn start(&mut self) -> Result<(), SourceError> {
        self.reader = Some(CaptureReader::open(&self.path)?);
        self.anchor = None;
        self.loop_time_us = 0;
        self.loop_counter = 0;
        self.first_ts_us = None;
        self.frames_this_loop = 0;
        Ok(())
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<bool, SourceError> {
        let reader = self.reader.as_mut().ok_or(SourceError::NotStarted)?;
        let mut got = match reader.next_frame(frame) {
            Ok(got) => got,
            // A file cut short (a recording that was killed, a copy that stopped) loops over
            // the frames before the damage instead of ending the replay.
            Err(err) if self.options.looping && self.frames_this_loop > 0 && !err.is_skippable() => {
                if !self.broken_end_reported {
                    tracing::warn!(
                        path = %self.path.display(),
                        error = %err,
                        frames = self.frames_this_loop,
                        "the capture ends in damage: looping over the frames before it"
                    );
                    self.broken_end_reported = true;
                }
                false
            }
            Err(err) => return Err(err.into()),
        };
        if !got && self.options.looping && self.frames_this_loop > 0 {
            let first = self.first_ts_us.unwrap_or(0);
            self.loop_time_us += self.last_ts_us.saturating_sub(first) + self.frame_period_us();
            self.loop_counter += self.last_counter + 1;
            self.frames_this_loop = 0;
            self.first_ts_us = None;
            let reader = self.reader.insert(CaptureReader::open(&self.path)?);
            got = reader.next_frame(frame)?;
        }
        if !got {
            return Ok(false);
        }
        self.first_ts_us.get_or_insert(frame.device_timestamp_us);
        self.last_ts_us = frame.device_timestamp_us;
        self.last_counter = frame.counter;
        self.frames_this_loop += 1;
        frame.device_timestamp_us += self.loop_time_us;
        frame.counter += self.loop_counter;
        self.pace(frame.device_timestamp_us);
        Ok(true)
    }

    fn stop(&mut self) -> Result<(), SourceError> {
        self.reader = None;
        Ok(())
    }
}

/// Reads records until one decodes, stepping over damaged ones as a replay would.
fn first_readable_frame(path: &Path) -> Result<(), CaptureError> {
    let mut reader = CaptureReader::open(path)?;
    let mut frame = Frame::default();
    let mut first_problem = None;
    loop {
        match reader.next_frame(&mut frame) {
            Ok(true) => return Ok(()),
            Ok(false) => break,
            Err(err) => {
                first_problem.get_or_insert_with(|| err.to_string());
                if !err.is_skippable() {
                    break;
                }
            }
        }
    }
    Err(CaptureError::NoReadableFrame { records: reader.frames_read(), first_problem })
}
