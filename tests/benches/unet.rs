//! UNet benchmark (issue 5, "Benchmark"): ms per 848x480 frame in tract at the working size
//! (212x120) with 1 and 2 threads, the resize costs around it, two frames in two threads, and
//! two baselines in the same run: the same network before tract's optimiser (decluttered typed
//! model only), and the optimised network pinned at the full 848x480 input.
//!
//! Run: `cargo bench --bench unet` (`-- --quick`: fewer runs).
//! Input is frame 0 of `captures/red-clean.bsc`. Figures are medians; for one-thread cases the
//! benchmark thread's CPU time is printed first (the one-core figure, robust to the other users
//! of this shared 2-core machine), wall time in brackets; multi-thread cases only have wall time.
//!
//! Goal (issue 5): at most 25 ms per frame on one core.

use std::hint::black_box;
use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use brickseg::capture::IndexedReader;
use brickseg::frame::{Frame, PixelFormat};
use brickseg::pixel::yuyv_to_rgb;
use brickseg::preprocess::tiles::{BilinearResizer, resize_bilinear};
use brickseg::unet::{MASK_THRESHOLD, Unet, quantise};
use tract_onnx::prelude::*;

mod common;
use common::median_ms;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
const W: usize = 848;
const H: usize = 480;

fn frame_rgb() -> Vec<u8> {
    let mut reader = IndexedReader::open(&Path::new(ROOT).join("captures/red-clean.bsc")).unwrap();
    let desc = reader.description().clone();
    let mut frame = Frame::default();
    reader.read_frame(0, &mut frame).unwrap();
    match desc.color.format {
        PixelFormat::Rgb8 => frame.color,
        PixelFormat::Yuyv => {
            let mut rgb = vec![0u8; W * H * 3];
            yuyv_to_rgb(&frame.color, W, H, &mut rgb).unwrap();
            rgb
        }
        other => panic!("colour format {other:?}"),
    }
}

