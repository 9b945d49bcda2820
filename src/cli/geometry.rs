//! `brickseg eval --geometry`: the joint geometry (`brickseg::geometry`) of synthetic frames
//! scored against what `synth` drew, a table like Table 1 per scenario.

use anyhow::{Context, bail};
use brickseg::classify::bundle::Bundle;
use brickseg::config::Config;
use brickseg::frame::Frame;
use brickseg::geometry::score::{GeometryErrors, abs_quantile, rms};
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, WallGeometry};
use brickseg::segment::Segmenter;
use brickseg::synth::Generator;

use super::classify::{EvalArgs, SYNTH_FRAME_STEP, synth_spec};

fn mm(v: Option<f64>) -> String {
    v.map_or("-".to_string(), |v| format!("{v:.2}"))
}

/// `eval --geometry`: every `--synth` recording through the daemon's stages, its joints scored.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    if args.sources.synth.is_empty() || !args.sources.captures.is_empty() || !args.sources.images.is_empty() {
        bail!("--geometry scores synthetic recordings only (--synth SPEC): only they know the true joints");
    }
    let bundle = Bundle::load(&args.models)?;
    let config = Config::load(&args.config)
        .with_context(|| format!("the stages' settings come from --config {}", args.config.display()))?;
    let settings = config.stage_settings();
    // The geometry takes the mask before the margin (`Segmented::before_margin`): it measures
    // the joint the mortar fills and narrows only the corridor by the margin.
    let cfg = GeometryConfig { safety_margin_mm: settings.safety_margin_mm, ..GeometryConfig::default() };
    println!(
        "geometry: the fused mask{} of each frame, safety margin {} mm on the corridors",
        if args.geometry_from_truth { " replaced by the ground truth" } else { "" },
        cfg.safety_margin_mm
    );
    println!(
        "| scenario | frames (degraded) | bed / head joints | samples | centre RMS / p99 mm | width RMS mm | recess RMS mm | false samples | corridor points in brick |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut all = GeometryErrors::default();
    for spec in &args.sources.synth {
        let (scenario, seed, frames) = synth_spec(spec)?;
        let mut g = Generator::new(&scenario, seed);
        let desc = g.description();
        let mut seg = Segmenter::new(&settings, Some((&bundle, &args.models)), &desc)
            .with_context(|| format!("the daemon's stages for {spec}"))?;
        let mut ws = GeometryWorkspace::new();
        let mut geo = WallGeometry::default();
        let mut errors = GeometryErrors::default();
        let mut frame = Frame::default();
        let mut truth_mask = Vec::new();
        for k in 0..frames {
            let index = k * SYNTH_FRAME_STEP;
            g.render(index, &mut frame);
            let r = seg.process(&frame).with_context(|| format!("{spec} frame {index}"))?;
            if (r.implausible.is_some() && !args.geometry_from_truth) || r.aligned_depth.is_empty() {
                errors.degraded += 1;
                errors.frames += 1;
                continue;
            }
            let mask = if args.geometry_from_truth {
                // Ignored truth pixels (the lens's folded corners) count as mortar: neither face
                // nor joint (a joint needs a face either side).
                truth_mask.clear();
                truth_mask.extend(frame.mask.as_deref().unwrap_or_default().iter().map(|&m| (m == 1) as u8));
                &truth_mask[..]
            } else {
                r.before_margin
            };
            ws.extract(&cfg, mask, r.aligned_depth, desc.depth_units_um, &desc.color_intrinsics, &mut geo)
                .with_context(|| format!("{spec} frame {index}"))?;
            errors.add(&g, index, &geo);
        }
        print_row(spec, &errors);
        all.merge(&errors);
    }
    print_row("**all**", &all);
    Ok(())
}

fn print_row(name: &str, e: &GeometryErrors) {
    println!(
        "| {name} | {} ({}) | {} / {} | {} | {} / {} | {} | {} | {} | {} of {}{} |",
        e.frames,
        e.degraded,
        e.bed_joints,
        e.head_joints,
        e.centre.len(),
        mm(rms(&e.centre)),
        mm(abs_quantile(&e.centre, 0.99)),
        mm(rms(&e.width)),
        mm(rms(&e.recess)),
        e.false_samples,
        e.corridor_in_brick,
        e.corridor_points,
        if e.corridor_in_brick > 0 {
            format!(" (deepest {:.2} mm)", e.worst_in_brick_mm)
        } else {
            String::new()
        }
    );
}
