//! The committed sample captures: they read back, and the documented command remakes each one
//! byte for byte (synth determinism, end to end through the capture writer).

use std::process::Command;

use brickseg::capture::{IndexSource, IndexedReader};
use brickseg::frame::Frame;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// (file, scenario, frames, seed): keep in step with the README's "Sample captures".
const SAMPLES: &[(&str, &str, u32, u64)] = &[("red-clean.bsc", "red-clean", 2, 1)];

#[test]
fn samples_are_remade_byte_for_byte_by_the_documented_command() {
    let dir = tempfile::tempdir().unwrap();
    for &(file, scenario, frames, seed) in SAMPLES {
        let out = dir.path().join(file);
        let status = Command::new(env!("CARGO_BIN_EXE_brickseg"))
            .args([
                "synth",
                "--scenario",
                scenario,
                "--frames",
                &frames.to_string(),
                "--seed",
                &seed.to_string(),
                "--out",
            ])
            .arg(&out)
            .status()
            .unwrap();
        assert!(status.success());
        let committed = std::fs::read(format!("{ROOT}/captures/{file}")).unwrap();
        let remade = std::fs::read(&out).unwrap();
        assert!(
            committed == remade,
            "captures/{file} differs from a fresh `brickseg synth` run: remake it (README)"
        );
    }
}

#[test]
fn samples_read_back_with_masks_and_the_camera_settings() {
    for &(file, _, frames, _) in SAMPLES {
        let mut r = IndexedReader::open(std::path::Path::new(&format!("{ROOT}/captures/{file}"))).unwrap();
        assert_eq!(r.len(), u64::from(frames));
        assert_eq!(r.index_source(), &IndexSource::Footer);
        let desc = r.description().clone();
        assert_eq!(desc.settings.depth_table.disparity_shift, 86);
        assert_eq!(desc.depth_units_um, 100.0);
        assert_eq!((desc.color.width, desc.color.height), (848, 480));
        let mut f = Frame::default();
        r.read_frame(0, &mut f).unwrap();
        let mask = f.mask.as_ref().expect("ground truth");
        let brick = mask.iter().filter(|&&m| m == 1).count() as f64 / mask.len() as f64;
        assert!((0.6..0.95).contains(&brick), "brick share {brick}");
    }
}
