//! The UNet, the paper's eighth pixel classifier, run with tract-onnx.
//!
//! The paper (Kajatin & Nalpantidis 2020, Table 1 row "UNet"; `../shared/paper-method.md`) trains
//! a UNet on RGB frames with PyTorch. Here the network is trained by `src/unet/train/train_unet.py`
//! (its README gives the command, seed and data) and shipped as `config/unet.onnx`; this module
//! loads it with tract-onnx 0.23 (`../shared/rust-crates.md` section 2), fixes its input shape,
//! optimises it once at start-up and runs it per frame:
//!
//! 1. The RGB8 frame is shrunk to the network's working size with
//!    [`resize_bilinear`](crate::preprocess::tiles::resize_bilinear) (through its fixed-size
//!    form [`BilinearResizer`], same bits), the resize the training script reproduces in numpy.
//!    A model of fixed input size runs at that size (frames of its aspect ratio only); the
//!    shipped model's H and W are free and it runs at [`free_working_size`]: 212x120 for the
//!    D435's 848x480, a photo shrunk by the whole factor that brings it nearest that area
//!    (a 224x224 patch at its own size).
//! 2. A model whose ONNX metadata says `colour_input = frame_normalised` ([`COLOUR_KEY`], the
//!    shipped one) sees the working-size image through [`FrameNormaliser`] (each channel's
//!    median to 128, one robust standard deviation to 16 levels: colour relative to the wall in
//!    view); then the network takes `1x3xHxW` float32 `value / 255` and returns `1x1xHxW`
//!    sigmoid brick probabilities.
//! 3. The probability is quantised to u8 (`round(p * 255)`, [`quantise`]) and enlarged back to the
//!    frame with the same bilinear resize; that 0..255 plane is what fusion consumes, and the
//!    mask is `prob >= 128`, i.e. `p >= 0.5` ([`MASK_THRESHOLD`]).
//!
//! Why a reduced size: on this 2-core machine tract needed about 95 ms for a base-8 UNet at
//! 424x240 (rust-crates.md 2.4), four times the 25 ms budget of issue 5; the network here is sized
//! for the budget and its full- against reduced-resolution accuracy is in
//! `config/unet-training.json`.
//!
//! Everything that can fail with the model file (missing, corrupt, an input that is not `1x3xHxW`
//! with the frame's aspect ratio, an output that is not `1x1xHxW`, a colour it does not name, a
//! plan that does not run) fails
//! in [`Unet::load`], which also runs the network once on a blank frame, so a bad model stops the
//! service at start-up rather than at its first frame. [`Unet::infer`] allocates nothing itself:
//! the working-size buffers and the input tensor are made once (tract allocates its intermediate
//! tensors inside the run).
//!
//! Threads: tract runs single-threaded by default; [`Unet::with_threads`] gives it a private rayon
//! pool of `n` threads for its matrix products (tract-linalg's `multithread-mm` executor,
//! rust-crates.md 2.3). The benchmark `tests/benches/unet.rs` measures both, and two frames run in
//! two threads with one `Unet` each. On this shared 2-core machine (`cargo bench --bench unet
//! --profile test`, three runs) the network took 18-26 ms of one core at 212x120 and a whole frame
//! about 25 ms; a 2-thread pool gave the network 17.7-18.8 ms wall, little better, because this
//! network's matrix products are small; two frames in two threads reached 14.8-28 ms per frame
//! depending on what else held the second core. Prefer one single-threaded `Unet` per thread.

pub mod stage;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tract_linalg::multithread::Executor;
use tract_onnx::prelude::*;
use tract_onnx::tract_hir::infer::Factoid;
use tract_onnx::tract_hir::internal::DimLike;

use crate::preprocess::normalise::{ColourInput, FrameNormaliser};
use crate::preprocess::tiles::BilinearResizer;

/// Probability (0..255) at or above which a pixel is brick: 128 is `p >= 0.5` after
/// [`quantise`], the decision the training script's metrics use.
pub const MASK_THRESHOLD: u8 = 128;

/// Channels of the network's input (RGB, as the paper's UNet: Table 1 domain "RGB").
pub const INPUT_CHANNELS: usize = 3;

/// The working area (pixels) a model whose input H and W are free is run at: the shipped
/// model's 212x120 (a quarter of 848x480 on each side, `src/unet/train/train_unet.py` NET_W,
/// NET_H). See [`free_working_size`].
pub const FREE_AREA: usize = 212 * 120;

