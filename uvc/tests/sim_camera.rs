//! The configure-and-stream sequence against the simulated D435, through the same code paths
//! the real camera uses (Camera, HwMonitor, advanced mode, probe/commit, stream readers).

mod common;

use std::sync::Arc;
use std::time::{Duration, Instant};

use common::SharedBuf;
use uvc::advanced::{self, DepthControl, DepthTable, Preset, Query};
use uvc::depth_config::DepthConfig;
use uvc::descriptors::Link;
use uvc::device::{Camera, HwmPipe};
use uvc::hwm::{Command, HwMonitor, HwmStatus, Route};
use uvc::sim::{Fault, SimD435, SimOptions};
use uvc::stream::{HealthEvent, Pairer, StreamKind, StreamOptions, StreamRequest, Streamer, select_profile};
use uvc::{Connector, ErrorKind, Transport};

/// The firmware's depth table in the client's type (the simulator keeps its own).
fn as_client(t: uvc::sim::FirmwareDepthTable) -> DepthTable {
    DepthTable {
        depth_units: t.depth_units,
        depth_clamp_min: t.depth_clamp_min,
        depth_clamp_max: t.depth_clamp_max,
        disparity_mode: t.disparity_mode,
        disparity_shift: t.disparity_shift,
    }
}

fn sim(opts: SimOptions) -> (SimD435, Camera) {
    let sim = SimD435::new(opts);
    let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap();
    (sim, cam)
}

#[test]
fn claiming_needs_the_kernel_driver_detached() {
    let sim = SimD435::new(SimOptions::default());
    let t = sim.open().unwrap();
    let e = t.claim_interface(0).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Busy);
    assert_eq!(e.raw(), Some(-6));
    t.detach_kernel_driver(0).unwrap();
    t.claim_interface(0).unwrap();
}

/// Closing the camera gives each video interface back to the kernel driver it was taken from
/// (issue 16 item 17: uvcvideo was never re-attached, so the camera stayed unusable to other
/// programs until it was re-plugged).
#[test]
fn closing_the_camera_gives_the_interfaces_back_to_uvcvideo() {
    let sim = SimD435::new(SimOptions::default());
    let video: Vec<u8> = (0..8).filter(|&i| sim.kernel_bound(i)).collect();
    assert!(video.contains(&0) && video.len() >= 3, "{video:?}");
    let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap();
    assert!(video.iter().all(|&i| !sim.kernel_bound(i)), "claimed from the driver");
    drop(cam);
    assert!(video.iter().all(|&i| sim.kernel_bound(i)), "given back");
    // A second open works as the first did.
    drop(Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu).unwrap());
    assert!(video.iter().all(|&i| sim.kernel_bound(i)));
    // Re-attaching refuses a claimed interface and one no driver had.
    let t = sim.open().unwrap();
    assert!(t.detach_kernel_driver(0).unwrap());
    assert!(!t.detach_kernel_driver(0).unwrap(), "nothing left to detach");
    t.claim_interface(0).unwrap();
    assert_eq!(t.attach_kernel_driver(0).unwrap_err().kind(), ErrorKind::Busy);
    t.release_interface(0).unwrap();
    t.attach_kernel_driver(0).unwrap();
    assert!(sim.kernel_bound(0));
}

/// Hardware-monitor commands outside streaming go out with a status request pending, as
/// librealsense's `invoke_powered` keeps one (issue 16 item 16); without the guard the
/// simulated firmware counts them.
#[test]
fn commands_outside_streaming_run_with_a_status_request_pending() {
    let (sim, cam) = sim(SimOptions::default());
    let before = sim.hwm_commands_unpowered();
    cam.info().unwrap();
    assert!(sim.hwm_commands_unpowered() > before, "the count sees an unpowered command");
    let counted = sim.hwm_commands_unpowered();
    let commands = |sim: &SimD435| sim.log().iter().filter(|l| l.starts_with("HWM")).count();
    let sent = commands(&sim);
    {
        let _powered = uvc::stream::Powered::up(&cam).unwrap();
        cam.info().unwrap();
        cam.calibration().unwrap();
        cam.configure(&DepthConfig { preset: Some(Preset::HighAccuracy), ..DepthConfig::default() }).unwrap();
    }
    // One request is pending at a time, and the next follows the last at once (as in
    // librealsense, whose callback resubmits it): a command may fall into that moment on a
    // loaded machine, so a stray one or two of the many are let pass.
    let sent = commands(&sim) - sent;
    let unpowered = sim.hwm_commands_unpowered() - counted;
    assert!(sent >= 20 && unpowered <= 2, "{unpowered} of {sent} commands without a status request");
    // The guard's reader has stopped: nothing is pending now.
    cam.info().unwrap();
    assert!(sim.hwm_commands_unpowered() > counted);
}

