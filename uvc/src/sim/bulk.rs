//! Bulk streaming of the simulated D435: the frame schedule of each video endpoint, played
//! against the transfers the host has submitted.
//!
//! The model. Frame `n` of a committed stream is due at `start + n x period` (real-time mode)
//! or as soon as a transfer asks for it. A due frame goes into the oldest transfer the host has
//! submitted; if none is submitted the device holds the frame for [`SimOptions::device_hold`]
//! and then loses it: the frame counter moves on, and the host sees a gap in the metadata's
//! frame counters. That is why a reader keeps several transfers in flight (librealsense keeps
//! 2): while it handles one frame the device fills the next transfer. How long a real D435 can
//! hold a frame is not published; the default is a guess (see `firmware_notes/quirks.md`, "Transfers in flight").
//!
//! A plain [`Transport::bulk_in`](crate::Transport::bulk_in) on a video endpoint is one
//! transfer submitted at the call: the same schedule with a queue of depth 1.
//!
//! [`SimOptions::device_hold`]: super::SimOptions::device_hold

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use super::{Fault, SimD435, State, gone, stall, wire};
use crate::error::{Error, ErrorKind, Result};
use crate::transport::{self, BulkInQueue};

/// The transfers one host reader has submitted on an endpoint, as the device sees them.
#[derive(Debug, Default)]
pub(super) struct Submitted {
    /// When each transfer not yet filled was submitted, oldest first.
    waiting: VecDeque<Instant>,
    /// Filled transfers (UVC payloads), oldest first.
    filled: VecDeque<Vec<u8>>,
    /// Transfer size: a longer payload is an overflow.
    size: usize,
}

fn timeout_error(endpoint: u8, why: &str) -> Error {
    Error::new(ErrorKind::Timeout, format!("bulk IN {endpoint:#04x}{why}")).with_raw(-7)
}

impl State {
    /// Play `endpoint`'s frame schedule up to `now` against `sub`. Returns when something
    /// next happens on the endpoint (a frame falls due, or a held frame is lost), or `None`
    /// when it sends nothing (not streaming, stuck, wedged).
    pub(super) fn run_endpoint(
        &mut self,
        endpoint: u8,
        now: Instant,
        sub: &mut Submitted,
    ) -> Result<Option<Instant>> {
        let iface = super::d435_descriptors::STREAMING
            .iter()
            .find(|vs| vs.endpoint == endpoint)
            .map(|vs| vs.number)
            .ok_or_else(|| {
                Error::new(ErrorKind::NotFound, format!("endpoint {endpoint:#04x}")).with_raw(-5)
            })?;
        self.interface_usable(iface)?;
        let realtime = self.options.realtime;
        let hold = self.options.device_hold;
        loop {
            let st = self.streams.get_mut(&endpoint).expect("stream per endpoint");
            if st.halted {
                return Err(stall(format!("endpoint {endpoint:#04x} halted")));
            }
            let Some(p) = st.committed else { return Ok(None) };
            if st.stuck || st.wedged {
                return Ok(None);
            }
            if sub.waiting.is_empty() && !realtime {
                // Frames come on demand and nobody asks.
                return Ok(Some(now));
            }
            let period = Duration::from_nanos(u64::from(p.frame_interval) * 100);
            // Faults that move the schedule act before the frame they precede.
            match st.pending.front() {
                Some(Fault::Late(_, d)) => {
                    let d = *d;
                    let f = st.pending.pop_front().expect("peeked");
                    st.not_before = Some(now + d);
                    st.started = Some(st.started.unwrap_or(now) + d);
                    self.log.push(format!("ep {endpoint:#04x}: {f:?}"));
                    continue;
                }
                Some(Fault::DropFrames(_, n)) => {
                    let n = *n;
                    let f = st.pending.pop_front().expect("peeked");
                    st.frame += n;
                    st.lost += n;
                    self.log.push(format!("ep {endpoint:#04x}: {f:?}"));
                    continue;
                }
                _ => {}
            }
            // The device's clock: PTS follow the schedule in both modes.
            let scheduled = *st.started.get_or_insert(now) + period * st.frame;
            let due = if realtime { scheduled } else { st.not_before.unwrap_or(now).max(now) };
            if due > now {
                return Ok(Some(due));
            }
            st.not_before = None;
            match sub.waiting.front() {
                Some(&submitted) if !realtime || submitted <= due + hold => {
                    sub.waiting.pop_front();
                    let payload = self.emit_frame(endpoint, scheduled)?;
                    if payload.len() > sub.size {
                        return Err(Error::new(
                            ErrorKind::Overflow,
                            format!(
                                "bulk IN {endpoint:#04x}: frame of {} bytes, transfer {}",
                                payload.len(),
                                sub.size
                            ),
                        )
                        .with_raw(-8));
                    }
                    sub.filled.push_back(payload);
                }
                _ if now > due + hold => {
                    let n = st.frame;
                    st.frame += 1;
                    st.lost += 1;
                    self.log.push(format!("ep {endpoint:#04x}: frame {n} lost, no transfer submitted"));
                }
                _ => return Ok(Some(due + hold)),
            }
        }
    }

