//! Payload parsing and frame hand-off against the USB 3 data rate.
//!
//! Required rate: 848x480 Z16 at 90 fps (73.3 MB/s) plus colour. The D435's colour sensor tops
//! out at 60 fps at 848x480 (its frame list, d435-lsusb/README.md), so the budget used here is
//! depth 848x480x2 B x 90 + colour 848x480x2 B x 60 = 122.1 MB/s.
//!
//! Measured in the same run:
//! - baseline: a plain `copy_from_slice` of one depth frame (what any hand-off costs at least);
//! - `validate`: header + metadata parsing and length/ERR checks (no copy);
//! - hand-off: validate, copy the pixels into a pooled buffer, send it through a bounded
//!   channel to another thread that drops it (what a reader thread does per frame);
//! - simulated reader: frames read from the simulated camera through the real reader thread
//!   (`Streamer`) as fast as they come, which adds the simulator's own frame generation.
//!
//! Run: `cargo bench -p uvc --bench payload`. Prints medians of 15 rounds.

use std::hint::black_box;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use uvc::payload::{self, HeaderSpec};

const W: usize = 848;
const H: usize = 480;
const FRAME: usize = W * H * 2;
const ROUNDS: usize = 15;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_per_frame(frames: usize, mut f: impl FnMut()) -> f64 {
    let rounds: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..frames {
                f();
            }
            t.elapsed().as_secs_f64() / frames as f64
        })
        .collect();
    median(rounds)
}

fn main() {
    let mut transfer = Vec::new();
    payload::encode_header(
        &HeaderSpec {
            fid: false,
            err: false,
            pts: 1,
            stc: 1,
            sof: 1,
            frame_counter: 1,
            exposure_us: 8500,
            frame_interval_us: 11_111,
            size: (848, 480, 90),
            depth: true,
        },
        &mut transfer,
    );
    transfer.extend((0..FRAME).map(|i| (i % 251) as u8));

    let need_mb_s = (FRAME as f64 * 90.0 + FRAME as f64 * 60.0) / 1e6;
    let mb_s = |sec: f64| FRAME as f64 / sec / 1e6;
    println!(
        "budget: depth 848x480 Z16 @90 + colour 848x480 YUYV @60 = {need_mb_s:.1} MB/s; one depth frame = {FRAME} B, period 11.11 ms"
    );

    let mut dst = vec![0u8; FRAME];
    let base = time_per_frame(50, || {
        dst.copy_from_slice(black_box(&transfer[transfer.len() - FRAME..]));
        black_box(&dst);
    });
    println!("baseline memcpy      : {:8.1} us/frame  {:8.0} MB/s", base * 1e6, mb_s(base));

    let val = time_per_frame(2000, || {
        let p = payload::validate(black_box(&transfer), FRAME).unwrap();
        black_box(p.metadata.frame_counter);
    });
    println!(
        "validate (no copy)   : {:8.3} us/frame  ({:.0} frames/s; header and metadata only)",
        val * 1e6,
        1.0 / val
    );

    // As the reader does it: copy into a pooled buffer, send, the consumer drops it (back to
    // the pool).
    let pool = uvc::pool::FramePool::new(10, FRAME);
    let (tx, rx) = mpsc::sync_channel::<uvc::pool::FrameBuf>(8);
    let consumer = std::thread::spawn(move || {
        let mut n = 0usize;
        while let Ok(f) = rx.recv() {
            n += f.len();
        }
        n
    });
    let hand = time_per_frame(50, || {
        let p = payload::validate(&transfer, FRAME).unwrap();
        let mut buf = pool.fill(p.pixels);
        while buf.is_none() {
            std::thread::yield_now();
            buf = pool.fill(p.pixels);
        }
        tx.send(buf.unwrap()).unwrap();
    });
    drop(tx);
    black_box(consumer.join().unwrap());
    println!(
        "validate + copy + hand-off: {:8.1} us/frame  {:8.0} MB/s  ({:.1}x the budget)",
        hand * 1e6,
        mb_s(hand),
        mb_s(hand) / need_mb_s
    );

    // The real reader thread on the simulated camera, not paced (realtime: false).
    let sim = uvc::sim::SimD435::new(uvc::sim::SimOptions::default());
    let cam = uvc::device::Camera::open(Box::new(sim.open().unwrap()), uvc::device::HwmPipe::Xu).unwrap();
    let conn: Arc<dyn uvc::Connector> = Arc::new(sim.connector());
    let req =
        uvc::stream::StreamRequest { kind: uvc::stream::StreamKind::Depth, width: 848, height: 480, fps: 90 };
    let s = uvc::stream::Streamer::start(cam, conn, vec![req], None, uvc::stream::StreamOptions::default())
        .unwrap();
    let rounds: Vec<f64> = (0..ROUNDS)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..20 {
                black_box(s.frames.recv_timeout(Duration::from_secs(5)).unwrap());
            }
            t.elapsed().as_secs_f64() / 20.0
        })
        .collect();
    let sim_t = median(rounds);
    println!(
        "sim reader -> consumer: {:8.1} us/frame  {:8.0} MB/s  (includes simulated frame generation)",
        sim_t * 1e6,
        mb_s(sim_t)
    );
    s.stop().unwrap();
}