#[test]
fn only_d435_d435i_d415_are_accepted() {
    for (pid, ok) in [(0x0B07, true), (0x0B3A, true), (0x0AD3, true), (0x0B5C, false), (0x0ADB, false)] {
        let sim = SimD435::new(SimOptions { product_id: pid, ..SimOptions::default() });
        match Camera::open(Box::new(sim.open().unwrap()), HwmPipe::Xu) {
            Ok(c) => assert!(ok && c.device.product_id == pid, "{pid:#06x} accepted"),
            Err(e) => {
                assert!(!ok, "{pid:#06x} rejected: {e}");
                assert_eq!(e.kind(), ErrorKind::NotFound);
            }
        }
    }
}

#[test]
fn info_over_xu_and_bulk() {
    let (_sim, cam) = sim(SimOptions::default());
    let info = cam.info().unwrap();
    assert_eq!(info.model, "Intel RealSense D435");
    assert_eq!(info.serial, "012345678901");
    assert_eq!(info.firmware.to_string(), "5.14.0.0");
    assert_eq!(info.link, Link::Usb3);
    assert!(info.advanced_mode);
    assert_eq!(info.depth_table, Some(as_client(uvc::sim::DEFAULT_DEPTH_TABLE)));
    assert_eq!(info.hwm_route, Route::Xu { interface: 0, unit: 3 });
    drop(cam);

    let sim = SimD435::new(SimOptions::default());
    let cam = Camera::open(Box::new(sim.open().unwrap()), HwmPipe::BulkIfPresent).unwrap();
    assert_eq!(cam.hwm().route(), Route::Bulk { interface: 5, out_ep: 0x01, in_ep: 0x81 });
    assert_eq!(cam.info().unwrap().serial, "012345678901");
}

#[test]
fn hwm_errors_are_typed_with_the_raw_code() {
    let (sim, cam) = sim(SimOptions::default());
    let e = cam.hwm().execute(&Command::new(0x77, [0; 4])).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device(HwmStatus::WrongCommand));
    assert_eq!(e.raw(), Some(-1));
    let e = cam.hwm().calibration_table(99).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device(HwmStatus::CalibrationWrongTableId));
    sim.inject(Fault::HwmError(uvc::sim::wire::status::HW_NOT_READY));
    let e = cam.hwm().gvd().unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device(HwmStatus::HwNotReady));
    assert!(e.is_transient());
    assert!(cam.hwm().gvd().is_ok(), "the fault is one-shot");
}

#[test]
fn transient_xu_stalls_are_retried() {
    let (sim, cam) = sim(SimOptions::default());
    sim.inject(Fault::XuStall(5));
    assert_eq!(cam.info().unwrap().serial, "012345678901");
    assert!(cam.xu().exposure_us().is_ok());
}

#[test]
fn xu_requests_that_time_out_are_retried_like_stalls() {
    // A slow GET_CUR (LIBUSB_ERROR_TIMEOUT) is retried as librealsense retries any failed XU
    // request, 100 tries 10 ms apart; it failed at once when only STALLs were retried.
    let (sim, cam) = sim(SimOptions::default());
    sim.inject(Fault::XuTimeout(3));
    assert_eq!(cam.info().unwrap().serial, "012345678901");
    assert!(cam.xu().exposure_us().is_ok());
    // More failures than tries: the error names the timeout.
    sim.inject(Fault::XuTimeout(uvc::xu::XU_RETRIES + 5));
    let err = cam.xu().exposure_us().unwrap_err();
    assert_eq!(err.kind(), ErrorKind::Timeout, "{err}");
}

