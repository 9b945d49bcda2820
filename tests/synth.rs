//! Properties of the synthetic D435 sessions (`brickseg::synth`): determinism, random access,
//! ground truth consistent with the geometry, the D435 depth model, and every scenario.

use brickseg::frame::{Frame, MASK_BRICK, MASK_MORTAR};
use brickseg::synth::{Generator, PAPER_SCENARIOS, SCENARIOS, Scenario, camera};

use brickseg::capture::{CaptureReader, WriterOptions, write_rendered};
use brickseg::frame::MASK_IGNORE;
use brickseg::synth::{BASELINE_MM, DEPTH_CLAMP, color_intrinsics, depth_intrinsics, depth_to_color};

const W: usize = 848;
const H: usize = 480;

#[test]
fn same_seed_same_bytes_in_any_order_and_thread_count() {
    let sc = Scenario::by_name("red-clean").unwrap();
    // Sequential frames 0..=5 with the default thread count.
    let mut seq = Generator::new(&sc, 7);
    let mut f = Frame::default();
    let mut frames = Vec::new();
    for k in 0..=5 {
        seq.render(k, &mut f);
        frames.push(f.clone());
    }
    // Frame 5 alone, from a fresh generator on one thread: identical.
    let mut alone = Generator::new(&sc, 7);
    alone.set_threads(1);
    let mut f5 = Frame::default();
    alone.render(5, &mut f5);
    assert_eq!(f5, frames[5], "frame 5 depends on what was rendered before or on threads");
    assert_eq!(f5.counter, 5);
    assert_eq!(f5.device_timestamp_us, 166_666, "30 fps spacing");
    assert_eq!(frames[1].device_timestamp_us - frames[0].device_timestamp_us, 33_333);
    // Consecutive frames differ (the rig moves, the noise is per frame).
    assert_ne!(frames[4].color, frames[5].color);
    assert_ne!(frames[4].depth, frames[5].depth);
    // Another seed is another wall.
    let mut other = Generator::new(&sc, 8);
    let mut g = Frame::default();
    other.render(5, &mut g);
    let differing =
        g.mask.as_ref().unwrap().iter().zip(f5.mask.as_ref().unwrap()).filter(|(a, b)| a != b).count();
    assert!(differing > W * H / 50, "seeds 7 and 8 give nearly the same mask ({differing} px differ)");
}

/// Mean of the values.
fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// HSV saturation of an RGB8 pixel.
fn saturation(p: &[u8]) -> f64 {
    let mx = *p.iter().max().unwrap() as f64;
    let mn = *p.iter().min().unwrap() as f64;
    if mx == 0.0 { 0.0 } else { (mx - mn) / mx }
}

