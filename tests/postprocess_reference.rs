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
        let cfg = PostprocessConfig {
            kernel: KernelShape::Rect,
            kernel_size: 5,
            min_island_area: a,
            min_hole_area: a,
        };
        let mut p = Postprocessor::new(cfg).unwrap();
        let mut got = vec![0u8; w * h];
        let r = p.process(w, h, &input, &mut got).unwrap();
        assert_eq!(count_diff(&got, &want), 0, "{m} chain A{a}");
        assert_eq!(
            (
                r.islands.components,
                r.islands.changed_components,
                r.holes.components,
                r.holes.changed_components
            ),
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

/// The command-line layer (`src/cli/postprocess.rs`), compiled here until the lead wires it
/// into the binary, run on the reference masks through real PNG files.
#[path = "../src/cli/postprocess.rs"]
mod cli_postprocess;

#[test]
fn cli_postprocess_round_trips_png_and_matches_opencv_chain() {
    use cli_postprocess::{BrickValue, PostprocessArgs, read_mask_png, run_postprocess, write_mask_png};
    let dir = tempfile::tempdir().unwrap();
    let (w, h, input) = mask("mask_b_input.npy");
    let (_, _, want) = mask("mask_b_chain_close_rect5_A50.npy");
    let inp = dir.path().join("in.png");
    write_mask_png(&inp, w, h, &input, BrickValue::Full).unwrap();
    let cfg = dir.path().join("pp.toml");
    std::fs::write(&cfg, "kernel = \"rect\"\nkernel_size = 5\nmin_island_area = 50\nmin_hole_area = 50\n")
        .unwrap();
    let out = dir.path().join("out.png");
    run_postprocess(PostprocessArgs {
        input: inp.clone(),
        out: out.clone(),
        config: Some(cfg),
        kernel: None,
        kernel_size: None,
        min_island_area: None,
        min_hole_area: None,
        brick_value: BrickValue::One,
    })
    .unwrap();
    let raw = image::open(&out).unwrap().into_luma8().into_raw();
    assert!(raw.iter().all(|&v| v <= 1), "--brick-value 1 writes 0/1");
    let (w2, h2, got) = read_mask_png(&out).unwrap();
    assert_eq!((w2, h2), (w, h));
    assert_eq!(count_diff(&got, &want), 0);
    // 128 is the ignore value of the one mask-PNG convention: these commands refuse it, naming where.
    let grey = dir.path().join("grey.png");
    let mut px = vec![0u8; 6];
    px[4] = 128;
    image::GrayImage::from_raw(3, 2, px).unwrap().save(&grey).unwrap();
    let e = read_mask_png(&grey).unwrap_err().to_string();
    assert!(e.contains("(x 1, y 1) ignore") && e.contains("grey.png"), "{e}");
}

#[test]
fn cli_fuse_majority_of_three_with_confidence() {
    use cli_postprocess::{BrickValue, FuseArgs, read_mask_png, run_fuse, write_mask_png};
    let dir = tempfile::tempdir().unwrap();
    // Three 4x1 masks; equal weights: 2 of 3 = 170 > 140 is brick, 1 of 3 = 85 is not.
    let ms = [[1u8, 1, 0, 0], [1, 0, 1, 0], [1, 1, 0, 0]];
    let paths: Vec<_> = (0..3).map(|i| dir.path().join(format!("m{i}.png"))).collect();
    for (p, m) in paths.iter().zip(&ms) {
        write_mask_png(p, 4, 1, m, BrickValue::Full).unwrap();
    }
    let out = dir.path().join("fused.png");
    let conf = dir.path().join("conf.png");
    let args = FuseArgs {
        masks: paths.clone(),
        weights: vec![],
        scores: None,
        threshold: 140.0,
        out: out.clone(),
        confidence_out: Some(conf.clone()),
        brick_value: BrickValue::Full,
        paper_only: true,
    };
    run_fuse(args.clone()).unwrap();
    assert_eq!(read_mask_png(&out).unwrap().2, vec![1, 1, 0, 0]);
    assert_eq!(image::open(&conf).unwrap().into_luma8().into_raw(), vec![255, 170, 85, 0]);
    // Scores file with a wrong count, and masks of different sizes, are errors.
    let scores = dir.path().join("scores.toml");
    std::fs::write(&scores, "[[model]]\nf1 = 0.9\naccuracy = 0.9\n").unwrap();
    assert!(run_fuse(FuseArgs { scores: Some(scores), ..args.clone() }).is_err());
    write_mask_png(&paths[2], 2, 2, &[1, 1, 0, 0], BrickValue::Full).unwrap();
    let e = run_fuse(args).unwrap_err().to_string();
    assert!(e.contains("is 2x2 but"), "{e}");
}

/// Counts heap allocations per thread, so the steady-state test below sees only its own.
mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;

    pub struct Counting;

    thread_local! {
        pub static ALLOCS: Cell<usize> = const { Cell::new(0) };
    }

    // SAFETY: forwards to the system allocator unchanged; only counts calls.
    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
            ALLOCS.with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.alloc(layout) }
        }
        unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
            // SAFETY: `ptr` came from `System.alloc` with this layout.
            unsafe { System.dealloc(ptr, layout) }
        }
        unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
            ALLOCS.with(|c| c.set(c.get() + 1));
            // SAFETY: same contract as the caller's.
            unsafe { System.realloc(ptr, layout, new_size) }
        }
    }

    pub fn count() -> usize {
        ALLOCS.with(|c| c.get())
    }
}

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting;