#[test]
fn calibration_tables_give_intrinsics_and_extrinsics() {
    let (_sim, cam) = sim(SimOptions::default());
    let (coef, rgb) = cam.calibration().unwrap();
    assert!((coef.baseline_mm.abs() - 50.02).abs() < 1e-4);
    let d = coef.depth_intrinsics(848, 480);
    assert_eq!([d.fx, d.fy, d.ppx, d.ppy], uvc::sim::SIM_DEPTH_848);
    let c = rgb.color_intrinsics(1920, 1080);
    assert!((c.fx - 1380.0).abs() < 1e-2 && (c.ppx - 965.0).abs() < 1e-2 && (c.ppy - 545.0).abs() < 1e-2);
    let c640 = rgb.color_intrinsics(640, 480);
    // 640x480 is the 1440x1080 centre of the calibrated image scaled by 480/1080.
    let s = 480.0 / 1080.0;
    assert!((c640.fx - 1380.0 * s).abs() < 1e-2 && (c640.fy - 1380.0 * s).abs() < 1e-2, "{c640:?}");
    // Depth-to-colour undoes colour-to-depth.
    let d2c = rgb.depth_to_color();
    let p = [0.01, -0.02, 0.18];
    let back = rgb.color_to_depth().transform(d2c.transform(p));
    for k in 0..3 {
        assert!((back[k] - p[k]).abs() < 1e-6);
    }
    // The colour imager sits about 15 mm along +x of the depth origin.
    assert!((d2c.translation[0] - 0.0148).abs() < 2e-4, "{:?}", d2c.translation);
}

#[test]
fn temperatures_are_valid_only_while_streaming() {
    let (_sim, cam) = sim(SimOptions::default());
    let t = cam.xu().temperatures().unwrap();
    assert_eq!((t.projector_c, t.asic_c), (None, None));
}

#[test]
fn depth_table_read_modify_write_is_verified() {
    let (sim, cam) = sim(SimOptions::default());
    let cfg = DepthConfig::default();
    let t = cam.configure(&cfg).unwrap();
    assert_eq!(
        t,
        DepthTable {
            depth_units: 100,
            depth_clamp_min: 1000,
            depth_clamp_max: 2460,
            disparity_mode: 0,
            disparity_shift: 86
        }
    );
    assert_eq!(as_client(sim.depth_table()), t);
    // Outside the device's range: refused before anything is written.
    let bad = DepthConfig { disparity_shift: 600, ..cfg };
    let e = cam.configure(&bad).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    assert_eq!(sim.depth_table().disparity_shift, 86);
    // The firmware's own range check, reached by writing the group directly.
    let raw = DepthTable { disparity_shift: 9999, ..t };
    let e = advanced::set(cam.hwm(), &raw).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device(HwmStatus::ValueOutOfRange));
    assert_eq!(e.raw(), Some(-29));
}

#[test]
fn a_depth_table_write_that_did_not_stick_is_caught_on_read_back() {
    let (sim, cam) = sim(SimOptions::default());
    sim.inject(Fault::LoseSetAdv);
    let e = cam.configure(&DepthConfig::default()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Protocol);
    assert!(e.to_string().contains("read back"), "{e}");
    // A second attempt goes through.
    assert_eq!(cam.configure(&DepthConfig::default()).unwrap().disparity_shift, 86);
}

#[test]
fn presets_are_written_as_advanced_mode_tables() {
    let (_sim, cam) = sim(SimOptions::default());
    advanced::apply_preset(cam.hwm(), Preset::HighAccuracy).unwrap();
    let dc: DepthControl = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((dc.score_thresh_a, dc.score_thresh_b, dc.texture_difference_threshold), (4, 2893, 1722));
    let cfg = DepthConfig { preset: Some(Preset::Default), ..DepthConfig::default() };
    cam.configure(&cfg).unwrap();
    let dc: DepthControl = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((dc.score_thresh_a, dc.score_thresh_b), (1, 2047));
}

