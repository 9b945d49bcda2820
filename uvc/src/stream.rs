//! Streaming: profile selection from the descriptors, probe/commit, one reader thread per bulk
//! endpoint, frame validation, depth/colour pairing by timestamp, the watchdog and reconnect.
//!
//! Why this shape (`../shared/d435-protocol.md` sections 1.5 and 9):
//! - the D435 sends one whole frame per bulk transfer of 1024 + dwMaxVideoFrameSize bytes;
//!   each endpoint's reader thread keeps [`StreamOptions::transfers`] of them in flight
//!   ([`BulkInQueue`](crate::transport::BulkInQueue); librealsense keeps 2), so the device has
//!   a transfer to fill while the reader hands the last frame on;
//! - a frame the device could not send shows as a jump in the metadata frame counter: it is
//!   reported as [`HealthEvent::FramesLost`], the measurement that says whether more transfers
//!   in flight are needed;
//! - a frame is accepted only when the transfer is exactly header + dwMaxVideoFrameSize bytes
//!   and the ERR bit is clear; anything else is dropped and reported;
//! - watchdog: librealsense clears the endpoint halt when no complete frame arrived for 10 frame
//!   periods ("uvc streamer watchdog triggered"); when that does not bring frames back within
//!   another 10 periods we re-run probe/commit on the interface ("reopen");
//! - a `Disconnected` error (cable, reset, brown-out) stops every reader; the supervisor then
//!   reopens the camera through its [`Connector`] with exponential backoff, re-applies the depth
//!   configuration (advanced-mode tables do not survive a reset) and restarts the streams.
//!
//! Every such event is a [`HealthEvent`] on a channel and a `tracing` record.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::depth_config::DepthConfig;
use crate::descriptors::{Configuration, Guid, Link, TransferType};
use crate::device::{Camera, HwmPipe};
use crate::error::{Error, ErrorKind, Result};
use crate::payload::{self, Metadata};
use crate::pool::{self, FrameBuf, FramePool};
use crate::probe;
use crate::status::StatusPacket;
use crate::transport::{Connector, Transport};

/// Which stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StreamKind {
    /// Z16 depth.
    Depth,
    /// YUYV colour.
    Color,
}

impl StreamKind {
    /// The format GUID of this stream.
    pub fn guid(self) -> Guid {
        match self {
            StreamKind::Depth => Guid::Z16,
            StreamKind::Color => Guid::YUY2,
        }
    }
}

/// A stream configuration chosen from the descriptors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamProfile {
    /// Which stream.
    pub kind: StreamKind,
    /// VideoStreaming interface.
    pub interface: u8,
    /// Bulk IN endpoint.
    pub endpoint: u8,
    /// bFormatIndex.
    pub format_index: u8,
    /// bFrameIndex.
    pub frame_index: u8,
    /// dwFrameInterval, 100 ns.
    pub interval: u32,
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// Bits per pixel.
    pub bits_per_pixel: u8,
    /// Nominal frame rate.
    pub fps: u32,
}

impl StreamProfile {
    /// One frame period.
    pub fn period(&self) -> Duration {
        Duration::from_nanos(u64::from(self.interval) * 100)
    }

    /// Pixel bytes of a frame.
    pub fn frame_bytes(&self) -> usize {
        usize::from(self.width) * usize::from(self.height) * usize::from(self.bits_per_pixel) / 8
    }
}

