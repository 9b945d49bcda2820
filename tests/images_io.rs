//! Image-file import and export: folder round trips, single depth images (PNG, .npy), the shared
//! reference arrays, photos linked into a folder, and bad inputs.

use std::path::{Path, PathBuf};

use brickseg::capture::images::{
    DESCRIPTION_FILE, DepthImage, ImageIoError, ViewRange, depth_view_rgb, export_frame, frame_stem,
    import_folder, jet, list_photos, read_depth_image, read_npy_f32, read_photo, read_photo_mask,
    write_depth_image, write_folder_description, write_mask_png, write_rgb_png,
};
use brickseg::frame::{
    CameraSettings, DepthTable, DeviceInfo, DistortionModel, Extrinsics, Frame, Intrinsics, MASK_BRICK,
    MASK_IGNORE, MASK_MORTAR, PixelFormat, StreamDescription, StreamInfo, UsbSpeed,
};

const REF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference/librealsense_filters");

/// xorshift64*: deterministic test data without a dependency.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
}

fn description(color_format: PixelFormat, w: u32, h: u32, cw: u32, ch: u32) -> StreamDescription {
    StreamDescription {
        device: DeviceInfo {
            model: "Intel RealSense D435".into(),
            serial: "728612070259".into(),
            firmware: "05.09.14.00".into(),
            usb_speed: UsbSpeed::Super,
        },
        depth: StreamInfo { width: w, height: h, format: PixelFormat::Z16, fps: 30 },
        color: StreamInfo { width: cw, height: ch, format: color_format, fps: 30 },
        depth_units_um: 100.0,
        depth_intrinsics: Intrinsics {
            width: w,
            height: h,
            fx: 424.2,
            fy: 424.2,
            ppx: 422.8,
            ppy: 234.5,
            model: DistortionModel::BrownConrady,
            coeffs: [0.0; 5],
        },
        color_intrinsics: Intrinsics {
            width: cw,
            height: ch,
            fx: 613.2037,
            fy: 613.4193,
            ppx: 319.93884,
            ppy: 239.183,
            model: DistortionModel::InverseBrownConrady,
            coeffs: [0.10588, -0.03982, -0.00062, 0.00163, -0.58355],
        },
        depth_to_color: Extrinsics {
            rotation: [
                0.9998633,
                -0.010310043,
                0.012925871,
                0.010308667,
                0.99994683,
                0.00017303004,
                -0.012926968,
                -3.9757888e-5,
                0.99991643,
            ],
            translation: [0.014311314, 0.00060230645, 0.0006108043],
        },
        baseline_mm: 50.170666,
        settings: CameraSettings {
            preset: "High Accuracy".into(),
            depth_table: DepthTable {
                depth_units_um: 100,
                depth_clamp_min: 0,
                depth_clamp_max: 65536,
                disparity_shift: 86,
            },
            laser_power_mw: Some(150.0),
        },
        provenance: vec![("generator".into(), "images_io test".into())],
    }
}

fn frames(desc: &StreamDescription, n: usize, seed: u64) -> Vec<Frame> {
    let mut rng = Rng(seed);
    (0..n)
        .map(|i| {
            let depth = (0..desc.depth.pixels())
                .map(|_| match rng.next() % 10 {
                    0 => 0,
                    1 => 65535,
                    _ => 1000 + (rng.next() % 1500) as u16,
                })
                .collect();
            let color = (0..desc.color.frame_bytes()).map(|_| rng.next() as u8).collect();
            let mask = (i != 1).then(|| {
                (0..desc.color.pixels())
                    .map(|_| [MASK_BRICK, MASK_MORTAR, MASK_IGNORE][(rng.next() % 3) as usize])
                    .collect()
            });
            Frame {
                counter: i as u64,
                device_timestamp_us: (i as f64 * 1e6 / desc.depth.fps as f64).round() as u64,
                host_timestamp_us: 0,
                depth,
                color,
                mask,
                metadata: None,
            }
        })
        .collect()
}

fn export_all(desc: &StreamDescription, frames: &[Frame], dir: &Path) {
    for (i, f) in frames.iter().enumerate() {
        let written = export_frame(desc, f, dir, &frame_stem(i as u64)).unwrap();
        assert_eq!(written.len(), if f.mask.is_some() { 4 } else { 3 });
    }
    write_folder_description(desc, dir).unwrap();
}

