//! `brickseg postprocess` and `brickseg fuse`: the post-processing and fusion stages on PNG masks,
//! so one stage can be checked against another tool (e.g. OpenCV) file by file.
//!
//! **Mask PNGs.** Input: any PNG the `image` crate reads, converted to 8-bit grey; 0 = mortar,
//! 1 or 255 = brick (so both 0/1 masks and viewable 0/255 masks work). Any other value is
//! refused with its position: a grey level in a "mask" means it is not a mask (e.g. a confidence
//! map or an anti-aliased drawing), and guessing a threshold there could call brick mortar.
//! Output: 8-bit grey PNG, mortar 0 and brick 255 (default, viewable) or 1 (`--brick-value 1`).
//! The confidence map is 0..255 grey.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use serde::Deserialize;

use brickseg::capture::images;
use brickseg::frame::MASK_IGNORE;
use brickseg::postprocess::{
    Components, ComponentsWorkspace, DEFAULT_THRESHOLD, Fuser, KernelShape, PostprocessConfig, Postprocessor,
    RectangleFill, fill_rectangles,
};
use brickseg::score::ModelScore;

/// Kernel shapes on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KernelArg {
    Rect,
    Ellipse,
    Cross,
}

impl From<KernelArg> for KernelShape {
    fn from(k: KernelArg) -> Self {
        match k {
            KernelArg::Rect => KernelShape::Rect,
            KernelArg::Ellipse => KernelShape::Ellipse,
            KernelArg::Cross => KernelShape::Cross,
        }
    }
}

/// Value written for brick pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BrickValue {
    #[value(name = "255")]
    Full,
    #[value(name = "1")]
    One,
}

/// `brickseg postprocess`: closing, island removal and hole filling of one mask.
#[derive(Debug, Clone, Args)]
pub struct PostprocessArgs {
    /// Input mask PNG (0 = mortar, 1 or 255 = brick).
    #[arg(long = "in", value_name = "MASK.png")]
    pub input: PathBuf,
    /// Output mask PNG.
    #[arg(long, value_name = "MASK.png")]
    pub out: PathBuf,
    /// TOML file with the settings (kernel, kernel_size, min_island_area, min_hole_area);
    /// flags given on the command line override it.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Closing kernel shape [default: rect].
    #[arg(long, value_enum)]
    pub kernel: Option<KernelArg>,
    /// Closing kernel size, odd; 1 = no closing [default: 5].
    #[arg(long)]
    pub kernel_size: Option<usize>,
    /// Brick components smaller than this many pixels are removed [default: 500].
    #[arg(long)]
    pub min_island_area: Option<u32>,
    /// Mortar holes smaller than this many pixels are filled [default: 500].
    #[arg(long)]
    pub min_hole_area: Option<u32>,
    /// Value of brick pixels in the output.
    #[arg(long, value_enum, default_value = "255")]
    pub brick_value: BrickValue,
}

