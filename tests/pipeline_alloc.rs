//! No allocation per frame in steady state: a counting global allocator around the frames
//! that pass through the pipeline after warm-up. Its own test binary, so no other test's
//! allocations are counted.
//!
//! crossbeam-channel allocates a few times the first time a thread waits (its wait context,
//! once per thread) and the first time a channel side gets a waiter (its waiter list, once per
//! side). On an idle machine that all happens during warm-up; on a loaded one a thread may
//! first wait at frame 200. Those one-offs are bounded by the pipeline's shape, so the test
//! allows exactly that many over a window long enough that one allocation per frame could
//! not hide in it.

mod common;

use std::sync::{Arc, Mutex};

use brickseg::capture::{CaptureSource, CaptureWriter, Pacing, ReplayOptions, WriterOptions};
use brickseg::pipeline::{Pipeline, PipelineConfig, Sink, Slot, Stage, StageError};
use common::{MaskProducts, small_description, test_frame};

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

/// Writes the mask from depth, in place.
struct Threshold;

impl Stage<MaskProducts> for Threshold {
    fn name(&self) -> &'static str {
        "threshold"
    }
    fn process(&mut self, slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        slot.products.mask.clear();
        slot.products.mask.extend(slot.frame.depth.iter().map(|&d| u8::from(d > 1850)));
        Ok(())
    }
}

/// Notes the allocation counter as each frame leaves.
struct Probe(Arc<Mutex<Vec<u64>>>);

impl Sink<MaskProducts> for Probe {
    fn consume(&mut self, _slot: &Slot<MaskProducts>) {
        let now = counting_alloc::allocations();
        // The Vec was sized up front; pushing does not allocate.
        self.0.lock().unwrap().push(now);
    }
}

#[test]
fn steady_state_frames_allocate_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let desc = small_description(64, 48);
    let path = dir.path().join("a.bsc");
    let mut w = CaptureWriter::create(&path, &desc, WriterOptions::default()).unwrap();
    let frames = 300u64;
    for i in 0..frames {
        let mut f = test_frame(&desc, i);
        // Constant optional parts, as from a camera: metadata on every frame, mask on none.
        f.metadata = Some(vec![7; 64]);
        f.mask = None;
        w.write_frame(&f).unwrap();
    }
    w.finish().unwrap();

    let marks = Arc::new(Mutex::new(Vec::with_capacity(frames as usize)));
    // Paced (20x real time), so every thread waits for each frame from the start, as on the
    // robot: a thread's first wait sets up its channel context once, which is not per-frame work.
    let pacing = Pacing::Recorded { speed: 20.0 };
    let source = CaptureSource::open(&path, ReplayOptions { pacing, looping: false }).unwrap();
    let config = PipelineConfig { queue_capacity: 2, lossless: true, workers: 0 };
    let p = Pipeline::start(
        Box::new(source),
        vec![Box::new(Threshold), Box::new(Threshold)],
        Box::new(Probe(marks.clone())),
        config,
    )
    .unwrap();
    p.finish().unwrap();
    let marks = marks.lock().unwrap();
    assert_eq!(marks.len() as u64, frames);
    // Warm-up: the first frames size the buffers of every slot in the pool. The last frames
    // overlap the end of the stream, where the reader reads the footer (a one-off). Between
    // the two, the counter must not move.
    let steps: Vec<(usize, u64)> = marks
        .windows(2)
        .enumerate()
        .filter(|(_, w)| w[1] != w[0])
        .map(|(i, w)| (i + 1, w[1] - w[0]))
        .collect();
    let (warm, tail) = (30, frames as usize - 12);
    let steady = marks[tail] - marks[warm];
    // Threads that wait on channels: source, two stages, sink. Channels: the free-slot pool
    // and three links (source -> stage -> stage -> sink), each with a sender and a receiver
    // side.
    let (threads, channel_sides) = (4, 2 * 4);
    let one_offs = (threads + channel_sides) as u64;
    assert!(
        steady <= one_offs,
        "{steady} allocations over frames {warm}..{tail} (crossbeam's one-offs: at most {one_offs}); \
         allocations between frames: {steps:?}"
    );
}