/// A complete Viewer-style advanced-mode file (High Accuracy with brickseg's depth table, as
/// the paper's author kept his camera; issue 16 item 18b): every group it sets is written and
/// read back, the depth controls are set, the colour sensor's controls are listed as not
/// applied; an out-of-range value names its key and leaves the camera as it was.
#[test]
fn a_viewer_json_file_is_written_and_read_back() {
    use uvc::advanced::{Census, Hdad, RauColorThresholds, Rsm};
    use uvc::viewer_json::ViewerJson;
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/viewer-high-accuracy.json"
    ))
    .unwrap();
    let json = ViewerJson::parse(&text).unwrap();
    assert_eq!(json.not_applied.len(), 14, "{:?}", json.not_applied);
    assert!(json.not_applied.iter().all(|k| k.starts_with("controls-color-") || k == "controls-depth-gain"));
    let (_sim, cam) = sim(SimOptions::default());
    cam.apply_viewer_json(&json).unwrap();
    // The stereo groups are High Accuracy's, as the preset writes them.
    let dc: DepthControl = advanced::get(cam.hwm(), Query::Current).unwrap();
    let want = Preset::HighAccuracy.groups();
    assert!(want.contains(&advanced::GroupValue::DepthControl(dc)), "{dc:?}");
    let rctc: RauColorThresholds = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((rctc.red, rctc.green, rctc.blue), (1007, 578, 803));
    let rsm: Rsm = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((rsm.rsm_bypass, rsm.remove_thresh), (0, 136));
    let hdad: Hdad = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((hdad.lambda_census, hdad.lambda_ad), (6.0, 751.0));
    let census: Census = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!((census.u_diameter, census.v_diameter), (9, 9));
    let t: DepthTable = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!(
        (t.depth_units, t.depth_clamp_min, t.depth_clamp_max, t.disparity_shift),
        (100, 1000, 2460, 86)
    );
    assert_eq!(cam.xu().laser_power().unwrap(), 150);
    assert_eq!(cam.xu().emitter().unwrap(), 1);
    assert!(cam.xu().auto_exposure().unwrap());

    // Out of the device's ranges: the key is named.
    for (from, to, key) in [
        ("\"controls-laserpower\": \"150\"", "\"controls-laserpower\": \"400\"", "controls-laserpower"),
        ("\"param-disparityshift\": \"86\"", "\"param-disparityshift\": \"900\"", "param-disparityshift"),
    ] {
        let json = ViewerJson::parse(&text.replace(from, to)).unwrap();
        let e = cam.apply_viewer_json(&json).unwrap_err().to_string();
        assert!(e.contains(key), "{e}");
    }
    // Checked before anything was written: the camera is as the good file left it.
    let t: DepthTable = advanced::get(cam.hwm(), Query::Current).unwrap();
    assert_eq!(t.disparity_shift, 86);
    assert_eq!(cam.xu().laser_power().unwrap(), 150);
    // Advanced mode off: refused, as librealsense does.
    let (_sim, off) = sim(SimOptions { advanced_mode: false, ..SimOptions::default() });
    assert_eq!(off.apply_viewer_json(&json).unwrap_err().kind(), ErrorKind::InvalidArgument);
}

#[test]
fn enabling_advanced_mode_resets_and_persists() {
    let (sim, cam) = sim(SimOptions { advanced_mode: false, ..SimOptions::default() });
    let e = cam.configure(&DepthConfig::default()).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::InvalidArgument);
    let e = advanced::get::<DepthTable>(cam.hwm(), Query::Current).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Device(HwmStatus::CommandIsLocked));
    let old = cam.transport();
    let cam = cam.ensure_advanced_mode(&sim.connector(), Duration::from_secs(2), HwmPipe::Xu).unwrap();
    assert_eq!(sim.generation(), 1, "one reset");
    assert_eq!(old.device_descriptor().unwrap_err().kind(), ErrorKind::Disconnected);
    assert!(cam.info().unwrap().advanced_mode);
    cam.configure(&DepthConfig::default()).unwrap();
    // A hardware reset keeps advanced mode but the tables return to their defaults.
    cam.hardware_reset().unwrap();
    let t = advanced::wait_for_reenumeration(&sim.connector(), Duration::from_secs(2)).unwrap();
    let cam = Camera::open(t, HwmPipe::Xu).unwrap();
    let info = cam.info().unwrap();
    assert!(info.advanced_mode);
    assert_eq!(info.depth_table, Some(as_client(uvc::sim::DEFAULT_DEPTH_TABLE)));
}

#[test]
fn hwm_over_bulk_matches_xu() {
    let sim = SimD435::new(SimOptions::default());
    let t: Arc<dyn Transport> = Arc::new(sim.open().unwrap());
    for i in [0, 5] {
        t.detach_kernel_driver(i).unwrap();
        t.claim_interface(i).unwrap();
    }
    let xu = HwMonitor::new(t.clone(), Route::Xu { interface: 0, unit: 3 });
    let bulk = HwMonitor::new(t, Route::Bulk { interface: 5, out_ep: 0x01, in_ep: 0x81 });
    assert_eq!(xu.gvd().unwrap(), bulk.gvd().unwrap());
    assert_eq!(xu.calibration_table(25).unwrap(), bulk.calibration_table(25).unwrap());
}

