//! The live-camera frame source over the simulated D435: the same code path as the robot's
//! camera (uvc Camera, hardware monitor, depth table, probe/commit, bulk readers, pairing).

use std::sync::Arc;

use brickseg::camera::{CameraOptions, CameraSource};
use brickseg::classify::stage::raw_depth_axis;
use brickseg::config::{Config, RawConfig};
use brickseg::frame::{Frame, PixelFormat, UsbSpeed};
use brickseg::output::server::{Server, ServerConfig};
use brickseg::output::sink::OutputSink;
use brickseg::pipeline::{Products, Slot};
use brickseg::source::{FrameSource, SourceError};
use brickseg::stages::FrameProducts;
use uvc::descriptors::Link;
use uvc::sim::{SimD435, SimOptions};

fn open(options: SimOptions) -> Result<CameraSource, SourceError> {
    let sim = SimD435::new(options);
    let transport = sim.open().unwrap();
    CameraSource::open(Box::new(transport), Arc::new(sim.connector()), CameraOptions::default())
}

#[test]
fn the_description_comes_from_the_camera_and_its_depth_table() {
    let src = open(SimOptions { realtime: true, ..SimOptions::default() }).unwrap();
    let d = src.description();
    assert_eq!(d.device.serial, "012345678901");
    assert_eq!(d.device.usb_speed, UsbSpeed::Super);
    assert_eq!(d.settings.depth_table.disparity_shift, 86);
    assert_eq!(
        (d.settings.depth_table.depth_clamp_min, d.settings.depth_table.depth_clamp_max),
        (1000, 2460)
    );
    assert_eq!(d.depth_units_um, 100.0);
    assert_eq!((d.depth.width, d.depth.height, d.color.format), (848, 480, PixelFormat::Yuyv));
    assert!(d.depth_intrinsics.fx > 300.0 && d.color_intrinsics.fx > 300.0);
    assert!(d.baseline_mm > 40.0 && d.baseline_mm < 60.0, "baseline {}", d.baseline_mm);
    d.validate().unwrap();
}

#[test]
fn streams_paired_frames_of_the_simulated_wall() {
    let mut src = open(SimOptions { realtime: true, ..SimOptions::default() }).unwrap();
    let mut f = Frame::default();
    assert!(matches!(src.next_frame(&mut f), Err(SourceError::NotStarted)));
    src.start().unwrap();
    let mut last = None;
    for _ in 0..5 {
        assert!(src.next_frame(&mut f).unwrap());
        assert_eq!(f.depth.len(), 848 * 480);
        assert_eq!(f.color.len(), 848 * 480 * 2);
        // The simulated wall is at 180 mm: 1800 in 100 um units on the bricks.
        let valid: Vec<u16> = f.depth.iter().copied().filter(|&d| d != 0).collect();
        let median = {
            let mut v = valid.clone();
            v.sort_unstable();
            v[v.len() / 2]
        };
        assert!((1790..=1830).contains(&median), "median depth {median}");
        if let Some(prev) = last {
            assert!(f.device_timestamp_us > prev, "timestamps advance");
        }
        last = Some(f.device_timestamp_us);
    }
    src.stop().unwrap();
}

#[test]
fn a_usb2_link_is_refused_with_what_it_means() {
    let err = open(SimOptions { link: Link::Usb2, ..SimOptions::default() }).err().unwrap();
    let text = err.to_string();
    assert!(text.contains("USB 2") && text.contains("848x480"), "{text}");
}

/// Depth and colour at their own rates (issue 16 item 10: 90 fps could not be configured,
/// because the colour stream was asked for the depth rate and stops at 60). Every combination
/// the D435 offers at 848x480 streams on the simulated camera; the pairs come at the slower
/// rate, each colour frame with the depth frame nearest it.
#[test]
fn every_offered_depth_and_colour_rate_pairs() {
    for depth_fps in [6, 15, 30, 60, 90] {
        for color_fps in [6, 15, 30, 60] {
            let sim = SimD435::new(SimOptions { realtime: true, ..SimOptions::default() });
            let options = CameraOptions {
                fps: depth_fps,
                color_fps,
                pair_tolerance_us: brickseg::camera::pair_tolerance_us(depth_fps, color_fps),
                ..CameraOptions::default()
            };
            let mut src =
                CameraSource::open(Box::new(sim.open().unwrap()), Arc::new(sim.connector()), options)
                    .unwrap();
            let d = src.description();
            assert_eq!((d.depth.fps, d.color.fps), (depth_fps, color_fps));
            src.start().unwrap();
            let mut f = Frame::default();
            let mut stamps = Vec::new();
            for _ in 0..4 {
                assert!(src.next_frame(&mut f).unwrap(), "{depth_fps}/{color_fps}");
                assert_eq!((f.depth.len(), f.color.len()), (848 * 480, 848 * 480 * 2));
                stamps.push(f.device_timestamp_us);
            }
            src.stop().unwrap();
            // Pairs a whole number of the slower stream's periods apart (one, or more where
            // the loaded machine lost frames), give or take the half period of the faster
            // stream by which the nearest partner may miss (the stamp is the depth frame's).
            let period = 1_000_000 / u64::from(depth_fps.min(color_fps));
            let slack = 0.6 * 1e6 / f64::from(depth_fps.max(color_fps)) + 0.1 * period as f64;
            for w in stamps.windows(2) {
                let gap = w[1] - w[0];
                let periods = (gap as f64 / period as f64).round();
                assert!(
                    periods >= 1.0 && (gap as f64 - periods * period as f64).abs() <= slack,
                    "{depth_fps}/{color_fps}: pairs {gap} us apart, period {period} us: {stamps:?}"
                );
            }
        }
    }
}

