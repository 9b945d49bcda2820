//! The pipeline framework: determinism, drop-oldest under load, stage errors, accounting.

mod common;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use brickseg::capture::{CaptureSource, CaptureWriter, Pacing, ReplayOptions, WriterOptions};
use brickseg::pipeline::{Pipeline, PipelineConfig, Sink, Slot, Stage, StageError};
use common::{MaskProducts, small_description, test_frame};

fn write_capture(dir: &tempfile::TempDir, frames: u64) -> PathBuf {
    let desc = small_description(32, 24);
    let path = dir.path().join("p.bsc");
    let mut w = CaptureWriter::create(&path, &desc, WriterOptions::default()).unwrap();
    for i in 0..frames {
        let mut f = test_frame(&desc, i);
        f.metadata = None;
        w.write_frame(&f).unwrap();
    }
    w.finish().unwrap();
    path
}

/// A real, simple segmentation stage: brick where depth is below the frame's mean valid depth
/// (bricks stand proud of the mortar). Deterministic and allocation-free.
struct DepthSplit;

impl Stage<MaskProducts> for DepthSplit {
    fn name(&self) -> &'static str {
        "depth-split"
    }
    fn process(&mut self, slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        let d = &slot.frame.depth;
        let (sum, n) =
            d.iter().filter(|&&v| v != 0).fold((0u64, 0u64), |(s, n), &v| (s + u64::from(v), n + 1));
        if n == 0 {
            return Err(StageError { stage: "depth-split", message: "no valid depth".into() });
        }
        let mean = (sum / n) as u16;
        slot.products.mask.clear();
        slot.products.mask.extend(d.iter().map(|&v| u8::from(v != 0 && v < mean)));
        Ok(())
    }
}

/// Sleeps in every frame: a stage that cannot keep up.
struct Slow(Duration);

impl Stage<MaskProducts> for Slow {
    fn name(&self) -> &'static str {
        "slow"
    }
    fn process(&mut self, _slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        std::thread::sleep(self.0);
        Ok(())
    }
}

/// Fails on every frame whose sequence is a multiple of 5.
struct FailsSometimes;

impl Stage<MaskProducts> for FailsSometimes {
    fn name(&self) -> &'static str {
        "fails"
    }
    fn process(&mut self, slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        if slot.sequence.is_multiple_of(5) {
            return Err(StageError { stage: "fails", message: format!("refusing frame {}", slot.sequence) });
        }
        Ok(())
    }
}

/// (sequence, mask) of every frame that came out.
type Outputs = Vec<(u64, Vec<u8>)>;

#[derive(Clone, Default)]
struct Collect(Arc<Mutex<Outputs>>);

impl Sink<MaskProducts> for Collect {
    fn consume(&mut self, slot: &Slot<MaskProducts>) {
        self.0.lock().unwrap().push((slot.sequence, slot.products.mask.clone()));
    }
}

fn run(
    path: &Path,
    stages: Vec<Box<dyn Stage<MaskProducts>>>,
    config: PipelineConfig,
    pacing: Pacing,
) -> (Vec<(u64, Vec<u8>)>, u64, u64) {
    let source = CaptureSource::open(path, ReplayOptions { pacing, looping: false }).unwrap();
    let sink = Collect::default();
    let p = Pipeline::start(Box::new(source), stages, Box::new(sink.clone()), config).unwrap();
    let stats = p.stats().clone();
    p.finish().unwrap();
    let out = sink.0.lock().unwrap().clone();
    (out, stats.frames_in.load(std::sync::atomic::Ordering::SeqCst), stats.dropped())
}

#[test]
fn the_same_capture_gives_identical_masks_on_every_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 12);
    let config = PipelineConfig { queue_capacity: 1, lossless: true, workers: 0 };
    let (a, n_a, d_a) = run(&path, vec![Box::new(DepthSplit)], config, Pacing::AsFastAsPossible);
    let (b, _, _) = run(
        &path,
        vec![Box::new(DepthSplit), Box::new(Slow(Duration::from_millis(3)))],
        config,
        Pacing::AsFastAsPossible,
    );
    assert_eq!((n_a, d_a), (12, 0));
    assert_eq!(a.len(), 12);
    assert_eq!(a, b, "timing must not change the masks");
    assert!(a.iter().all(|(_, m)| m.len() == 32 * 24 && m.contains(&1) && m.contains(&0)));
    assert_eq!(a.iter().map(|(s, _)| *s).collect::<Vec<_>>(), (0..12).collect::<Vec<_>>());
}