#[test]
fn usb2_link_offers_no_848x480_and_uses_the_xu() {
    let (_sim, cam) = sim(SimOptions { link: Link::Usb2, ..SimOptions::default() });
    assert_eq!(cam.link, Link::Usb2);
    assert!(!cam.has_vendor_interface());
    let e = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, 30).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
    assert!(e.to_string().contains("USB 2"), "{e}");
    assert!(select_profile(&cam.config, cam.link, StreamKind::Depth, 640, 480, 30).is_ok());
    assert_eq!(cam.info().unwrap().serial, "012345678901");
}

#[test]
fn profiles_come_from_the_descriptors() {
    let (_sim, cam) = sim(SimOptions::default());
    let p = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, 90).unwrap();
    assert_eq!(
        (p.interface, p.endpoint, p.format_index, p.frame_index, p.interval),
        (1, 0x82, 1, 7, 111_111)
    );
    let c = select_profile(&cam.config, cam.link, StreamKind::Color, 640, 480, 60).unwrap();
    assert_eq!(
        (c.interface, c.endpoint, c.format_index, c.frame_index, c.interval),
        (4, 0x84, 1, 5, 166_666)
    );
    let e = select_profile(&cam.config, cam.link, StreamKind::Color, 640, 480, 90).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Unsupported);
}

fn streamer(sim: &SimD435, cam: Camera, reqs: Vec<StreamRequest>, depth: Option<DepthConfig>) -> Streamer {
    let conn: Arc<dyn Connector> = Arc::new(sim.connector());
    Streamer::start(cam, conn, reqs, depth, StreamOptions::default()).unwrap()
}

const DEPTH_90: StreamRequest = StreamRequest { kind: StreamKind::Depth, width: 848, height: 480, fps: 90 };
const COLOR_60: StreamRequest = StreamRequest { kind: StreamKind::Color, width: 640, height: 480, fps: 60 };

fn wait_for(s: &Streamer, what: &str, mut pred: impl FnMut(&HealthEvent) -> bool) -> Vec<HealthEvent> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut seen = Vec::new();
    while Instant::now() < deadline {
        // Keep frames flowing so readers never block on a full queue.
        while s.frames.try_recv().is_ok() {}
        if let Ok(e) = s.health.recv_timeout(Duration::from_millis(5)) {
            let hit = pred(&e);
            seen.push(e);
            if hit {
                return seen;
            }
        }
    }
    panic!("no {what} event; saw {seen:?}");
}

fn frames(s: &Streamer, kind: StreamKind, n: usize) -> Vec<uvc::stream::VideoFrame> {
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut out = Vec::new();
    while out.len() < n {
        assert!(Instant::now() < deadline, "only {} {kind:?} frames", out.len());
        if let Ok(f) = s.frames.recv_timeout(Duration::from_millis(100))
            && f.kind == kind
        {
            out.push(f);
        }
    }
    out
}

#[test]
fn configure_and_stream_depth_and_colour() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let cfg = DepthConfig::default();
    cam.configure(&cfg).unwrap();
    let s = streamer(&sim, cam, vec![DEPTH_90, COLOR_60], Some(cfg));
    let d = frames(&s, StreamKind::Depth, 10);
    assert_eq!(d[0].data.len(), 848 * 480 * 2);
    // The wall at 180 mm in 100 µm units is 1800 (row 20 is brick, not a joint).
    let px = |f: &uvc::stream::VideoFrame, x: usize, y: usize| {
        u16::from_le_bytes([f.data[(y * 848 + x) * 2], f.data[(y * 848 + x) * 2 + 1]])
    };
    assert_eq!(px(&d[0], 0, 20), 1800);
    assert_eq!(px(&d[0], 0, 5), 1820, "joint 2 mm deeper");
    let counters: Vec<u32> = d.iter().map(|f| f.metadata.frame_counter.unwrap()).collect();
    assert!(counters.windows(2).all(|w| w[1] > w[0]), "{counters:?}");
    assert_eq!(d[0].metadata.configuration, Some((848, 480, 90)));
    let step = uvc::stream::ts_diff(d[1].pts_us, d[0].pts_us);
    assert!((11_000..=11_200).contains(&step), "PTS step {step} µs at 90 fps");
    let c = frames(&s, StreamKind::Color, 3);
    assert_eq!(c[0].data.len(), 640 * 480 * 2);
    s.stop().unwrap();
}

