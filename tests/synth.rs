//! Properties of the synthetic D435 sessions (`brickseg::synth`): determinism, random access,
//! ground truth consistent with the geometry, the D435 depth model, and every scenario.

use brickseg::frame::{Frame, MASK_BRICK, MASK_MORTAR};
use brickseg::synth::{Generator, SCENARIOS, Scenario, camera};

fn render(name: &str, seed: u64, index: u32) -> Frame {
    let mut g = Generator::new(&Scenario::by_name(name).unwrap(), seed);
    let mut f = Frame::default();
    g.render(index, &mut f);
    f
}

/// Writes colour, mask and a false-colour depth view of frame 0 of every scenario as PNG into
/// `$SYNTH_PREVIEW_DIR` (default /tmp/synth-preview), for looking at them next to real photos:
/// `cargo test --release --test synth -- --ignored write_previews`.
#[test]
#[ignore]
fn write_previews() {
    let dir = std::env::var("SYNTH_PREVIEW_DIR").unwrap_or_else(|_| "/tmp/synth-preview".to_string());
    std::fs::create_dir_all(&dir).unwrap();
    let seed: u64 = std::env::var("SYNTH_PREVIEW_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    for name in SCENARIOS {
        let f = render(name, seed, 0);
        image::save_buffer(
            format!("{dir}/{name}_color.png"),
            &f.color,
            848,
            480,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
        let mask: Vec<u8> = f.mask.as_ref().unwrap().iter().map(|&m| if m == 1 { 255 } else { 0 }).collect();
        image::save_buffer(format!("{dir}/{name}_mask.png"), &mask, 848, 480, image::ExtendedColorType::L8)
            .unwrap();
        let valid: Vec<u16> = f.depth.iter().copied().filter(|&d| d > 0).collect();
        let lo = valid.iter().copied().min().unwrap_or(0) as f32;
        let hi = valid.iter().copied().max().unwrap_or(1) as f32;
        let mut view = Vec::with_capacity(848 * 480 * 3);
        for &d in &f.depth {
            if d == 0 {
                view.extend_from_slice(&[0, 0, 0]);
            } else {
                let t = ((d as f32 - lo) / (hi - lo).max(1.0)).clamp(0.0, 1.0);
                view.extend_from_slice(&[
                    (255.0 * t) as u8,
                    (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
                    (255.0 * (1.0 - t)) as u8,
                ]);
            }
        }
        image::save_buffer(
            format!("{dir}/{name}_depth.png"),
            &view,
            848,
            480,
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    }
}