/// Opening the source (identity, calibration, preset and depth table) sends every
/// hardware-monitor command with a status request pending (issue 16 item 16).
#[test]
fn opening_the_camera_keeps_a_status_request_pending_around_its_commands() {
    let sim = SimD435::new(SimOptions { realtime: true, ..SimOptions::default() });
    let options = CameraOptions {
        depth: uvc::depth_config::DepthConfig {
            preset: Some(uvc::advanced::Preset::HighAccuracy),
            ..Default::default()
        },
        ..CameraOptions::default()
    };
    let src = CameraSource::open(Box::new(sim.open().unwrap()), Arc::new(sim.connector()), options).unwrap();
    // At most a stray one in the moment between two requests (uvc's sim_camera test says why).
    assert!(sim.hwm_commands_unpowered() <= 2, "{}", sim.hwm_commands_unpowered());
    drop(src);
}

/// `[camera.depth]` decides the working range (issue 15 item 5): the table the daemon writes is
/// read back into the stream description, and the output's out-of-range flag and the raw-depth
/// models' table axis follow it. A wall at 260 mm is out of range with the shipped table
/// (100..246 mm) and in range with one reaching 300 mm.
#[test]
fn the_configured_depth_table_decides_the_working_range() {
    let shipped = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/config/brickseg.toml"));
    let text = std::fs::read_to_string(shipped).unwrap();
    let farther = text.replace("clamp_max = 2460", "clamp_max = 3000");
    assert_ne!(farther, text);
    for (config_text, range, hi, flagged) in
        [(text, (100.0, 246.0), 250.0, 1), (farther, (100.0, 300.0), 300.0, 0)]
    {
        let raw: RawConfig = toml::from_str(&config_text).unwrap();
        let config = Config::from_raw(raw, shipped).unwrap();
        let sim = SimD435::new(SimOptions::default());
        let src = CameraSource::open(
            Box::new(sim.open().unwrap()),
            Arc::new(sim.connector()),
            config.camera.clone(),
        )
        .unwrap();
        let desc = src.description();
        assert_eq!(desc.settings.depth_table.working_range_mm(), range);
        assert_eq!(raw_depth_axis(range).hi, hi);

        let server = Server::start(&ServerConfig::loopback(0), desc.color.width, desc.color.height).unwrap();
        let (mut sink, stats) = OutputSink::new(
            server.publisher(),
            desc,
            config.threshold,
            config.low_confidence_band,
            Arc::new(|| 0),
        );
        assert_eq!(stats.working_range_mm, range);
        let mut slot = Slot::<FrameProducts>::for_stream(desc);
        slot.products.fail_safe(desc.color.pixels());
        slot.products.pre.wall_distance_mm = 260.0;
        brickseg::pipeline::Sink::consume(&mut sink, &slot);
        assert_eq!(stats.out_of_range.load(std::sync::atomic::Ordering::Relaxed), flagged, "{range:?}");
    }
}

/// The depth-to-colour extrinsics in the description move a point as the calibration table's do
/// (uvc keeps librealsense's column-major rotation, a frame row-major: copied as they are, the
/// simulated D435's 0.5 degree about y would turn the other way, some 10 px at 180 mm).
#[test]
fn the_description_moves_points_as_the_calibration_does() {
    let sim = SimD435::new(SimOptions::default());
    let (_, rgb) = uvc::device::Camera::open(Box::new(sim.open().unwrap()), uvc::device::HwmPipe::Xu)
        .unwrap()
        .calibration()
        .unwrap();
    let d2c = rgb.depth_to_color();
    assert!(d2c.rotation[2].abs() > 1e-3, "the simulated D435 is rotated: {:?}", d2c.rotation);
    let src = open(SimOptions::default()).unwrap();
    let e = src.description().depth_to_color;
    for p in [[0.05, -0.03, 0.18], [-0.08, 0.04, 0.24], [0.0, 0.0, 0.1]] {
        let (want, got) = (d2c.transform(p), e.transform(p));
        for k in 0..3 {
            assert!((want[k] - got[k]).abs() < 1e-6, "{p:?}: calibration {want:?}, description {got:?}");
        }
    }
}
