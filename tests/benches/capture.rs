//! Capture write and read throughput at 848x480 on synthetic brick-wall frames, next to a plain
//! copy and a plain file write/read of the same bytes measured in the same run.
//!
//! `cargo bench --bench capture` (prints medians over the repetitions; set BENCH_REPS to change
//! their number). Frames come from `brickseg synth` (scenario red-clean), so compression sees
//! realistic depth noise and texture.

use std::io::{Read, Write};
use std::time::Instant;

use brickseg::capture::{CaptureReader, CaptureWriter, Codec, IndexedReader, WriterOptions};
use brickseg::frame::Frame;
use brickseg::synth::{Generator, Scenario};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cpu}, {} logical cores", std::thread::available_parallelism().map_or(0, |n| n.get()))
}

fn main() {
    let reps: usize = std::env::var("BENCH_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(7);
    let n_frames = 24u32;
    let scenario = Scenario::by_name("red-clean").expect("scenario");
    let mut generator = Generator::new(&scenario, 1);
    let desc = generator.description();
    let frames: Vec<Frame> = (0..n_frames)
        .map(|i| {
            let mut f = Frame::default();
            generator.render(i, &mut f);
            f
        })
        .collect();
    let raw_bytes: Vec<Vec<u8>> = frames
        .iter()
        .map(|f| {
            let mut b: Vec<u8> = f.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
            b.extend_from_slice(&f.color);
            b.extend_from_slice(f.mask.as_deref().unwrap_or(&[]));
            b
        })
        .collect();
    let frame_mb = raw_bytes[0].len() as f64 / 1e6;
    let dir = tempfile::tempdir().expect("temp dir");
    println!(
        "capture throughput, {}x{} depth Z16 + colour RGB8 + mask = {:.2} MB raw per frame, {n_frames} frames, median of {reps}",
        desc.depth.width, desc.depth.height, frame_mb
    );
    println!("machine: {}", machine());
    println!("{:<40} {:>10} {:>10} {:>12}", "case", "frames/s", "MB/s raw", "file MB");

    let report = |name: &str, secs: Vec<f64>, file_bytes: u64| {
        let s = median(secs);
        println!(
            "{name:<40} {:>10.1} {:>10.1} {:>12.2}",
            n_frames as f64 / s,
            n_frames as f64 * frame_mb / s,
            file_bytes as f64 / 1e6
        );
    };

    // Baselines: the same bytes copied in memory, and written to / read from a plain file.
    let mut sink = vec![0u8; raw_bytes[0].len()];
    let times = (0..reps)
        .map(|_| {
            let t = Instant::now();
            for b in &raw_bytes {
                sink.copy_from_slice(std::hint::black_box(b));
            }
            std::hint::black_box(&sink);
            t.elapsed().as_secs_f64()
        })
        .collect();
    report("baseline: memcpy", times, 0);
    let plain = dir.path().join("plain.bin");
    let times = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let mut w = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&plain).unwrap());
            for b in &raw_bytes {
                w.write_all(b).unwrap();
            }
            w.flush().unwrap();
            t.elapsed().as_secs_f64()
        })
        .collect();
    report("baseline: plain file write", times, std::fs::metadata(&plain).unwrap().len());
    let times = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let mut r = std::io::BufReader::with_capacity(1 << 20, std::fs::File::open(&plain).unwrap());
            for _ in 0..n_frames {
                r.read_exact(&mut sink).unwrap();
            }
            t.elapsed().as_secs_f64()
        })
        .collect();
    report("baseline: plain file read", times, 0);

    for (codec, label) in [(Codec::Lz4Planes, "lz4+planes"), (Codec::Raw, "raw")] {
        let path = dir.path().join(format!("{label}.bsc"));
        let times = (0..reps)
            .map(|_| {
                let t = Instant::now();
                let mut w =
                    CaptureWriter::create(&path, &desc, WriterOptions { codec, sync_every: None }).unwrap();
                for f in &frames {
                    w.write_frame(f).unwrap();
                }
                w.finish().unwrap();
                t.elapsed().as_secs_f64()
            })
            .collect();
        report(&format!("capture write ({label})"), times, std::fs::metadata(&path).unwrap().len());
        let mut f = Frame::default();
        let times = (0..reps)
            .map(|_| {
                let t = Instant::now();
                let mut r = CaptureReader::open(&path).unwrap();
                while r.next_frame(&mut f).unwrap() {}
                t.elapsed().as_secs_f64()
            })
            .collect();
        report(&format!("capture streaming read ({label})"), times, 0);
        let times = (0..reps)
            .map(|_| {
                let t = Instant::now();
                let mut r = IndexedReader::open(&path).unwrap();
                for i in (0..r.len()).rev() {
                    r.read_frame(i, &mut f).unwrap();
                }
                t.elapsed().as_secs_f64()
            })
            .collect();
        report(&format!("capture random read, reverse ({label})"), times, 0);
    }
}