    /// The payload of `endpoint`'s next frame (header, metadata, pixels), counted as sent;
    /// `scheduled` is its time on the device clock (the PTS).
    fn emit_frame(&mut self, endpoint: u8, scheduled: Instant) -> Result<Vec<u8>> {
        let mut short = 0usize;
        let mut err = false;
        let mut short_metadata = false;
        let st = self.streams.get_mut(&endpoint).expect("stream per endpoint");
        if let Some(f) = st.pending.pop_front() {
            match f {
                Fault::ShortTransfer(_, n) => short = n,
                Fault::ErrBit(_) => err = true,
                Fault::ShortMetadata(_) => short_metadata = true,
                _ => {}
            }
            self.log.push(format!("ep {endpoint:#04x}: {f:?}"));
        }
        let snapshot = self.streams.get(&endpoint).cloned().expect("stream");
        if snapshot.base.is_empty() {
            let base =
                if snapshot.depth { self.depth_pixels(&snapshot) } else { State::color_pixels(&snapshot) };
            self.streams.get_mut(&endpoint).expect("stream").base = base;
        }
        let clock_start = self.clock_start;
        let st = self.streams.get_mut(&endpoint).expect("stream");
        let p = st.committed.expect("emitting only while committed");
        let n = st.frame;
        st.frame += 1;
        let pts = scheduled.saturating_duration_since(clock_start).as_micros() as u32;
        let header = wire::payload::Header {
            fid: n % 2 == 1,
            err,
            pts_us: pts,
            frame_counter: n,
            exposure_us: 8500,
            frame_interval_us: p.frame_interval / 10,
            width: st.width,
            height: st.height,
            fps: (10_000_000 / p.frame_interval) as u16,
            depth: st.depth,
        };
        let mut out = Vec::with_capacity(256 + st.base.len());
        out.extend(wire::payload::header(&header));
        if short_metadata && st.depth {
            shorten_depth_control(&mut out);
        }
        out.extend(&st.base);
        out.truncate(out.len().saturating_sub(short));
        Ok(out)
    }
}

/// Cuts the Depth Control block of a depth header (12-byte standard header, then Capture Timing
/// 40, Capture Stats 80, Depth Control 60, Configuration 40 bytes) to 48 bytes: its size field
/// and bHeaderLength rewritten, its last 12 bytes removed.
fn shorten_depth_control(header: &mut Vec<u8>) {
    const AT: usize = wire::payload::DEPTH_CONTROL_AT;
    const CUT: usize = 12;
    let size = u32::from_le_bytes([header[AT + 4], header[AT + 5], header[AT + 6], header[AT + 7]]) as usize;
    assert_eq!(size, wire::payload::DEPTH_CONTROL_SIZE, "the simulator's depth header layout");
    header[AT + 4..AT + 8].copy_from_slice(&((size - CUT) as u32).to_le_bytes());
    header.drain(AT + size - CUT..AT + size);
    header[0] -= CUT as u8;
}