/// The network's spatial dims must be a multiple of this (its two 2x2 poolings).
pub const SIZE_STEP: usize = 4;

/// The ONNX metadata key that says how the network sees colour: `absolute` (RGB / 255, the
/// default when the key is absent) or `frame_normalised` (the working-size RGB passed through
/// [`FrameNormaliser`] first, then / 255). The training script writes it.
pub const COLOUR_KEY: &str = "colour_input";

/// Errors of the UNet: every model problem names the file.
#[derive(Debug, thiserror::Error)]
pub enum UnetError {
    #[error("UNet model {path}: cannot read: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("UNet model {path}: not a usable ONNX model: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("UNet model {path}: metadata {key} is {found:?}, expected \"absolute\" or \"frame_normalised\"")]
    Colour { path: PathBuf, key: &'static str, found: String },
    #[error("UNet model {path}: input is {found}, expected {expected}")]
    InputShape { path: PathBuf, found: String, expected: String },
    #[error("UNet model {path}: output is {found}, expected {expected}")]
    OutputShape { path: PathBuf, found: String, expected: String },
    #[error("UNet: frame size {width}x{height} is empty")]
    FrameSize { width: usize, height: usize },
    #[error("UNet: {what} has {len} values, expected {expected}")]
    Buffer { what: &'static str, len: usize, expected: usize },
    #[error("UNet model {path}: inference failed: {reason}")]
    Run { path: PathBuf, reason: String },
    /// A weight (a constant of the network) is NaN or infinite: refused at load. tract's ReLU and
    /// sigmoid turn NaN into finite numbers, so a network of NaN weights can give finite nonsense
    /// rather than NaN: the weights themselves are checked.
    #[error("UNet model {path}: {count} weights of {tensor} are not finite (NaN or infinite)")]
    NonFiniteWeights { path: PathBuf, tensor: String, count: usize },
    /// The network gave NaN or infinite probabilities (a broken export, an overflow): at load
    /// the model is refused; on a frame the UNet counts as failed and votes brick.
    #[error(
        "UNet model {path}: {count} of {total} outputs are not finite (first at output index {first}){}",
        if *.at_load { ", on the start-up run: the model's weights are broken" } else { "" }
    )]
    NonFinite { path: PathBuf, count: usize, total: usize, first: usize, at_load: bool },
}

/// A loaded, optimised UNet for frames of one size, with its working buffers.
pub struct Unet {
    path: PathBuf,
    /// The optimised plan's run state, kept across frames.
    state: TypedSimpleState,
    executor: Executor,
    threads: usize,
    frame: (usize, usize),
    work: (usize, usize),
    /// RGB8 at the working size.
    small_rgb: Vec<u8>,
    /// How the network sees colour, from the model's metadata ([`COLOUR_KEY`]).
    colour: ColourInput,
    normaliser: FrameNormaliser,
    /// The input tensor `1x3xHxW`, refilled in place each frame (tract holds no reference to it
    /// after a run, so `Arc::get_mut` succeeds).
    input: Arc<Tensor>,
    /// Network output at the working size.
    out: Vec<f32>,
    /// Frame to working size (RGB) and back (probability): `resize_bilinear` with the taps
    /// and row interpolations reused.
    shrink: BilinearResizer,
    enlarge: BilinearResizer,
    /// Quantised probability at the working size.
    small_prob: Vec<u8>,
}

impl std::fmt::Debug for Unet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Unet")
            .field("path", &self.path)
            .field("frame", &self.frame)
            .field("work", &self.work)
            .field("threads", &self.threads)
            .field("colour", &self.colour)
            .finish_non_exhaustive()
    }
}

/// `round(p * 255)` clamped, the same rounding as the u8 bilinear resize
/// (`(v + 0.5)` truncated). `NaN` becomes 255, brick: [`Unet::infer`] refuses a non-finite
/// output before it gets here, and should one slip through it must never read as mortar.
pub fn quantise(p: f32) -> u8 {
    if p.is_nan() {
        return 255;
    }
    (p * 255.0 + 0.5).clamp(0.0, 255.0) as u8
}

