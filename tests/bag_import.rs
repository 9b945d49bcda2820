//! The real D435 recording in `../shared/captures/` (its README lists the values asserted here),
//! and damaged copies of it: cut short, or with one byte changed.

use std::path::{Path, PathBuf};

use brickseg::capture::bag::{BagError, BagImport, import_bag, scan_bag};
use brickseg::frame::{DistortionModel, PixelFormat, UsbSpeed};

const BAG: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/captures/d435_single_depth_color_640x480.bag");

fn import_real() -> BagImport {
    import_bag(Path::new(BAG)).expect("the shared D435 recording imports")
}

fn close(a: f32, b: f64, tol: f64, what: &str) {
    assert!((a as f64 - b).abs() <= tol, "{what}: {a} is not within {tol} of {b}");
}

#[test]
fn real_recording_values_match_its_readme() {
    let imp = import_real();
    let d = &imp.description;
    d.validate().unwrap();

    assert_eq!(d.device.model, "Intel RealSense D435");
    assert_eq!(d.device.serial, "728612070259");
    assert_eq!(d.device.firmware, "05.09.14.00");
    assert_eq!(d.device.usb_speed, UsbSpeed::Super); // "Usb Type Descriptor" = "3.2"

    assert_eq!((d.depth.width, d.depth.height, d.depth.format, d.depth.fps), (640, 480, PixelFormat::Z16, 6));
    assert_eq!(
        (d.color.width, d.color.height, d.color.format, d.color.fps),
        (640, 480, PixelFormat::Rgb8, 6)
    );
    assert_eq!(d.depth_units_um, 1000.0);
    assert_eq!(d.settings.depth_table.depth_units_um, 1000);
    close(d.baseline_mm, 50.17, 0.005, "baseline mm");

    // README: depth K fx = fy = 390.43, cx 331.39, cy 242.19 (two decimals, so 0.005).
    let di = &d.depth_intrinsics;
    close(di.fx, 390.43, 0.005, "depth fx");
    close(di.fy, 390.43, 0.005, "depth fy");
    close(di.ppx, 331.39, 0.005, "depth ppx");
    close(di.ppy, 242.19, 0.005, "depth ppy");
    // colour K fx 613.20, fy 613.42, cx 319.94, cy 239.18.
    let ci = &d.color_intrinsics;
    close(ci.fx, 613.20, 0.005, "colour fx");
    close(ci.fy, 613.42, 0.005, "colour fy");
    close(ci.ppx, 319.94, 0.005, "colour ppx");
    close(ci.ppy, 239.18, 0.005, "colour ppy");
    // The recording names both models "Brown Conrady" (librealsense of 2018).
    assert_eq!(di.model, DistortionModel::BrownConrady);
    assert_eq!(ci.model, DistortionModel::BrownConrady);
    assert_eq!((di.width, di.height, ci.width, ci.height), (640, 480, 640, 480));

    // Colour tf t = (0.01431, 0.00060, 0.00061) m, q = (-5e-05, 0.00646, 0.00515, 0.99997);
    // depth's tf is the identity, so depth-to-colour is the colour tf (module docs of bag.rs).
    let e = &d.depth_to_color;
    for (k, want) in [0.01431, 0.00060, 0.00061].into_iter().enumerate() {
        close(e.translation[k], want, 0.000005, "translation");
    }
    let (x, y, z, w) = (-5e-05f64, 0.00646, 0.00515, 0.99997);
    let r = [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - z * w),
        2.0 * (x * z + y * w),
        2.0 * (x * y + z * w),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - x * w),
        2.0 * (x * z - y * w),
        2.0 * (y * z + x * w),
        1.0 - 2.0 * (x * x + y * y),
    ];
    for (got, want) in e.rotation.iter().zip(r) {
        // q is printed to 5 decimals: each matrix entry is good to about 2e-5.
        close(*got, want, 3e-5, "rotation");
    }
    // Row-major, rotation about y of about 2 * 0.00646 rad: R[0][2] ~ +0.0129, R[2][0] ~ -0.0129.
    assert!(e.rotation[2] > 0.012 && e.rotation[6] < -0.012);

    // Two depth frames, one colour frame: both frames use it.
    assert_eq!(imp.frames.len(), 2);
    assert_eq!(imp.pairing.len(), 2);
    for (i, (f, p)) in imp.frames.iter().zip(&imp.pairing).enumerate() {
        assert_eq!(f.depth.len(), 640 * 480);
        assert_eq!(f.color.len(), 640 * 480 * 3);
        assert_eq!(f.mask, None);
        assert_eq!((p.depth_index, p.color_index), (i, 0));
        assert_eq!(p.delta_us, p.depth_timestamp_us.abs_diff(p.color_timestamp_us));
        assert_eq!(f.device_timestamp_us, p.depth_timestamp_us);
        let zeros = f.depth.iter().filter(|&&z| z == 0).count() as f64 / f.depth.len() as f64;
        assert!(
            (0.062..0.072).contains(&zeros),
            "frame {i}: {:.2} % zero depth, README says about 6.7 %",
            zeros * 100.0
        );
        // An office wall at about 1.5 m: the median valid depth is between 1 and 2 m.
        let mut valid: Vec<u16> = f.depth.iter().copied().filter(|&z| z != 0).collect();
        let mid = valid.len() / 2;
        let median = *valid.select_nth_unstable(mid).1;
        assert!((1000..2000).contains(&median), "median depth {median} mm");
    }
    assert_eq!(imp.frames[0].color, imp.frames[1].color);
    // Header seq and stamp of the first depth image (frame 169 at 360815.089 ms, equal to its "Frame Timestamp" metadata, hardware
    // clock), its system_time metadata 1534232519732.935547 ms, and the first colour pixel.
    assert_eq!(imp.frames[0].counter, 169);
    assert_eq!(imp.frames[1].counter, 170);
    assert_eq!(imp.frames[0].device_timestamp_us, 360_815_089);
    assert_eq!(imp.frames[0].host_timestamp_us, 1_534_232_519_732_936);
    assert!(imp.frames[1].device_timestamp_us > imp.frames[0].device_timestamp_us);
    assert_eq!(&imp.frames[0].color[..3], &[0xac, 0x96, 0x73]);
    assert_eq!(imp.pairing[0].color_timestamp_us, 360_713_523);
    let md = &imp.pairing[0].depth_metadata;
    assert!(md.contains(&("Frame Counter".to_string(), "169".to_string())), "{md:?}");
    assert!(imp.pairing[0].color_metadata.iter().any(|(k, _)| k == "Actual Exposure"));

    assert_eq!(d.provenance_value("bag.sensor_0.option.Depth Units"), Some("0.001"));
    assert_eq!(d.provenance_value("bag.device.Product Id"), Some("0B07"));
    assert_eq!(d.provenance_value("bag.timestamp_domain"), Some("Hardware Clock"));
    assert_eq!(d.settings.laser_power_mw, Some(150.0));
}

