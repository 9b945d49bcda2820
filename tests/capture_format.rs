//! The capture file format: round trips, crash truncation at every offset, crafted headers,
//! CRC damage, index rebuild, mutated files, and replay pacing.

mod common;

use std::io::Cursor;
use std::time::Duration;

use brickseg::capture::format::{FILE_HEADER_FIXED, FRAME_FIXED, RECORD_PREFIX};
use brickseg::capture::*;
use brickseg::frame::Frame;
use brickseg::source::{FrameSource, ManualClock};
use common::{capture_bytes, small_description, test_frame};
use proptest::prelude::*;

fn read_all(bytes: &[u8]) -> (Vec<Frame>, Option<CaptureError>, Ending) {
    let mut r = CaptureReader::new(Cursor::new(bytes)).expect("header");
    let mut frames = Vec::new();
    loop {
        let mut f = Frame::default();
        match r.next_frame(&mut f) {
            Ok(true) => frames.push(f),
            Ok(false) => return (frames, None, r.ending()),
            Err(e) => return (frames, Some(e), r.ending()),
        }
    }
}

#[test]
fn round_trip_both_codecs() {
    let desc = small_description(32, 24);
    for codec in [Codec::Raw, Codec::Lz4Planes] {
        let bytes = capture_bytes(&desc, 7, WriterOptions { codec, sync_every: None }, true);
        let (frames, err, ending) = read_all(&bytes);
        assert!(err.is_none(), "{err:?}");
        assert_eq!(ending, Ending::Finished);
        assert_eq!(frames.len(), 7);
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(f, &test_frame(&desc, i as u64), "frame {i} with {codec:?}");
        }
        let r = CaptureReader::new(Cursor::new(&bytes)).unwrap();
        assert_eq!(r.description(), &desc);
    }
}

#[test]
fn random_access_from_the_footer_and_from_a_scan() {
    let desc = small_description(32, 24);
    for finish in [true, false] {
        let bytes = capture_bytes(&desc, 9, WriterOptions::default(), finish);
        let mut r = IndexedReader::new(Cursor::new(&bytes)).unwrap();
        let expected_source =
            if finish { IndexSource::Footer } else { IndexSource::Scanned { stopped: None } };
        assert_eq!(r.index_source(), &expected_source);
        assert_eq!(r.len(), 9);
        let mut f = Frame::default();
        for i in [8, 0, 4, 4, 1] {
            r.read_frame(i, &mut f).unwrap();
            assert_eq!(f, test_frame(&desc, i));
        }
        assert!(matches!(r.read_frame(9, &mut f), Err(CaptureError::NoSuchFrame { index: 9, count: 9 })));
        assert_eq!(r.entries()[3].counter, 1003);
    }
}

#[test]
fn a_writer_that_never_finished_leaves_every_frame_readable() {
    let desc = small_description(16, 12);
    let bytes = capture_bytes(&desc, 5, WriterOptions::default(), false);
    let (frames, err, ending) = read_all(&bytes);
    assert!(err.is_none());
    assert_eq!(frames.len(), 5);
    assert_eq!(ending, Ending::NoIndex);
}

/// Cut the file at every byte offset inside the last record: every earlier frame comes back,
/// then "truncated in frame N at byte B".
#[test]
fn truncation_at_every_offset_of_the_last_record() {
    let desc = small_description(16, 12);
    let frames = 4u64;
    let unfinished = capture_bytes(&desc, frames, WriterOptions::default(), false);
    let finished = capture_bytes(&desc, frames, WriterOptions::default(), true);
    let idx = IndexedReader::new(Cursor::new(&finished)).unwrap();
    let last_start = idx.entries()[frames as usize - 1].offset as usize;
    let last_end = unfinished.len();
    for cut in last_start + 1..last_end {
        let (got, err, ending) = read_all(&finished[..cut]);
        assert_eq!(got.len() as u64, frames - 1, "cut at {cut}");
        for (i, f) in got.iter().enumerate() {
            assert_eq!(f, &test_frame(&desc, i as u64));
        }
        match err {
            Some(CaptureError::Truncated { frame, offset, at }) => {
                assert_eq!((frame, offset, at), (frames - 1, last_start as u64, cut as u64));
                let text = CaptureError::Truncated { frame, offset, at }.to_string();
                assert!(text.contains(&format!("truncated in frame {} at byte {cut}", frames - 1)), "{text}");
            }
            other => panic!("cut at {cut}: expected Truncated, got {other:?}"),
        }
        assert_eq!(ending, Ending::Broken);
        // Random access on the cut file rebuilds the index and finds the complete frames.
        let r = IndexedReader::new(Cursor::new(&finished[..cut])).unwrap();
        assert_eq!(r.len(), frames - 1, "cut at {cut}");
        assert!(matches!(r.index_source(), IndexSource::Scanned { stopped: Some(_) }));
    }
    // A cut anywhere inside the footer loses no frame.
    for cut in last_end..finished.len() {
        let (got, err, ending) = read_all(&finished[..cut]);
        assert!(err.is_none(), "cut at {cut}: {err:?}");
        assert_eq!(got.len() as u64, frames);
        assert_eq!(ending, if cut == last_end { Ending::NoIndex } else { Ending::DamagedIndex });
        let r = IndexedReader::new(Cursor::new(&finished[..cut])).unwrap();
        assert_eq!(r.len(), frames);
    }
}