#[test]
fn depth_and_colour_pair_by_timestamp() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90, COLOR_60], None);
    let mut pairer = Pairer::new(5_600);
    let mut pairs = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while pairs.len() < 5 && Instant::now() < deadline {
        if let Ok(f) = s.frames.recv_timeout(Duration::from_millis(100))
            && let Some(p) = pairer.push(f)
        {
            pairs.push(p);
        }
    }
    assert_eq!(pairs.len(), 5);
    for (d, c) in &pairs {
        assert_eq!((d.kind, c.kind), (StreamKind::Depth, StreamKind::Color));
        assert!(uvc::stream::ts_diff(d.pts_us, c.pts_us).abs() <= 5_600);
    }
}

#[test]
fn stall_is_cleared_and_streaming_continues() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::Stall(0x82));
    wait_for(&s, "stall", |e| matches!(e, HealthEvent::Stall { kind: StreamKind::Depth }));
    frames(&s, StreamKind::Depth, 3);
}

#[test]
fn short_transfer_and_err_bit_frames_are_dropped() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::ShortTransfer(0x82, 1000));
    let seen = wait_for(
        &s,
        "short transfer drop",
        |e| matches!(e, HealthEvent::FrameDropped { reason, .. } if reason.contains("expected header")),
    );
    assert!(seen.iter().all(|e| !matches!(e, HealthEvent::Disconnected { .. })));
    sim.inject(Fault::ErrBit(0x82));
    wait_for(
        &s,
        "ERR drop",
        |e| matches!(e, HealthEvent::FrameDropped { reason, .. } if reason.contains("ERR")),
    );
    frames(&s, StreamKind::Depth, 2);
}

#[test]
fn watchdog_clears_halt_when_frames_stop() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::Stuck(0x82));
    wait_for(&s, "watchdog", |e| matches!(e, HealthEvent::WatchdogClearHalt { endpoint: 0x82, .. }));
    frames(&s, StreamKind::Depth, 3);
}

#[test]
fn watchdog_reopens_a_wedged_stream() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::Wedged(0x82));
    let seen =
        wait_for(&s, "reopen", |e| matches!(e, HealthEvent::WatchdogReopen { kind: StreamKind::Depth }));
    assert!(
        seen.iter().any(|e| matches!(e, HealthEvent::WatchdogClearHalt { .. })),
        "clear halt comes first: {seen:?}"
    );
    wait_for(&s, "restart", |e| matches!(e, HealthEvent::Started(p) if p.kind == StreamKind::Depth));
    frames(&s, StreamKind::Depth, 3);
}

#[test]
fn a_failed_start_is_an_error_not_a_hang() {
    let (sim, cam) = sim(SimOptions::default());
    let conn: Arc<dyn Connector> = Arc::new(sim.connector());
    let bad = StreamRequest { kind: StreamKind::Color, width: 640, height: 480, fps: 90 };
    let e = Streamer::start(cam, conn, vec![DEPTH_90, bad], None, StreamOptions::default())
        .err()
        .expect("colour at 90 fps does not exist");
    assert_eq!(e.kind(), ErrorKind::Unsupported);
}

#[test]
fn frame_buffers_are_pooled_and_a_greedy_consumer_gets_drops_not_growth() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    // Hold every frame: after the pool's 10 buffers are out, frames are dropped, not allocated.
    let held = frames(&s, StreamKind::Depth, 10);
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut saw = false;
    while !saw && Instant::now() < deadline {
        if let Ok(HealthEvent::FrameDropped { reason, .. }) = s.health.recv_timeout(Duration::from_millis(50))
        {
            saw = reason.contains("frame buffers held");
        }
    }
    assert!(saw, "no pool-exhausted drop");
    drop(held);
    frames(&s, StreamKind::Depth, 3);
}

#[test]
fn late_frame_arrives_with_its_late_timestamp() {
    // A device that holds frames as long as it takes: this test is about a late frame, and a
    // loaded machine must not turn a slow reader into lost frames here (bulk_queue.rs has those).
    let opts = SimOptions { realtime: true, device_hold: Duration::from_secs(1), ..SimOptions::default() };
    let (sim, cam) = sim(opts);
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    let mut f = frames(&s, StreamKind::Depth, 3);
    sim.inject(Fault::Late(0x82, Duration::from_millis(40)));
    // Collect everything for a while: frames queued before the fault come first.
    let until = Instant::now() + Duration::from_millis(500);
    while Instant::now() < until {
        if let Ok(x) = s.frames.recv_timeout(Duration::from_millis(20)) {
            f.push(x);
        }
    }
    let gaps: Vec<i64> = f.windows(2).map(|w| uvc::stream::ts_diff(w[1].pts_us, w[0].pts_us)).collect();
    assert!(gaps.iter().any(|&g| g > 40_000), "{gaps:?} {:?}", sim.log());
    // Frame counters stay contiguous: the frame was late, not lost.
    let counters: Vec<u32> = f.iter().map(|f| f.metadata.frame_counter.unwrap()).collect();
    assert!(counters.windows(2).all(|w| w[1] == w[0] + 1), "{counters:?}");
}