/// Find `kind` at `width` x `height` and `fps` in the descriptors.
pub fn select_profile(
    config: &Configuration,
    link: Link,
    kind: StreamKind,
    width: u16,
    height: u16,
    fps: u32,
) -> Result<StreamProfile> {
    let guid = kind.guid();
    let (iface, vs, format) =
        config.video_streams().find_map(|(i, vs)| vs.format(&guid).map(|f| (i, vs, f))).ok_or_else(|| {
            Error::new(ErrorKind::NotFound, format!("no {kind:?} format ({guid}) in the descriptors"))
        })?;
    let Some(frame) = format.frame(width, height) else {
        let mut msg = format!("{kind:?} {width}x{height} not offered");
        if link == Link::Usb2 {
            msg.push_str(": ");
            msg.push_str(link.describe());
        }
        return Err(Error::new(ErrorKind::Unsupported, msg));
    };
    let interval = frame.interval_for_fps(fps).ok_or_else(|| {
        Error::new(
            ErrorKind::Unsupported,
            format!("{kind:?} {width}x{height} at {fps} fps not offered (rates: {:?})", frame.fps_list()),
        )
    })?;
    Ok(StreamProfile {
        kind,
        interface: iface.number(),
        endpoint: vs.header.endpoint_address,
        format_index: format.index,
        frame_index: frame.index,
        interval,
        width,
        height,
        bits_per_pixel: format.bits_per_pixel,
        fps,
    })
}

/// A validated frame handed to the consumer.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoFrame {
    /// Which stream.
    pub kind: StreamKind,
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// Device timestamp (payload PTS), µs.
    pub pts_us: u32,
    /// Metadata (frame counter, exposure, ...).
    pub metadata: Metadata,
    /// Pixels (Z16 little-endian, or YUYV), on loan from the stream's [`FramePool`]: drop the
    /// frame to give the buffer back.
    pub data: FrameBuf,
    /// Host arrival time.
    pub arrived: Instant,
}

/// What happened on the streams, for the health log.
#[derive(Debug, Clone, PartialEq)]
pub enum HealthEvent {
    /// Streaming started (or restarted) with this profile.
    Started(StreamProfile),
    /// A transfer was not a usable frame.
    FrameDropped {
        /// Which stream (depth or colour).
        kind: StreamKind,
        /// What went wrong, in words.
        reason: String,
    },
    /// Frames whose metadata had a block shorter than its known layout (firmware changed the
    /// block sizes): the frames are kept with those fields unset. Reported at the first such
    /// frame of a stream and then every [`SHORT_METADATA_REPORT_EVERY`] frames.
    MetadataShort {
        /// Which stream (depth or colour).
        kind: StreamKind,
        /// Such frames since the stream started.
        frames: u64,
    },
    /// The metadata frame counter jumped: frames the device could not send (no transfer in
    /// flight in time, or the camera dropped them).
    FramesLost {
        /// Which stream (depth or colour).
        kind: StreamKind,
        /// Frames missing between the last two received.
        count: u32,
    },
    /// The endpoint stalled and its halt was cleared.
    Stall {
        /// Which stream (depth or colour).
        kind: StreamKind,
    },
    /// No frame in 10 periods: halt cleared.
    WatchdogClearHalt {
        /// Which stream (depth or colour).
        kind: StreamKind,
        /// The endpoint address.
        endpoint: u8,
    },
    /// Still no frame after clearing the halt: probe/commit again.
    WatchdogReopen {
        /// Which stream (depth or colour).
        kind: StreamKind,
    },
    /// The camera is gone.
    Disconnected {
        /// The error that told.
        error: String,
    },
    /// Trying to reopen after `delay`.
    Reconnecting {
        /// Attempt number, from 1.
        attempt: u32,
        /// Wait before this attempt.
        delay: Duration,
    },
    /// Streams are back.
    Reconnected {
        /// Attempts it took.
        attempts: u32,
    },
    /// Projector and ASIC temperatures, read every [`StreamOptions::temperature_period`].
    Temperatures(crate::xu::Temperatures),
    /// A status packet from the VideoControl interrupt endpoint.
    Status(StatusPacket),
    /// Something on the interrupt endpoint that is not a status packet.
    StatusMalformed {
        /// What the parser said.
        error: String,
    },
}