#[test]
fn steady_state_step_and_fusion_allocate_nothing() {
    use brickseg::postprocess::Fuser;
    let (w, h, input) = mask("mask_a_input.npy");
    let mut step = Postprocessor::new(PostprocessConfig::default()).unwrap();
    let mut outs = vec![vec![0u8; w * h]; 8];
    let scores: Vec<_> =
        (0..8).map(|i| brickseg::score::ModelScore { f1: 0.9 + 0.005 * i as f64, accuracy: 0.93 }).collect();
    let mut fuser = Fuser::from_scores(&scores, 140.0).unwrap();
    let (mut fused, mut conf) = (vec![0u8; w * h], vec![0u8; w * h]);
    let mut frame = |outs: &mut Vec<Vec<u8>>, fused: &mut [u8], conf: &mut [u8]| {
        for o in outs.iter_mut() {
            step.process(w, h, &input, o).unwrap();
        }
        let views: [Option<&[u8]>; 8] = std::array::from_fn(|i| Some(outs[i].as_slice()));
        fuser.fuse(w, h, &views, fused, Some(conf)).unwrap();
    };
    // The counter is live: an allocation on this thread is seen.
    let probe = counting::count();
    std::hint::black_box(vec![0u8; 16]);
    assert!(counting::count() > probe);
    frame(&mut outs, &mut fused, &mut conf); // warm-up: buffers grow to size
    let before = counting::count();
    frame(&mut outs, &mut fused, &mut conf);
    assert_eq!(counting::count() - before, 0, "allocations in a steady-state frame");
    let (_, _, want) = mask("mask_a_chain_close_rect5_A500.npy");
    assert_eq!(fused, want, "eight identical masks fuse to the same mask");

    // The safety margin with per-pixel depth (its median scratch included).
    use brickseg::frame::Intrinsics;
    use brickseg::postprocess::{MarginDepth, MarginWorkspace};
    let intr = Intrinsics::pinhole(w as u32, h as u32, 600.13, 599.74, 421.09, 244.27);
    let depth: Vec<u16> = (0..w * h).map(|i| if i % 97 == 0 { 0 } else { 1800 + (i % 13) as u16 }).collect();
    let mut margin = MarginWorkspace::new();
    let mut grown = vec![0u8; w * h];
    let src = MarginDepth::PerPixel { depth: &depth, depth_units_um: 100.0 };
    margin.grow_bricks(w, h, &fused, &mut grown, 1.0, &intr, src).unwrap();
    let before = counting::count();
    margin.grow_bricks(w, h, &fused, &mut grown, 1.0, &intr, src).unwrap();
    assert_eq!(counting::count() - before, 0, "allocations in a steady-state safety margin");
}

#[test]
fn cli_arguments_parse_as_documented() {
    use clap::Parser;
    use cli_postprocess::{BrickValue, FuseArgs, KernelArg, PostprocessArgs};
    #[derive(Parser)]
    struct Pp {
        #[command(flatten)]
        a: PostprocessArgs,
    }
    #[derive(Parser)]
    struct Fu {
        #[command(flatten)]
        a: FuseArgs,
    }
    let p = Pp::try_parse_from([
        "postprocess",
        "--in",
        "a.png",
        "--out",
        "b.png",
        "--kernel",
        "ellipse",
        "--kernel-size",
        "7",
        "--brick-value",
        "1",
    ])
    .unwrap()
    .a;
    assert_eq!(
        (p.kernel, p.kernel_size, p.brick_value),
        (Some(KernelArg::Ellipse), Some(7), BrickValue::One)
    );
    assert_eq!(p.input, std::path::PathBuf::from("a.png"));
    let f = Fu::try_parse_from([
        "fuse", "--mask", "a.png", "--weight", "0.6", "--mask", "b.png", "--weight", "0.4", "--out", "f.png",
    ])
    .unwrap()
    .a;
    assert_eq!(f.masks.len(), 2);
    assert_eq!(f.weights, vec![0.6, 0.4]);
    assert_eq!((f.threshold, f.brick_value, f.paper_only), (140.0, BrickValue::Full, false));
    // --weight and --scores exclude each other; --mask is required.
    assert!(
        Fu::try_parse_from([
            "fuse", "--mask", "a.png", "--weight", "1", "--scores", "s.toml", "--out", "f.png"
        ])
        .is_err()
    );
    assert!(Fu::try_parse_from(["fuse", "--out", "f.png"]).is_err());
}
