//! `brickseg bench`: the daemon's whole pipeline (source, every stage the config builds, the
//! result server's encoder) on a capture, measured twice per stage-thread count:
//!
//! - **throughput**: the capture replayed as fast as possible, looping, lossless (a full queue
//!   makes the source wait), so frames per second is what the pipeline sustains;
//! - **camera rate**: replayed at the recorded rate with the daemon's drop-oldest queues, so
//!   the end-to-end latency (frame delivered by the source to mask handed to the server) and
//!   the drops are what the robot would see.
//!
//! Per stage it prints the busy time (p50/p99/max), and for each run the peak resident memory
//! of the process (VmHWM, reset before each run through /proc/self/clear_refs where the kernel
//! allows it). The same config and builder as `brickseg run` (`brickseg::stages::DaemonStages::load`).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Args;

use brickseg::capture::{CaptureSource, Pacing, ReplayOptions};
use brickseg::config::{Config, SourceConfig};
use brickseg::output::server::{Endpoint, Server};
use brickseg::output::sink::OutputSink;
use brickseg::pipeline::{Pipeline, PipelineConfig};
use brickseg::source::FrameSource;

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// The daemon's config file (stages, models, post-processing).
    #[arg(long, default_value = "config/brickseg.toml")]
    pub config: PathBuf,
    /// The capture to replay (default: the config's capture source).
    #[arg(long, value_name = "FILE")]
    pub capture: Option<PathBuf>,
    /// Frames out per run.
    #[arg(long, default_value_t = 150)]
    pub frames: u64,
    /// Stage-thread counts to measure (0 = one thread per stage).
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub workers: Vec<usize>,
    /// Skip the run at the recorded rate.
    #[arg(long)]
    pub no_camera_rate: bool,
}

/// What one run measured.
struct RunFigures {
    fps: f64,
    frames: u64,
    dropped: u64,
    e2e: [f64; 3],
    stages: Vec<(&'static str, [f64; 3], u64)>,
    peak_mb: Option<f64>,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let config = Config::load(&args.config)?;
    let capture = match (&args.capture, &config.source) {
        (Some(p), _) => p.clone(),
        (None, SourceConfig::Capture { path, .. }) => path.clone(),
        (None, _) => bail!("{}: the source is not a capture: give --capture FILE", args.config.display()),
    };
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    println!(
        "machine: {}, {} logical CPUs",
        cpu_model(),
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    println!(
        "config {}, capture {}, {} frames per run",
        config.path.display(),
        capture.display(),
        args.frames
    );
    for &workers in &args.workers {
        let mut modes = vec![("throughput", Pacing::AsFastAsPossible, true)];
        if !args.no_camera_rate {
            modes.push(("camera rate", Pacing::Recorded { speed: 1.0 }, false));
        }
        for (label, pacing, lossless) in modes {
            let f = one_run(&config, &capture, args.frames, workers, pacing, lossless)
                .with_context(|| format!("{label} run with {workers} stage threads"))?;
            print_run(label, workers, &f);
        }
    }
    Ok(())
}

fn one_run(
    config: &Config,
    capture: &std::path::Path,
    frames: u64,
    workers: usize,
    pacing: Pacing,
    lossless: bool,
) -> anyhow::Result<RunFigures> {
    let source = CaptureSource::open(capture, ReplayOptions { pacing, looping: true })
        .with_context(|| format!("opening {}", capture.display()))?;
    let desc = source.description().clone();
    let built =
        brickseg::stages::DaemonStages::load(&config.stage_settings(), config.models.as_deref(), &desc)?;
    let mut output = config.output.clone();
    output.endpoint = Endpoint::Tcp(std::net::SocketAddr::from(([127, 0, 0, 1], 0)));
    let server = Server::start(&output, desc.color.width, desc.color.height)
        .context("starting a result server on an ephemeral loopback port")?;
    let (sink, _) = OutputSink::new(
        server.publisher(),
        &desc,
        config.threshold,
        config.low_confidence_band,
        Arc::new(|| 0),
    );
    let reset = reset_peak_rss();
    let pipeline_config =
        PipelineConfig { queue_capacity: config.pipeline.queue_capacity, lossless, workers };
    let mut pipeline =
        Pipeline::start(Box::new(source), built.into_stages(), Box::new(sink), pipeline_config)?;
    let stats = pipeline.stats().clone();
    // The first frames warm caches and the temporal filter: measure from the fifth one out.
    let warm_up = 5.min(frames);
    while stats.frames_out.load(Ordering::SeqCst) < warm_up {
        std::thread::sleep(Duration::from_millis(1));
    }
    for s in &stats.stages {
        let _ = s.busy.take_summary();
    }
    let _ = stats.end_to_end.take_summary();
    let dropped0 = stats.dropped();
    let t0 = Instant::now();
    let out0 = stats.frames_out.load(Ordering::SeqCst);
    let deadline = Duration::from_secs(600);
    while stats.frames_out.load(Ordering::SeqCst) < out0 + frames {
        if t0.elapsed() > deadline {
            bail!("fewer than {frames} frames came out in {} s", deadline.as_secs());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let secs = t0.elapsed().as_secs_f64();
    let out = stats.frames_out.load(Ordering::SeqCst) - out0;
    let dropped = stats.dropped() - dropped0;
    // The stage threads merge their latencies into the shared histograms now and then, and
    // for good when they end: stop first, then read (the frames in flight at the stop are in).
    pipeline.shutdown()?;
    server.shutdown();
    let ms = |s: brickseg::pipeline::LatencySummary| {
        [s.p50_us as f64 / 1e3, s.p99_us as f64 / 1e3, s.max_us as f64 / 1e3]
    };
    let figures = RunFigures {
        fps: out as f64 / secs,
        frames: out,
        dropped,
        e2e: ms(stats.end_to_end.take_summary()),
        stages: stats
            .stages
            .iter()
            .map(|s| {
                let l = s.busy.take_summary();
                let n = l.count;
                (s.name, ms(l), n)
            })
            .collect(),
        peak_mb: if reset { peak_rss_mb() } else { None },
    };
    Ok(figures)
}

fn print_run(label: &str, workers: usize, f: &RunFigures) {
    let threads = if workers == 0 { "one per stage".to_string() } else { workers.to_string() };
    println!(
        "\n{label}, stage threads {threads}: {:.1} fps over {} frames, {} dropped; end-to-end p50 {:.1} p99 {:.1} max {:.1} ms; peak RSS {}",
        f.fps,
        f.frames,
        f.dropped,
        f.e2e[0],
        f.e2e[1],
        f.e2e[2],
        f.peak_mb.map_or("unknown".to_string(), |m| format!("{m:.0} MB"))
    );
    println!("  {:>12} {:>9} {:>9} {:>9} {:>7}", "stage", "p50 ms", "p99 ms", "max ms", "frames");
    for (name, l, n) in &f.stages {
        println!("  {name:>12} {:>9.2} {:>9.2} {:>9.2} {n:>7}", l[0], l[1], l[2]);
    }
}

/// Resets the kernel's peak-RSS counter of this process (Linux 4.0+); false where refused.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// VmHWM of this process in MB.
fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".to_string())
}