/// Knobs of the streamer.
#[derive(Debug, Clone)]
pub struct StreamOptions {
    /// Frames queued for the consumer before new ones are dropped.
    pub queue: usize,
    /// Bulk transfers kept in flight per stream (1 to
    /// [`MAX_IN_FLIGHT`](crate::transport::MAX_IN_FLIGHT); librealsense: 2).
    pub transfers: usize,
    /// Frame periods without a frame before the watchdog acts (librealsense: 10).
    pub watchdog_periods: u32,
    /// First reconnect delay; doubles up to `backoff_max`.
    pub backoff_start: Duration,
    /// Longest reconnect delay.
    pub backoff_max: Duration,
    /// Give up reconnecting after this many attempts (`None`: never).
    pub max_reconnects: Option<u32>,
    /// HWM pipe for re-configuration after a reconnect.
    pub pipe: HwmPipe,
    /// How often the supervisor reads the temperatures (XU control 0x09, valid only while
    /// streaming); `None`: never.
    pub temperature_period: Option<Duration>,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions {
            queue: 8,
            transfers: 2,
            watchdog_periods: 10,
            backoff_start: Duration::from_millis(50),
            backoff_max: Duration::from_secs(2),
            max_reconnects: None,
            pipe: HwmPipe::Xu,
            temperature_period: Some(Duration::from_secs(2)),
        }
    }
}

/// Buffer margin over dwMaxVideoFrameSize for the payload header (librealsense: 1024).
pub const HEADER_MARGIN: usize = 1024;

/// What a reader thread sends the supervisor when it ends.
type ReaderDone = (StreamProfile, ReaderExit);

enum ReaderExit {
    Stopped,
    Reopen,
    Disconnected(Error),
}

struct Shared {
    frames: SyncSender<VideoFrame>,
    health: mpsc::Sender<HealthEvent>,
    stop: AtomicBool,
    options: StreamOptions,
}

impl Shared {
    fn report(&self, e: HealthEvent) {
        log_event(&e);
        let _ = self.health.send(e);
    }
}

/// How each health event is logged.
fn log_event(e: &HealthEvent) {
    {
        match e {
            HealthEvent::FrameDropped { kind, reason } => tracing::warn!(?kind, reason, "frame dropped"),
            HealthEvent::FramesLost { kind, count } => {
                tracing::warn!(?kind, count, "frames lost before the host (frame counter jumped)")
            }
            HealthEvent::MetadataShort { kind, frames } => tracing::warn!(
                ?kind,
                frames,
                "frames kept with a metadata block shorter than its known layout (those fields unset)"
            ),
            HealthEvent::Disconnected { error } => tracing::error!(error, "camera disconnected"),
            HealthEvent::Status(p) => tracing::info!(status = %p, "camera status packet"),
            HealthEvent::StatusMalformed { error } => tracing::warn!(error, "malformed camera status packet"),
            HealthEvent::Temperatures(t) => {
                tracing::debug!(projector_c = ?t.projector_c, asic_c = ?t.asic_c, "camera temperatures")
            }
            other => tracing::info!(event = ?other, "stream health"),
        }
    }
}

/// Start one stream: probe/commit, then clear the halt before the first read (librealsense
/// `uvc-streamer.cpp` start sequence). Returns the committed frame size.
pub fn start_stream(t: &dyn Transport, bcd_uvc: u16, p: &StreamProfile) -> Result<usize> {
    let committed = probe::negotiate(t, p.interface, bcd_uvc, p.format_index, p.frame_index, p.interval)?;
    let size = committed.max_video_frame_size as usize;
    if size != p.frame_bytes() {
        tracing::warn!(
            device = size,
            descriptor = p.frame_bytes(),
            "dwMaxVideoFrameSize differs from width*height*bpp"
        );
    }
    t.clear_halt(p.endpoint)?;
    Ok(size)
}

/// [`HealthEvent::MetadataShort`] is reported at the first frame with a short metadata block
/// and then once per this many (a firmware that shortens a block does so on every frame).
pub const SHORT_METADATA_REPORT_EVERY: u64 = 1000;

