//! The post-processing stage against OpenCV 5.1.0's own outputs in `shared/reference/opencv_mask`
//! (made by `cv2.morphologyEx(MORPH_CLOSE)` and `cv2.connectedComponentsWithStats` with 8-connectivity;
//! see that folder's README, "OpenCV details", and manifest.json).
//!
//! Masks and kernels must match exactly. Components are compared by label count, sorted areas
//! and canonical statistics (rows ordered by each component's first pixel in raster order), since
//! label numbers depend on the labelling algorithm. Centroids are compared to 1e-9 px.

use std::fs::File;
use std::io::BufReader;

use brickseg::postprocess::{
    Components, ComponentsWorkspace, KernelShape, MorphWorkspace, PostprocessConfig, Postprocessor,
    StructuringElement, Target, close_reference,
};

const DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/reference/opencv_mask/");

/// Reads one `.npy` file: its shape and values.
fn npy<T: npyz::Deserialize>(name: &str) -> (Vec<usize>, Vec<T>) {
    let path = format!("{DIR}{name}");
    let f = File::open(&path).unwrap_or_else(|e| panic!("open {path}: {e}"));
    let npy = npyz::NpyFile::new(BufReader::new(f)).unwrap_or_else(|e| panic!("parse {path}: {e}"));
    let shape = npy.shape().iter().map(|&d| d as usize).collect();
    (shape, npy.into_vec().unwrap_or_else(|e| panic!("read {path}: {e}")))
}

/// A mask and its (width, height).
fn mask(name: &str) -> (usize, usize, Vec<u8>) {
    let (shape, v) = npy::<u8>(name);
    assert_eq!(shape.len(), 2, "{name}");
    (shape[1], shape[0], v)
}

fn count_diff(a: &[u8], b: &[u8]) -> usize {
    a.iter().zip(b).filter(|(x, y)| x != y).count()
}

const SHAPES: [(KernelShape, &str); 2] = [(KernelShape::Rect, "rect"), (KernelShape::Ellipse, "ellipse")];

#[test]
fn kernels_equal_get_structuring_element() {
    for (shape, name) in SHAPES {
        for k in [3, 5, 7] {
            let (s, want) = npy::<u8>(&format!("kernel_{name}{k}.npy"));
            assert_eq!(s, vec![k, k]);
            assert_eq!(StructuringElement::new(shape, k).unwrap().to_matrix(), want, "{name}{k}");
        }
    }
}

#[test]
fn closing_is_bit_exact() {
    let mut ws = MorphWorkspace::new();
    for m in ["mask_a", "mask_b"] {
        let (w, h, input) = mask(&format!("{m}_input.npy"));
        for (shape, name) in SHAPES {
            for k in [3, 5, 7] {
                let (_, _, want) = mask(&format!("{m}_close_{name}{k}.npy"));
                let se = StructuringElement::new(shape, k).unwrap();
                let mut got = vec![0u8; w * h];
                ws.close(&se, w, h, &input, &mut got).unwrap();
                assert_eq!(count_diff(&got, &want), 0, "{m} close {name}{k}: fast path differs from OpenCV");
                // The plain reference too (on the smaller mask, to keep the debug test short).
                if m == "mask_b" {
                    let mut slow = vec![0u8; w * h];
                    close_reference(&se, w, h, &input, &mut slow).unwrap();
                    assert_eq!(count_diff(&slow, &want), 0, "{m} close {name}{k}: reference differs");
                }
            }
        }
    }
}

#[test]
fn area_filters_are_exact() {
    let mut ws = ComponentsWorkspace::new();
    for m in ["mask_a", "mask_b"] {
        let (w, h, input) = mask(&format!("{m}_input.npy"));
        for a in [50u32, 500] {
            let (_, _, want_islands) = mask(&format!("{m}_islands_A{a}.npy"));
            let (_, _, want_holes) = mask(&format!("{m}_islands_holes_A{a}.npy"));
            let mut got = input.clone();
            ws.remove_small_islands(w, h, &mut got, a).unwrap();
            assert_eq!(count_diff(&got, &want_islands), 0, "{m} islands A{a}");
            ws.fill_small_holes(w, h, &mut got, a).unwrap();
            assert_eq!(count_diff(&got, &want_holes), 0, "{m} islands+holes A{a}");
        }
    }
}

#[test]
fn chain_matches_and_counts_agree_with_manifest() {
    // Counts from manifest.json, `counts` of mask_{a,b}_chain_close_rect5_A{50,500}.
    let cases = [
        ("mask_a", 50, 450, 422, 58, 9),
        ("mask_a", 500, 450, 431, 58, 39),
        ("mask_b", 50, 167, 161, 60, 15),
        ("mask_b", 500, 167, 164, 60, 42),
    ];
    for (m, a, fg, removed, bg, filled) in cases {
        let (w, h, input) = mask(&format!("{m}_input.npy"));
        let (_, _, want) = mask(&format!("{m}_chain_close_rect5_A{a}.npy"));
        let cfg = PostprocessConfig { kernel: KernelShape::Rect, kernel_size: 5, min_island_area: a, min_hole_area: a };
        let mut p = Postprocessor::new(cfg).unwrap();
        let mut got = vec![0u8; w * h];
        let r = p.process(w, h, &input, &mut got).unwrap();
        assert_eq!(count_diff(&got, &want), 0, "{m} chain A{a}");
        assert_eq!(
            (r.islands.components, r.islands.changed_components, r.holes.components, r.holes.changed_components),
            (fg, removed, bg, filled),
            "{m} chain A{a} counts"
        );
    }
}

fn check_components(c: &Components, which: &str) {
    let (_, areas) = npy::<i32>(&format!("mask_a_cc8_{which}_areas_sorted.npy"));
    let (shape, stats) = npy::<i32>(&format!("mask_a_cc8_{which}_stats_canonical.npy"));
    let (_, cents) = npy::<f64>(&format!("mask_a_cc8_{which}_centroids_canonical.npy"));
    assert_eq!(c.count(), shape[0], "{which} label count (OpenCV returns this + 1)");
    let got_areas: Vec<i32> = c.sorted_areas().iter().map(|&a| a as i32).collect();
    assert_eq!(got_areas, areas, "{which} sorted areas");
    for (i, s) in c.canonical().iter().enumerate() {
        let row = &stats[5 * i..5 * i + 5];
        assert_eq!(
            [s.left as i32, s.top as i32, s.width as i32, s.height as i32, s.area as i32],
            row,
            "{which} canonical stats row {i}"
        );
        assert!((s.centroid_x - cents[2 * i]).abs() < 1e-9, "{which} centroid x row {i}");
        assert!((s.centroid_y - cents[2 * i + 1]).abs() < 1e-9, "{which} centroid y row {i}");
    }
}

#[test]
fn labelling_stats_equal_connected_components_with_stats() {
    let (w, h, input) = mask("mask_a_input.npy");
    let mut ws = ComponentsWorkspace::new();
    let mut c = Components::default();
    ws.label(w, h, &input, Target::Brick, &mut c).unwrap();
    check_components(&c, "fg");
    assert_eq!(c.count() + 1, 1054); // manifest: n_labels_returned
    ws.label(w, h, &input, Target::Mortar, &mut c).unwrap();
    check_components(&c, "bg");
    assert_eq!(c.count() + 1, 2533);
}
