//! The pipeline's sink on the robot: publishes each finished frame to the result server and
//! keeps the figures the health line reports about the output itself.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use super::protocol::{FLAG_DEGRADED, FLAG_OUT_OF_RANGE, ResultHeader};
use super::server::Publisher;
use crate::frame::{Intrinsics, StreamDescription};
use crate::pipeline::{Sink, Slot};
use crate::stages::FrameProducts;

/// Output figures, shared with the health reporter.
#[derive(Debug, Default)]
pub struct OutputStats {
    pub published: AtomicU64,
    /// Frames the server could not take (counted in the server's stats too).
    pub not_published: AtomicU64,
    /// Last frame's measured wall distance, f32 bits.
    pub wall_distance_mm_bits: AtomicU32,
    /// Last frame's share of low-confidence pixels, in 1/10000.
    pub low_confidence_bp: AtomicU32,
    /// Frames whose wall distance was outside the working range.
    pub out_of_range: AtomicU64,
    /// Frames sent flagged degraded (a model disabled or failed, or the fail-safe).
    pub degraded: AtomicU64,
    /// Of those, frames whose fused result was implausible for a brick wall and went out as
    /// the fail-safe (all brick).
    pub implausible: AtomicU64,
    /// Of those, frames a stage failed on (preprocess, classify, fuse), sent as the fail-safe.
    pub stage_failed: AtomicU64,
    /// The working range of the depth table in force, millimetres
    /// ([`crate::frame::DepthTable::working_range_mm`]): a wall outside it is flagged.
    pub working_range_mm: (f32, f32),
}

impl OutputStats {
    pub fn wall_distance_mm(&self) -> f32 {
        f32::from_bits(self.wall_distance_mm_bits.load(Ordering::Relaxed))
    }
}

/// Publishes results.
pub struct OutputSink {
    publisher: Publisher,
    intrinsics: Intrinsics,
    depth_units_um: f32,
    threshold: u8,
    low_band: u8,
    stats: Arc<OutputStats>,
    dropped_seen: u64,
    dropped: Arc<dyn Fn() -> u64 + Send + Sync>,
}

impl OutputSink {
    /// A sink for frames of `desc`, whose depth table gives the working range; `dropped` reads
    /// the pipeline's total drop count (for the per-message "dropped since").
    pub fn new(
        publisher: Publisher,
        desc: &StreamDescription,
        threshold: f64,
        low_band: u8,
        dropped: Arc<dyn Fn() -> u64 + Send + Sync>,
    ) -> (Self, Arc<OutputStats>) {
        let working_range_mm = desc.settings.depth_table.working_range_mm();
        let stats = Arc::new(OutputStats { working_range_mm, ..OutputStats::default() });
        let sink = OutputSink {
            publisher,
            intrinsics: desc.color_intrinsics,
            depth_units_um: desc.depth_units_um,
            threshold: threshold.clamp(0.0, 255.0) as u8,
            low_band,
            stats: stats.clone(),
            dropped_seen: 0,
            dropped,
        };
        (sink, stats)
    }
}

impl Sink<FrameProducts> for OutputSink {
    fn consume(&mut self, slot: &Slot<FrameProducts>) {
        let (wall, fused) = (slot.products.pre.wall_distance_mm, &slot.products.fused);
        let mut flags = fused.flags;
        let (near, far) = self.stats.working_range_mm;
        if wall > 0.0 && !(near..=far).contains(&wall) {
            flags |= FLAG_OUT_OF_RANGE;
            self.stats.out_of_range.fetch_add(1, Ordering::Relaxed);
        }
        if flags & FLAG_DEGRADED != 0 {
            self.stats.degraded.fetch_add(1, Ordering::Relaxed);
        }
        if fused.implausible {
            self.stats.implausible.fetch_add(1, Ordering::Relaxed);
        }
        if slot.failed_stage.is_some() {
            self.stats.stage_failed.fetch_add(1, Ordering::Relaxed);
        }
        let dropped_total = (self.dropped)();
        let dropped = dropped_total.saturating_sub(self.dropped_seen);
        self.dropped_seen = dropped_total;
        let latency_us = slot.arrived.map_or(0, |a| a.elapsed().as_micros().min(u128::from(u32::MAX)) as u32);
        let host_us = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64);
        let header = ResultHeader {
            sequence: slot.sequence,
            device_timestamp_us: slot.frame.device_timestamp_us,
            host_timestamp_us: host_us,
            latency_us,
            flags,
            dropped: dropped.min(u64::from(u32::MAX)) as u32,
            failed_models: fused.failed_models,
            intrinsics: self.intrinsics,
            depth_units_um: self.depth_units_um,
            wall_distance_mm: wall,
        };
        if self.publisher.publish(&header, &fused.mask, &fused.confidence) {
            self.stats.published.fetch_add(1, Ordering::Relaxed);
        } else {
            self.stats.not_published.fetch_add(1, Ordering::Relaxed);
        }
        let (lo, hi) =
            (self.threshold.saturating_sub(self.low_band), self.threshold.saturating_add(self.low_band));
        let low = fused.confidence.iter().filter(|&&c| c > lo && c < hi).count() as u64;
        let bp = (low * 10_000).checked_div(fused.confidence.len() as u64).unwrap_or(0);
        self.stats.low_confidence_bp.store(bp as u32, Ordering::Relaxed);
        self.stats.wall_distance_mm_bits.store(wall.to_bits(), Ordering::Relaxed);
    }
}