/// Frames missing between two frame counters (0 when `now` follows `last`; a counter that went
/// back, as after a reopen, is no loss).
pub fn counter_gap(last: u32, now: u32) -> u32 {
    let d = now.wrapping_sub(last);
    if d == 0 || d > u32::MAX / 2 { 0 } else { d - 1 }
}

fn reader(t: Arc<dyn Transport>, p: StreamProfile, frame_size: usize, shared: Arc<Shared>) -> ReaderExit {
    let mut queue = match t.bulk_in_queue(p.endpoint, HEADER_MARGIN + frame_size, shared.options.transfers) {
        Ok(q) => q,
        Err(e) if e.kind() == ErrorKind::Disconnected => return ReaderExit::Disconnected(e),
        Err(e) => {
            shared.report(HealthEvent::FrameDropped { kind: p.kind, reason: format!("no bulk queue: {e}") });
            // Not at full speed: the supervisor reopens the stream after this.
            std::thread::sleep(p.period() * shared.options.watchdog_periods);
            return ReaderExit::Reopen;
        }
    };
    // queue + 2: a full consumer queue, the frame the consumer is working on, and one being filled.
    let frames = FramePool::new((shared.options.queue + 2).max(pool::DEFAULT_BUFFERS), frame_size);
    let period = p.period();
    let read_timeout = (period * 2).max(Duration::from_millis(20));
    let watchdog = period * shared.options.watchdog_periods;
    let mut last_frame = Instant::now();
    let mut last_counter: Option<u32> = None;
    let mut short_metadata = 0u64;
    let mut halt_cleared = false;
    while !shared.stop.load(Ordering::Relaxed) {
        match queue.next(read_timeout) {
            Ok(bytes) => match payload::validate(bytes, frame_size) {
                Ok(pl) => {
                    last_frame = Instant::now();
                    halt_cleared = false;
                    if pl.metadata.short_blocks > 0 {
                        short_metadata += 1;
                        if short_metadata % SHORT_METADATA_REPORT_EVERY == 1 {
                            shared
                                .report(HealthEvent::MetadataShort { kind: p.kind, frames: short_metadata });
                        }
                    }
                    if let Some(c) = pl.metadata.frame_counter {
                        let lost = last_counter.map_or(0, |l| counter_gap(l, c));
                        if lost > 0 {
                            shared.report(HealthEvent::FramesLost { kind: p.kind, count: lost });
                        }
                        last_counter = Some(c);
                    }
                    let Some(data) = frames.fill(pl.pixels) else {
                        let reason = format!("all {} frame buffers held by the consumer", frames.in_use());
                        shared.report(HealthEvent::FrameDropped { kind: p.kind, reason });
                        continue;
                    };
                    let f = VideoFrame {
                        kind: p.kind,
                        width: p.width,
                        height: p.height,
                        pts_us: pl.header.pts.unwrap_or(0),
                        metadata: pl.metadata,
                        data,
                        arrived: last_frame,
                    };
                    match shared.frames.try_send(f) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => shared.report(HealthEvent::FrameDropped {
                            kind: p.kind,
                            reason: "consumer queue full".into(),
                        }),
                        Err(TrySendError::Disconnected(_)) => return ReaderExit::Stopped,
                    }
                }
                Err(e) => shared.report(HealthEvent::FrameDropped { kind: p.kind, reason: e.to_string() }),
            },
            Err(e) => match e.kind() {
                ErrorKind::Timeout => {}
                ErrorKind::Stall => {
                    // The queue cancelled its transfers; they are submitted again at the next
                    // call, after the halt is cleared.
                    shared.report(HealthEvent::Stall { kind: p.kind });
                    if let Err(e) = t.clear_halt(p.endpoint)
                        && e.kind() == ErrorKind::Disconnected
                    {
                        return ReaderExit::Disconnected(e);
                    }
                }
                ErrorKind::Disconnected => return ReaderExit::Disconnected(e),
                _ => shared.report(HealthEvent::FrameDropped { kind: p.kind, reason: e.to_string() }),
            },
        }
        if last_frame.elapsed() >= watchdog {
            if halt_cleared {
                shared.report(HealthEvent::WatchdogReopen { kind: p.kind });
                return ReaderExit::Reopen;
            }
            shared.report(HealthEvent::WatchdogClearHalt { kind: p.kind, endpoint: p.endpoint });
            if let Err(e) = t.clear_halt(p.endpoint)
                && e.kind() == ErrorKind::Disconnected
            {
                return ReaderExit::Disconnected(e);
            }
            halt_cleared = true;
            last_frame = Instant::now();
        }
    }
    // Stop: librealsense cancels its requests and then clears the halt once more, which leaves
    // the endpoint clean for the next start.
    drop(queue);
    if let Err(e) = t.clear_halt(p.endpoint) {
        tracing::debug!(error = %e, "clear halt at stop");
    }
    ReaderExit::Stopped
}