#[test]
fn disconnect_reconnects_with_backoff_and_reapplies_the_depth_table() {
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    let cfg = DepthConfig::default();
    cam.configure(&cfg).unwrap();
    let s = streamer(&sim, cam, vec![DEPTH_90, COLOR_60], Some(cfg));
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::Disconnect);
    let seen = wait_for(&s, "reconnected", |e| matches!(e, HealthEvent::Reconnected { .. }));
    assert!(seen.iter().any(|e| matches!(e, HealthEvent::Disconnected { .. })));
    assert!(seen.iter().any(|e| matches!(e, HealthEvent::Reconnecting { attempt: 1, .. })));
    assert_eq!(sim.depth_table().disparity_shift, 86, "re-applied after the reset");
    let d = frames(&s, StreamKind::Depth, 3);
    assert_eq!(u16::from_le_bytes([d[2].data[848 * 2 * 20], d[2].data[848 * 2 * 20 + 1]]), 1800);
    frames(&s, StreamKind::Color, 2);
    s.stop().unwrap();
}

#[test]
fn usb_trace_records_setup_packets_and_data() {
    let sim = SimD435::new(SimOptions::default());
    let buf = SharedBuf::default();
    let t = uvc::transport::trace::TraceTransport::new(sim.open().unwrap(), Box::new(buf.clone()));
    let cam = Camera::open(Box::new(t), HwmPipe::Xu).unwrap();
    cam.info().unwrap();
    let text = buf.text();
    assert!(text.contains("detach kernel driver 0 -> ok"), "{text}");
    // The GVD request through the XU: SET_CUR selector 1 on unit 3, interface 0.
    assert!(text.contains("control OUT bmRequestType 0x21 bRequest 0x01 wValue 0x0100 wIndex 0x0300 len 1024 -> ok 1024: 14 00 ab cd 10 00 00 00"), "{text}");
    assert!(text.contains("control IN bmRequestType 0xa1 bRequest 0x81 wValue 0x0100 wIndex 0x0300 len 1024 -> ok 1024: 10 00 00 00"), "{text}");
}

#[test]
fn probe_and_commit_send_the_size_fields_zeroed_as_librealsense_does() {
    // librealsense zeroes bytes 18..25 (dwMaxVideoFrameSize, dwMaxPayloadTransferSize) of every
    // probe/commit SET_CUR, the commit included; the device's sizes come back in GET_CUR.
    let sim = SimD435::new(SimOptions::default());
    let buf = SharedBuf::default();
    let t = uvc::transport::trace::TraceTransport::new(sim.open().unwrap(), Box::new(buf.clone()));
    let cam = Camera::open(Box::new(t), HwmPipe::Xu).unwrap();
    let p = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, 90).unwrap();
    let size = uvc::stream::start_stream(&*cam.transport(), cam.bcd_uvc_for(p.interface), &p).unwrap();
    assert_eq!(size, 848 * 480 * 2, "the device's dwMaxVideoFrameSize reached the caller");
    let text = buf.text();
    // SET_CUR (0x01) to the probe (wValue 0x0100) and the commit (0x0200) of that interface.
    let index = format!("wIndex {:#06x}", p.interface);
    let mut seen = 0;
    for control in ["0x0100", "0x0200"] {
        let head = format!("control OUT bmRequestType 0x21 bRequest 0x01 wValue {control} {index}");
        for line in text.lines().filter(|l| l.contains(&head)) {
            let hex = line.rsplit(": ").next().unwrap();
            let bytes: Vec<u8> = hex.split(' ').map(|h| u8::from_str_radix(h, 16).unwrap()).collect();
            assert!(bytes.len() >= 26, "{line}");
            assert_eq!(bytes[18..26], [0u8; 8], "{line}");
            seen += 1;
        }
    }
    assert_eq!(seen, 2, "one probe and one commit SET_CUR:\n{text}");
}