#[test]
fn a_slow_stage_drops_the_oldest_frames_and_latency_stays_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 60);
    let config = PipelineConfig { queue_capacity: 1, lossless: false, workers: 0 };
    // Source at 30 fps x 4 = one frame per 8.3 ms; the slow stage takes 25 ms.
    let (out, frames_in, dropped) = run(
        &path,
        vec![Box::new(DepthSplit), Box::new(Slow(Duration::from_millis(25)))],
        config,
        Pacing::Recorded { speed: 4.0 },
    );
    assert_eq!(frames_in, 60);
    assert!(dropped > 10, "dropped only {dropped}");
    assert_eq!(out.len() as u64 + dropped, frames_in, "every frame is delivered or counted");
    let seqs: Vec<u64> = out.iter().map(|(s, _)| *s).collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "order kept: {seqs:?}");
    // The newest frame is never the one dropped.
    assert_eq!(*seqs.last().unwrap(), 59);
}

#[test]
fn a_failing_stage_sends_only_its_frames_as_the_fail_safe() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 20);
    let config = PipelineConfig { queue_capacity: 2, lossless: true, workers: 0 };
    let (out, frames_in, dropped) =
        run(&path, vec![Box::new(FailsSometimes), Box::new(DepthSplit)], config, Pacing::AsFastAsPossible);
    assert_eq!((frames_in, dropped), (20, 0));
    let seqs: Vec<u64> = out.iter().map(|(s, _)| *s).collect();
    assert_eq!(seqs, (0..20).collect::<Vec<_>>());
    // The failed frames are all brick; the others are DepthSplit's masks.
    let (ok, _, _) = run(&path, vec![Box::new(DepthSplit)], config, Pacing::AsFastAsPossible);
    for ((sequence, mask), (_, want)) in out.iter().zip(&ok) {
        if sequence % 5 == 0 {
            assert_eq!(*mask, vec![brickseg::frame::MASK_BRICK; 32 * 24], "frame {sequence}");
        } else {
            assert_eq!(mask, want, "frame {sequence}");
        }
    }
}

#[test]
fn grouped_stages_give_the_same_masks_and_keep_per_stage_statistics() {
    use brickseg::pipeline::group_sizes;
    assert_eq!(group_sizes(3, 2), vec![1, 2]);
    assert_eq!(group_sizes(4, 2), vec![2, 2]);
    assert_eq!(group_sizes(4, 3), vec![1, 1, 2]);
    assert_eq!(group_sizes(3, 0), vec![1, 1, 1]);
    assert_eq!(group_sizes(2, 5), vec![1, 1]);
    assert_eq!(group_sizes(0, 1), Vec::<usize>::new());

    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 20);
    let stages = || -> Vec<Box<dyn Stage<MaskProducts>>> {
        vec![Box::new(FailsSometimes), Box::new(DepthSplit), Box::new(Slow(Duration::from_millis(1)))]
    };
    let mut results = Vec::new();
    for workers in [0, 1, 2, 3] {
        let config = PipelineConfig { queue_capacity: 2, lossless: true, workers };
        let source =
            CaptureSource::open(&path, ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false })
                .unwrap();
        let sink = Collect::default();
        let p = Pipeline::start(Box::new(source), stages(), Box::new(sink.clone()), config).unwrap();
        let stats = p.stats().clone();
        assert_eq!(p.queue_depths().count(), group_sizes(3, workers).len() + 1, "workers {workers}");
        p.finish().unwrap();
        // Every stage is timed and counted on its own, grouped or not.
        let counts: Vec<u64> =
            stats.stages.iter().map(|s| s.processed.load(std::sync::atomic::Ordering::SeqCst)).collect();
        assert_eq!(counts, vec![20, 16, 16], "workers {workers}");
        assert_eq!(stats.stages[0].errors.load(std::sync::atomic::Ordering::SeqCst), 4);
        assert_eq!(stats.stages[2].busy.take_summary().count, 16, "workers {workers}");
        results.push(sink.0.lock().unwrap().clone());
    }
    // The frames the first stage failed on skipped the others and went out as the fail-safe.
    assert_eq!(results[0].len(), 20);
    for (sequence, mask) in &results[0] {
        if sequence.is_multiple_of(5) {
            assert_eq!(*mask, vec![brickseg::frame::MASK_BRICK; 32 * 24], "frame {sequence}");
        }
    }
    assert!(results.iter().all(|r| *r == results[0]), "grouping must not change the output");
}

/// Fails on every frame.
struct AlwaysFails;

impl Stage<MaskProducts> for AlwaysFails {
    fn name(&self) -> &'static str {
        "always-fails"
    }
    fn process(&mut self, _slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        Err(StageError { stage: "always-fails", message: "this frame is refused".into() })
    }
}