/// The number of non-finite values in `values` and the index of the first, when there is one.
pub fn non_finite(values: &[f32]) -> Option<(usize, usize)> {
    let first = values.iter().position(|v| !v.is_finite())?;
    let count = values[first..].iter().filter(|v| !v.is_finite()).count();
    Some((count, first))
}

fn model_err(path: &Path, e: impl std::fmt::Display) -> UnetError {
    UnetError::Model { path: path.to_path_buf(), reason: format!("{e:#}") }
}

fn shape_text(dims: &[Option<usize>]) -> String {
    let d: Vec<String> = dims.iter().map(|d| d.map_or("?".to_string(), |v| v.to_string())).collect();
    d.join("x")
}

impl Unet {
    /// Loads `path`, fixes its input to `1x3xHxW` (the model's own H and W; a model with free H
    /// and W gets [`free_working_size`]), reads its colour ([`COLOUR_KEY`]), optimises it and
    /// runs it once.
    ///
    /// Errors: [`UnetError::Read`] (missing or unreadable file), [`UnetError::Model`] (not ONNX, an
    /// unsupported op, or the optimiser fails), [`UnetError::InputShape`] (not `1x3xHxW` f32, H
    /// and W fixed and not the frame's aspect ratio or larger than the frame, or free and the
    /// frame under 4 px a side), [`UnetError::Colour`] (a colour it does not know),
    /// [`UnetError::OutputShape`] (not `1x1xHxW`), [`UnetError::FrameSize`] (empty frame),
    /// [`UnetError::Run`].
    pub fn load(path: &Path, frame_width: usize, frame_height: usize) -> Result<Unet, UnetError> {
        if frame_width == 0 || frame_height == 0 {
            return Err(UnetError::FrameSize { width: frame_width, height: frame_height });
        }
        let bytes =
            std::fs::read(path).map_err(|source| UnetError::Read { path: path.to_path_buf(), source })?;
        let model =
            tract_onnx::onnx().model_for_read(&mut bytes.as_slice()).map_err(|e| model_err(path, e))?;
        let (work_w, work_h) = working_size(path, &model, frame_width, frame_height)?;
        let colour = colour_input(path, &model)?;
        let shape = [1, INPUT_CHANNELS, work_h, work_w];
        let typed = model
            .with_input_fact(0, f32::fact(shape).into())
            .and_then(|m| m.into_typed())
            .map_err(|e| model_err(path, e))?;
        check_weights(path, &typed)?;
        let optimised = typed.into_optimized().map_err(|e| model_err(path, e))?;
        let outputs = optimised.output_outlets().map_err(|e| model_err(path, e))?.len();
        let out_fact = optimised.output_fact(0).map_err(|e| model_err(path, e))?;
        let out_dims: Vec<Option<usize>> = out_fact.shape.iter().map(|d| d.to_usize().ok()).collect();
        let want = [Some(1), Some(1), Some(work_h), Some(work_w)];
        if outputs != 1 || out_dims != want || out_fact.datum_type != f32::datum_type() {
            return Err(UnetError::OutputShape {
                path: path.to_path_buf(),
                found: format!(
                    "{} output(s), the first {:?} {}",
                    outputs,
                    out_fact.datum_type,
                    shape_text(&out_dims)
                ),
                expected: format!("one F32 output 1x1x{work_h}x{work_w}"),
            });
        }
        let plan = optimised.into_runnable().map_err(|e| model_err(path, e))?;
        let state = plan.spawn().map_err(|e| model_err(path, e))?;
        let input = Arc::new(Tensor::zero::<f32>(&shape).map_err(|e| model_err(path, e))?);
        let mut unet = Unet {
            path: path.to_path_buf(),
            state,
            executor: Executor::SingleThread,
            threads: 1,
            frame: (frame_width, frame_height),
            work: (work_w, work_h),
            small_rgb: vec![0; work_w * work_h * INPUT_CHANNELS],
            colour,
            normaliser: FrameNormaliser::new(),
            input,
            out: vec![0.0; work_w * work_h],
            small_prob: vec![0; work_w * work_h],
            shrink: BilinearResizer::new((frame_width, frame_height), (work_w, work_h), INPUT_CHANNELS)
                .map_err(|e| model_err(path, e))?,
            enlarge: BilinearResizer::new((work_w, work_h), (frame_width, frame_height), 1)
                .map_err(|e| model_err(path, e))?,
        };
        // One run on a blank frame: whatever fails at run time fails here, at start-up, and so
        // does a network whose output is not finite (NaN weights).
        unet.run_network_on_small()?;
        unet.check_finite(true)?;
        Ok(unet)
    }

