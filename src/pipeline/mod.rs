//! The real-time pipeline: a frame source, a chain of stages each on its own thread, and a
//! sink, joined by bounded lock-free channels (crossbeam) carrying frame slots from a
//! preallocated pool.
//!
//! Rules the design keeps, and why:
//! - **No allocation per frame in steady state.** Slots (the frame and every working buffer)
//!   are allocated once, travel through the stages and come back to the pool through a return
//!   channel. Stages write into the slot's buffers. `tests/pipeline_alloc.rs` counts
//!   allocations around steady-state frames to hold this.
//! - **Latency never builds up.** When a stage is behind, the stage feeding it does not wait:
//!   it takes the oldest frame out of the full queue, returns it to the pool, counts it as a
//!   drop for that link and queues the new one. A controller wants the newest mask.
//! - **Deterministic.** Stages see frames in source order (one thread per stage), so the same
//!   capture gives byte-identical masks on every run, whatever the timing; only which frames
//!   are dropped depends on timing, and replay with `lossless` never drops.
//! - **Stages replaced between two frames.** [`Pipeline::replace_stages`] hands each stage
//!   thread its new stages with the first sequence number they take: a frame goes through the
//!   old stages only or the new ones only, never a mix (the daemon's SIGHUP bundle swap).
//! - **Telemetry without locks per frame.** Counters are atomics; each stage thread records its
//!   latencies in its own histogram and publishes a copy once per health interval.

pub mod stats;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::{
    Receiver, RecvTimeoutError, SendTimeoutError, Sender, TrySendError, bounded, unbounded,
};
use thiserror::Error;

use crate::frame::{Frame, StreamDescription};
use crate::source::{FrameSource, SourceError};
pub use stats::{LatencyRecorder, LatencySummary, PipelineStats, StageStats};

/// What a slot carries besides the frame: the products its stages make, each owned by the
/// layer that makes it (the daemon's are `stages::FrameProducts`). The pipeline only makes
/// them, resets them when a new frame arrives and turns them into the fail-safe when a stage
/// fails; what each stage reads and writes of them is in that stage's signature.
pub trait Products: Send + 'static {
    /// Products with every buffer sized for frames of `desc`, so the first frames do not
    /// allocate either.
    fn for_stream(desc: &StreamDescription) -> Self;
    /// Forgets what belonged to the previous frame, once a new one is in the slot.
    fn begin_frame(&mut self);
    /// Makes this frame's result the fail-safe for frames of `pixels` colour pixels: what goes
    /// out when a stage failed and brickseg cannot tell (all brick, flagged degraded).
    fn fail_safe(&mut self, pixels: usize);
}

/// One frame in flight: the frame, where it stands in the stream, and the products `P` the
/// stages write.
#[derive(Debug)]
pub struct Slot<P> {
    /// The pipeline's own sequence number (counts every frame the source delivered).
    pub sequence: u64,
    /// When the source delivered the frame.
    pub arrived: Option<Instant>,
    /// The frame as the source delivered it; the stages only read it.
    pub frame: Frame,
    /// The stage that failed on this frame: the frame skipped the stages after it and its
    /// products are the fail-safe ([`Products::fail_safe`]).
    pub failed_stage: Option<&'static str>,
    /// What the stages made of the frame.
    pub products: P,
}

impl<P: Products> Slot<P> {
    /// A slot with the frame's and the products' buffers sized for `desc`.
    pub fn for_stream(desc: &StreamDescription) -> Slot<P> {
        Slot {
            sequence: 0,
            arrived: None,
            frame: Frame {
                depth: Vec::with_capacity(desc.depth.pixels()),
                color: Vec::with_capacity(desc.color.frame_bytes()),
                mask: Some(Vec::with_capacity(desc.color.pixels())),
                metadata: Some(Vec::with_capacity(1024)),
                ..Frame::default()
            },
            failed_stage: None,
            products: P::for_stream(desc),
        }
    }

    /// Resets what belongs to the previous frame once a new one is in `frame`: the pipeline's
    /// source thread and `segment::Segmenter` both call it, so the stages see the same slot.
    pub fn begin_frame(&mut self, sequence: u64) {
        self.sequence = sequence;
        self.failed_stage = None;
        self.products.begin_frame();
    }
}