/// Wait on `sub` until its oldest transfer is filled or `deadline` passes.
fn wait_filled(
    sim: &SimD435,
    generation: u64,
    endpoint: u8,
    sub: &mut Submitted,
    deadline: Instant,
) -> Result<()> {
    loop {
        if !sub.filled.is_empty() {
            return Ok(());
        }
        let now = Instant::now();
        let wake = {
            let mut s = sim.lock();
            if s.generation != generation {
                return Err(gone());
            }
            s.run_endpoint(endpoint, now, sub)?
        };
        if !sub.filled.is_empty() {
            return Ok(());
        }
        if now >= deadline {
            return Err(timeout_error(endpoint, ""));
        }
        let until = wake.unwrap_or(deadline).min(deadline);
        std::thread::sleep(until.saturating_duration_since(now).max(Duration::from_micros(100)));
    }
}

/// One transfer submitted now, filled by the schedule or timed out: `Transport::bulk_in` on a
/// video endpoint.
pub(super) fn read_once(
    sim: &SimD435,
    generation: u64,
    endpoint: u8,
    buf: &mut [u8],
    timeout: Duration,
) -> Result<usize> {
    let now = Instant::now();
    let mut sub = Submitted { waiting: VecDeque::from([now]), filled: VecDeque::new(), size: buf.len() };
    wait_filled(sim, generation, endpoint, &mut sub, now + timeout)?;
    let payload = sub.filled.pop_front().expect("filled");
    buf[..payload.len()].copy_from_slice(&payload);
    Ok(payload.len())
}

/// A queue of transfers on a simulated video endpoint.
pub(super) struct SimQueue {
    sim: SimD435,
    generation: u64,
    endpoint: u8,
    depth: usize,
    sub: Submitted,
    /// The payload the last `next` returned, given back at the next call.
    held: Option<Vec<u8>>,
    /// Every transfer was cancelled by an error: submit them all at the next call.
    cancelled: bool,
}

impl SimQueue {
    pub(super) fn open(
        sim: SimD435,
        generation: u64,
        endpoint: u8,
        size: usize,
        depth: usize,
    ) -> Result<SimQueue> {
        transport::check_queue(endpoint, size, depth)?;
        {
            let s = sim.lock();
            if s.generation != generation {
                return Err(gone());
            }
            if !s.streams.contains_key(&endpoint) {
                return Err(Error::new(ErrorKind::NotFound, format!("endpoint {endpoint:#04x}")).with_raw(-5));
            }
        }
        let now = Instant::now();
        let sub =
            Submitted { waiting: std::iter::repeat_n(now, depth).collect(), filled: VecDeque::new(), size };
        Ok(SimQueue { sim, generation, endpoint, depth, sub, held: None, cancelled: false })
    }
}

impl BulkInQueue for SimQueue {
    fn next(&mut self, timeout: Duration) -> Result<&[u8]> {
        let now = Instant::now();
        if self.cancelled {
            self.sub.waiting = std::iter::repeat_n(now, self.depth).collect();
            self.cancelled = false;
        } else if self.held.take().is_some() {
            self.sub.waiting.push_back(now);
        }
        match wait_filled(&self.sim, self.generation, self.endpoint, &mut self.sub, now + timeout) {
            Ok(()) => {}
            Err(e) if e.kind() == ErrorKind::Timeout => return Err(e),
            Err(e) => {
                self.sub.waiting.clear();
                self.sub.filled.clear();
                self.cancelled = true;
                return Err(e);
            }
        }
        self.held = self.sub.filled.pop_front();
        Ok(self.held.as_deref().expect("filled"))
    }

    fn in_flight(&self) -> usize {
        if self.cancelled { 0 } else { self.sub.waiting.len() + self.sub.filled.len() }
    }

    fn depth(&self) -> usize {
        self.depth
    }
}