/// The VideoControl interrupt (status) endpoint, if the descriptors have one.
pub fn status_endpoint(config: &Configuration) -> Option<u8> {
    config.video_controls().find_map(|(i, _)| i.endpoint(TransferType::Interrupt, true)).map(|e| e.address)
}

/// Keeps one interrupt IN transfer pending on the status endpoint, as librealsense does to
/// keep the UVC function powered, and reports each packet. Ends at stop, or when the camera
/// is gone (the stream readers report that).
fn status_reader(t: Arc<dyn Transport>, endpoint: u8, shared: Arc<Shared>) {
    read_status(&*t, endpoint, &shared.stop, &|e| shared.report(e));
}

/// The loop of [`status_reader`]: one request pending at a time until `stop`.
fn read_status(t: &dyn Transport, endpoint: u8, stop: &AtomicBool, report: &dyn Fn(HealthEvent)) {
    // librealsense's request size; the endpoint's packets are at most 64 bytes.
    let mut buf = vec![0u8; 1024];
    while !stop.load(Ordering::Relaxed) {
        match t.interrupt_in(endpoint, &mut buf, Duration::from_millis(100)) {
            Ok(n) => match StatusPacket::parse(&buf[..n]) {
                Ok(p) => report(HealthEvent::Status(p)),
                Err(e) => report(HealthEvent::StatusMalformed { error: e.to_string() }),
            },
            Err(e) => match e.kind() {
                ErrorKind::Timeout => {}
                ErrorKind::Disconnected => return,
                ErrorKind::Stall => {
                    if t.clear_halt(endpoint).is_err_and(|e| e.kind() == ErrorKind::Disconnected) {
                        return;
                    }
                }
                _ => {
                    tracing::warn!(error = %e, "reading the camera's status endpoint");
                    std::thread::sleep(Duration::from_millis(100));
                }
            },
        }
    }
}

fn spawn_status_reader(camera: &Camera, shared: &Arc<Shared>) -> Result<Option<JoinHandle<()>>> {
    let Some(endpoint) = status_endpoint(&camera.config) else { return Ok(None) };
    let (t, sh) = (camera.transport(), shared.clone());
    std::thread::Builder::new()
        .name("uvc-status".into())
        .spawn(move || status_reader(t, endpoint, sh))
        .map(Some)
        .map_err(|e| Error::new(ErrorKind::Io, format!("spawn status reader: {e}")))
}