#[test]
fn export_then_import_is_bit_exact() {
    let desc = description(PixelFormat::Rgb8, 848, 480, 640, 480);
    desc.validate().unwrap();
    let original = frames(&desc, 3, 1);
    let dir = tempfile::tempdir().unwrap();
    export_all(&desc, &original, dir.path());
    assert!(dir.path().join("frame_000000_depth_view.png").exists());
    assert!(!dir.path().join("frame_000001_mask.png").exists());

    let (back_desc, back) = import_folder(dir.path()).unwrap();
    assert_eq!(back.len(), 3);
    for (a, b) in back.iter().zip(&original) {
        assert!(a == b, "frame {} differs after the round trip", b.counter);
    }
    let mut d = back_desc.clone();
    assert_eq!(d.provenance.pop().map(|(k, _)| k), Some("imported_from".to_string()));
    assert_eq!(d, desc);
}

#[test]
fn jpeg_colour_imports() {
    let desc = description(PixelFormat::Rgb8, 32, 24, 40, 30);
    let mut f = frames(&desc, 1, 2).remove(0);
    f.mask = None;
    // A smooth colour image survives JPEG closely; random noise would not.
    f.color = (0..40 * 30).flat_map(|i| [(i % 40 * 6) as u8, (i / 40 * 8) as u8, 128]).collect();
    let dir = tempfile::tempdir().unwrap();
    export_frame(&desc, &f, dir.path(), "j").unwrap();
    write_folder_description(&desc, dir.path()).unwrap();
    let png = dir.path().join("j_color.png");
    image::open(&png).unwrap().save(dir.path().join("j_color.jpg")).unwrap();
    std::fs::remove_file(&png).unwrap();
    let (_, back) = import_folder(dir.path()).unwrap();
    assert!(back[0].depth == f.depth);
    let worst = back[0].color.iter().zip(&f.color).map(|(a, b)| a.abs_diff(*b)).max().unwrap();
    assert!(worst < 40, "JPEG colour is off by {worst}");
}

#[test]
fn yuyv_colour_is_exported_as_rgb() {
    let desc = description(PixelFormat::Yuyv, 64, 48, 64, 48);
    let mut f = frames(&desc, 1, 7).remove(0);
    f.mask = None;
    let dir = tempfile::tempdir().unwrap();
    export_frame(&desc, &f, dir.path(), "y").unwrap();
    write_folder_description(&desc, dir.path()).unwrap();
    let (d, back) = import_folder(dir.path()).unwrap();
    assert_eq!(d.color.format, PixelFormat::Rgb8);
    let mut rgb = vec![0u8; 64 * 48 * 3];
    brickseg::pixel::yuyv_to_rgb(&f.color, 64, 48, &mut rgb).unwrap();
    assert!(back[0].color == rgb);
}

#[test]
fn depth_view_uses_the_documented_map() {
    let desc = description(PixelFormat::Rgb8, 848, 480, 848, 480);
    let f = frames(&desc, 1, 3).remove(0);
    let dir = tempfile::tempdir().unwrap();
    export_frame(&desc, &f, dir.path(), "v").unwrap();
    let img = image::open(dir.path().join("v_depth_view.png")).unwrap().into_rgb8();
    assert_eq!(img.into_raw(), depth_view_rgb(&f.depth, 100.0, ViewRange::default()));
    // In the working-range view, 100 mm is the first colour of the map and 0 is black.
    let v = depth_view_rgb(&[0, 1000, 2460], 100.0, ViewRange::Millimetres { near: 100.0, far: 246.0 });
    assert_eq!(v, [[0, 0, 0], jet(0.0), jet(1.0)].concat());
}

