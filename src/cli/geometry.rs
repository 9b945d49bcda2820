//! `brickseg eval --geometry`: the joint geometry (`brickseg::geometry`) of synthetic frames
//! scored against what `synth` drew, a table like Table 1 per scenario.

use anyhow::{Context, bail};
use brickseg::classify::bundle::Bundle;
use brickseg::config::Config;
use brickseg::frame::Frame;
use brickseg::geometry::{GeometryConfig, GeometryWorkspace, JointKind, WallGeometry};
use brickseg::segment::Segmenter;
use brickseg::synth::{Generator, TruthKind};

use super::classify::{EvalArgs, SYNTH_FRAME_STEP, synth_spec};

/// A sample farther than this from every true joint of its kind is counted as a false joint,
/// not as a centre-line error.
const FALSE_JOINT_MM: f64 = 5.0;

/// The errors of one scenario's samples.
#[derive(Debug, Default)]
pub struct GeometryErrors {
    pub frames: usize,
    /// Frames sent as the fail-safe (no geometry).
    pub degraded: usize,
    pub bed_joints: usize,
    pub head_joints: usize,
    /// Centre-line offsets from the true centre line, mm.
    pub centre: Vec<f64>,
    /// Measured minus true width, mm.
    pub width: Vec<f64>,
    /// Measured minus true recess, mm.
    pub recess: Vec<f64>,
    /// Samples farther than [`FALSE_JOINT_MM`] from a true joint.
    pub false_samples: usize,
    /// Corridor points checked, and those inside a true brick.
    pub corridor_points: usize,
    pub corridor_in_brick: usize,
    /// The deepest a corridor point lay inside a brick, mm.
    pub worst_in_brick_mm: f64,
}

impl GeometryErrors {
    /// Adds frame `index`'s geometry, scored against `g`'s truth.
    pub fn add(&mut self, g: &Generator, index: u32, geo: &WallGeometry) {
        self.frames += 1;
        self.bed_joints += geo.count(JointKind::Bed);
        self.head_joints += geo.count(JointKind::Head);
        let f64s = |p: [f32; 3]| p.map(|v| v as f64);
        for joint in &geo.joints {
            let kind = match joint.kind {
                JointKind::Bed => TruthKind::Bed,
                JointKind::Head => TruthKind::Head,
            };
            let samples = geo.samples_of(joint);
            for (k, s) in samples.iter().enumerate() {
                let t = g.joint_truth(index, kind, f64s(s.centre));
                if t.offset_mm.abs() > FALSE_JOINT_MM {
                    self.false_samples += 1;
                    continue;
                }
                self.centre.push(t.offset_mm);
                self.width.push(s.width_mm as f64 - t.width_mm);
                if let (Some(r), Some(tr)) = (s.recess_mm, t.recess_mm) {
                    self.recess.push(r as f64 - tr);
                }
                // The corridor's edge points, and the midpoints of its edges to the next sample's.
                let Some(c) = s.corridor else { continue };
                let next = samples.get(k + 1).and_then(|n| n.corridor);
                for side in 0..2 {
                    let mut points = vec![c[side]];
                    if let Some(n) = next {
                        points.push([0, 1, 2].map(|i| 0.5 * (c[side][i] + n[side][i])));
                    }
                    for p in points {
                        self.corridor_points += 1;
                        if let Some(d) = g.brick_at(index, f64s(p)) {
                            self.corridor_in_brick += 1;
                            self.worst_in_brick_mm = self.worst_in_brick_mm.max(d);
                        }
                    }
                }
            }
        }
    }
}

/// Root mean square.
pub fn rms(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
}

/// The `q`-quantile of the absolute values.
pub fn abs_quantile(v: &[f64], q: f64) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    let k = ((a.len() as f64 - 1.0) * q).round() as usize;
    Some(a[k])
}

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
    let mut settings = config.stage_settings();
    // The geometry takes the mask before the margin: it measures the joint the mortar fills
    // and narrows only the corridor by the margin.
    let cfg = GeometryConfig { safety_margin_mm: settings.safety_margin_mm, ..GeometryConfig::default() };
    settings.safety_margin_mm = 0.0;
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
                r.fused
            };
            ws.extract(&cfg, mask, r.aligned_depth, desc.depth_units_um, &desc.color_intrinsics, &mut geo)
                .with_context(|| format!("{spec} frame {index}"))?;
            errors.add(&g, index, &geo);
        }
        print_row(spec, &errors);
        all.frames += errors.frames;
        all.degraded += errors.degraded;
        all.bed_joints += errors.bed_joints;
        all.head_joints += errors.head_joints;
        all.centre.extend(&errors.centre);
        all.width.extend(&errors.width);
        all.recess.extend(&errors.recess);
        all.false_samples += errors.false_samples;
        all.corridor_points += errors.corridor_points;
        all.corridor_in_brick += errors.corridor_in_brick;
        all.worst_in_brick_mm = all.worst_in_brick_mm.max(errors.worst_in_brick_mm);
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