    /// Runs tract's matrix products on a private pool of `threads` threads (1: the calling
    /// thread only, tract's default).
    pub fn with_threads(mut self, threads: usize) -> Self {
        let threads = threads.max(1);
        self.executor = if threads == 1 { Executor::SingleThread } else { Executor::multithread(threads) };
        self.threads = threads;
        self
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The network's input size `(width, height)`.
    pub fn working_size(&self) -> (usize, usize) {
        self.work
    }

    /// How the network sees colour (the model's [`COLOUR_KEY`] metadata).
    pub fn colour(&self) -> ColourInput {
        self.colour
    }

    /// The frame size `(width, height)` [`Unet::infer`] takes.
    pub fn frame_size(&self) -> (usize, usize) {
        self.frame
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the network on an RGB8 image already at the working size and in the network's colour
    /// (for a `frame_normalised` model: already normalised); returns its brick probabilities
    /// (0..1, row-major, working size). The parity test's entry point.
    pub fn run_network(&mut self, small_rgb: &[u8]) -> Result<&[f32], UnetError> {
        check("working-size RGB input", small_rgb.len(), self.small_rgb.len())?;
        self.small_rgb.copy_from_slice(small_rgb);
        self.run_network_on_small()?;
        Ok(&self.out)
    }

    /// One frame: `rgb` (RGB8, frame size) to `prob` (0..255 brick probability, frame size) and
    /// `mask` (1 brick, 0 mortar, frame size).
    pub fn infer(&mut self, rgb: &[u8], prob: &mut [u8], mask: &mut [u8]) -> Result<(), UnetError> {
        let (fw, fh) = self.frame;
        check("RGB frame", rgb.len(), fw * fh * INPUT_CHANNELS)?;
        check("probability output", prob.len(), fw * fh)?;
        check("mask output", mask.len(), fw * fh)?;
        if let Err(e) = self.shrink.resize(rgb, &mut self.small_rgb) {
            return Err(self.run_err(e));
        }
        if self.colour == ColourInput::FrameNormalised
            && let Err(e) = self.normaliser.normalise_in_place(&mut self.small_rgb)
        {
            return Err(self.run_err(e));
        }
        self.run_network_on_small()?;
        self.check_finite(false)?;
        for (q, &p) in self.small_prob.iter_mut().zip(&self.out) {
            *q = quantise(p);
        }
        if let Err(e) = self.enlarge.resize(&self.small_prob, prob) {
            return Err(self.run_err(e));
        }
        for (m, &p) in mask.iter_mut().zip(prob.iter()) {
            *m = u8::from(p >= MASK_THRESHOLD);
        }
        Ok(())
    }

    /// [`UnetError::NonFinite`] when the last run's output holds a NaN or an infinity.
    fn check_finite(&self, at_load: bool) -> Result<(), UnetError> {
        match non_finite(&self.out) {
            None => Ok(()),
            Some((count, first)) => Err(UnetError::NonFinite {
                path: self.path.clone(),
                count,
                total: self.out.len(),
                first,
                at_load,
            }),
        }
    }

    fn run_err(&self, e: impl std::fmt::Display) -> UnetError {
        UnetError::Run { path: self.path.clone(), reason: format!("{e:#}") }
    }

    /// Fills the input tensor from `small_rgb` (HWC u8 to CHW f32 / 255), runs the plan, copies
    /// the output into `out`.
    fn run_network_on_small(&mut self) -> Result<(), UnetError> {
        let (ww, wh) = self.work;
        let plane = ww * wh;
        if Arc::get_mut(&mut self.input).is_none() {
            // tract kept a reference to the last input (it does not in 0.23.10): use a fresh one
            // rather than write into a tensor someone else reads.
            self.input =
                Arc::new(Tensor::zero::<f32>(&[1, INPUT_CHANNELS, wh, ww]).map_err(|e| self.run_err(e))?);
        }
        {
            let Some(tensor) = Arc::get_mut(&mut self.input) else {
                unreachable!("the input tensor was just made exclusive")
            };
            let mut view = tensor
                .try_as_plain_ram_mut()
                .map_err(|e| UnetError::Run { path: self.path.clone(), reason: format!("{e:#}") })?;
            let data = view
                .as_slice_mut::<f32>()
                .map_err(|e| UnetError::Run { path: self.path.clone(), reason: format!("{e:#}") })?;
            for (i, px) in self.small_rgb.chunks_exact(INPUT_CHANNELS).enumerate() {
                for (c, &v) in px.iter().enumerate() {
                    data[c * plane + i] = f32::from(v) / 255.0;
                }
            }
        }
        let state = &mut self.state;
        let value = self.input.clone().into_tvalue();
        let result = tract_linalg::multithread::multithread_tract_scope(self.executor.clone(), || {
            state.run(tvec!(value))
        });
        let outputs = result.map_err(|e| self.run_err(e))?;
        let first = outputs.first().ok_or_else(|| self.run_err("no output"))?;
        let plain = first.try_as_plain_ram().map_err(|e| self.run_err(e))?;
        let values = plain.as_slice::<f32>().map_err(|e| self.run_err(e))?;
        check("network output", values.len(), plane)?;
        self.out.copy_from_slice(values);
        Ok(())
    }
}

/// Refuses a network with a non-finite f32 constant, naming the first such node.
fn check_weights(path: &Path, model: &TypedModel) -> Result<(), UnetError> {
    use tract_onnx::tract_core::ops::konst::Const;
    for node in model.nodes() {
        let Some(c) = node.op_as::<Const>() else { continue };
        let t = c.val();
        if t.datum_type() != f32::datum_type() {
            continue;
        }
        let plain = t.try_as_plain_ram().map_err(|e| model_err(path, e))?;
        let values = plain.as_slice::<f32>().map_err(|e| model_err(path, e))?;
        if let Some((count, _)) = non_finite(values) {
            return Err(UnetError::NonFiniteWeights {
                path: path.to_path_buf(),
                tensor: node.name.clone(),
                count,
            });
        }
    }
    Ok(())
}

fn check(what: &'static str, len: usize, expected: usize) -> Result<(), UnetError> {
    if len != expected {
        return Err(UnetError::Buffer { what, len, expected });
    }
    Ok(())
}

/// The working size from the model's input fact, checked against the frame.
fn working_size(
    path: &Path,
    model: &InferenceModel,
    frame_width: usize,
    frame_height: usize,
) -> Result<(usize, usize), UnetError> {
    let inputs = model.input_outlets().map_err(|e| model_err(path, e))?.len();
    let fact = model.input_fact(0).map_err(|e| model_err(path, e))?;
    let expected =
        format!("one F32 input 1x3xHxW with W:H = {frame_width}:{frame_height}, at most the frame");
    let dims: Vec<Option<usize>> =
        fact.shape.dims().map(|d| d.concretize().and_then(|d| d.to_usize().ok())).collect();
    let dt = fact.datum_type.concretize();
    let found = format!(
        "{} input(s), the first {} {}",
        inputs,
        dt.map_or("?".to_string(), |t| format!("{t:?}")),
        shape_text(&dims)
    );
    let bad = || UnetError::InputShape {
        path: path.to_path_buf(),
        found: found.clone(),
        expected: expected.clone(),
    };
    if inputs != 1 || fact.shape.is_open() || dims.len() != 4 || dt.is_some_and(|t| t != f32::datum_type()) {
        return Err(bad());
    }
    if dims[0].is_some_and(|n| n != 1) || dims[1] != Some(INPUT_CHANNELS) {
        return Err(bad());
    }
    match (dims[3], dims[2]) {
        (Some(w), Some(h)) => {
            if w == 0 || h == 0 || w > frame_width || h > frame_height || w * frame_height != h * frame_width
            {
                return Err(bad());
            }
            Ok((w, h))
        }
        // Free spatial dims: the frame shrunk to about the area the model was trained at.
        (None, None) => free_working_size(frame_width, frame_height).ok_or_else(|| UnetError::InputShape {
            path: path.to_path_buf(),
            found: found.clone(),
            expected: format!(
                "a frame of at least {SIZE_STEP}x{SIZE_STEP} for a model of free size, not {frame_width}x{frame_height}"
            ),
        }),
        _ => Err(bad()),
    }
}

/// The working size of a model whose input H and W are free, for a `frame_width` x
/// `frame_height` frame: the frame shrunk by the whole factor `f >= 1` that brings its area
/// nearest to [`FREE_AREA`] (never enlarged), each side then rounded to a multiple of
/// [`SIZE_STEP`]. 848x480 (the D435's frame) gives 212x120 (f = 4), as the shipped model was
/// trained; a 424x240 photo gives 212x120 (f = 2), a 224x224 photo its own size (f = 1).
/// Rounding never takes a side over the frame's; `None` when a side would be under
/// [`SIZE_STEP`].
pub fn free_working_size(frame_width: usize, frame_height: usize) -> Option<(usize, usize)> {
    let area = (frame_width * frame_height) as f64;
    let f = (area / FREE_AREA as f64).sqrt().round().max(1.0);
    let side = |len: usize| {
        let steps = len as f64 / f / SIZE_STEP as f64;
        let mut s = (steps.round() as usize) * SIZE_STEP;
        if s > len {
            s = (steps.floor() as usize) * SIZE_STEP;
        }
        (s >= SIZE_STEP).then_some(s)
    };
    Some((side(frame_width)?, side(frame_height)?))
}

/// The colour the network was trained on: the model's [`COLOUR_KEY`] metadata.
fn colour_input(path: &Path, model: &InferenceModel) -> Result<ColourInput, UnetError> {
    let key = format!("onnx.metadata_props.{COLOUR_KEY}");
    let Some(value) = model.properties.get(&key) else { return Ok(ColourInput::Absolute) };
    let text = value.try_as_plain_ram().ok().and_then(|p| p.as_slice::<String>().ok()?.first().cloned());
    let found = text.unwrap_or_else(|| format!("{value:?}"));
    match found.as_str() {
        "absolute" => Ok(ColourInput::Absolute),
        "frame_normalised" => Ok(ColourInput::FrameNormalised),
        _ => Err(UnetError::Colour { path: path.to_path_buf(), key: COLOUR_KEY, found }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preprocess::tiles::Interpolate;

    #[test]
    fn quantise_rounds_like_the_u8_resize_and_128_means_one_half() {
        for i in 0..=1000 {
            let p = i as f32 / 1000.0;
            assert_eq!(quantise(p), u8::from_f32(p * 255.0), "p = {p}");
        }
        assert_eq!(quantise(0.0), 0);
        assert_eq!(quantise(1.0), 255);
        assert_eq!(quantise(0.5), MASK_THRESHOLD);
        assert!(quantise(0.498) < MASK_THRESHOLD);
        assert_eq!(quantise(-1.0), 0);
        assert_eq!(quantise(2.0), 255);
        assert_eq!(quantise(f32::NAN), 255, "NaN must never read as mortar");
        assert_eq!(quantise(f32::INFINITY), 255);
        assert_eq!(quantise(f32::NEG_INFINITY), 0);
    }

    #[test]
    fn a_free_model_runs_near_the_trained_area_in_whole_shrink_factors() {
        assert_eq!(free_working_size(848, 480), Some((212, 120)));
        assert_eq!(free_working_size(424, 240), Some((212, 120)));
        assert_eq!(free_working_size(640, 480), Some((212, 160)));
        assert_eq!(free_working_size(1280, 720), Some((212, 120)));
        assert_eq!(free_working_size(1920, 1080), Some((212, 120)));
        assert_eq!(free_working_size(224, 224), Some((224, 224)));
        assert_eq!(free_working_size(226, 223), Some((224, 220)));
        assert_eq!(free_working_size(64, 32), Some((64, 32)));
        assert_eq!(free_working_size(4, 4), Some((4, 4)));
        assert_eq!(free_working_size(3, 64), None);
        assert_eq!(free_working_size(1, 1), None);
        for w in 4..300 {
            for h in [4, 7, 120, 333] {
                let (ww, wh) = free_working_size(w, h).unwrap();
                assert!(ww.is_multiple_of(SIZE_STEP) && wh.is_multiple_of(SIZE_STEP) && ww <= w && wh <= h);
            }
        }
    }

    #[test]
    fn non_finite_counts_and_finds_the_first() {
        assert_eq!(non_finite(&[0.0, 1.0, 0.5]), None);
        assert_eq!(non_finite(&[]), None);
        assert_eq!(non_finite(&[0.0, f32::NAN, 1.0, f32::INFINITY, f32::NAN]), Some((3, 1)));
        assert_eq!(non_finite(&[f32::NEG_INFINITY]), Some((1, 0)));
    }
}
