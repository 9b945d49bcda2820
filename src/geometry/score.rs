//! The geometry of a synthetic frame scored against what `synth` drew (`brickseg eval
//! --geometry`, `tests/geometry.rs`): each sample's centre against the true centre line of the
//! nearest joint of its kind, its width and recess against that joint's, and every corridor
//! point against the true bricks.

use super::{JointKind, WallGeometry};
use crate::synth::{Generator, TruthKind};

/// A sample farther than this from every true joint of its kind is counted as a false joint,
/// not as a centre-line error.
pub const FALSE_JOINT_MM: f64 = 5.0;

/// The errors of one scenario's samples.
#[derive(Debug, Clone, Default)]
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

    /// Adds another set's counts and errors.
    pub fn merge(&mut self, o: &GeometryErrors) {
        self.frames += o.frames;
        self.degraded += o.degraded;
        self.bed_joints += o.bed_joints;
        self.head_joints += o.head_joints;
        self.centre.extend(&o.centre);
        self.width.extend(&o.width);
        self.recess.extend(&o.recess);
        self.false_samples += o.false_samples;
        self.corridor_points += o.corridor_points;
        self.corridor_in_brick += o.corridor_in_brick;
        self.worst_in_brick_mm = self.worst_in_brick_mm.max(o.worst_in_brick_mm);
    }
}

/// Root mean square (`None` for no values).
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