#[test]
fn single_depth_images_round_trip_as_png_and_npy() {
    let mut rng = Rng(11);
    let img = DepthImage { width: 37, height: 5, data: (0..37 * 5).map(|_| rng.next() as u16).collect() };
    let dir = tempfile::tempdir().unwrap();
    for name in ["d.png", "d.npy", "D.NPY"] {
        let p = dir.path().join(name);
        write_depth_image(&p, &img).unwrap();
        assert_eq!(read_depth_image(&p).unwrap(), img, "{name}");
    }
    // What numpy expects: magic, little-endian uint16, C order, shape (height, width).
    let bytes = std::fs::read(dir.path().join("d.npy")).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header = String::from_utf8_lossy(&bytes[..128]);
    assert!(
        header.contains("'descr': '<u2'") && header.contains("'shape': (5, 37") && header.contains("False"),
        "{header}"
    );
    let le: Vec<u8> = img.data.iter().flat_map(|v| v.to_le_bytes()).collect();
    assert_eq!(&bytes[bytes.len() - le.len()..], &le[..], "the data is the raw little-endian values");
}

#[test]
fn the_shared_reference_frame_reads_with_its_manifest_statistics() {
    let img = read_depth_image(&PathBuf::from(REF).join("u100um_full_frame0.npy")).unwrap();
    assert_eq!((img.width, img.height, img.data.len()), (848, 480, 848 * 480));
    // manifest.json: zero_px 60572, nonzero min 1591, max 2084, mean 1802.0425 (100 um units:
    // 159..208 mm, inside brickseg's working range).
    let nz: Vec<u16> = img.data.iter().copied().filter(|&z| z != 0).collect();
    assert_eq!(img.data.len() - nz.len(), 60572);
    assert_eq!(nz.iter().min(), Some(&1591));
    assert_eq!(nz.iter().max(), Some(&2084));
    let mean = nz.iter().map(|&z| z as f64).sum::<f64>() / nz.len() as f64;
    assert!((mean - 1802.0425).abs() < 1e-3, "{mean}");
    // The same file as PNG gives the same values.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("frame0.png");
    write_depth_image(&p, &img).unwrap();
    assert_eq!(read_depth_image(&p).unwrap(), img);
}

#[test]
fn float_reference_reads_and_matches_the_depth_it_came_from() {
    let disp = read_npy_f32(&PathBuf::from(REF).join("u100um_frame0_disparity.npy")).unwrap();
    assert_eq!(disp.shape, vec![240, 424]);
    assert_eq!(disp.data.iter().filter(|&&d| d == 0.0).count(), 27548);
    // README: d = float32(factor) / z with factor 6787200.5, and input[0] is the window
    // [120:360, 0:424] of the full frame.
    let full = read_depth_image(&PathBuf::from(REF).join("u100um_full_frame0.npy")).unwrap();
    let factor = 6_787_200.5f32;
    for r in 0..240 {
        for c in 0..424 {
            let z = full.data[(120 + r) * 848 + c];
            let want = if z == 0 { 0.0 } else { factor / z as f32 };
            assert_eq!(disp.data[r * 424 + c].to_bits(), want.to_bits(), "pixel ({c}, {r})");
        }
    }
    // A float array is not a depth image, and a 3-D one is not one either.
    let e = read_depth_image(&PathBuf::from(REF).join("u100um_frame0_disparity.npy")).unwrap_err();
    assert!(matches!(e, ImageIoError::WrongFormat { .. }), "{e:?}");
    let e = read_depth_image(&PathBuf::from(REF).join("u100um_input.npy")).unwrap_err();
    assert!(e.to_string().contains("2-D"), "{e}");
}

fn write_grey8(path: &Path, w: u32, h: u32, v: u8) {
    image::GrayImage::from_pixel(w, h, image::Luma([v])).save(path).unwrap();
}

/// An exported two-frame folder to damage.
fn folder() -> (tempfile::TempDir, StreamDescription) {
    let desc = description(PixelFormat::Rgb8, 32, 24, 40, 30);
    let dir = tempfile::tempdir().unwrap();
    export_all(&desc, &frames(&desc, 2, 5), dir.path());
    (dir, desc)
}

/// An image over the size limit says how large it is and what the limit is (issue 16 item 9:
/// the decoder's own message was "Image size exceeds limit").
#[test]
fn an_image_too_large_names_its_size_and_the_limit() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("wide.png");
    image::GrayImage::new(5000, 2).save(&p).unwrap();
    for e in [brickseg::capture::images::read_photo(&p).unwrap_err(), read_depth_image(&p).unwrap_err()] {
        let text = e.to_string();
        assert!(matches!(e, ImageIoError::TooLarge { .. }), "{e:?}");
        assert!(text.contains("5000x2") && text.contains("4096x4096") && text.contains("wide.png"), "{text}");
    }
}

