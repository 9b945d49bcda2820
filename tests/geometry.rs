//! The joint geometry on synthetic walls, where `synth` knows the truth: every scenario at
//! seeds no model was trained on, measured on the ground-truth mask (the geometry's own error,
//! without the classifiers'; `brickseg eval --geometry` measures it on the fused mask too).

use brickseg::config::Config;
use brickseg::frame::Frame;
use brickseg::geometry::score::{GeometryErrors, abs_quantile, rms};
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, WallGeometry};
use brickseg::segment::Segmenter;
use brickseg::synth::{Generator, SCENARIOS, Scenario};

#[test]
fn joints_of_every_scenario_are_found_to_a_millimetre_on_the_true_mask() {
    let settings = Config::load("config/brickseg.toml".as_ref()).unwrap().stage_settings();
    let cfg = GeometryConfig::default();
    let mut all = GeometryErrors::default();
    for &name in SCENARIOS {
        let mut per = GeometryErrors::default();
        for seed in [601, 602, 603] {
            let mut g = Generator::new(&Scenario::by_name(name).unwrap(), seed);
            let desc = g.description();
            let mut frame = Frame::default();
            g.render(0, &mut frame);
            // The daemon's preprocess stage aligns the depth (no bundle: no models run).
            let mut seg = Segmenter::new(&settings, None, &desc).unwrap();
            let depth = seg.process(&frame).unwrap().aligned_depth.to_vec();
            let mask: Vec<u8> = frame.mask.as_deref().unwrap().iter().map(|&m| (m == 1) as u8).collect();
            let mut geo = WallGeometry::default();
            GeometryWorkspace::new()
                .extract(&cfg, &mask, &depth, desc.depth_units_um, &desc.color_intrinsics, &mut geo)
                .unwrap();
            per.add(&g, 0, &geo);
        }
        // Every scenario shows joints of both kinds.
        assert!(per.bed_joints >= 3 && per.head_joints >= 1, "{name}: {per:?}");
        all.merge(&per);
    }
    let (centre, p99, width, recess) = (
        rms(&all.centre).unwrap(),
        abs_quantile(&all.centre, 0.99).unwrap(),
        rms(&all.width).unwrap(),
        rms(&all.recess).unwrap(),
    );
    println!(
        "{} samples: centre RMS {centre:.2} mm, p99 {p99:.2} mm; width RMS {width:.2} mm; recess RMS {recess:.2} mm; \
         {} false samples; {} of {} corridor points in a brick (deepest {:.2} mm)",
        all.centre.len(),
        all.false_samples,
        all.corridor_in_brick,
        all.corridor_points,
        all.worst_in_brick_mm
    );
    // Issue 14's figures, on the true mask.
    assert!(centre <= 1.0 && p99 <= 2.5, "centre line: RMS {centre} p99 {p99}");
    assert!(width <= 1.0, "width RMS {width}");
    assert!(recess <= 1.0, "recess RMS {recess}");
    assert!(all.false_samples * 100 <= all.centre.len(), "{} false samples", all.false_samples);
    // Not yet the safety property (none at all): 0.1 % of the corridor's points lie in a brick
    // at these seeds (at joint ends and chipped arrises). This bounds it from growing.
    assert!(
        all.corridor_in_brick * 200 <= all.corridor_points,
        "{} of {}",
        all.corridor_in_brick,
        all.corridor_points
    );
}
