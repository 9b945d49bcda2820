//! `brickseg label`: the labelling page (src/label/) for a photo folder or a capture's frames,
//! served on the loopback interface until Ctrl+C.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;

use brickseg::capture::images::is_photo;
use brickseg::classify::bundle::Bundle;
use brickseg::config::Config;
use brickseg::label::LabelFolder;
use brickseg::label::export::{Selection, export_capture, frame_name};
use brickseg::label::predict::{PhotoPredictor, Precomputed};
use brickseg::label::proposal::{ProposalConfig, propose_capture};
use brickseg::label::server::{LabelState, Predict, Prediction, serve};

/// `brickseg label`.
#[derive(Debug, Clone, Args)]
pub struct LabelArgs {
    /// A photo folder (`NAME.png` or `.jpg`, labels saved beside it as `NAME.mask.png`), or a
    /// capture, whose frames are exported into `--out` first.
    #[arg(long = "in", value_name = "PATH")]
    pub input: PathBuf,
    /// Of a capture: the photo folder its frames go to (default: `CAPTURE.labels/` beside it).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Of a capture: every this many frames (30: one a second at 30 fps).
    #[arg(long, default_value_t = 30)]
    pub every: u64,
    /// Of a capture: at most this many frames.
    #[arg(long, default_value_t = 10)]
    pub frames: u64,
    /// The bundle whose prediction the page overlays (default: the config's `models`; photos
    /// need a colour-only bundle such as config/models-color.json).
    #[arg(long, value_name = "FILE")]
    pub models: Option<PathBuf>,
    /// No prediction overlay (and no config needed).
    #[arg(long, conflicts_with = "models")]
    pub no_prediction: bool,
    /// The daemon's config: the stages the prediction runs through.
    #[arg(long, default_value = "config/brickseg.toml")]
    pub config: PathBuf,
    /// Where to serve the page: a loopback address (port 0 picks a free one).
    #[arg(long, default_value = "127.0.0.1:7880")]
    pub listen: SocketAddr,
}

pub fn run(args: &LabelArgs) -> anyhow::Result<()> {
    if !args.listen.ip().is_loopback() {
        bail!(
            "--listen {}: the labelling page reads and writes files with no login, so it serves on a \
             loopback address only (127.0.0.1 or ::1)",
            args.listen
        );
    }
    let capture = !args.input.is_dir() && !is_photo(&args.input);
    // A capture's depth proposal runs the config's preprocess stage, so a capture always needs it.
    let config = if args.no_prediction && !capture { None } else { Some(Config::load(&args.config)?) };
    let bundle = if args.no_prediction {
        None
    } else {
        let config = config.as_ref().expect("loaded above");
        let path = match (&args.models, &config.models) {
            (Some(p), _) | (None, Some(p)) => p.clone(),
            (None, None) => bail!(
                "no bundle for the prediction overlay: give --models, set `models` in {}, or --no-prediction",
                config.path.display()
            ),
        };
        let bundle = Bundle::load(&path)?;
        Some((config.stage_settings(), bundle, path))
    };
    let mut proposer: Option<Box<dyn Predict>> = None;
    let (dir, predictor): (PathBuf, Option<Box<dyn Predict>>) = if args.input.is_dir() {
        let predictor = bundle.map(|(settings, bundle, path)| {
            Box::new(PhotoPredictor::new(settings, bundle, &path)) as Box<dyn Predict>
        });
        (args.input.clone(), predictor)
    } else if is_photo(&args.input) {
        bail!("{}: give the folder the photo is in (its label is saved beside it)", args.input.display());
    } else {
        let dir = args.out.clone().unwrap_or_else(|| default_out(&args.input));
        let sel = Selection { every: args.every, frames: args.frames };
        let predict = bundle.as_ref().map(|(s, b, p)| (s, b, p.as_path()));
        let (names, pre) = export_capture(&args.input, &dir, sel, predict)?;
        println!("{}: {} frames exported into {}", args.input.display(), names.len(), dir.display());
        let settings = config.as_ref().expect("a capture loads the config").stage_settings();
        let cfg = ProposalConfig::default();
        let proposed = propose_capture(&args.input, &settings.preprocess, &cfg, sel)?;
        let masks = proposed
            .into_iter()
            .map(|p| (frame_name(p.index), Prediction { mask: p.labels, note: None }))
            .collect();
        let what = format!(
            "depth proposal: behind the wall plane by {} mm or more mortar, within {} mm brick, {} px from any other label",
            cfg.recess_mm, cfg.face_mm, cfg.margin_px
        );
        proposer = Some(Box::new(Precomputed { what, masks }));
        (dir, pre.map(|p| Box::new(p) as Box<dyn Predict>))
    };
    let folder = LabelFolder::open(&dir)?;
    let server = tiny_http::Server::http(args.listen)
        .map_err(|e| anyhow::anyhow!("cannot serve the labelling page on {}: {e}", args.listen))?;
    let addr = server.server_addr().to_ip().context("the server has no IP address")?;
    let frames = folder.frames.len();
    let mut state = LabelState { folder, predictor, proposer };
    println!("labelling {frames} frames of {} at http://{addr}/ (Ctrl+C stops)", dir.display());
    serve(&server, &mut state);
    Ok(())
}

/// `wall.bsc` -> `wall.bsc.labels` beside it.
fn default_out(capture: &Path) -> PathBuf {
    let mut name = capture.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".labels");
    capture.with_file_name(name)
}