#[test]
fn bad_depth_files_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("eight.png");
    write_grey8(&p, 8, 8, 10);
    let e = read_depth_image(&p).unwrap_err();
    assert!(matches!(e, ImageIoError::WrongFormat { .. }) && e.to_string().contains("8-bit"), "{e}");
    let e = read_depth_image(&dir.path().join("x.tiff")).unwrap_err();
    assert!(matches!(e, ImageIoError::UnsupportedExtension { .. }), "{e:?}");
    let e =
        write_depth_image(&dir.path().join("x.npy"), &DepthImage { width: 3, height: 3, data: vec![0; 8] });
    assert!(matches!(e, Err(ImageIoError::BufferSize { .. })));
    // A cut .npy and a cut PNG.
    let good = DepthImage { width: 20, height: 10, data: vec![1234; 200] };
    for name in ["c.npy", "c.png"] {
        let p = dir.path().join(name);
        write_depth_image(&p, &good).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        // Cuts in the header, in the middle, and (for the PNG) inside the image data chunk.
        // A PNG cut only in its final IEND chunk still holds the whole image and decodes.
        let data_at = bytes.windows(4).position(|w| w == b"IDAT").map_or(bytes.len() - 3, |i| i + 6);
        for cut in [0, 5, bytes.len() / 2, data_at] {
            std::fs::write(&p, &bytes[..cut]).unwrap();
            assert!(read_depth_image(&p).is_err(), "{name} cut at {cut}");
        }
    }
}

#[test]
fn bad_folders_are_errors() {
    // 8-bit depth in a folder.
    let (dir, _) = folder();
    write_grey8(&dir.path().join("frame_000001_depth.png"), 32, 24, 9);
    let e = import_folder(dir.path()).unwrap_err();
    assert!(matches!(e, ImageIoError::WrongFormat { .. }), "{e:?}");

    // Wrong size: a colour image of another size than the TOML says.
    let (dir, _) = folder();
    image::RgbImage::new(41, 30).save(dir.path().join("frame_000000_color.png")).unwrap();
    let e = import_folder(dir.path()).unwrap_err();
    assert!(matches!(e, ImageIoError::SizeMismatch { width: 41, expected_width: 40, .. }), "{e:?}");

    // A mask grey level that is not 0/128/255, with its pixel named.
    let (dir, _) = folder();
    write_grey8(&dir.path().join("frame_000000_mask.png"), 40, 30, 7);
    let e = import_folder(dir.path()).unwrap_err();
    assert!(matches!(e, ImageIoError::MaskValue { x: 0, y: 0, value: 7, .. }), "{e:?}");

    // A corrupt colour PNG (one byte changed in the middle of the image data, then cut).
    let (dir, _) = folder();
    let p = dir.path().join("frame_000001_color.png");
    let mut bytes = std::fs::read(&p).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0xff;
    std::fs::write(&p, &bytes).unwrap();
    let e = import_folder(dir.path()).unwrap_err();
    assert!(matches!(e, ImageIoError::Image { .. }), "{e:?}");
    assert!(e.to_string().contains("frame_000001_color.png"), "{e}");

    // A frame without its depth.
    let (dir, _) = folder();
    std::fs::remove_file(dir.path().join("frame_000001_depth.png")).unwrap();
    let e = import_folder(dir.path()).unwrap_err();
    assert!(matches!(&e, ImageIoError::MissingFile { stem, .. } if stem == "frame_000001"), "{e:?}");

    // No description, and an empty folder.
    let (dir, _) = folder();
    std::fs::remove_file(dir.path().join(DESCRIPTION_FILE)).unwrap();
    assert!(matches!(import_folder(dir.path()), Err(ImageIoError::NoDescription { .. })));
    let empty = tempfile::tempdir().unwrap();
    write_folder_description(&description(PixelFormat::Rgb8, 8, 8, 8, 8), empty.path()).unwrap();
    assert!(matches!(import_folder(empty.path()), Err(ImageIoError::NoFrames { .. })));
}