#[derive(Debug)]
enum SinkError {
    Bag(BagError),
    Full,
}

impl From<BagError> for SinkError {
    fn from(e: BagError) -> Self {
        SinkError::Bag(e)
    }
}

#[test]
fn scanning_then_streaming_gives_the_same_frames() {
    let whole = import_real();
    let scan = scan_bag(Path::new(BAG)).unwrap();
    assert_eq!(scan.len(), 2);
    assert_eq!(scan.description, whole.description);
    assert_eq!(scan.pairing, whole.pairing);
    let mut got = Vec::new();
    scan.for_each_frame(|f, p| {
        got.push((f, p.clone()));
        Ok::<(), BagError>(())
    })
    .unwrap();
    assert_eq!(got.len(), 2);
    for ((f, p), (wf, wp)) in got.iter().zip(whole.frames.iter().zip(&whole.pairing)) {
        assert!(f == wf, "streamed frame {} differs", f.counter);
        assert_eq!(p, wp);
    }

    // The caller's error stops the pass at once and comes back as it was.
    let mut calls = 0;
    let r = scan.for_each_frame(|_, _| {
        calls += 1;
        Err(SinkError::Full)
    });
    assert!(matches!(r, Err(SinkError::Full)), "{r:?}");
    assert_eq!(calls, 1);

    // A file damaged between the scan and the decoding pass is reported, not decoded.
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(BAG).unwrap();
    let p = damaged_copy(dir.path(), "later.bag", &bytes);
    let scan = scan_bag(&p).unwrap();
    let mut b = bytes.clone();
    b[lz4_frames(&bytes)[1] + 3000] ^= 1;
    std::fs::write(&p, &b).unwrap();
    let r = scan.for_each_frame(|_, _| Ok::<(), SinkError>(()));
    assert!(matches!(r, Err(SinkError::Bag(BagError::Chunk { record, .. })) if record > 0), "{r:?}");
}