/// (sequence, flags, mask, stage that failed) of one frame that came out.
type FailSafe = (u64, u32, Vec<u8>, Option<&'static str>);

#[derive(Clone, Default)]
struct CollectFailSafes(Arc<Mutex<Vec<FailSafe>>>);

impl Sink<MaskProducts> for CollectFailSafes {
    fn consume(&mut self, slot: &Slot<MaskProducts>) {
        self.0.lock().unwrap().push((
            slot.sequence,
            slot.products.flags,
            slot.products.mask.clone(),
            slot.failed_stage,
        ));
    }
}

/// A stage that fails on every frame (issue 16 item 3): every frame still goes out, as the
/// fail-safe (all brick, flagged degraded) without the stages after the failure, and the
/// warning is written once, not once a frame; every failure is counted.
#[test]
fn frames_a_stage_fails_on_go_out_as_the_fail_safe_with_one_warning() {
    let log = common::capture_logs();
    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 50);
    // The two stages on one thread, then each on its own.
    for workers in [1, 0] {
        let config = PipelineConfig { queue_capacity: 2, lossless: true, workers };
        let source =
            CaptureSource::open(&path, ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false })
                .unwrap();
        let sink = CollectFailSafes::default();
        let stages: Vec<Box<dyn Stage<MaskProducts>>> = vec![Box::new(AlwaysFails), Box::new(DepthSplit)];
        let p = Pipeline::start(Box::new(source), stages, Box::new(sink.clone()), config).unwrap();
        let stats = p.stats().clone();
        p.finish().unwrap();
        let out = sink.0.lock().unwrap().clone();
        assert_eq!(out.len(), 50, "workers {workers}");
        for (sequence, flags, mask, failed) in &out {
            assert_ne!(flags & brickseg::output::protocol::FLAG_DEGRADED, 0, "frame {sequence}");
            assert_eq!(*mask, vec![brickseg::frame::MASK_BRICK; 32 * 24], "frame {sequence}");
            assert_eq!(*failed, Some("always-fails"), "frame {sequence}");
        }
        assert_eq!(stats.stages[0].errors.load(std::sync::atomic::Ordering::SeqCst), 50);
        // The stage after the failure never ran; nothing was dropped.
        assert_eq!(
            stats.stages[1].processed.load(std::sync::atomic::Ordering::SeqCst),
            0,
            "workers {workers}"
        );
        assert_eq!(stats.dropped(), 0);
    }
    let text = log.text();
    let warnings = text.lines().filter(|l| l.contains("always-fails")).count();
    assert_eq!(warnings, 2, "one warning per run of 50 failures: {text}");
}

/// Writes its version into one byte of the mask: which stages a frame went through.
struct Mark {
    name: &'static str,
    byte: usize,
    version: u8,
}

impl Stage<MaskProducts> for Mark {
    fn name(&self) -> &'static str {
        self.name
    }
    fn process(&mut self, slot: &mut Slot<MaskProducts>) -> Result<(), StageError> {
        slot.products.mask.resize(2, 0);
        slot.products.mask[self.byte] = self.version;
        std::thread::sleep(Duration::from_millis(2));
        Ok(())
    }
}

#[test]
fn replaced_stages_take_over_between_two_frames_and_no_frame_sees_a_mix() {
    use std::sync::atomic::Ordering;
    let dir = tempfile::tempdir().unwrap();
    let path = write_capture(&dir, 80);
    let marks = |v: u8| -> Vec<Box<dyn Stage<MaskProducts>>> {
        vec![
            Box::new(Mark { name: "first", byte: 0, version: v }),
            Box::new(Slow(Duration::from_millis(1))),
            Box::new(Mark { name: "second", byte: 1, version: v }),
        ]
    };
    for workers in [0, 2] {
        let config = PipelineConfig { queue_capacity: 2, lossless: true, workers };
        let source =
            CaptureSource::open(&path, ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false })
                .unwrap();
        let sink = Collect::default();
        let p = Pipeline::start(Box::new(source), marks(1), Box::new(sink.clone()), config).unwrap();
        while p.stats().frames_out.load(Ordering::SeqCst) < 10 {
            std::thread::sleep(Duration::from_millis(1));
        }
        // A list that does not match is refused and changes nothing.
        let short: Vec<Option<Box<dyn Stage<MaskProducts>>>> = vec![None, None];
        assert_eq!(
            p.replace_stages(short).unwrap_err().to_string(),
            "the replacement has 2 stages, the pipeline runs 3"
        );
        let renamed: Vec<Option<Box<dyn Stage<MaskProducts>>>> =
            vec![None, None, Some(Box::new(Mark { name: "other", byte: 1, version: 9 }))];
        assert!(p.replace_stages(renamed).unwrap_err().to_string().contains("stage 2 is second"));
        // The slow stage is kept (None), the two marks replaced.
        let new: Vec<Option<Box<dyn Stage<MaskProducts>>>> =
            marks(2).into_iter().map(|s| if s.name() == "slow" { None } else { Some(s) }).collect();
        let from = p.replace_stages(new).unwrap();
        p.finish().unwrap();
        let out = sink.0.lock().unwrap().clone();
        assert_eq!(out.len(), 80, "workers {workers}");
        assert!((11..70).contains(&from), "the swap came mid-stream: from {from}, workers {workers}");
        for (sequence, mask) in &out {
            let want = if *sequence < from { 1 } else { 2 };
            assert_eq!(mask[..], [want, want], "frame {sequence}, swap from {from}, workers {workers}");
        }
    }
}