/// Why a stage could not process a frame.
#[derive(Debug, Error)]
#[error("{stage}: {message}")]
pub struct StageError {
    pub stage: &'static str,
    pub message: String,
}

/// One step of the pipeline. Lifecycle: built from config, `process` per frame on the
/// stage's own thread, dropped at stop.
pub trait Stage<P>: Send {
    /// A short name for logs and statistics.
    fn name(&self) -> &'static str;
    /// Processes one frame in place. On an error the frame skips the later stages and goes
    /// out as the fail-safe (counted, logged at a limited rate); the pipeline goes on with the
    /// next.
    fn process(&mut self, slot: &mut Slot<P>) -> Result<(), StageError>;
}

/// Where finished frames go (the result server, a recorder, a test's collector).
pub trait Sink<P>: Send {
    /// Takes one finished frame; the slot goes back to the pool when it returns.
    fn consume(&mut self, slot: &Slot<P>);
}

/// Pipeline sizing, from the `[pipeline]` config section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PipelineConfig {
    /// Capacity of each queue between stages. 1-2 keeps latency at a frame or two.
    pub queue_capacity: usize,
    /// Never drop: a full queue makes its producer wait (offline replay, tests). The daemon
    /// on the robot runs with `false`.
    pub lossless: bool,
    /// Threads the stages run on (besides the source and the sink threads); 0 = one per stage.
    /// Fewer threads than stages group neighbouring stages ([`group_sizes`]): a frame then
    /// crosses fewer queues, and on a computer with fewer cores than stages the threads do
    /// not compete for them.
    pub workers: usize,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig { queue_capacity: 2, lossless: false, workers: 0 }
    }
}

/// How many neighbouring stages each of `workers` threads runs (0 or more than `stages`: one
/// each). The first threads get the fewer stages: the first stage (preprocessing) is the
/// heaviest. E.g. 3 stages on 2 threads: [1, 2]; 4 on 2: [2, 2]; 4 on 3: [1, 1, 2].
pub fn group_sizes(stages: usize, workers: usize) -> Vec<usize> {
    let t = if workers == 0 || workers > stages { stages } else { workers };
    if t == 0 {
        return Vec::new();
    }
    let (base, extra) = (stages / t, stages % t);
    (0..t).map(|g| base + usize::from(g >= t - extra)).collect()
}

/// A stage's failures are logged on the first and then every this many.
const ERROR_LOG_EVERY: u64 = 1000;

/// How often blocked threads look at the stop flag.
const POLL: std::time::Duration = std::time::Duration::from_millis(20);

/// New stages for one stage thread, from one frame on (`None` keeps the running stage).
struct Swap<P> {
    from_sequence: u64,
    stages: Vec<Option<Box<dyn Stage<P>>>>,
}

/// Why [`Pipeline::replace_stages`] refused a replacement.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum ReplaceError {
    #[error("the replacement has {got} stages, the pipeline runs {running}")]
    Count { got: usize, running: usize },
    #[error("stage {index} is {running}, the replacement for it is {got}")]
    Name { index: usize, running: &'static str, got: &'static str },
    #[error("the pipeline has stopped")]
    Stopped,
}

/// A running pipeline.
pub struct Pipeline<P> {
    /// Per stage thread: how many stages it runs, and where its replacements go.
    swaps: Vec<(usize, Sender<Swap<P>>)>,
    /// A receiver of every queue (into each stage, then into the sink), to read their depths.
    queues: Vec<Receiver<Box<Slot<P>>>>,
    stop: Arc<AtomicBool>,
    /// Stops the source only: the frames already in go on to the sink ([`Pipeline::drain`]).
    source_stop: Arc<AtomicBool>,
    stats: Arc<PipelineStats>,
    threads: Vec<JoinHandle<()>>,
    source_thread: Option<JoinHandle<Result<(), SourceError>>>,
}

