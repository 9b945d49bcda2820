//! Tests on a real camera through rusb. They are `#[ignore]`d so the normal suite (and CI,
//! which has no USB) never runs them, and each one returns early, passing, when no camera is on
//! the bus.
//!
//! To run them on a machine with a D435 (or D435i / D415) on a USB 3 port, with the udev rule of
//! `firmware_notes/udev.md` installed (or as root):
//!
//! ```sh
//! cargo test -p uvc --test hardware -- --ignored --nocapture --test-threads=1
//! ```
//!
//! They read and stream only; nothing is written to the camera except the probe/commit needed to
//! stream, so advanced-mode state and the depth table are left as they were.

#![cfg(feature = "rusb")]

use std::sync::Arc;
use std::time::{Duration, Instant};

use uvc::device::{Camera, HwmPipe};
use uvc::stream::{StreamKind, StreamOptions, StreamRequest, Streamer};
use uvc::transport::rusb::Usb;
use uvc::{Connector, ErrorKind};

#[test]
fn context_creation_never_panics_without_usb() {
    // On CI (no usbfs) this is an Err; with USB it lists devices. Either way no panic: the
    // global libusb context is never used (../shared/rust-crates.md section 3.1).
    match Usb::new().and_then(|u| u.list()) {
        Ok(cams) => eprintln!("{} camera(s) on the bus", cams.len()),
        Err(e) => eprintln!("no USB here: {e}"),
    }
}

fn first_camera() -> Option<Camera> {
    let usb = match Usb::new() {
        Ok(u) => u,
        Err(e) => {
            eprintln!("skipping: no USB ({e})");
            return None;
        }
    };
    let cams = usb.list().ok()?;
    let Some(info) = cams.first() else {
        eprintln!("skipping: no D435/D435i/D415 on the bus");
        return None;
    };
    eprintln!("found {info:?}");
    let t = usb.open(info).expect("open (permission? see firmware_notes/udev.md)");
    Some(Camera::open(Box::new(t), HwmPipe::Xu).expect("claim interfaces"))
}

#[test]
#[ignore = "needs a RealSense camera on the bus; see the module docs"]
fn hardware_info_and_calibration() {
    let Some(cam) = first_camera() else { return };
    let info = cam.info().expect("GVD / UAMG");
    eprintln!("{info:?}");
    eprintln!("{}", info.link.describe());
    assert!(info.firmware >= uvc::hwm::MIN_FIRMWARE_D435, "firmware {}", info.firmware);
    let (coef, rgb) = cam.calibration().expect("calibration tables with valid CRC");
    eprintln!("baseline {} mm, depth 848x480 {:?}", coef.baseline_mm, coef.depth_intrinsics(848, 480));
    eprintln!(
        "colour 640x480 {:?}, depth->colour {:?}",
        rgb.color_intrinsics(640, 480),
        rgb.depth_to_color()
    );
    match cam.xu().temperatures() {
        Ok(t) => eprintln!("temperatures {t:?}"),
        Err(e) => eprintln!("temperatures: {e}"),
    }
}

#[test]
#[ignore = "needs a RealSense camera on a USB 3 port; see the module docs"]
fn hardware_stream_depth_for_two_seconds() {
    let Some(cam) = first_camera() else { return };
    let fps = if cam.link == uvc::descriptors::Link::Usb3 { 90 } else { 15 };
    let (w, h) = if cam.link == uvc::descriptors::Link::Usb3 { (848, 480) } else { (640, 480) };
    let usb = Usb::new().expect("usb");
    let connector: Arc<dyn Connector> = Arc::new(usb.connector(None));
    let s = Streamer::start(
        cam,
        connector,
        vec![StreamRequest { kind: StreamKind::Depth, width: w, height: h, fps }],
        None,
        StreamOptions::default(),
    )
    .expect("start depth");
    let start = Instant::now();
    let mut n = 0u32;
    while start.elapsed() < Duration::from_secs(2) {
        if let Ok(f) = s.frames.recv_timeout(Duration::from_millis(500)) {
            assert_eq!(f.data.len(), usize::from(w) * usize::from(h) * 2);
            n += 1;
        }
    }
    let health: Vec<_> = s.health.try_iter().collect();
    eprintln!("{n} frames in 2 s at {fps} fps; health {health:?}");
    assert!(n >= fps, "fewer than one second's worth of frames");
    if let Err(e) = s.stop() {
        assert_ne!(e.kind(), ErrorKind::Protocol, "{e}");
    }
}

/// The measurement behind `[camera] usb_transfers`: frames the camera could not send (gaps in
/// the metadata frame counter) in 5 s of depth at 90 fps plus colour, with 1 and then 2
/// transfers in flight per stream. It prints the figures; it asserts only that frames came.
#[test]
#[ignore = "needs a RealSense camera on a USB 3 port; see the module docs"]
fn hardware_frames_lost_by_transfers_in_flight() {
    for transfers in [1, 2] {
        let Some(cam) = first_camera() else { return };
        if cam.link != uvc::descriptors::Link::Usb3 {
            eprintln!("skipping: 848x480 at 90 fps needs USB 3 ({})", cam.link.describe());
            return;
        }
        let usb = Usb::new().expect("usb");
        let connector: Arc<dyn Connector> = Arc::new(usb.connector(None));
        let requests = vec![
            StreamRequest { kind: StreamKind::Depth, width: 848, height: 480, fps: 90 },
            StreamRequest { kind: StreamKind::Color, width: 848, height: 480, fps: 60 },
        ];
        let opts = StreamOptions { transfers, ..StreamOptions::default() };
        let s = Streamer::start(cam, connector, requests, None, opts).expect("start depth and colour");
        let start = Instant::now();
        let (mut depth, mut color, mut lost) = (0u32, 0u32, [0u32; 2]);
        while start.elapsed() < Duration::from_secs(5) {
            if let Ok(f) = s.frames.recv_timeout(Duration::from_millis(500)) {
                match f.kind {
                    StreamKind::Depth => depth += 1,
                    StreamKind::Color => color += 1,
                }
            }
            for e in s.health.try_iter() {
                if let uvc::stream::HealthEvent::FramesLost { kind, count } = e {
                    lost[usize::from(kind == StreamKind::Color)] += count;
                }
            }
        }
        eprintln!(
            "{transfers} transfer(s) in flight: depth {depth} frames, {} lost; colour {color} frames, {} lost (5 s)",
            lost[0], lost[1]
        );
        assert!(depth >= 90, "fewer than one second's worth of depth frames");
        s.stop().expect("stop");
        // Let the camera settle before the next run claims it again.
        std::thread::sleep(Duration::from_millis(500));
    }
}
