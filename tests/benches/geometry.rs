//! Geometry benchmark (issue 14: <= 3 ms a frame on one core): `GeometryWorkspace::extract` on
//! synthetic 848x480 frames (their ground-truth masks and the depth the daemon's preprocess
//! stage aligns to them), beside the postprocess's connected-component labelling of the same
//! mask in the same run, for scale. One thread.
//!
//! Run: `cargo bench --bench geometry` (add `-- --quick` for 10 runs instead of 50). Prints the
//! median over the runs in milliseconds: the benchmark thread's CPU time (the one-core figure)
//! and, in brackets, the wall time.

use std::hint::black_box;

use brickseg::config::Config;
use brickseg::frame::Frame;
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, WallGeometry};
use brickseg::postprocess::{Components, ComponentsWorkspace, Target};
use brickseg::segment::Segmenter;
use brickseg::synth::{Generator, Scenario};

mod common;
use common::median_ms;

fn main() {
    let runs = if std::env::args().any(|a| a == "--quick") { 10 } else { 50 };
    println!("geometry bench: 848x480, median of {runs} runs, one thread");
    let cfg = GeometryConfig::default();
    for name in ["red-clean", "multicolor", "thin-joints"] {
        let mut g = Generator::new(&Scenario::by_name(name).unwrap(), 501);
        let desc = g.description();
        let mut frame = Frame::default();
        g.render(0, &mut frame);
        // The daemon's stages align the depth (the models' votes are not used here).
        let settings = Config::load("config/brickseg.toml".as_ref()).unwrap().stage_settings();
        let mut seg = Segmenter::new(&settings, None, &desc).unwrap();
        let depth = seg.process(&frame).unwrap().aligned_depth.to_vec();
        let mask: Vec<u8> = frame.mask.as_deref().unwrap().iter().map(|&m| (m == 1) as u8).collect();
        let mut ws = GeometryWorkspace::new();
        let mut geo = WallGeometry::default();
        let (w, h) = (desc.color.width as usize, desc.color.height as usize);
        let extract = median_ms(runs, true, || {
            ws.extract(&cfg, black_box(&mask), &depth, desc.depth_units_um, &desc.color_intrinsics, &mut geo)
                .unwrap()
        });
        let mut cc = ComponentsWorkspace::new();
        let mut comps = Components::default();
        let label =
            median_ms(runs, true, || cc.label(w, h, black_box(&mask), Target::Brick, &mut comps).unwrap());
        println!(
            "{name:<12} extract {:>7.3} ms (wall {:>7.3}): {} faces, {} joints, {} samples;   brick labelling alone {:>7.3} ms (wall {:>7.3})",
            extract.0,
            extract.1,
            geo.faces.len(),
            geo.joints.len(),
            geo.samples.len(),
            label.0,
            label.1
        );
    }
}