/// `brickseg fuse`: weighted fusion of several (post-processed) masks.
#[derive(Debug, Clone, Args)]
pub struct FuseArgs {
    /// A model's mask PNG; repeat once per model.
    #[arg(long = "mask", value_name = "PNG", required = true)]
    pub masks: Vec<PathBuf>,
    /// A model's weight, one per --mask in the same order (normalised to sum 1).
    #[arg(long = "weight", value_name = "W", conflicts_with = "scores")]
    pub weights: Vec<f64>,
    /// TOML file with one `[[model]]` table (`f1`, `accuracy`, optional `name`) per --mask, in
    /// order; weights are their softmax (paper eq. 5). Without --weight or --scores all models
    /// weigh the same.
    #[arg(long, value_name = "FILE")]
    pub scores: Option<PathBuf>,
    /// Brick where the combined 0..255 value is strictly greater than this.
    #[arg(long, default_value_t = DEFAULT_THRESHOLD)]
    pub threshold: f64,
    /// Output mask PNG.
    #[arg(long, value_name = "PNG")]
    pub out: PathBuf,
    /// Also write the 0..255 confidence map here.
    #[arg(long, value_name = "PNG")]
    pub confidence_out: Option<PathBuf>,
    /// Value of brick pixels in the output mask.
    #[arg(long, value_enum, default_value = "255")]
    pub brick_value: BrickValue,
    /// Skip the rectangle completion that runs after fusion by default (beyond the paper: it
    /// lowered the brick-called-mortar rate on held-out synthetic walls, see
    /// `cargo bench --bench postprocess -- --regularisation`). With this flag, `fuse` is exactly
    /// the paper's eq. 5 and threshold, to compare with other tools.
    #[arg(long)]
    pub paper_only: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScoresFile {
    model: Vec<ScoreEntry>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScoreEntry {
    #[serde(default)]
    #[allow(dead_code)] // documentation for the reader of the file
    name: Option<String>,
    f1: f64,
    accuracy: f64,
}

/// Reads a 0/1 mask from a mask PNG in brickseg's one convention
/// (`capture::images::read_mask_png`: 0 mortar, 255 or 1 brick); a mask that marks pixels
/// ignore (128 in the viewable form, 255 beside 1s) is refused, as these commands decide every
/// pixel.
pub fn read_mask_png(path: &Path) -> anyhow::Result<(usize, usize, Vec<u8>)> {
    let (w, h, mask) =
        images::read_mask_png(path).with_context(|| format!("reading mask {}", path.display()))?;
    if let Some(i) = mask.iter().position(|&v| v == MASK_IGNORE) {
        bail!(
            "mask {} marks (x {}, y {}) ignore: these commands take masks of mortar (0) and brick (1 or 255) only",
            path.display(),
            i % w as usize,
            i / w as usize
        );
    }
    Ok((w as usize, h as usize, mask))
}

/// Writes a 0/1 mask as an 8-bit grey PNG with brick = `brick_value`: 255 is the viewable form
/// (`capture::images::write_mask_png`), 1 the raw values; both read back with [`read_mask_png`].
pub fn write_mask_png(
    path: &Path,
    width: usize,
    height: usize,
    mask: &[u8],
    brick_value: BrickValue,
) -> anyhow::Result<()> {
    let (w, h) = (width as u32, height as u32);
    match brick_value {
        BrickValue::Full => images::write_mask_png(path, mask, w, h),
        BrickValue::One => images::write_grey_png(path, mask, w, h),
    }
    .with_context(|| format!("writing {}", path.display()))
}

/// Runs `brickseg postprocess`.
pub fn run_postprocess(args: PostprocessArgs) -> anyhow::Result<()> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            PostprocessConfig::from_toml_str(&text).with_context(|| format!("in {}", p.display()))?
        }
        None => PostprocessConfig::default(),
    };
    if let Some(k) = args.kernel {
        cfg.kernel = k.into();
    }
    if let Some(k) = args.kernel_size {
        cfg.kernel_size = k;
    }
    if let Some(a) = args.min_island_area {
        cfg.min_island_area = a;
    }
    if let Some(a) = args.min_hole_area {
        cfg.min_hole_area = a;
    }
    let mut step = Postprocessor::new(cfg)?;
    let (w, h, mut mask) = read_mask_png(&args.input)?;
    let report = step.process_in_place(w, h, &mut mask)?;
    write_mask_png(&args.out, w, h, &mask, args.brick_value)?;
    println!(
        "{}x{}: removed {} of {} brick islands ({} px), filled {} of {} holes ({} px) -> {}",
        w,
        h,
        report.islands.changed_components,
        report.islands.components,
        report.islands.changed_pixels,
        report.holes.changed_components,
        report.holes.components,
        report.holes.changed_pixels,
        args.out.display()
    );
    Ok(())
}

/// Runs `brickseg fuse`.
pub fn run_fuse(args: FuseArgs) -> anyhow::Result<()> {
    let n = args.masks.len();
    let mut fuser = if let Some(p) = &args.scores {
        let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        let file: ScoresFile = toml::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        if file.model.len() != n {
            bail!("{} lists {} models but {n} masks were given", p.display(), file.model.len());
        }
        let scores: Vec<ModelScore> =
            file.model.iter().map(|m| ModelScore { f1: m.f1, accuracy: m.accuracy }).collect();
        Fuser::from_scores(&scores, args.threshold)?
    } else if !args.weights.is_empty() {
        if args.weights.len() != n {
            bail!("{} --weight values for {n} --mask files", args.weights.len());
        }
        Fuser::from_weights(&args.weights, args.threshold)?
    } else {
        Fuser::from_weights(&vec![1.0; n], args.threshold)?
    };
    let mut size = None;
    let mut masks = Vec::with_capacity(n);
    for p in &args.masks {
        let (w, h, m) = read_mask_png(p)?;
        match size {
            None => size = Some((w, h, p)),
            Some((w0, h0, p0)) if (w0, h0) != (w, h) => {
                bail!("mask {} is {w}x{h} but {} is {w0}x{h0}", p.display(), p0.display())
            }
            Some(_) => {}
        }
        masks.push(m);
    }
    let (w, h, _) = size.context("no masks given")?;
    let views: Vec<Option<&[u8]>> = masks.iter().map(|m| Some(m.as_slice())).collect();
    let mut out = vec![0u8; w * h];
    let mut conf = vec![0u8; w * h];
    fuser.fuse(w, h, &views, &mut out, Some(&mut conf))?;
    if !args.paper_only && RectangleFill::default().enabled {
        let r = fill_rectangles(
            w,
            h,
            &mut out,
            &RectangleFill::default(),
            &mut ComponentsWorkspace::new(),
            &mut Components::default(),
        )?;
        println!("rectangle completion: {} bricks, {} px filled", r.completed, r.filled_pixels);
    }
    write_mask_png(&args.out, w, h, &out, args.brick_value)?;
    if let Some(p) = &args.confidence_out {
        images::write_grey_png(p, &conf, w as u32, h as u32)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    let total: f64 = fuser.weights().iter().sum();
    let weights: Vec<String> = fuser.weights().iter().map(|x| format!("{:.4}", x / total)).collect();
    println!(
        "{n} masks {w}x{h}, weights [{}], threshold {}: {} brick px -> {}",
        weights.join(", "),
        fuser.threshold(),
        out.iter().filter(|&&v| v == 1).count(),
        args.out.display()
    );
    Ok(())
}
