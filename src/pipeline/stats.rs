//! Pipeline counters and latency histograms.
//!
//! Counters are atomics. Latencies are recorded by the thread that measures them into its own
//! histogram ([`LatencyRecorder`]) and merged into the shared one at most every
//! [`PUBLISH_INTERVAL`], so the hot path takes no lock per frame.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use hdrhistogram::Histogram;

/// How often a thread merges its local histogram into the shared one. The health line is
/// printed every few seconds, so a quarter of a second of staleness is invisible in it.
pub const PUBLISH_INTERVAL: Duration = Duration::from_millis(250);

/// Largest latency recorded, in microseconds; longer ones are clamped to it (and show as max).
pub const MAX_LATENCY_US: u64 = 60_000_000;

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_LATENCY_US, 3).expect("valid histogram bounds")
}

/// A shared latency histogram (microseconds).
#[derive(Debug)]
pub struct SharedHistogram(Mutex<Histogram<u64>>);

impl Default for SharedHistogram {
    fn default() -> Self {
        SharedHistogram(Mutex::new(new_histogram()))
    }
}

/// Percentiles of one interval, microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LatencySummary {
    pub count: u64,
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
}

impl SharedHistogram {
    /// Percentiles since the last call, then starts a new interval.
    pub fn take_summary(&self) -> LatencySummary {
        let mut h = self.0.lock().unwrap_or_else(|e| e.into_inner());
        let s = LatencySummary {
            count: h.len(),
            p50_us: h.value_at_quantile(0.5),
            p99_us: h.value_at_quantile(0.99),
            max_us: h.max(),
        };
        h.reset();
        s
    }
}

/// Records latencies locally and merges them into a [`SharedHistogram`] now and then.
pub struct LatencyRecorder<'a> {
    local: Histogram<u64>,
    shared: &'a SharedHistogram,
    last_publish: Instant,
}

impl<'a> LatencyRecorder<'a> {
    pub fn new(shared: &'a SharedHistogram) -> Self {
        LatencyRecorder { local: new_histogram(), shared, last_publish: Instant::now() }
    }

    /// Records one latency. Allocation-free: the histogram's buckets are fixed at creation.
    pub fn record(&mut self, d: Duration) {
        let us = (d.as_micros() as u64).clamp(1, MAX_LATENCY_US);
        self.local.saturating_record(us);
        if self.last_publish.elapsed() >= PUBLISH_INTERVAL {
            self.flush();
        }
    }

    /// Merges what was recorded into the shared histogram.
    pub fn flush(&mut self) {
        if self.local.is_empty() {
            return;
        }
        let mut shared = self.shared.0.lock().unwrap_or_else(|e| e.into_inner());
        // Same bounds on both sides, so adding cannot fail or resize.
        let _ = shared.add(&self.local);
        drop(shared);
        self.local.reset();
        self.last_publish = Instant::now();
    }
}

impl Drop for LatencyRecorder<'_> {
    fn drop(&mut self) {
        self.flush();
    }
}

/// Counters and latencies of one stage.
#[derive(Debug)]
pub struct StageStats {
    pub name: &'static str,
    pub processed: AtomicU64,
    /// Frames the stage failed on: each went on as the fail-safe (all brick, degraded) without
    /// the stages after it; the first and every 1000th are logged.
    pub errors: AtomicU64,
    /// Frames dropped from the queue after this stage because the next one was behind.
    pub dropped_after: AtomicU64,
    /// Time inside `process`.
    pub busy: SharedHistogram,
}

/// Counters of a whole pipeline.
#[derive(Debug)]
pub struct PipelineStats {
    pub stages: Vec<StageStats>,
    pub pool_size: usize,
    pub frames_in: AtomicU64,
    pub frames_out: AtomicU64,
    /// Frames dropped from the first queue because the first stage was behind.
    pub dropped_at_input: AtomicU64,
    /// Damaged frames the source skipped.
    pub source_errors: AtomicU64,
    pub source_done: AtomicBool,
    /// From the source delivering a frame to the sink finishing it.
    pub end_to_end: SharedHistogram,
}

impl PipelineStats {
    pub fn new(stage_names: &[&'static str], pool_size: usize) -> Self {
        PipelineStats {
            stages: stage_names
                .iter()
                .map(|&name| StageStats {
                    name,
                    processed: AtomicU64::new(0),
                    errors: AtomicU64::new(0),
                    dropped_after: AtomicU64::new(0),
                    busy: SharedHistogram::default(),
                })
                .collect(),
            pool_size,
            frames_in: AtomicU64::new(0),
            frames_out: AtomicU64::new(0),
            dropped_at_input: AtomicU64::new(0),
            source_errors: AtomicU64::new(0),
            source_done: AtomicBool::new(false),
            end_to_end: SharedHistogram::default(),
        }
    }

    /// Frames dropped anywhere: from a full queue. (A frame a stage failed on is not dropped:
    /// it goes out as the fail-safe.)
    pub fn dropped(&self) -> u64 {
        self.dropped_at_input.load(Ordering::Relaxed)
            + self.stages.iter().map(|s| s.dropped_after.load(Ordering::Relaxed)).sum::<u64>()
    }

    /// True when the source has ended.
    pub fn source_done(&self) -> bool {
        self.source_done.load(Ordering::SeqCst)
    }

    /// True when the source has ended and every frame it delivered is accounted for.
    pub fn is_drained(&self) -> bool {
        self.source_done()
            && self.frames_in.load(Ordering::SeqCst)
                == self.frames_out.load(Ordering::SeqCst) + self.dropped()
    }
}