#[test]
fn every_scenario_is_physically_plausible() {
    let di = depth_intrinsics();
    let ci = color_intrinsics();
    let ex = depth_to_color();
    let fb = di.fx as f64 * BASELINE_MM;
    for name in SCENARIOS {
        let sc = Scenario::by_name(name).unwrap();
        let mut g = Generator::new(&sc, 3);
        g.description().validate().unwrap();
        let mut f = Frame::default();
        g.render(2, &mut f);
        assert_eq!(f.depth.len(), W * H);
        assert_eq!(f.color.len(), W * H * 3);
        let mask = f.mask.as_ref().unwrap();

        // Ground truth: only brick, mortar and (folded corners) ignore; a plausible brick share.
        let brick = mask.iter().filter(|&&m| m == MASK_BRICK).count() as f64;
        let mortar = mask.iter().filter(|&&m| m == MASK_MORTAR).count() as f64;
        let ignore = mask.iter().filter(|&&m| m == MASK_IGNORE).count();
        assert_eq!(brick as usize + mortar as usize + ignore, W * H, "{name}: stray mask values");
        // A stretcher's share of its slot is 228 x 54 over (228 + joint) x (54 + joint); headers,
        // chips and the view's edges move it by a few percent.
        let share = brick / (brick + mortar);
        let nominal = 228.0 * 54.0 / ((228.0 + sc.joint_mm) * (54.0 + sc.joint_mm));
        assert!(
            (nominal - 0.1..nominal + 0.12).contains(&share),
            "{name}: brick share {share:.3}, nominal {nominal:.3} for {} mm joints",
            sc.joint_mm
        );

        // Colour agrees with the mask. On the paper's walls brick pixels are more saturated than
        // mortar on average (mortar is grey/beige), except on the multicoloured wall with grey
        // bricks, where they only have to be no less saturated. On every wall the mean colours
        // of brick and mortar are apart, except on the painted one, where one paint covers both
        // and only the joints' shadow makes mortar darker.
        let (mut sb, mut sm) = (Vec::new(), Vec::new());
        let (mut cb, mut cm) = ([0.0f64; 3], [0.0f64; 3]);
        for (i, &m) in mask.iter().enumerate() {
            let px = &f.color[3 * i..3 * i + 3];
            let s = saturation(px);
            if m == MASK_BRICK {
                sb.push(s);
                (0..3).for_each(|c| cb[c] += px[c] as f64 / brick);
            } else if m == MASK_MORTAR {
                sm.push(s);
                (0..3).for_each(|c| cm[c] += px[c] as f64 / mortar);
            }
        }
        if PAPER_SCENARIOS.contains(name) {
            let margin = if *name == "multicolor" { 0.0 } else { 0.15 };
            assert!(
                mean(&sb) > mean(&sm) + margin,
                "{name}: saturation brick {} mortar {}",
                mean(&sb),
                mean(&sm)
            );
        }
        let apart = (0..3).map(|c| (cb[c] - cm[c]).powi(2)).sum::<f64>().sqrt();
        if *name == "painted" {
            let luma = |c: [f64; 3]| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2];
            assert!(luma(cm) < luma(cb) - 5.0, "{name}: mortar {cm:?} not darker than brick {cb:?}");
        } else {
            assert!(apart > 20.0, "{name}: mean brick {cb:?} and mortar {cm:?} only {apart:.1} apart");
        }

        // Depth: only zero or inside the clamp; enough of it valid.
        let valid: Vec<f64> = f.depth.iter().filter(|&&d| d > 0).map(|&d| d as f64 / 10.0).collect();
        assert!(f.depth.iter().all(|&d| d == 0 || (DEPTH_CLAMP.0..=DEPTH_CLAMP.1).contains(&(d as i32))));
        assert!(valid.len() > W * H / 2, "{name}: only {} valid depth pixels", valid.len());

        // The distance is the scenario's: the median depth is the brick faces' (most pixels).
        let want = g.camera_distance_mm(2);
        let med = median(valid.clone());
        let tol = 2.0 + want * (sc.pitch_deg.abs() + sc.yaw_deg.abs()).to_radians() * 0.5;
        assert!((med - want).abs() < tol, "{name}: median depth {med:.1} mm, camera at {want:.1} mm");

        // Left invalid band (paper eq. 3): no depth left of the disparity of the farthest
        // surface, since the right imager cannot see there.
        let z_far = valid.iter().cloned().fold(0.0, f64::max);
        let band = (fb / z_far) as usize - 2;
        let rows_with_depth_in_band =
            (0..H).filter(|&v| f.depth[v * W..v * W + band.min(W)].iter().any(|&d| d != 0)).count();
        assert_eq!(rows_with_depth_in_band, 0, "{name}: depth inside the {band} px invalid band");
        // ... and the band is not much wider than the nearest surface's disparity.
        let z_near = valid.iter().cloned().fold(f64::INFINITY, f64::min);
        let right = ((fb / z_near) as usize + 12).min(W - 1);
        let col_valid = (0..H).filter(|&v| f.depth[v * W + right] != 0).count();
        assert!(col_valid > H / 2, "{name}: column {right} is mostly invalid ({col_valid} of {H} valid)");

        // Mortar is recessed: project every valid depth pixel into the colour image (depth
        // intrinsics, extrinsics, colour intrinsics with distortion) and compare the depth of
        // the points that land on mortar with those on brick, per 60-px tile (tilt-robust).
        let mut diffs = Vec::new();
        let tile = 60;
        let mut tb = vec![Vec::new(); (W / tile + 1) * (H / tile + 1)];
        let mut tm = vec![Vec::new(); tb.len()];
        for v in 0..H {
            for u in 0..W {
                let d = f.depth[v * W + u];
                if d == 0 {
                    continue;
                }
                let z = d as f64 * 1e-4; // metres
                let p = [
                    (u as f64 - di.ppx as f64) / di.fx as f64 * z,
                    (v as f64 - di.ppy as f64) / di.fy as f64 * z,
                    z,
                ];
                let q = ex.transform([p[0] as f32, p[1] as f32, p[2] as f32]);
                let px = camera::project(&ci, [q[0] as f64, q[1] as f64, q[2] as f64]);
                let (cu, cv) = (px[0].round(), px[1].round());
                if cu < 0.0 || cv < 0.0 || cu >= W as f64 || cv >= H as f64 {
                    continue;
                }
                let (cu, cv) = (cu as usize, cv as usize);
                let t = (cv / tile) * (W / tile + 1) + cu / tile;
                match mask[cv * W + cu] {
                    MASK_BRICK => tb[t].push(z * 1000.0),
                    MASK_MORTAR => tm[t].push(z * 1000.0),
                    _ => {}
                }
            }
        }
        for (b, m) in tb.iter().zip(tm.iter()) {
            if b.len() > 100 && m.len() > 100 {
                diffs.push(median(m.clone()) - median(b.clone()));
            }
        }
        assert!(diffs.len() >= 3, "{name}: too few tiles with both materials");
        let recess = median(diffs.clone());
        assert!(
            recess > 0.5 * sc.recess_mm.0 && recess < sc.recess_mm.1 + 2.0,
            "{name}: mortar lies {recess:.2} mm behind the bricks (recess {:?})",
            sc.recess_mm
        );
        let behind = diffs.iter().filter(|&&d| d > 0.5).count();
        assert!(behind * 10 >= diffs.len() * 9, "{name}: mortar not behind brick in most tiles: {diffs:?}");
    }
}

