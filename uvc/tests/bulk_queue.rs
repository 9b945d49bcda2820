//! Bulk transfers in flight (`Transport::bulk_in_queue`) against the simulated D435: order,
//! the error contract, and what a second transfer buys a reader that is sometimes late.
//!
//! The tests take turns ([`serial`]): the late-reader test times real sleeps against the
//! simulated frame clock, and the others build frames as fast as the CPU allows.

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::SharedBuf;
use uvc::device::{Camera, HwmPipe};
use uvc::payload;
use uvc::sim::{Fault, SimD435, SimOptions};
use uvc::stream::{
    self, HEADER_MARGIN, HealthEvent, StreamKind, StreamOptions, StreamProfile, StreamRequest, Streamer,
    counter_gap, select_profile,
};
use uvc::transport::{BulkInQueue, MAX_IN_FLIGHT};
use uvc::{Connector, ErrorKind};

fn serial() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}

/// A camera streaming 848x480 depth at `fps`, and its profile and committed frame size.
fn streaming(opts: SimOptions, fps: u32) -> (SimD435, Camera, StreamProfile, usize) {
    let sim = SimD435::new(opts);
    let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap();
    let p = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, fps).unwrap();
    let t = cam.transport();
    let size = stream::start_stream(&*t, cam.bcd_uvc_for(p.interface), &p).unwrap();
    (sim, cam, p, size)
}

fn queue(cam: &Camera, p: &StreamProfile, size: usize, depth: usize) -> Box<dyn BulkInQueue> {
    cam.transport().bulk_in_queue(p.endpoint, HEADER_MARGIN + size, depth).unwrap()
}

fn counter(bytes: &[u8], size: usize) -> u32 {
    payload::validate(bytes, size).unwrap().metadata.frame_counter.unwrap()
}

#[test]
fn frames_come_in_order_with_the_transfers_kept_in_flight() {
    let _turn = serial();
    let (_sim, cam, p, size) = streaming(SimOptions::default(), 90);
    let mut q = queue(&cam, &p, size, 3);
    assert_eq!((q.depth(), q.in_flight()), (3, 3));
    let mut counters = Vec::new();
    for _ in 0..7 {
        let bytes = q.next(Duration::from_secs(1)).unwrap();
        assert_eq!(bytes.len(), usize::from(bytes[0]) + size);
        counters.push(counter(bytes, size));
        // The buffer just returned is the caller's until the next call.
        assert_eq!(q.in_flight(), 2);
    }
    assert_eq!(counters, (0..7).collect::<Vec<u32>>());
}

#[test]
fn queue_depth_and_endpoint_are_checked() {
    let _turn = serial();
    let (_sim, cam, p, size) = streaming(SimOptions::default(), 90);
    let t = cam.transport();
    for depth in [0, MAX_IN_FLIGHT + 1] {
        let e = t.bulk_in_queue(p.endpoint, size, depth).err().expect("bad depth");
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
        assert!(e.to_string().contains("transfers in flight"), "{e}");
    }
    let e = t.bulk_in_queue(0x02, size, 2).err().expect("OUT endpoint");
    assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
    let e = t.bulk_in_queue(0x8F, size, 2).err().expect("no such endpoint");
    assert_eq!(e.kind(), ErrorKind::NotFound, "{e}");
    // A transfer smaller than the frame is an overflow, as libusb reports it.
    let mut q = t.bulk_in_queue(p.endpoint, size, 2).unwrap();
    assert_eq!(q.next(Duration::from_secs(1)).unwrap_err().kind(), ErrorKind::Overflow);
}

/// Read until the queue fails: transfers the device filled before a fault still complete.
fn first_error(q: &mut dyn BulkInQueue, timeout: Duration) -> uvc::Error {
    for _ in 0..=q.depth() {
        if let Err(e) = q.next(timeout) {
            return e;
        }
    }
    panic!("no error after {} transfers", q.depth() + 1);
}

#[test]
fn a_timeout_keeps_the_transfers_and_a_stall_cancels_them() {
    let _turn = serial();
    let (sim, cam, p, size) = streaming(SimOptions::default(), 90);
    let mut q = queue(&cam, &p, size, 2);
    q.next(Duration::from_secs(1)).unwrap();
    sim.inject(Fault::Stuck(p.endpoint));
    let e = first_error(&mut *q, Duration::from_millis(30));
    assert_eq!(e.kind(), ErrorKind::Timeout);
    assert_eq!(q.in_flight(), 2, "still submitted after a timeout");
    cam.transport().clear_halt(p.endpoint).unwrap();
    q.next(Duration::from_secs(1)).unwrap();

    sim.inject(Fault::Stall(p.endpoint));
    let e = first_error(&mut *q, Duration::from_secs(1));
    assert_eq!(e.kind(), ErrorKind::Stall);
    assert_eq!(q.in_flight(), 0, "a stall cancels every transfer");
    // Still halted: the queue submits again and gets the same answer.
    assert_eq!(q.next(Duration::from_secs(1)).unwrap_err().kind(), ErrorKind::Stall);
    cam.transport().clear_halt(p.endpoint).unwrap();
    q.next(Duration::from_secs(1)).unwrap();
    assert_eq!(q.in_flight(), 1, "both submitted again, one handed out");
}

#[test]
fn a_disconnect_ends_the_queue() {
    let _turn = serial();
    let (sim, cam, p, size) = streaming(SimOptions::default(), 90);
    let mut q = queue(&cam, &p, size, 2);
    q.next(Duration::from_secs(1)).unwrap();
    sim.inject(Fault::Disconnect);
    assert_eq!(first_error(&mut *q, Duration::from_secs(1)).kind(), ErrorKind::Disconnected);
}