impl<P: Products> Pipeline<P> {
    /// Starts the source, one thread per stage and the sink. Returns at once.
    pub fn start(
        mut source: Box<dyn FrameSource>,
        stages: Vec<Box<dyn Stage<P>>>,
        mut sink: Box<dyn Sink<P>>,
        config: PipelineConfig,
    ) -> Result<Pipeline<P>, SourceError> {
        let desc = source.description().clone();
        let pixels = desc.color.pixels();
        let cap = config.queue_capacity.max(1);
        let sizes = group_sizes(stages.len(), config.workers);
        // Enough slots that the source always finds one: every queue full, every stage thread
        // and the sink holding one, and one being filled.
        let pool_size = cap * (sizes.len() + 1) + sizes.len() + 2;
        let (free_tx, free_rx) = bounded::<Box<Slot<P>>>(pool_size);
        for _ in 0..pool_size {
            free_tx.send(Box::new(Slot::<P>::for_stream(&desc))).expect("pool has room");
        }
        let names: Vec<&'static str> = stages.iter().map(|s| s.name()).collect();
        let stats = Arc::new(PipelineStats::new(&names, pool_size));
        let stop = Arc::new(AtomicBool::new(false));
        let mut links = Vec::new();
        for _ in 0..=sizes.len() {
            links.push(bounded::<Box<Slot<P>>>(cap));
        }
        let mut threads = Vec::new();
        let mut swaps = Vec::new();
        source.start()?;
        let mut stages = stages.into_iter();
        let mut first = 0;
        for (g, &size) in sizes.iter().enumerate() {
            let mut group: Vec<Box<dyn Stage<P>>> = stages.by_ref().take(size).collect();
            let input = links[g].1.clone();
            let (out_tx, out_rx) = (links[g + 1].0.clone(), links[g + 1].1.clone());
            let (free_tx, stats, stop) = (free_tx.clone(), stats.clone(), stop.clone());
            let (swap_tx, swap_rx) = unbounded::<Swap<P>>();
            swaps.push((size, swap_tx));
            let thread_name = group.iter().map(|s| s.name()).collect::<Vec<_>>().join("+");
            let handle = std::thread::Builder::new()
                .name(format!("stage-{thread_name}"))
                .spawn(move || {
                    let st = &stats.stages[first..first + size];
                    let mut busy: Vec<LatencyRecorder> = st.iter().map(|s| LatencyRecorder::new(&s.busy)).collect();
                    let mut pending: std::collections::VecDeque<Swap<P>> = std::collections::VecDeque::new();
                    while let Some(mut slot) = recv(&input, &stop) {
                        pending.extend(swap_rx.try_iter());
                        while pending.front().is_some_and(|s| s.from_sequence <= slot.sequence) {
                            let swap = pending.pop_front().expect("looked at");
                            for (old, new) in group.iter_mut().zip(swap.stages) {
                                if let Some(new) = new {
                                    // The old stage is dropped here, on its own thread.
                                    *old = new;
                                }
                            }
                        }
                        for (k, stage) in group.iter_mut().enumerate() {
                            if slot.failed_stage.is_some() {
                                break;
                            }
                            let t0 = Instant::now();
                            let result = stage.process(&mut slot);
                            busy[k].record(t0.elapsed());
                            st[k].processed.fetch_add(1, Ordering::Relaxed);
                            if let Err(err) = result {
                                let n = st[k].errors.fetch_add(1, Ordering::Relaxed) + 1;
                                if n == 1 || n.is_multiple_of(ERROR_LOG_EVERY) {
                                    tracing::warn!(
                                        stage = stage.name(),
                                        sequence = slot.sequence,
                                        failures = n,
                                        %err,
                                        "frame sent as the fail-safe (all brick, degraded); the first and every {ERROR_LOG_EVERY}th failure of a stage are logged, all are counted in the health line"
                                    );
                                }
                                slot.failed_stage = Some(stage.name());
                                slot.products.fail_safe(pixels);
                            }
                        }
                        let link = Link { tx: &out_tx, rx: &out_rx, free: &free_tx, stop: &stop };
                        link.forward(slot, &st[size - 1].dropped_after, config.lossless);
                    }
                })
                .map_err(|e| SourceError::Camera(format!("spawning a stage thread: {e}")))?;
            threads.push(handle);
            first += size;
        }
        {
            let input = links[links.len() - 1].1.clone();
            let (free_tx, stats, stop) = (free_tx.clone(), stats.clone(), stop.clone());
            threads.push(
                std::thread::Builder::new()
                    .name("sink".into())
                    .spawn(move || {
                        let mut latency = LatencyRecorder::new(&stats.end_to_end);
                        while let Some(slot) = recv(&input, &stop) {
                            sink.consume(&slot);
                            if let Some(arrived) = slot.arrived {
                                latency.record(arrived.elapsed());
                            }
                            // Counted after the slot is back, so "drained" means every slot is home.
                            let _ = free_tx.send(slot);
                            stats.frames_out.fetch_add(1, Ordering::SeqCst);
                        }
                    })
                    .map_err(|e| SourceError::Camera(format!("spawning the sink thread: {e}")))?,
            );
        }
        let (first_tx, first_rx) = (links[0].0.clone(), links[0].1.clone());
        let source_stop = Arc::new(AtomicBool::new(false));
        let (stats_s, stop_s, source_stop_s) = (stats.clone(), stop.clone(), source_stop.clone());
        let source_thread = std::thread::Builder::new()
            .name("source".into())
            .spawn(move || {
                let mut sequence = 0u64;
                let result = loop {
                    if stop_s.load(Ordering::SeqCst) || source_stop_s.load(Ordering::SeqCst) {
                        break Ok(());
                    }
                    let Some(mut slot) = recv(&free_rx, &stop_s) else { break Ok(()) };
                    match source.next_frame(&mut slot.frame) {
                        Ok(true) => {
                            slot.begin_frame(sequence);
                            slot.arrived = Some(Instant::now());
                            sequence += 1;
                            stats_s.frames_in.fetch_add(1, Ordering::SeqCst);
                            let link = Link { tx: &first_tx, rx: &first_rx, free: &free_tx, stop: &stop_s };
                            link.forward(slot, &stats_s.dropped_at_input, config.lossless);
                        }
                        Ok(false) => break Ok(()),
                        Err(err) if err.is_recoverable() => {
                            let n = stats_s.source_errors.fetch_add(1, Ordering::Relaxed) + 1;
                            if n == 1 || n.is_multiple_of(ERROR_LOG_EVERY) {
                                tracing::warn!(%err, skipped = n, "source: frame skipped (the first and every {ERROR_LOG_EVERY}th are logged, all are counted in the health line)");
                            }
                            let _ = free_tx.send(slot);
                        }
                        Err(err) => break Err(err),
                    }
                };
                let _ = source.stop();
                stats_s.source_done.store(true, Ordering::SeqCst);
                result
            })
            .map_err(|e| SourceError::Camera(format!("spawning the source thread: {e}")))?;
        let queues = links.iter().map(|(_, rx)| rx.clone()).collect();
        Ok(Pipeline { swaps, queues, stop, source_stop, stats, threads, source_thread: Some(source_thread) })
    }