#[test]
fn truncated_or_foreign_headers() {
    let desc = small_description(16, 12);
    let bytes = capture_bytes(&desc, 1, WriterOptions::default(), true);
    let header_end = IndexedReader::new(Cursor::new(&bytes)).unwrap().entries()[0].offset as usize;
    for cut in 0..header_end {
        match CaptureReader::new(Cursor::new(&bytes[..cut])) {
            Err(CaptureError::TruncatedHeader { at }) => assert_eq!(at, cut as u64),
            other => panic!("cut at {cut}: {:?}", other.err()),
        }
    }
    let png = b"\x89PNG\r\n\x1a\n0000000000000000";
    assert!(matches!(CaptureReader::new(Cursor::new(&png[..])), Err(CaptureError::BadMagic { .. })));
}

fn with_crc_fixed(mut bytes: Vec<u8>, header_len: usize) -> Vec<u8> {
    let crc = crc32fast::hash(&bytes[..header_len]);
    bytes[header_len..header_len + 4].copy_from_slice(&crc.to_le_bytes());
    bytes
}

#[test]
fn crafted_headers_are_rejected_without_allocating() {
    let desc = small_description(16, 12);
    let bytes = capture_bytes(&desc, 1, WriterOptions::default(), true);
    let body_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let header_len = FILE_HEADER_FIXED + body_len;

    // A newer format that this reader cannot read.
    let mut newer = bytes.clone();
    newer[8..10].copy_from_slice(&7u16.to_le_bytes());
    newer[10..12].copy_from_slice(&5u16.to_le_bytes());
    let err = CaptureReader::new(Cursor::new(with_crc_fixed(newer, header_len))).err().unwrap();
    assert!(matches!(err, CaptureError::UnsupportedVersion { version: 7, min_readable: 5 }), "{err}");

    // A newer format that still declares itself readable by version 1 is read.
    let mut compatible = bytes.clone();
    compatible[8..10].copy_from_slice(&2u16.to_le_bytes());
    let r = CaptureReader::new(Cursor::new(with_crc_fixed(compatible, header_len))).unwrap();
    assert_eq!(r.version(), 2);

    // An absurd header length.
    let mut huge = bytes.clone();
    huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(CaptureReader::new(Cursor::new(huge)), Err(CaptureError::HeaderTooLarge { .. })));

    // A header whose text asks for an absurd stream size, with a valid CRC.
    let text = std::str::from_utf8(&bytes[FILE_HEADER_FIXED..header_len]).unwrap();
    let crafted = text.replacen("width = 16", "width = 4000000000", 1);
    assert_ne!(crafted, text);
    let mut file = bytes[..FILE_HEADER_FIXED].to_vec();
    file[12..16].copy_from_slice(&(crafted.len() as u32).to_le_bytes());
    file.extend_from_slice(crafted.as_bytes());
    let crc = crc32fast::hash(&file);
    file.extend_from_slice(&crc.to_le_bytes());
    let err = CaptureReader::new(Cursor::new(file)).err().unwrap();
    assert!(matches!(err, CaptureError::Header(_)), "{err}");

    // Header damage is caught by the CRC.
    let mut damaged = bytes.clone();
    damaged[FILE_HEADER_FIXED + 3] ^= 0x20;
    assert!(matches!(CaptureReader::new(Cursor::new(damaged)), Err(CaptureError::HeaderCrc { .. })));
}

