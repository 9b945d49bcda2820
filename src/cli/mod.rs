//! Command-line interface: `brickseg <command>`. Each command group lives in its own file with
//! its clap `Args` and a `run` function; this file only lists them.

mod autolabel;
mod bench;
mod camera;
mod capture;
mod classify;
mod client;
mod geometry;
mod label;
mod postprocess;
mod preprocess;
mod run;
mod segment;
mod synth;

use clap::{Parser, Subcommand};

/// brickseg: brick/mortar segmentation for a mortar-raking robot (Intel RealSense D435).
#[derive(Debug, Parser)]
#[command(name = "brickseg", version, about)]
pub struct Cli {
    /// Log filter (tracing's EnvFilter syntax), e.g. "info" or "brickseg=debug".
    #[arg(long, global = true, default_value = "info", env = "BRICKSEG_LOG")]
    pub log: String,
    /// Log format: text, json (one JSON object a line), journald, or auto (the journal when
    /// systemd runs brickseg, text otherwise).
    #[arg(long, global = true, value_enum, default_value = "auto", env = "BRICKSEG_LOG_FORMAT")]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Auto,
    Text,
    Json,
    Journald,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// List the connected camera: model, serial, firmware, USB link, advanced mode, depth table.
    Devices(camera::DevicesArgs),
    /// Configure the camera.
    #[command(subcommand)]
    Camera(camera::CameraCommand),
    /// Record live frames from the camera into a capture file.
    Record(camera::RecordArgs),
    /// Inspect, export and import capture files.
    #[command(subcommand)]
    Capture(capture::CaptureCommand),
    /// Connect to a running brickseg and print (and optionally record) the results it sends.
    Client(client::ClientArgs),
    /// Run the real-time service: source, pipeline, result server, health logs, systemd.
    Run(run::RunArgs),
    /// Measure the daemon's pipeline on a capture: throughput, latency, time per stage, memory.
    Bench(bench::BenchArgs),
    /// Generate a synthetic D435 brick-wall session (colour, depth, ground truth) as a capture.
    Synth(synth::SynthArgs),
    /// Render views of photo-scanned brick textures (colour + mask) as a photo folder: the
    /// photographic training walls for colour bundles.
    SynthPhotos(synth::SynthPhotosArgs),
    /// Train the seven classic pixel classifiers into a model bundle (paper settings).
    Train(classify::TrainArgs),
    /// Score a model bundle on labelled captures: the paper's Table 1, as text, JSON and CSV.
    Eval(classify::EvalArgs),
    /// Post-process one mask PNG: closing, island removal, hole filling (paper step 4).
    Postprocess(postprocess::PostprocessArgs),
    /// Fuse several mask PNGs with softmax or explicit weights and a threshold (paper step 5).
    Fuse(postprocess::FuseArgs),
    /// Run the depth filters, alignment and feature planes on a capture (or one depth image).
    Preprocess(preprocess::PreprocessArgs),
    /// Segment a capture, a photo or a folder of photos as the daemon does: each model's mask,
    /// the fused mask and its confidence, as PNGs.
    Segment(segment::SegmentArgs),
    /// Label photos or a capture's frames in a web page served on 127.0.0.1: brush and polygon
    /// for brick, mortar and ignore, the current bundle's prediction to accept or correct,
    /// saved as NAME.mask.png for `train --images`.
    Label(label::LabelArgs),
}

impl Command {
    /// Commands that write a report to stdout and talk on no socket: when the reader of their
    /// output goes away (`brickseg capture info x | head`), they should stop as other Unix tools
    /// do, not panic in `println!`. `run`, `bench`, `client` and `record` are not among them: a
    /// closed peer there is an error to handle, and must not kill the process.
    pub fn only_prints(&self) -> bool {
        match self {
            Command::Run(_)
            | Command::Bench(_)
            | Command::Client(_)
            | Command::Record(_)
            | Command::Label(_) => false,
            Command::Devices(_)
            | Command::Camera(_)
            | Command::Capture(_)
            | Command::Synth(_)
            | Command::SynthPhotos(_)
            | Command::Train(_)
            | Command::Eval(_)
            | Command::Postprocess(_)
            | Command::Fuse(_)
            | Command::Preprocess(_)
            | Command::Segment(_) => true,
        }
    }
}

/// Runs one parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Devices(args) => camera::devices(&args),
        Command::Camera(camera::CameraCommand::Configure(args)) => camera::configure(&args),
        Command::Record(args) => camera::record(&args),
        Command::Capture(cmd) => capture::run(&cmd),
        Command::Client(args) => client::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Synth(args) => synth::run(&args),
        Command::SynthPhotos(args) => synth::run_photos(&args),
        Command::Train(args) => classify::run_train(&args),
        Command::Eval(args) => classify::run_eval(&args),
        Command::Postprocess(args) => postprocess::run_postprocess(args),
        Command::Fuse(args) => postprocess::run_fuse(args),
        Command::Preprocess(args) => preprocess::run(&args),
        Command::Segment(args) => segment::run(&args),
        Command::Label(args) => label::run(&args),
    }
}