#[test]
fn near_and_far_are_at_their_distances() {
    for (name, lo, hi) in [("near", 100.0, 110.0), ("far", 230.0, 246.0)] {
        let g = Generator::new(&Scenario::by_name(name).unwrap(), 1);
        for k in [0, 50, 500] {
            let d = g.camera_distance_mm(k);
            assert!((lo..hi).contains(&d), "{name} frame {k}: camera {d:.1} mm from the wall");
        }
    }
}

/// Depth noise follows the stereo law sigma_z = z^2 sigma_d / (f b): render the same frame with
/// and without disparity noise (everything else is seeded identically) and compare.
#[test]
fn depth_noise_grows_with_distance_squared() {
    let fb = depth_intrinsics().fx as f64 * BASELINE_MM;
    let mut stds = Vec::new();
    for name in ["near", "far"] {
        let noisy_sc = Scenario::by_name(name).unwrap();
        let clean_sc = Scenario { depth_noise_px: 0.0, ..noisy_sc.clone() };
        let mut a = Frame::default();
        let mut b = Frame::default();
        Generator::new(&noisy_sc, 5).render(1, &mut a);
        let mut g = Generator::new(&clean_sc, 5);
        g.render(1, &mut b);
        let res: Vec<f64> = a
            .depth
            .iter()
            .zip(&b.depth)
            .filter(|(x, y)| **x != 0 && **y != 0)
            .map(|(x, y)| (*x as f64 - *y as f64) / 10.0)
            .collect();
        let m = mean(&res);
        let std = (res.iter().map(|r| (r - m) * (r - m)).sum::<f64>() / res.len() as f64).sqrt();
        let z = g.camera_distance_mm(1);
        let predicted = z * z * noisy_sc.depth_noise_px / fb;
        stds.push((z, std, predicted));
    }
    eprintln!("(distance mm, measured std mm, predicted std mm): {stds:?}");
    let (near, far) = (stds[0], stds[1]);
    // Far: the prediction within 25 % (quantisation to 0.1 mm and 1/32 px adds a little).
    assert!((far.1 / far.2 - 1.0).abs() < 0.25, "far: std {:.3} mm, predicted {:.3} mm", far.1, far.2);
    // Near: below 0.1 mm units the quantisation dominates, but it is far quieter.
    assert!(far.1 > 2.5 * near.1, "noise near {:?} far {:?}", near, far);
}

#[test]
fn session_file_is_byte_identical_and_reads_back() {
    let sc = Scenario::by_name("near").unwrap();
    let session = || {
        let mut g = Generator::new(&sc, 11);
        let desc = g.description().clone();
        write_rendered(Vec::new(), &desc, WriterOptions::default(), 2, |k, f| g.render(k, f)).unwrap()
    };
    let (a, bytes) = session();
    let (b, _) = session();
    // bytes_written counts header and frames; the index footer follows.
    assert!(bytes > 0 && (bytes as usize) < a.len());
    assert!(a == b, "two runs of the same session differ");
    let mut reader = CaptureReader::new(std::io::Cursor::new(a)).unwrap();
    assert_eq!(reader.description().provenance_value("scenario"), Some("near"));
    assert_eq!(reader.description().provenance_value("seed"), Some("11"));
    let mut f = Frame::default();
    let mut g = Generator::new(&sc, 11);
    let mut want = Frame::default();
    for k in 0..2 {
        assert!(reader.next_frame(&mut f).unwrap());
        g.render(k, &mut want);
        assert_eq!(f.depth, want.depth);
        assert_eq!(f.color, want.color);
        assert_eq!(f.mask, want.mask);
    }
    assert!(!reader.next_frame(&mut f).unwrap());
}