    /// Replaces stages between two frames: `new` has an entry per stage in order, `Some` with
    /// a stage of the same name to replace it, `None` to keep the running one (and its state,
    /// e.g. the temporal filter's). Every frame the source has not yet begun goes through the
    /// new stages, every frame it has through the old ones only; returns the first sequence
    /// number of the new ones. Nothing is replaced when the list does not match.
    pub fn replace_stages(&self, new: Vec<Option<Box<dyn Stage<P>>>>) -> Result<u64, ReplaceError> {
        let running = &self.stats.stages;
        if new.len() != running.len() {
            return Err(ReplaceError::Count { got: new.len(), running: running.len() });
        }
        for (index, (n, stage)) in new.iter().zip(running).enumerate() {
            if let Some(s) = n
                && s.name() != stage.name
            {
                return Err(ReplaceError::Name { index, running: stage.name, got: s.name() });
            }
        }
        // The source begins frame `frames_in` at most before counting it: the next one up is
        // the first no stage can have seen.
        let from_sequence = self.stats.frames_in.load(Ordering::SeqCst) + 1;
        let mut new = new.into_iter();
        for (size, tx) in &self.swaps {
            let stages: Vec<_> = new.by_ref().take(*size).collect();
            tx.send(Swap { from_sequence, stages }).map_err(|_| ReplaceError::Stopped)?;
        }
        Ok(from_sequence)
    }
}