fn with_toml(edit: impl Fn(String) -> String) -> ImageIoError {
    let (dir, _) = folder();
    let p = dir.path().join(DESCRIPTION_FILE);
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, edit(text)).unwrap();
    import_folder(dir.path()).unwrap_err()
}

#[test]
fn bad_descriptions_are_errors() {
    let drop_line = |key: &'static str| {
        move |t: String| t.lines().filter(|l| !l.starts_with(key)).collect::<Vec<_>>().join("\n")
    };
    for key in ["fps", "depth_units_um", "baseline_mm", "fx ="] {
        let e = with_toml(drop_line(key));
        assert!(matches!(e, ImageIoError::Toml { .. }), "{key}: {e:?}");
        assert!(e.to_string().contains(key.trim_end_matches(" =")), "{key}: {e}");
    }
    let e = with_toml(|t| t.replace("[depth_to_color]", "[depth_to_colour]"));
    assert!(matches!(e, ImageIoError::Toml { .. }), "{e:?}");
    let e = with_toml(|t| format!("shutter = 1\n{t}"));
    assert!(e.to_string().contains("shutter"), "{e}");
    let e = with_toml(|t| t.replace("fps = 30", "fps = 0"));
    assert!(matches!(e, ImageIoError::Description { .. }) && e.to_string().contains("fps"), "{e}");
    let e = with_toml(|t| t.replacen("fx = 424.2", "fx = -1.0", 1));
    assert!(matches!(e, ImageIoError::Description { .. }), "{e:?}");
    let e = with_toml(|t| t.replace("model = \"brown_conrady\"", "model = \"fisheye\""));
    assert!(matches!(e, ImageIoError::Toml { .. }), "{e:?}");
}

#[test]
fn mismatched_frames_are_not_exported() {
    let desc = description(PixelFormat::Rgb8, 32, 24, 40, 30);
    let mut f = frames(&desc, 1, 9).remove(0);
    let dir = tempfile::tempdir().unwrap();
    f.depth.pop();
    assert!(matches!(
        export_frame(&desc, &f, dir.path(), "a"),
        Err(ImageIoError::BufferSize { what: "depth", .. })
    ));
    let mut f = frames(&desc, 1, 9).remove(0);
    f.mask.as_mut().unwrap()[3] = 2;
    let e = export_frame(&desc, &f, dir.path(), "a").unwrap_err();
    assert!(matches!(e, ImageIoError::MaskValue { x: 3, y: 0, value: 2, .. }), "{e:?}");
    assert!(export_frame(&desc, &frames(&desc, 1, 9)[0], dir.path(), "a/b").is_err());
}

#[test]
fn photos_linked_into_a_folder_are_read_and_a_dangling_link_is_named() {
    let data = tempfile::tempdir().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (8u32, 6u32);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 5 % 256) as u8).collect();
    let mask: Vec<u8> = (0..w * h).map(|i| u8::from(i % 3 != 0)).collect();
    write_rgb_png(&data.path().join("wall.png"), &rgb, w, h).unwrap();
    write_mask_png(&data.path().join("wall.mask.png"), &mask, w, h).unwrap();
    // The photo linked in, the mask a plain file beside it.
    std::os::unix::fs::symlink(data.path().join("wall.png"), dir.path().join("wall.png")).unwrap();
    std::fs::copy(data.path().join("wall.mask.png"), dir.path().join("wall.mask.png")).unwrap();
    let photos = list_photos(dir.path()).unwrap();
    assert_eq!(photos.len(), 1);
    assert_eq!(photos[0].stem, "wall");
    assert_eq!(photos[0].mask.as_deref(), Some(dir.path().join("wall.mask.png").as_path()));
    assert_eq!(read_photo(&photos[0].photo).unwrap(), (w, h, rgb));
    assert_eq!(read_photo_mask(photos[0].mask.as_ref().unwrap(), w, h).unwrap(), mask);
    // A link to nothing is an error naming the link.
    std::os::unix::fs::symlink(data.path().join("gone.png"), dir.path().join("gone.png")).unwrap();
    let err = list_photos(dir.path()).unwrap_err().to_string();
    assert!(err.contains("gone.png"), "{err}");
}