fn damaged_copy(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

/// Offsets of the two LZ4 frames (magic 04 22 4D 18) in the file, i.e. inside the two chunks.
fn lz4_frames(bytes: &[u8]) -> Vec<usize> {
    bytes.windows(4).enumerate().filter(|(_, w)| *w == [0x04, 0x22, 0x4d, 0x18]).map(|(i, _)| i).collect()
}

#[test]
fn truncated_copies_are_reported_not_panicked_on() {
    let bytes = std::fs::read(BAG).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let frames = lz4_frames(&bytes);
    assert_eq!(frames.len(), 2, "the recording has two LZ4 chunks");
    let mut cuts: Vec<usize> = (0..64).map(|k| k * bytes.len() / 64).collect();
    cuts.extend([0, 5, 13, 16, 17, 100, frames[0] - 1, frames[0] + 7, frames[1] + 1000, bytes.len() - 1]);
    for cut in cuts {
        let p = damaged_copy(dir.path(), "cut.bag", &bytes[..cut]);
        let Err(e) = import_bag(&p) else { panic!("a copy cut at byte {cut} must not import") };
        let msg = e.to_string();
        assert!(msg.contains("cut.bag"), "cut at {cut}: the error names the file: {msg}");
        if (4096..997_561).contains(&cut) {
            // Past the header and before the index: the header's index_pos is past the end.
            assert!(matches!(e, BagError::Truncated { .. }), "cut at {cut}: {e:?}");
            assert!(msg.contains("truncated"), "{msg}");
        }
    }
}

#[test]
fn a_changed_byte_in_a_chunk_is_an_error() {
    let bytes = std::fs::read(BAG).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let frames = lz4_frames(&bytes);
    // Inside each LZ4 frame: its descriptor, early, middle and late compressed data.
    let mut at = Vec::new();
    for &f in &frames {
        // The chunk record's data (the LZ4 frame) is preceded by its u32 length.
        let len = u32::from_le_bytes(bytes[f - 4..f].try_into().unwrap()) as usize;
        let end = f + len;
        at.extend([f + 4, f + 6, f + 50, f + 5000, (f + end) / 2, end - 10, end - 1]);
    }
    for pos in at {
        let mut b = bytes.clone();
        b[pos] ^= 0x5a;
        let p = damaged_copy(dir.path(), "flip.bag", &b);
        let Err(e) = import_bag(&p) else { panic!("byte {pos} changed must be caught") };
        assert!(
            matches!(e, BagError::Chunk { .. } | BagError::ChunkMessage { .. } | BagError::ChunkSize { .. }),
            "byte {pos}: expected a chunk error, got {e:?}"
        );
        assert!(e.to_string().contains("record"), "{e}");
    }
}

#[test]
fn any_changed_byte_gives_an_error_or_the_same_import() {
    // No silent corruption: a change outside the checksummed chunk data (header padding, index
    // section) may be harmless, but then the import must be exactly the original.
    let bytes = std::fs::read(BAG).unwrap();
    let original = import_real();
    let dir = tempfile::tempdir().unwrap();
    let mut positions: Vec<usize> = (0..bytes.len()).step_by(9973).collect();
    positions.extend(0..200); // the whole bag header record's fields
    positions.extend((997_561..bytes.len()).step_by(611)); // the index section
    for pos in positions {
        let mut b = bytes.clone();
        b[pos] = b[pos].wrapping_add(0x41);
        let p = damaged_copy(dir.path(), "mutant.bag", &b);
        if let Ok(imp) = import_bag(&p) {
            assert!(imp.frames == original.frames, "byte {pos} changed the frames silently");
            let mut a = imp.description.clone();
            let mut o = original.description.clone();
            a.provenance.clear();
            o.provenance.clear();
            assert_eq!(a, o, "byte {pos} changed the description silently");
        }
    }
}

#[test]
fn a_crafted_chunk_size_is_refused_before_anything_is_reserved() {
    let bytes = std::fs::read(BAG).unwrap();
    let frames = lz4_frames(&bytes);
    // The chunk record header sits just before its data length and LZ4 frame.
    let at = bytes[..frames[0]].windows(5).rposition(|w| w == b"size=").unwrap() + 5;
    let mut b = bytes.clone();
    b[at..at + 4].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let dir = tempfile::tempdir().unwrap();
    let p = damaged_copy(dir.path(), "size.bag", &b);
    let Err(e) = import_bag(&p) else { panic!("a 4 GB chunk claim must be refused") };
    assert!(matches!(e, BagError::ChunkSize { record: 0, .. }), "{e:?}");
    assert!(e.to_string().contains("4294967280 decompressed bytes"), "{e}");
}

#[test]
fn not_a_bag() {
    let dir = tempfile::tempdir().unwrap();
    let p = damaged_copy(dir.path(), "x.bag", b"#ROSBAG V1.2\nsomething that is not a v2 bag");
    assert!(matches!(import_bag(&p), Err(BagError::NotABag { .. })));
    let e = import_bag(&dir.path().join("missing.bag")).unwrap_err();
    assert!(matches!(e, BagError::Io { .. }), "{e:?}");
}
