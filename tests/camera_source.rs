//! The live-camera frame source over the simulated D435: the same code path as the robot's
//! camera (uvc Camera, hardware monitor, depth table, probe/commit, bulk readers, pairing).

use std::sync::Arc;

use brickseg::camera::{CameraOptions, CameraSource};
use brickseg::frame::{Frame, PixelFormat, UsbSpeed};
use brickseg::source::{FrameSource, SourceError};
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