/// Read `frames` frames; after every third, hold it for 1.25 frame periods (a reader that is
/// sometimes late). Returns the frames lost as the reader saw them (counter gaps) and as the
/// device counted them.
fn late_reader(depth: usize) -> (u32, u32) {
    let (sim, cam, p, size) = streaming(SimOptions { realtime: true, ..SimOptions::default() }, 15);
    let mut q = queue(&cam, &p, size, depth);
    let mut last = None;
    let mut gaps = 0;
    for i in 0..12 {
        let bytes = q.next(Duration::from_secs(1)).unwrap();
        let c = counter(bytes, size);
        gaps += last.map_or(0, |l| counter_gap(l, c));
        last = Some(c);
        if i % 3 == 2 {
            std::thread::sleep(p.period() * 5 / 4);
        }
    }
    (gaps, sim.frames_lost(p.endpoint))
}

#[test]
fn a_second_transfer_in_flight_saves_the_frames_a_late_reader_loses() {
    let _turn = serial();
    // One transfer: the frame due while the reader is late finds none and is lost, every time
    // (late by 1.25 periods is past the due time plus the device's hold). Scheduling noise can
    // only add losses.
    let (gaps, lost) = late_reader(1);
    // Reads 3, 6 and 9 follow a late hand-back (the fourth, after the last read, is not seen).
    assert!(gaps >= 3, "{gaps} frames lost with one transfer");
    assert_eq!(gaps, lost, "the reader sees exactly what the device lost");
    // Two: the second transfer takes that frame; a loss would need the reader 0.75 periods
    // (50 ms at 15 fps) later still.
    let (gaps, lost) = late_reader(2);
    assert_eq!((gaps, lost), (0, 0), "frames lost with two transfers in flight");
}

#[test]
fn frame_counter_gaps() {
    let _turn = serial();
    assert_eq!(counter_gap(7, 8), 0);
    assert_eq!(counter_gap(7, 11), 3);
    assert_eq!(counter_gap(u32::MAX, 0), 0, "the counter wraps");
    assert_eq!(counter_gap(u32::MAX - 1, 1), 2);
    assert_eq!(counter_gap(50, 0), 0, "a counter that restarts (reopen) is no loss");
    assert_eq!(counter_gap(5, 5), 0);
}

const DEPTH_90: StreamRequest = StreamRequest { kind: StreamKind::Depth, width: 848, height: 480, fps: 90 };

#[test]
fn the_streamer_reports_frames_the_camera_did_not_send() {
    let _turn = serial();
    let sim = SimD435::new(SimOptions { realtime: true, ..SimOptions::default() });
    let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap();
    let conn: Arc<dyn Connector> = Arc::new(sim.connector());
    let s = Streamer::start(cam, conn, vec![DEPTH_90], None, StreamOptions::default()).unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut got = 0;
    while got < 3 {
        assert!(Instant::now() < deadline, "no frames");
        if s.frames.recv_timeout(Duration::from_millis(100)).is_ok() {
            got += 1;
        }
    }
    sim.inject(Fault::DropFrames(0x82, 3));
    let mut seen = Vec::new();
    loop {
        assert!(Instant::now() < deadline, "no FramesLost event: {seen:?}");
        while s.frames.try_recv().is_ok() {}
        if let Ok(e) = s.health.recv_timeout(Duration::from_millis(5)) {
            // Exactly the injected 3, unless this machine also made the reader late.
            if matches!(e, HealthEvent::FramesLost { kind: StreamKind::Depth, count } if count >= 3) {
                break;
            }
            seen.push(e);
        }
    }
    s.stop().unwrap();
}

#[test]
fn the_streamer_refuses_a_bad_transfer_count() {
    let _turn = serial();
    for transfers in [0, MAX_IN_FLIGHT + 1] {
        let sim = SimD435::new(SimOptions::default());
        let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap();
        let conn: Arc<dyn Connector> = Arc::new(sim.connector());
        let opts = StreamOptions { transfers, ..StreamOptions::default() };
        let e = Streamer::start(cam, conn, vec![DEPTH_90], None, opts).err().expect("refused");
        assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
    }
}

#[test]
fn usb_trace_shows_the_queue_and_each_completion() {
    let _turn = serial();
    let sim = SimD435::new(SimOptions::default());
    let buf = SharedBuf::default();
    let t = uvc::transport::trace::TraceTransport::new(sim.open().unwrap(), Box::new(buf.clone()));
    let cam = Camera::open(Box::new(t), HwmPipe::Xu).unwrap();
    let p = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, 90).unwrap();
    let size = stream::start_stream(&*cam.transport(), cam.bcd_uvc_for(p.interface), &p).unwrap();
    let mut q = queue(&cam, &p, size, 2);
    q.next(Duration::from_secs(1)).unwrap();
    q.next(Duration::from_secs(1)).unwrap();
    let text = buf.text();
    let total = HEADER_MARGIN + size;
    assert!(text.contains(&format!("bulk IN 0x82 queue of 2 x {total} bytes -> ok")), "{text}");
    // Each completion: how many were in flight when it was awaited, its length (header +
    // pixels) and its first bytes.
    let first = text.lines().find(|l| l.contains("bulk IN 0x82 queued (2 in flight) -> ok ")).expect(&text);
    let len: usize = first.split("-> ok ").nth(1).unwrap().split(':').next().unwrap().parse().unwrap();
    assert!(len > size && len - size < 256, "{first}");
    assert!(text.contains("bulk IN 0x82 queued (1 in flight) -> ok"), "{text}");
}