#[test]
fn record_damage_names_the_frame_and_offset() {
    let desc = small_description(16, 12);
    let bytes = capture_bytes(&desc, 3, WriterOptions::default(), true);
    let idx = IndexedReader::new(Cursor::new(&bytes)).unwrap();
    let second = idx.entries()[1].offset as usize;

    // One flipped payload bit: a CRC error for frame 1, and the reader goes on to frame 2.
    let mut flipped = bytes.clone();
    flipped[second + RECORD_PREFIX + FRAME_FIXED + 5] ^= 1;
    let mut r = CaptureReader::new(Cursor::new(&flipped)).unwrap();
    let mut f = Frame::default();
    assert!(r.next_frame(&mut f).unwrap());
    match r.next_frame(&mut f) {
        Err(CaptureError::RecordCrc { frame: 1, offset, .. }) => assert_eq!(offset, second as u64),
        other => panic!("{other:?}"),
    }
    assert!(r.next_frame(&mut f).unwrap());
    assert_eq!(f, test_frame(&desc, 2));
    // The footer is intact, so random access still reaches the good frames.
    let mut ir = IndexedReader::new(Cursor::new(&flipped)).unwrap();
    ir.read_frame(2, &mut f).unwrap();
    assert!(matches!(ir.read_frame(1, &mut f), Err(CaptureError::RecordCrc { frame: 1, .. })));

    // An absurd record length is refused before anything is allocated for it.
    let mut long = bytes.clone();
    long[second + 4..second + 8].copy_from_slice(&u32::MAX.to_le_bytes());
    let (got, err, _) = read_all(&long);
    assert_eq!(got.len(), 1);
    assert!(matches!(err, Some(CaptureError::RecordTooLarge { frame: 1, .. })), "{err:?}");

    // A broken tag.
    let mut tag = bytes.clone();
    tag[second] = b'X';
    let (got, err, _) = read_all(&tag);
    assert_eq!(got.len(), 1);
    assert!(matches!(err, Some(CaptureError::BadRecordTag { frame: 1, .. })), "{err:?}");
}

#[test]
fn frames_that_do_not_match_the_stream_are_refused() {
    let desc = small_description(16, 12);
    let mut w = CaptureWriter::new(Vec::new(), &desc, WriterOptions::default()).unwrap();
    let mut f = test_frame(&desc, 1);
    f.depth.pop();
    assert!(matches!(w.write_frame(&f), Err(CaptureError::FrameMismatch { frame: 0, .. })));
    let mut f = test_frame(&desc, 1);
    f.mask.as_mut().unwrap().push(1);
    assert!(matches!(w.write_frame(&f), Err(CaptureError::FrameMismatch { .. })));
    w.write_frame(&test_frame(&desc, 1)).unwrap();
    assert_eq!(w.frames_written(), 1);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
    /// Any single-byte change, or a run of bytes overwritten, anywhere in a file: the readers
    /// never panic, and every frame they do return is one that was written.
    #[test]
    fn mutated_files_never_panic(pos in any::<prop::sample::Index>(), len in 1usize..16, value in any::<u8>(), xor in any::<bool>()) {
        let desc = small_description(16, 12);
        let mut bytes = capture_bytes(&desc, 3, WriterOptions::default(), true);
        let start = pos.index(bytes.len());
        for b in bytes.iter_mut().skip(start).take(len) {
            if xor { *b ^= value | 1 } else { *b = value }
        }
        let originals: Vec<Frame> = (0..3).map(|i| test_frame(&desc, i)).collect();
        if let Ok(mut r) = CaptureReader::new(Cursor::new(&bytes)) {
            let mut f = Frame::default();
            for _ in 0..10 {
                match r.next_frame(&mut f) {
                    Ok(true) => prop_assert!(originals.contains(&f)),
                    Ok(false) => break,
                    Err(_) => {}
                }
            }
        }
        if let Ok(mut r) = IndexedReader::new(Cursor::new(&bytes)) {
            let mut f = Frame::default();
            for i in 0..r.len().min(10) {
                if r.read_frame(i, &mut f).is_ok() {
                    prop_assert!(originals.contains(&f));
                }
            }
        }
    }
}

fn write_file(dir: &tempfile::TempDir, frames: u64) -> std::path::PathBuf {
    let desc = small_description(16, 12);
    let path = dir.path().join("s.bsc");
    let mut w =
        CaptureWriter::create(&path, &desc, WriterOptions { sync_every: Some(2), ..Default::default() })
            .unwrap();
    for i in 0..frames {
        w.write_frame(&test_frame(&desc, i)).unwrap();
    }
    w.finish().unwrap();
    path
}

#[test]
fn replay_at_the_recorded_rate_sleeps_between_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, 4);
    let opts = ReplayOptions { pacing: Pacing::Recorded { speed: 1.0 }, looping: false };
    let mut src = CaptureSource::with_clock(&path, opts, ManualClock::default()).unwrap();
    let mut f = Frame::default();
    assert!(matches!(src.next_frame(&mut f), Err(brickseg::source::SourceError::NotStarted)));
    src.start().unwrap();
    let mut n = 0;
    while src.next_frame(&mut f).unwrap() {
        n += 1;
    }
    assert_eq!(n, 4);
    assert_eq!(src.clock().sleeps, vec![Duration::from_micros(33_333); 3]);
    src.stop().unwrap();
}