impl<P> Pipeline<P> {
    /// Live statistics.
    pub fn stats(&self) -> &Arc<PipelineStats> {
        &self.stats
    }

    /// Frames waiting in each queue now: into each stage in order, then into the sink.
    pub fn queue_depths(&self) -> impl Iterator<Item = usize> + '_ {
        self.queues.iter().map(Receiver::len)
    }

    /// True once the source has ended and every frame has left the sink.
    pub fn is_drained(&self) -> bool {
        self.stats.is_drained()
    }

    /// Waits for the source to end and every frame in flight to be finished, then returns
    /// the source's result. The end cascades: when the source thread ends its sender is
    /// dropped, the first stage drains its queue and ends, and so on to the sink.
    pub fn finish(mut self) -> Result<(), SourceError> {
        let result = self.join_source();
        for t in self.threads.drain(..) {
            // A stage that panicked has lost its frame; the others finish theirs.
            let _ = t.join();
        }
        result
    }

    fn join_source(&mut self) -> Result<(), SourceError> {
        match self.source_thread.take() {
            Some(t) => {
                t.join().unwrap_or_else(|_| Err(SourceError::Camera("the source thread panicked".into())))
            }
            None => Ok(()),
        }
    }

    /// Stops the source and lets every frame it already delivered through to the sink, then
    /// joins: the daemon's SIGTERM ("finishing the frames in flight"). Takes at most the frames
    /// in flight times the slowest stage.
    pub fn drain(&mut self) -> Result<(), SourceError> {
        self.source_stop.store(true, Ordering::SeqCst);
        let result = self.join_source();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        result
    }

    /// Stops at once: frames in flight are finished by the stage that holds them, queued
    /// frames are discarded.
    pub fn shutdown(&mut self) -> Result<(), SourceError> {
        self.stop.store(true, Ordering::SeqCst);
        let result = self.join_source();
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        result
    }
}

impl<P> Drop for Pipeline<P> {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// Receives, waking up to look at the stop flag; `None` when stopping.
fn recv<T>(rx: &Receiver<T>, stop: &AtomicBool) -> Option<T> {
    loop {
        match rx.recv_timeout(POLL) {
            Ok(slot) => return Some(slot),
            Err(RecvTimeoutError::Timeout) if !stop.load(Ordering::SeqCst) => {}
            Err(_) => return None,
        }
    }
}

/// The queue into the next stage, with what a producer needs to drop from it.
struct Link<'a, T> {
    tx: &'a Sender<T>,
    /// The queue's own receiver, to take the oldest frame out when it is full.
    rx: &'a Receiver<T>,
    free: &'a Sender<T>,
    stop: &'a AtomicBool,
}

impl<T> Link<'_, T> {
    /// Queues `slot`. When the queue is full: in lossless mode wait (until stopped); otherwise
    /// take the oldest frame out, return it to the pool, count it, and queue the new one.
    fn forward(&self, mut slot: T, dropped: &AtomicU64, lossless: bool) {
        loop {
            if lossless {
                match self.tx.send_timeout(slot, POLL) {
                    Ok(()) => return,
                    Err(SendTimeoutError::Timeout(back)) if !self.stop.load(Ordering::SeqCst) => slot = back,
                    Err(SendTimeoutError::Timeout(back) | SendTimeoutError::Disconnected(back)) => {
                        let _ = self.free.send(back);
                        return;
                    }
                }
                continue;
            }
            match self.tx.try_send(slot) {
                Ok(()) => return,
                Err(TrySendError::Full(back)) => {
                    slot = back;
                    if let Ok(oldest) = self.rx.try_recv() {
                        dropped.fetch_add(1, Ordering::SeqCst);
                        let _ = self.free.send(oldest);
                    }
                }
                Err(TrySendError::Disconnected(back)) => {
                    let _ = self.free.send(back);
                    return;
                }
            }
        }
    }
}