/// The network as a raw tract plan at `h x w`, optimised or only typed (decluttered).
fn raw_plan(path: &Path, h: usize, w: usize, optimise: bool) -> Arc<TypedSimplePlan> {
    let typed = tract_onnx::onnx()
        .model_for_path(path)
        .unwrap()
        .with_input_fact(0, f32::fact([1, 3, h, w]).into())
        .unwrap()
        .into_typed()
        .unwrap()
        .into_decluttered()
        .unwrap();
    let model = if optimise { typed.into_optimized().unwrap() } else { typed };
    model.into_runnable().unwrap()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick");
    let runs = if quick { 5 } else { 25 };
    let path = Path::new(ROOT).join("config/unet.onnx");
    let rgb = frame_rgb();

    let t = Instant::now();
    let mut unet1 = Unet::load(&path, W, H).unwrap();
    let load_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut unet2 = Unet::load(&path, W, H).unwrap().with_threads(2);
    let (ww, wh) = unet1.working_size();
    println!(
        "UNet {} at {ww}x{wh} for {W}x{H} frames; load + optimise + one run: {load_ms:.0} ms",
        path.display()
    );
    println!("medians of {runs} runs, ms per frame: CPU of the benchmark thread [wall]");

    // Resize costs alone: the reference `resize_bilinear`, and the fixed-size resizer `infer`
    // uses (same bits, property-tested), in the same run.
    let mut small = vec![0u8; ww * wh * 3];
    let (down_cpu, down_wall) =
        median_ms(runs, true, || resize_bilinear(black_box(&rgb), (W, H), &mut small, (ww, wh), 3).unwrap());
    let mut shrink = BilinearResizer::new((W, H), (ww, wh), 3).unwrap();
    let (fdown_cpu, fdown_wall) =
        median_ms(runs, true, || shrink.resize(black_box(&rgb), &mut small).unwrap());
    let small_prob: Vec<u8> = unet1.run_network(&small).unwrap().iter().map(|&p| quantise(p)).collect();
    let (mut prob, mut mask) = (vec![0u8; W * H], vec![0u8; W * H]);
    let (up_cpu, up_wall) = median_ms(runs, true, || {
        resize_bilinear(black_box(&small_prob), (ww, wh), &mut prob, (W, H), 1).unwrap();
        for (m, &p) in mask.iter_mut().zip(prob.iter()) {
            *m = u8::from(p >= MASK_THRESHOLD);
        }
    });
    let mut enlarge = BilinearResizer::new((ww, wh), (W, H), 1).unwrap();
    let (fup_cpu, fup_wall) = median_ms(runs, true, || {
        enlarge.resize(black_box(&small_prob), &mut prob).unwrap();
        for (m, &p) in mask.iter_mut().zip(prob.iter()) {
            *m = u8::from(p >= MASK_THRESHOLD);
        }
    });
    println!("  resize {W}x{H}x3 -> {ww}x{wh}x3, reference:       {down_cpu:7.2} [{down_wall:7.2}]");
    println!("  resize {W}x{H}x3 -> {ww}x{wh}x3, fixed-size:      {fdown_cpu:7.2} [{fdown_wall:7.2}]");
    println!("  enlarge {ww}x{wh} -> {W}x{H} + threshold, reference: {up_cpu:7.2} [{up_wall:7.2}]");
    println!("  enlarge {ww}x{wh} -> {W}x{H} + threshold, fixed-size: {fup_cpu:7.2} [{fup_wall:7.2}]");

    // The network alone, then the whole frame.
    let (net1_cpu, net1_wall) = median_ms(runs, true, || {
        black_box(unet1.run_network(black_box(&small)).unwrap());
    });
    let (_, net2_wall) = median_ms(runs, true, || {
        black_box(unet2.run_network(black_box(&small)).unwrap());
    });
    println!("  network at {ww}x{wh}, 1 thread:                 {net1_cpu:7.2} [{net1_wall:7.2}]");
    println!("  network at {ww}x{wh}, 2 threads (wall):          {:>7} [{net2_wall:7.2}]", "-");
    let (inf1_cpu, inf1_wall) =
        median_ms(runs, true, || unet1.infer(black_box(&rgb), &mut prob, &mut mask).unwrap());
    let (_, inf2_wall) =
        median_ms(runs, true, || unet2.infer(black_box(&rgb), &mut prob, &mut mask).unwrap());
    println!("  infer (resize + network + enlarge), 1 thread:  {inf1_cpu:7.2} [{inf1_wall:7.2}]");
    println!("  infer, 2 threads (wall):                       {:>7} [{inf2_wall:7.2}]", "-");

    // Two frames at once, one single-threaded Unet per thread: throughput.
    let mut other = Unet::load(&path, W, H).unwrap();
    let pairs = runs.max(4) / 2;
    let t = Instant::now();
    std::thread::scope(|s| {
        for u in [&mut unet1, &mut other] {
            let rgb = &rgb;
            s.spawn(move || {
                let (mut p, mut m) = (vec![0u8; W * H], vec![0u8; W * H]);
                for _ in 0..pairs {
                    u.infer(black_box(rgb), &mut p, &mut m).unwrap();
                }
            });
        }
    });
    let per_frame = t.elapsed().as_secs_f64() * 1e3 / (2 * pairs) as f64;
    println!(
        "  infer, 2 frames in 2 threads (wall per frame): {:>7} [{per_frame:7.2}] ({:.0} frames/s)",
        "-",
        1e3 / per_frame
    );

    // Baselines in the same run.
    let input: Tensor = Tensor::zero::<f32>(&[1, 3, wh, ww]).unwrap();
    let plain = raw_plan(&path, wh, ww, false);
    let (plain_cpu, plain_wall) = median_ms(runs.min(10), true, || {
        black_box(plain.run(tvec!(input.clone().into_tvalue())).unwrap());
    });
    println!("  baseline: network at {ww}x{wh} not optimised:   {plain_cpu:7.2} [{plain_wall:7.2}]");
    let full = raw_plan(&path, H, W, true);
    let full_input: Tensor = Tensor::zero::<f32>(&[1, 3, H, W]).unwrap();
    let (full_cpu, full_wall) = median_ms(runs.min(5), true, || {
        black_box(full.run(tvec!(full_input.clone().into_tvalue())).unwrap());
    });
    println!("  baseline: network at {W}x{H} (full), 1 thread:  {full_cpu:7.2} [{full_wall:7.2}]");
    println!(
        "goal: <= 25 ms per frame on one core: infer takes {inf1_cpu:.2} ms CPU; the network at full size \
         takes {:.1}x that, before optimisation the working-size network {:.1}x the optimised one",
        full_cpu / inf1_cpu,
        plain_cpu / net1_cpu
    );
}
