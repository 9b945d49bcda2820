//! Helpers shared by the integration tests: small stream descriptions and frames with
//! deterministic, non-trivial content.
#![allow(dead_code)]

use brickseg::frame::*;
use brickseg::pipeline::Products;

/// What the pipeline tests' own stages make of a frame: one mask and the flags; the fail-safe
/// is all brick, flagged degraded, as the daemon's.
#[derive(Debug, Default)]
pub struct MaskProducts {
    pub mask: Vec<u8>,
    pub flags: u32,
}

impl Products for MaskProducts {
    fn for_stream(desc: &StreamDescription) -> MaskProducts {
        MaskProducts { mask: Vec::with_capacity(desc.color.pixels()), flags: 0 }
    }

    fn begin_frame(&mut self) {
        self.flags = 0;
    }

    fn fail_safe(&mut self, pixels: usize) {
        self.mask.clear();
        self.mask.resize(pixels, MASK_BRICK);
        self.flags |= FLAG_DEGRADED;
    }
}

/// A D435-like description at a small size, so tests that touch every byte stay fast.
pub fn small_description(width: u32, height: u32) -> StreamDescription {
    let depth_i = Intrinsics::pinhole(
        width,
        height,
        424.2 * width as f32 / 848.0,
        425.42 * width as f32 / 848.0,
        width as f32 / 2.0,
        height as f32 / 2.0,
    );
    let mut color_i = Intrinsics::pinhole(
        width,
        height,
        600.13 * width as f32 / 848.0,
        599.74 * width as f32 / 848.0,
        width as f32 / 2.0 - 0.5,
        height as f32 / 2.0 + 0.25,
    );
    color_i.model = DistortionModel::InverseBrownConrady;
    color_i.coeffs = [0.10588, -0.03982, -0.00062, 0.00163, -0.58355];
    StreamDescription {
        device: DeviceInfo {
            model: "test".into(),
            serial: "0000".into(),
            firmware: "5.16.0.1".into(),
            usb_speed: UsbSpeed::Super,
        },
        depth: StreamInfo { width, height, format: PixelFormat::Z16, fps: 30 },
        color: StreamInfo { width, height, format: PixelFormat::Rgb8, fps: 30 },
        depth_units_um: 100.0,
        depth_intrinsics: depth_i,
        color_intrinsics: color_i,
        depth_to_color: Extrinsics {
            rotation: [1.0, 0.0, 0.0052, 0.0, 1.0, 0.0, -0.0052, 0.0, 1.0],
            translation: [0.015, 0.0, 0.0003],
        },
        baseline_mm: 50.0,
        settings: CameraSettings {
            preset: "High Accuracy".into(),
            depth_table: DepthTable {
                depth_units_um: 100,
                depth_clamp_min: 1000,
                depth_clamp_max: 2460,
                disparity_shift: 86,
            },
            laser_power_mw: Some(150.0),
        },
        provenance: vec![("generator".into(), "tests".into())],
    }
}

/// Frame `i` of a test session: depth ramps with noise, colour and mask patterns; every third
/// frame has no mask and every other frame carries metadata, to exercise both flags.
pub fn test_frame(desc: &StreamDescription, i: u64) -> Frame {
    let mut state = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let depth = (0..desc.depth.pixels())
        .map(|p| if rnd() % 17 == 0 { 0 } else { 1800 + (p % 97) as u16 + (rnd() % 5) as u16 })
        .collect();
    let color = (0..desc.color.frame_bytes()).map(|b| (b as u64 * 7 + rnd() % 3) as u8).collect();
    let mask = (!i.is_multiple_of(3)).then(|| {
        (0..desc.color.pixels())
            .map(|p| {
                if p % 11 < 2 {
                    0
                } else if p % 53 == 0 {
                    255
                } else {
                    1
                }
            })
            .collect()
    });
    let metadata = (i.is_multiple_of(2)).then(|| (0..40).map(|b| (b + i) as u8).collect());
    Frame {
        counter: 1000 + i,
        device_timestamp_us: 5_000_000 + i * 33_333,
        host_timestamp_us: 1_765_000_000_000_000 + i * 33_400,
        depth,
        color,
        mask,
        metadata,
    }
}

/// A whole capture in memory.
pub fn capture_bytes(
    desc: &StreamDescription,
    frames: u64,
    options: brickseg::capture::WriterOptions,
    finish: bool,
) -> Vec<u8> {
    let mut w = brickseg::capture::CaptureWriter::new(Vec::new(), desc, options).unwrap();
    for i in 0..frames {
        w.write_frame(&test_frame(desc, i)).unwrap();
    }
    if finish { w.finish().unwrap() } else { w.abandon() }
}

/// Every `tracing` line the test binary writes, for counting warnings ([`capture_logs`]).
#[derive(Clone, Default)]
pub struct LogLines(std::sync::Arc<std::sync::Mutex<Vec<u8>>>);

impl LogLines {
    /// What was written so far.
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.0.lock().unwrap()).into_owned()
    }
}

impl std::io::Write for LogLines {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// Sends the binary's `tracing` output to a buffer. Global, because the code under test logs
/// from its own threads: one test per binary may call it, and counts only its own lines.
pub fn capture_logs() -> LogLines {
    let log = LogLines::default();
    let writer = log.clone();
    let subscriber = tracing_subscriber::fmt().with_writer(move || writer.clone()).with_ansi(false).finish();
    tracing::subscriber::set_global_default(subscriber).expect("one log capture per test binary");
    log
}

/// The committed sample capture's two frames alternated `frames` times into `dir/ten.bsc`, with
/// frame counters 0.. and device timestamps 100 ms apart from 1 s: a longer recording for replays
/// (the daemon's tests, the golden result bytes).
pub fn sample_capture_repeated(dir: &std::path::Path, frames: u64) -> std::path::PathBuf {
    use brickseg::capture::{CaptureReader, CaptureWriter, WriterOptions};
    let root = env!("CARGO_MANIFEST_DIR");
    let mut reader =
        CaptureReader::open(std::path::Path::new(&format!("{root}/captures/red-clean.bsc"))).unwrap();
    let desc = reader.description().clone();
    let mut sample = Vec::new();
    let mut f = Frame::default();
    while reader.next_frame(&mut f).unwrap() {
        sample.push(f.clone());
    }
    let path = dir.join("ten.bsc");
    let mut w = CaptureWriter::create(&path, &desc, WriterOptions::default()).unwrap();
    for i in 0..frames {
        let mut f = sample[(i % 2) as usize].clone();
        f.counter = i;
        f.device_timestamp_us = 1_000_000 + i * 100_000;
        f.host_timestamp_us = f.device_timestamp_us;
        w.write_frame(&f).unwrap();
    }
    w.finish().unwrap();
    path
}
