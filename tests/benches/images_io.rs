//! Export and import speed of one 848x480 frame (capture::images), next to writing and reading
//! the same bytes raw in the same run. Run: `cargo bench --bench images_io`.
//!
//! Prints the median of several runs per case, in milliseconds.

use std::path::Path;
use std::time::Instant;

use brickseg::capture::images::{
    DepthImage, ViewRange, depth_view_rgb, export_frame, import_folder, read_depth_image, write_depth_image,
    write_folder_description,
};
use brickseg::frame::{
    CameraSettings, DepthTable, DeviceInfo, DistortionModel, Extrinsics, Frame, Intrinsics, PixelFormat,
    StreamDescription, StreamInfo, UsbSpeed,
};

const W: u32 = 848;
const H: u32 = 480;
const RUNS: usize = 15;

fn description() -> StreamDescription {
    let intr = Intrinsics {
        width: W,
        height: H,
        fx: 424.2,
        fy: 424.2,
        ppx: 422.8,
        ppy: 234.5,
        model: DistortionModel::BrownConrady,
        coeffs: [0.0; 5],
    };
    StreamDescription {
        device: DeviceInfo {
            model: "bench".into(),
            serial: String::new(),
            firmware: String::new(),
            usb_speed: UsbSpeed::Unknown,
        },
        depth: StreamInfo { width: W, height: H, format: PixelFormat::Z16, fps: 30 },
        color: StreamInfo { width: W, height: H, format: PixelFormat::Rgb8, fps: 30 },
        depth_units_um: 100.0,
        depth_intrinsics: intr,
        color_intrinsics: intr,
        depth_to_color: Extrinsics::IDENTITY,
        baseline_mm: 50.0,
        settings: CameraSettings {
            preset: "bench".into(),
            depth_table: DepthTable {
                depth_units_um: 100,
                depth_clamp_min: 0,
                depth_clamp_max: 65536,
                disparity_shift: 86,
            },
            laser_power_mw: None,
        },
        provenance: Vec::new(),
    }
}

/// A wall-like frame: depth 180 mm +- relief with noise and holes, textured colour, a mask.
fn frame() -> Frame {
    let mut s = 0x9e37_79b9_7f4a_7c15u64;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s
    };
    let n = (W * H) as usize;
    let mut depth = Vec::with_capacity(n);
    let mut color = Vec::with_capacity(3 * n);
    let mut mask = Vec::with_capacity(n);
    for i in 0..n {
        let (x, y) = (i % W as usize, i / W as usize);
        let joint = y % 60 < 8 || (x + (y / 60) * 120) % 240 < 8;
        let r = rnd();
        depth.push(if r % 17 == 0 { 0 } else { 1800 + if joint { 60 } else { 0 } + (r >> 8) as u16 % 7 });
        let base: [u8; 3] = if joint { [170, 165, 150] } else { [150, 60, 40] };
        color.extend(base.map(|c| c.saturating_add((r >> 16) as u8 % 24)));
        mask.push(if joint { 0 } else { 1 });
    }
    Frame {
        counter: 0,
        device_timestamp_us: 0,
        host_timestamp_us: 0,
        depth,
        color,
        mask: Some(mask),
        metadata: None,
    }
}

fn median_ms(mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..RUNS)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[RUNS / 2]
}

fn raw_bytes(f: &Frame) -> Vec<u8> {
    let mut b: Vec<u8> = f.depth.iter().flat_map(|v| v.to_le_bytes()).collect();
    b.extend_from_slice(&f.color);
    b.extend_from_slice(f.mask.as_deref().unwrap_or(&[]));
    b
}

fn main() {
    let desc = description();
    let f = frame();
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let raw = raw_bytes(&f);
    let raw_path = d.join("raw.bin");

    println!("capture::images, one {W}x{H} frame (depth + RGB8 colour + mask), median of {RUNS} runs");
    let base_w = median_ms(|| std::fs::write(&raw_path, &raw).expect("write"));
    println!("  baseline: write the same {} bytes raw          {base_w:8.2} ms", raw.len());
    let exp = median_ms(|| {
        export_frame(&desc, &f, d, "frame_000000").expect("export");
    });
    println!("  export_frame (4 PNGs: colour, depth, view, mask)    {exp:8.2} ms");
    let view = median_ms(|| {
        std::hint::black_box(depth_view_rgb(&f.depth, 100.0, ViewRange::default()));
    });
    println!("  of which depth_view_rgb (percentile range, no I/O)  {view:8.2} ms");

    write_folder_description(&desc, d).expect("toml");
    let base_r = median_ms(|| {
        std::hint::black_box(std::fs::read(&raw_path).expect("read"));
    });
    println!("  baseline: read the same bytes raw                   {base_r:8.2} ms");
    let imp = median_ms(|| {
        std::hint::black_box(import_folder(Path::new(d)).expect("import"));
    });
    println!("  import_folder (1 frame: colour, depth, mask PNGs)   {imp:8.2} ms");

    let img = DepthImage { width: W, height: H, data: f.depth.clone() };
    for ext in ["npy", "png"] {
        let p = d.join(format!("depth.{ext}"));
        let w = median_ms(|| write_depth_image(&p, &img).expect("write depth"));
        let r = median_ms(|| {
            std::hint::black_box(read_depth_image(&p).expect("read depth"));
        });
        println!("  depth image .{ext}: write {w:7.2} ms, read {r:7.2} ms");
    }
}