/// A camera powered up as librealsense's `invoke_powered` does around every command outside
/// streaming: an interrupt request pending on the status endpoint for as long as this lives
/// (`shared/d435-protocol.md` 1.4). Status packets that arrive are logged.
pub struct Powered {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Powered {
    /// Starts the status request on `camera`'s interrupt endpoint (none: nothing to keep
    /// pending, as on a USB 2 descriptor set without one). Returns once the reader runs.
    pub fn up(camera: &Camera) -> Result<Powered> {
        let stop = Arc::new(AtomicBool::new(false));
        let Some(endpoint) = status_endpoint(&camera.config) else {
            return Ok(Powered { stop, thread: None });
        };
        let (t, st) = (camera.transport(), stop.clone());
        let (ready_tx, ready_rx) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("uvc-powered".into())
            .spawn(move || {
                let _ = ready_tx.send(());
                read_status(&*t, endpoint, &st, &|e| log_event(&e));
            })
            .map_err(|e| Error::new(ErrorKind::Io, format!("spawn status reader: {e}")))?;
        let _ = ready_rx.recv();
        // The reader is about to submit its first request: give it the moment to do so before
        // the first command goes out.
        std::thread::sleep(Duration::from_millis(5));
        Ok(Powered { stop, thread: Some(thread) })
    }
}

impl Drop for Powered {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The status readers of one streamer's cameras (one per reconnect). Dropped when the
/// supervisor ends: streaming is over then, so it stops everything and waits.
struct StatusThreads {
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl Drop for StatusThreads {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Requested stream: kind, size, rate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamRequest {
    /// Which stream (depth or colour).
    pub kind: StreamKind,
    /// Width in pixels.
    pub width: u16,
    /// Height in pixels.
    pub height: u16,
    /// Frames per second.
    pub fps: u32,
}

/// Running streams of one camera, with their supervisor.
pub struct Streamer {
    /// Validated frames, depth and colour interleaved.
    pub frames: Receiver<VideoFrame>,
    /// Health events.
    pub health: Receiver<HealthEvent>,
    shared: Arc<Shared>,
    supervisor: Option<JoinHandle<Result<()>>>,
}

fn launch(
    camera: &Camera,
    requests: &[StreamRequest],
    shared: &Arc<Shared>,
    exits: &mpsc::Sender<(StreamProfile, ReaderExit)>,
) -> Result<Vec<StreamProfile>> {
    let mut out = Vec::new();
    for r in requests {
        let p = select_profile(&camera.config, camera.link, r.kind, r.width, r.height, r.fps)?;
        spawn_reader(camera, p, shared, exits)?;
        out.push(p);
    }
    Ok(out)
}

fn spawn_reader(
    camera: &Camera,
    p: StreamProfile,
    shared: &Arc<Shared>,
    exits: &mpsc::Sender<(StreamProfile, ReaderExit)>,
) -> Result<()> {
    let t = camera.transport();
    let size = start_stream(&*t, camera.bcd_uvc_for(p.interface), &p)?;
    shared.report(HealthEvent::Started(p));
    let (sh, tx) = (shared.clone(), exits.clone());
    std::thread::Builder::new()
        .name(format!("uvc-{:?}", p.kind).to_lowercase())
        .spawn(move || {
            let exit = reader(t, p, size, sh);
            let _ = tx.send((p, exit));
        })
        .map_err(|e| Error::new(ErrorKind::Io, format!("spawn reader thread: {e}")))?;
    Ok(())
}

impl Streamer {
    /// Start `requests` on `camera`. `connector` reopens the camera after a disconnect;
    /// `depth` is re-applied after every reconnect.
    pub fn start(
        camera: Camera,
        connector: Arc<dyn Connector>,
        requests: Vec<StreamRequest>,
        depth: Option<DepthConfig>,
        options: StreamOptions,
    ) -> Result<Streamer> {
        if !(1..=crate::transport::MAX_IN_FLIGHT).contains(&options.transfers) {
            return Err(Error::new(
                ErrorKind::InvalidArgument,
                format!(
                    "{} bulk transfers in flight per stream: 1 to {} allowed",
                    options.transfers,
                    crate::transport::MAX_IN_FLIGHT
                ),
            ));
        }
        let (ftx, frames) = mpsc::sync_channel(options.queue);
        let (htx, health) = mpsc::channel();
        let shared = Arc::new(Shared { frames: ftx, health: htx, stop: AtomicBool::new(false), options });
        let (etx, erx) = mpsc::channel();
        if let Err(e) = launch(&camera, &requests, &shared, &etx) {
            // Readers already started for earlier requests see the flag and exit.
            shared.stop.store(true, Ordering::Relaxed);
            return Err(e);
        }
        let mut status = StatusThreads { shared: shared.clone(), threads: Vec::new() };
        match spawn_status_reader(&camera, &shared) {
            Ok(t) => status.threads.extend(t),
            Err(e) => {
                shared.stop.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
        let sh = shared.clone();
        let supervisor = std::thread::Builder::new()
            .name("uvc-supervisor".into())
            .spawn(move || supervise(camera, connector, requests, depth, sh, (etx, erx), status))
            .map_err(|e| Error::new(ErrorKind::Io, format!("spawn supervisor: {e}")))?;
        Ok(Streamer { frames, health, shared, supervisor: Some(supervisor) })
    }

    /// Stop the readers and the supervisor; returns the supervisor's result.
    pub fn stop(mut self) -> Result<()> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<()> {
        self.shared.stop.store(true, Ordering::Relaxed);
        match self.supervisor.take() {
            Some(h) => {
                h.join().unwrap_or_else(|_| Err(Error::new(ErrorKind::Io, "stream supervisor panicked")))
            }
            None => Ok(()),
        }
    }
}

impl Drop for Streamer {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

fn supervise(
    camera: Camera,
    connector: Arc<dyn Connector>,
    requests: Vec<StreamRequest>,
    depth: Option<DepthConfig>,
    shared: Arc<Shared>,
    (etx, erx): (mpsc::Sender<ReaderDone>, Receiver<ReaderDone>),
    status: StatusThreads,
) -> Result<()> {
    let mut camera = Some(camera);
    // Declared after the camera, so dropped before it: the status readers are stopped and
    // joined while the interface they read is still claimed (the camera's drop releases it).
    let mut status = status;
    let mut running = requests.len();
    let stop_all = |shared: &Shared| shared.stop.load(Ordering::Relaxed);
    let mut last_temperature: Option<Instant> = None;
    loop {
        let (p, exit) = match erx.recv_timeout(Duration::from_millis(50)) {
            Ok(x) => x,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if stop_all(&shared) && running == 0 {
                    return Ok(());
                }
                if let (Some(period), Some(cam)) = (shared.options.temperature_period, &camera)
                    && running > 0
                    && last_temperature.is_none_or(|t| t.elapsed() >= period)
                {
                    last_temperature = Some(Instant::now());
                    // A failed read is not a stream fault: the readers see a disconnect first.
                    match cam.xu().temperatures() {
                        Ok(t) => shared.report(HealthEvent::Temperatures(t)),
                        Err(e) => tracing::debug!(error = %e, "reading the camera temperatures failed"),
                    }
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
        };
        running -= 1;
        match exit {
            ReaderExit::Stopped => {
                if stop_all(&shared) && running == 0 {
                    return Ok(());
                }
            }
            ReaderExit::Reopen => {
                let cam = camera.as_ref().expect("camera present while streaming");
                match spawn_reader(cam, p, &shared, &etx) {
                    Ok(()) => running += 1,
                    Err(e) if e.kind() == ErrorKind::Disconnected => {
                        shared.report(HealthEvent::Disconnected { error: e.to_string() });
                    }
                    Err(e) => return Err(e.within("watchdog reopen")),
                }
                if running == 0 {
                    // Only reachable after a disconnect during reopen: fall into reconnect.
                    camera = None;
                }
            }
            ReaderExit::Disconnected(e) => {
                shared.report(HealthEvent::Disconnected { error: e.to_string() });
                camera = None;
            }
        }
        if camera.is_none() && running == 0 {
            if stop_all(&shared) {
                return Ok(());
            }
            let cam = reconnect(&*connector, &depth, &shared)?;
            running = launch(&cam, &requests, &shared, &etx)?.len();
            status.threads.extend(spawn_status_reader(&cam, &shared)?);
            camera = Some(cam);
        }
    }
}

fn reconnect(connector: &dyn Connector, depth: &Option<DepthConfig>, shared: &Shared) -> Result<Camera> {
    let o = &shared.options;
    let mut delay = o.backoff_start;
    let mut attempt = 0;
    loop {
        attempt += 1;
        if o.max_reconnects.is_some_and(|m| attempt > m) || shared.stop.load(Ordering::Relaxed) {
            return Err(Error::new(
                ErrorKind::Disconnected,
                format!("camera did not come back after {} attempts", attempt - 1),
            ));
        }
        shared.report(HealthEvent::Reconnecting { attempt, delay });
        std::thread::sleep(delay);
        delay = (delay * 2).min(o.backoff_max);
        let cam = match connector.open().and_then(|t| Camera::open(t, o.pipe)) {
            Ok(c) => c,
            Err(e) => {
                tracing::debug!(attempt, error = %e, "reconnect attempt failed");
                continue;
            }
        };
        let powered = Powered::up(&cam);
        if let Some(cfg) = depth
            && let Err(e) = cam.configure(cfg)
        {
            tracing::warn!(error = %e, "re-applying the depth configuration failed");
            continue;
        }
        drop(powered);
        shared.report(HealthEvent::Reconnected { attempts: attempt });
        return Ok(cam);
    }
}

/// Pairs depth and colour frames whose timestamps are within `tolerance_us` (PTS is a u32 µs
/// device counter that wraps every ~71.6 minutes, so differences are taken modulo 2^32).
pub struct Pairer {
    tolerance_us: u32,
    depth: Vec<VideoFrame>,
    color: Vec<VideoFrame>,
    /// Frames discarded unmatched.
    pub discarded: u64,
}

/// Signed difference `a - b` of two wrapping u32 µs timestamps.
pub fn ts_diff(a: u32, b: u32) -> i64 {
    i64::from(a.wrapping_sub(b) as i32)
}

impl Pairer {
    /// Frames kept per stream while waiting for a partner.
    pub const KEEP: usize = 4;

    /// A pairer. The first frame of the other stream within `tolerance_us` is taken: half the
    /// faster stream's period makes that the nearest one when the rates differ.
    pub fn new(tolerance_us: u32) -> Self {
        Pairer { tolerance_us, depth: Vec::new(), color: Vec::new(), discarded: 0 }
    }

    /// Add a frame; returns a (depth, colour) pair when one completes.
    pub fn push(&mut self, f: VideoFrame) -> Option<(VideoFrame, VideoFrame)> {
        let (mine, other) = match f.kind {
            StreamKind::Depth => (&mut self.depth, &mut self.color),
            StreamKind::Color => (&mut self.color, &mut self.depth),
        };
        let best = other
            .iter()
            .enumerate()
            .map(|(i, o)| (i, ts_diff(f.pts_us, o.pts_us).abs()))
            .min_by_key(|&(_, d)| d);
        if let Some((i, d)) = best
            && d <= i64::from(self.tolerance_us)
        {
            let partner = other.remove(i);
            // Older frames of the other stream can no longer pair with anything newer.
            let before = other.len();
            other.retain(|o| ts_diff(o.pts_us, partner.pts_us) > 0);
            self.discarded += (before - other.len()) as u64;
            return Some(match f.kind {
                StreamKind::Depth => (f, partner),
                StreamKind::Color => (partner, f),
            });
        }
        mine.push(f);
        if mine.len() > Self::KEEP {
            mine.remove(0);
            self.discarded += 1;
        }
        None
    }
}