#[test]
fn a_short_probe_reply_with_the_used_fields_is_taken_a_shorter_one_is_named() {
    // librealsense ignores the transferred count of a probe GET; a reply that holds the fields
    // brickseg reads (through dwMaxVideoFrameSize) starts the stream, with the rest zero.
    let (sim, cam) = sim(SimOptions::default());
    let p = select_profile(&cam.config, cam.link, StreamKind::Depth, 848, 480, 90).unwrap();
    let bcd = cam.bcd_uvc_for(p.interface);
    assert_eq!(uvc::probe::block_len(bcd), 48, "the D435's 48-byte block");
    sim.inject(Fault::ShortProbeReply(30));
    let size = uvc::stream::start_stream(&*cam.transport(), bcd, &p).unwrap();
    assert_eq!(size, 848 * 480 * 2);
    // GET_MAX comes first: 10 bytes lack the frame size and the echoed fields.
    sim.inject(Fault::ShortProbeReply(10));
    let err = uvc::stream::start_stream(&*cam.transport(), bcd, &p).unwrap_err();
    let text = err.to_string();
    assert_eq!(err.kind(), ErrorKind::Protocol, "{text}");
    assert!(
        text.contains("GET_MAX probe") && text.contains("10 bytes") && text.contains("48-byte"),
        "{text}"
    );
    // The next negotiation, with whole replies again, works.
    assert!(uvc::stream::start_stream(&*cam.transport(), bcd, &p).is_ok());
}

#[test]
fn a_frame_with_a_short_metadata_block_is_kept_and_counted() {
    let (sim, cam) = sim(SimOptions::default());
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::ShortMetadata(0x82));
    sim.inject(Fault::ShortMetadata(0x82));
    let seen = wait_for(&s, "short metadata", |e| matches!(e, HealthEvent::MetadataShort { frames: 1, .. }));
    // The frame with the short block must not be dropped for it. While this thread waits it
    // reads no frames, so on a loaded machine the consumer queue fills and frames are dropped
    // for that; those say so and are not the frame's fault.
    assert!(
        !seen.iter().any(
            |e| matches!(e, HealthEvent::FrameDropped { reason, .. } if reason != "consumer queue full")
        ),
        "a short block drops no frame: {seen:?}"
    );
    // Frames go on, and the one with the short block came through with its counter.
    let d = frames(&s, StreamKind::Depth, 3);
    assert!(d.iter().all(|f| f.metadata.frame_counter.is_some()));
    s.stop().unwrap();
}

#[test]
fn the_usb_trace_reaches_its_file_line_by_line_through_a_buffered_writer() {
    // `--usb-trace` writes through a BufWriter; a command that fails exits without dropping it,
    // so every line must be on its way at once.
    let sim = SimD435::new(SimOptions::default());
    let buf = SharedBuf::default();
    let writer = std::io::BufWriter::with_capacity(1 << 20, buf.clone());
    let t = uvc::transport::trace::TraceTransport::new(sim.open().unwrap(), Box::new(writer));
    let cam = Camera::open(Box::new(t), HwmPipe::Xu).unwrap();
    cam.info().unwrap();
    let text = buf.text();
    assert!(text.contains("control IN bmRequestType 0xa1 bRequest 0x81"), "{text}");
    std::mem::forget(cam);
}

#[test]
fn status_packets_on_the_interrupt_endpoint_reach_the_health_events() {
    use uvc::status::StatusPacket;
    let (sim, cam) = sim(SimOptions { realtime: true, ..SimOptions::default() });
    assert_eq!(uvc::stream::status_endpoint(&cam.config), Some(0x87), "from the descriptors");
    let s = streamer(&sim, cam, vec![DEPTH_90], None);
    frames(&s, StreamKind::Depth, 2);
    sim.inject(Fault::Status(vec![0x02, 0x01, 0x01]));
    wait_for(&s, "status packet", |e| {
        matches!(e, HealthEvent::Status(StatusPacket::StreamError { interface: 1, code: 1, .. }))
    });
    // Garbage on the endpoint is reported with what was wrong; streaming goes on.
    sim.inject(Fault::Status(vec![0x07, 0x00, 0x00]));
    wait_for(
        &s,
        "malformed status",
        |e| matches!(e, HealthEvent::StatusMalformed { error } if error.contains("bStatusType")),
    );
    frames(&s, StreamKind::Depth, 2);
    s.stop().unwrap();
}