#[test]
fn replay_loops_with_monotonic_time_and_counters() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, 3);
    let opts = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: true };
    let mut src = CaptureSource::open(&path, opts).unwrap();
    src.start().unwrap();
    let mut f = Frame::default();
    let mut seen = Vec::new();
    for _ in 0..7 {
        assert!(src.next_frame(&mut f).unwrap());
        seen.push((f.counter, f.device_timestamp_us));
    }
    for pair in seen.windows(2) {
        assert!(pair[1].0 > pair[0].0 && pair[1].1 > pair[0].1, "{seen:?}");
    }
    // Loop 2 starts one frame period after loop 1 ended.
    assert_eq!(seen[3].1 - seen[2].1, 33_333);
    let desc = small_description(16, 12);
    assert_eq!(f.depth, test_frame(&desc, 0).depth);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    /// A valid header followed by arbitrary bytes, or arbitrary bytes alone: both readers
    /// return and deliver no frame (this is the fuzz target's body, run in the normal suite).
    #[test]
    fn arbitrary_bytes_after_a_valid_header(tail in prop::collection::vec(any::<u8>(), 0..600), keep_header in any::<bool>()) {
        let desc = small_description(8, 6);
        let full = capture_bytes(&desc, 1, WriterOptions::default(), true);
        let header_end = IndexedReader::new(Cursor::new(&full)).unwrap().entries()[0].offset as usize;
        let mut bytes = if keep_header { full[..header_end].to_vec() } else { Vec::new() };
        bytes.extend_from_slice(&tail);
        let (streamed, indexed) = exercise_readers(&bytes);
        // Random bytes never pass for a frame record: its CRC would have to match by chance.
        prop_assert_eq!((streamed, indexed), (0, 0));
    }
}

/// A looping replay of a capture cut inside its last record (a killed recording, a copy that
/// stopped) loops over the whole frames before the cut instead of ending (issue 16 item 4).
#[test]
fn a_looping_replay_of_a_cut_capture_loops_over_its_whole_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, 4);
    let bytes = std::fs::read(&path).unwrap();
    let last = IndexedReader::new(Cursor::new(&bytes)).unwrap().entries()[3].offset as usize;
    std::fs::write(&path, &bytes[..last + RECORD_PREFIX + 3]).unwrap();
    let desc = small_description(16, 12);
    let looping = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: true };
    let mut src = CaptureSource::open(&path, looping).unwrap();
    src.start().unwrap();
    let mut f = Frame::default();
    let mut counters = Vec::new();
    for i in 0..10u64 {
        assert!(src.next_frame(&mut f).unwrap(), "frame {i}");
        assert_eq!(f.depth, test_frame(&desc, i % 3).depth, "frame {i}");
        counters.push(f.counter);
    }
    assert!(counters.windows(2).all(|w| w[1] > w[0]), "{counters:?}");
    // Played once, the same file still ends with the error that says where.
    let once = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false };
    let mut src = CaptureSource::open(&path, once).unwrap();
    src.start().unwrap();
    for _ in 0..3 {
        assert!(src.next_frame(&mut f).unwrap());
    }
    let err = src.next_frame(&mut f).unwrap_err();
    assert!(
        matches!(
            &err,
            brickseg::source::SourceError::Recording { source, recoverable: false }
                if matches!(source.downcast_ref(), Some(CaptureError::Truncated { frame: 3, .. }))
        ),
        "{err}"
    );
}

/// A capture with no frame a replay could send is refused when it is opened, so that
/// `run --check-config` fails instead of `run` exiting 0 having sent nothing (issue 16 item 4).
#[test]
fn a_capture_with_no_readable_frame_is_refused_at_open() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, 2);
    let bytes = std::fs::read(&path).unwrap();
    let entries = IndexedReader::new(Cursor::new(&bytes)).unwrap().entries().to_vec();
    let opts = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: true };
    // The header and a few bytes of the first record.
    std::fs::write(&path, &bytes[..entries[0].offset as usize + 5]).unwrap();
    let err = CaptureSource::open(&path, opts).err().expect("a header-only capture was accepted");
    let text = err.to_string();
    assert!(matches!(err, CaptureError::NoReadableFrame { records: 0, .. }), "{text}");
    assert!(text.contains("no readable frame") && text.contains("truncated in frame 0"), "{text}");
    // Every record damaged: the reader steps over each, and there is still nothing to send.
    let mut damaged = bytes.clone();
    for e in &entries {
        damaged[e.offset as usize + RECORD_PREFIX + FRAME_FIXED + 5] ^= 1;
    }
    std::fs::write(&path, &damaged).unwrap();
    let err = CaptureSource::open(&path, opts).err().expect("a capture of damaged frames was accepted");
    let text = err.to_string();
    assert!(matches!(err, CaptureError::NoReadableFrame { records: 2, .. }), "{text}");
    assert!(text.contains("CRC mismatch"), "{text}");
    // One good frame is enough.
    damaged[entries[1].offset as usize + RECORD_PREFIX + FRAME_FIXED + 5] ^= 1;
    std::fs::write(&path, &damaged).unwrap();
    CaptureSource::open(&path, opts).unwrap();
}
