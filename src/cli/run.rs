//! `brickseg run`: the daemon. Source -> preprocess -> classify (the bundle's seven) -> UNet ->
//! fuse -> result server (the stages of `stages::DaemonStages`), with a health line every few seconds, systemd
//! notifications (READY after the first frame is out, watchdog pings only while frames keep
//! coming out) and a clean stop on SIGTERM/SIGINT.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use brickseg::capture::CaptureSource;
use brickseg::config::{Config, SourceConfig};
use brickseg::output::server::Server;
use brickseg::output::sink::{OutputSink, OutputStats};
use brickseg::pipeline::{Pipeline, PipelineStats, Slot, Stage};
use brickseg::source::FrameSource;
use brickseg::stages::{BuildError, DaemonStages, FrameProducts};
use clap::Args;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The daemon's config file.
    #[arg(long, default_value = "config/brickseg.toml")]
    pub config: PathBuf,
    /// Validate the config, open the source and try the output endpoint, then exit: for
    /// systemd's ExecStartPre=.
    #[arg(long)]
    pub check_config: bool,
    /// Stop after this many frames are out (for tests and trials).
    #[arg(long)]
    pub frames: Option<u64>,
    /// Stream from the simulated D435 instead of the config's source.
    #[arg(long)]
    pub simulated: bool,
    /// Write every USB transfer (setup packet, data in hex) to FILE; needs a camera source
    /// (`source.kind = "camera"` or `"simulated"`, or `--simulated`).
    #[arg(long, value_name = "FILE")]
    pub usb_trace: Option<PathBuf>,
    /// Inject a fault into the simulated camera (with --simulated), to try the daemon's
    /// recovery: NAME[:ARG...][@SECONDS], as `brickseg devices --help` lists. Repeatable.
    #[arg(long = "simulated-fault", value_name = "SPEC")]
    pub simulated_faults: Vec<uvc::sim::schedule::ScheduledFault>,
}

/// How often the supervising loop looks at signals, progress and the health clock. SIGTERM is
/// noticed within this, and the stop then takes one frame time per stage: well under the 1 s
/// the unit allows.
const TICK: Duration = Duration::from_millis(50);

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    // First of all: a SIGHUP or SIGTERM that arrives while the models load (seconds) must not
    // kill the daemon by the default action.
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(signal, stop.clone()).context("installing signal handlers")?;
    }
    let hangup = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGHUP, hangup.clone())
        .context("installing signal handlers")?;
    let config = Config::load(&args.config)?;
    let source_config = if args.simulated { SourceConfig::Simulated } else { config.source.clone() };
    if args.usb_trace.is_some() && matches!(source_config, SourceConfig::Capture { .. }) {
        anyhow::bail!(
            "--usb-trace needs a camera, but {} replays a capture file (use --simulated, or source.kind = \"camera\")",
            args.config.display()
        );
    }
    if !args.simulated_faults.is_empty() && !matches!(source_config, SourceConfig::Simulated) {
        anyhow::bail!(
            "--simulated-fault needs the simulated camera (--simulated, or source.kind = \"simulated\")"
        );
    }
    let (mut source, source_label) =
        open_source(&source_config, &config.camera, args.usb_trace.as_deref(), &args.simulated_faults)?;
    let desc = source.description().clone();
    let (width, height) = (desc.color.width as usize, desc.color.height as usize);
    let built = DaemonStages::load(&config.stage_settings(), config.models.as_deref(), &desc)?;
    if built.model_names.is_empty() {
        tracing::warn!("no model bundle configured: every frame goes out as the all-brick fail-safe");
    } else {
        tracing::info!(models = %built.model_names.join(", "), weights = ?built.weights, "classifiers loaded");
    }
    let mut stages = built.into_stages();
    if args.check_config {
        Server::check(&config.output.endpoint).with_context(|| {
            format!("{}: output.endpoint {}", config.path.display(), config.output.endpoint)
        })?;
        first_frame_through(source.as_mut(), &mut stages)
            .with_context(|| format!("{}: the first frame of {source_label}", config.path.display()))?;
        println!(
            "{}: OK (source {} {}x{}, {} stages, output {})",
            config.path.display(),
            source_label,
            width,
            height,
            stages.len(),
            config.output.endpoint
        );
        return Ok(());
    }
    let server = Server::start(&config.output, width as u32, height as u32)
        .with_context(|| format!("starting the result server on {}", config.output.endpoint))?;
    // The sink needs the drop count, which lives in the pipeline's stats, created at start:
    // hand it a cell that is filled once the pipeline exists.
    let stats_cell: Arc<std::sync::OnceLock<Arc<PipelineStats>>> = Arc::new(std::sync::OnceLock::new());
    let cell = stats_cell.clone();
    let dropped = Arc::new(move || cell.get().map_or(0, |s| s.dropped()));
    let (sink, out_stats) =
        OutputSink::new(server.publisher(), &desc, config.threshold, config.low_confidence_band, dropped);
    let camera_status = source.camera_status();
    let mut pipeline = Pipeline::start(source, stages, Box::new(sink), config.pipeline)?;
    let stats = pipeline.stats().clone();
    let _ = stats_cell.set(stats.clone());
    tracing::info!(config = %config.path.display(), endpoint = %config.output.endpoint, "brickseg running");

    let watchdog = sd_notify::watchdog_enabled();
    let mut ready = false;
    // Frames out at the last watchdog ping.
    let mut out_at_ping = 0;
    let mut last_ping = Instant::now();
    let mut health = HealthClock::new(config.health_interval, &stats, camera_status);
    // The classifiers a SIGHUP is loading, beside the running ones.
    let mut rebuild: Option<std::thread::JoinHandle<Result<DaemonStages, BuildError>>> = None;
    loop {
        std::thread::sleep(TICK);
        let out = stats.frames_out.load(Ordering::SeqCst);
        if !ready && out > 0 {
            ready = true;
            notify(&[sd_notify::NotifyState::Ready]);
        }
        // Ping only on progress (a frame out since the last ping), a third of the interval
        // apart: a pipeline that stopped delivering is restarted by systemd.
        if let Some(period) = watchdog
            && out > out_at_ping
            && last_ping.elapsed() >= period / 3
        {
            notify(&[sd_notify::NotifyState::Watchdog]);
            last_ping = Instant::now();
            out_at_ping = out;
        }
        health.maybe_report(&pipeline, &out_stats, &server);
        // One reload at a time: a SIGHUP during one waits for it to finish.
        if rebuild.is_none() && hangup.swap(false, Ordering::SeqCst) {
            // systemd 253+ wants the reload's start time with it (sd_notify(3)).
            match sd_notify::NotifyState::monotonic_usec_now() {
                Ok(now) => notify(&[sd_notify::NotifyState::Reloading, now]),
                Err(_) => notify(&[sd_notify::NotifyState::Reloading]),
            }
            rebuild = reload(&config, &mut health, &desc);
            if rebuild.is_none() {
                notify(&[sd_notify::NotifyState::Ready]);
            }
        }
        if rebuild.as_ref().is_some_and(|h| h.is_finished()) {
            let handle = rebuild.take().expect("looked at");
            swap_in(handle.join(), &pipeline);
            notify(&[sd_notify::NotifyState::Ready]);
        }
        if stop.load(Ordering::SeqCst) {
            tracing::info!("stop requested: finishing the frames in flight");
            notify(&[sd_notify::NotifyState::Stopping]);
            break;
        }
        if args.frames.is_some_and(|n| out >= n) || stats.is_drained() {
            break;
        }
    }
    // Whatever the source delivered goes out: on SIGTERM and on --frames alike.
    let result = pipeline.drain();
    health.report(&pipeline, &out_stats, &server);
    server.shutdown();
    result.context("the frame source failed")?;
    Ok(())
}

/// Opens the configured frame source; also returns a label for logs.
fn open_source(
    source: &SourceConfig,
    camera: &brickseg::camera::CameraOptions,
    usb_trace: Option<&std::path::Path>,
    faults: &[uvc::sim::schedule::ScheduledFault],
) -> anyhow::Result<(Box<dyn FrameSource>, String)> {
    Ok(match source {
        SourceConfig::Capture { path, replay } => {
            let s =
                CaptureSource::open(path, *replay).with_context(|| format!("opening {}", path.display()))?;
            (Box::new(s), path.display().to_string())
        }
        SourceConfig::Simulated | SourceConfig::Camera { .. } => {
            let select = super::camera::CameraSelect {
                simulated: matches!(source, SourceConfig::Simulated),
                serial: match source {
                    SourceConfig::Camera { serial } => serial.clone(),
                    _ => None,
                },
                usb_trace: usb_trace.map(std::path::Path::to_path_buf),
                faults: faults.to_vec(),
            };
            let (s, label) = super::camera::open_source(&select, camera.clone())?;
            (Box::new(s), label)
        }
    })
}

/// Reads the source's first frame and runs it through every stage, as `run` would: a source
/// whose frames every stage chain refuses (a capture of another size, say) fails the config
/// check instead of sending only fail-safes.
fn first_frame_through(
    source: &mut dyn FrameSource,
    stages: &mut [Box<dyn Stage<FrameProducts>>],
) -> anyhow::Result<()> {
    /// Damaged frames (a camera's, a capture's) stepped over before giving up.
    const TRIES: usize = 30;
    let mut slot = Slot::<FrameProducts>::for_stream(source.description());
    source.start()?;
    let mut got = false;
    for _ in 0..TRIES {
        match source.next_frame(&mut slot.frame) {
            Ok(true) => {
                got = true;
                break;
            }
            Ok(false) => anyhow::bail!("the source ended before delivering a frame"),
            Err(err) if err.is_recoverable() => tracing::warn!(%err, "source: frame skipped"),
            Err(err) => return Err(err.into()),
        }
    }
    let _ = source.stop();
    anyhow::ensure!(got, "{TRIES} frames in a row were damaged");
    slot.begin_frame(0);
    for stage in stages.iter_mut() {
        stage.process(&mut slot)?;
    }
    Ok(())
}

/// SIGHUP: re-reads the config file. The health interval is applied at once; the classifiers
/// (`models`, `[unet]`, `[adaptive]`, their files re-read even when the config names the same
/// ones: a calibration writes a new bundle in place) are loaded and checked on a thread of
/// their own, beside the running ones, with the running config's other settings, and
/// [`swap_in`] puts them in between two frames. A change anywhere else is named in the log as
/// needing a restart; a config that no longer validates is rejected and the daemon goes on as
/// it was (`None`).
fn reload(
    running: &Config,
    health: &mut HealthClock,
    desc: &brickseg::frame::StreamDescription,
) -> Option<std::thread::JoinHandle<Result<DaemonStages, BuildError>>> {
    let new = match Config::load(&running.path) {
        Ok(c) => c,
        Err(e) => {
            tracing::warn!(error = %e, "SIGHUP: the config does not validate; nothing changed");
            return None;
        }
    };
    health.interval = new.health_interval;
    let mut restart = Vec::new();
    let differs = |a: &dyn std::fmt::Debug, b: &dyn std::fmt::Debug| format!("{a:?}") != format!("{b:?}");
    if differs(&running.source, &new.source) {
        restart.push("source");
    }
    if differs(&running.pipeline, &new.pipeline) {
        restart.push("pipeline");
    }
    if differs(&running.preprocess, &new.preprocess) {
        restart.push("preprocess");
    }
    if differs(&running.postprocess, &new.postprocess) || differs(&running.rectangles, &new.rectangles) {
        restart.push("postprocess/fusion");
    }
    if running.threshold != new.threshold || running.low_confidence_band != new.low_confidence_band {
        restart.push("fusion.threshold/telemetry.low_confidence_band");
    }
    if differs(&running.output, &new.output) {
        restart.push("output");
    }
    if restart.is_empty() {
        tracing::info!(health_interval_s = new.health_interval.as_secs_f64(), "SIGHUP: config reloaded");
    } else {
        tracing::warn!(
            health_interval_s = new.health_interval.as_secs_f64(),
            needs_restart = %restart.join(", "),
            "SIGHUP: config reloaded; the health interval and the classifiers are applied, the other changes need a restart"
        );
    }
    // The running settings, but for the classifiers.
    let mut settings = running.stage_settings();
    let fresh = new.stage_settings();
    settings.unet = fresh.unet;
    settings.adaptive = fresh.adaptive;
    let (models, desc) = (new.models.clone(), desc.clone());
    tracing::info!(models = ?models, "SIGHUP: loading the classifiers beside the running ones");
    let spawned = std::thread::Builder::new()
        .name("reload".into())
        .spawn(move || DaemonStages::load(&settings, models.as_deref(), &desc));
    match spawned {
        Ok(h) => Some(h),
        Err(e) => {
            tracing::warn!(error = %e, "SIGHUP: cannot start loading the classifiers; the running ones stay");
            None
        }
    }
}

/// Puts the classifiers a reload loaded into the running pipeline between two frames (the
/// preprocess stage and its temporal state stay), or says why the running ones stay.
fn swap_in(
    loaded: std::thread::Result<Result<DaemonStages, BuildError>>,
    pipeline: &Pipeline<FrameProducts>,
) {
    let built = match loaded {
        Ok(Ok(built)) => built,
        Ok(Err(e)) => {
            tracing::warn!(error = %e, "SIGHUP: the new classifiers did not load; the running ones stay");
            return;
        }
        Err(_) => {
            tracing::warn!("SIGHUP: loading the new classifiers panicked; the running ones stay");
            return;
        }
    };
    let (models, weights) = (built.model_names.join(", "), built.weights.clone());
    let list = built
        .into_stages()
        .into_iter()
        .map(|s| if s.name() == brickseg::preprocess::stage::NAME { None } else { Some(s) })
        .collect();
    match pipeline.replace_stages(list) {
        Ok(from) => tracing::info!(
            from_frame = from,
            models = %models,
            weights = ?weights,
            "SIGHUP: new classifiers in from frame {from}; clients stay connected"
        ),
        Err(e) => tracing::warn!(
            error = %e,
            "SIGHUP: the new classifiers change the stage list, which needs a restart; the running ones stay"
        ),
    }
}

fn notify(state: &[sd_notify::NotifyState]) {
    if let Err(e) = sd_notify::notify(state) {
        tracing::warn!(error = %e, "systemd notification failed");
    }
}

/// Prints the health line every interval, with rates over the interval.
struct HealthClock {
    interval: Duration,
    last: Instant,
    frames_in: u64,
    frames_out: u64,
    /// The live camera's state and temperatures; `None` for replay.
    camera: Option<Arc<brickseg::source::CameraStatus>>,
}

impl HealthClock {
    fn new(
        interval: Duration,
        stats: &PipelineStats,
        camera: Option<Arc<brickseg::source::CameraStatus>>,
    ) -> Self {
        HealthClock {
            camera,
            interval,
            last: Instant::now(),
            frames_in: stats.frames_in.load(Ordering::Relaxed),
            frames_out: stats.frames_out.load(Ordering::Relaxed),
        }
    }

    fn maybe_report(&mut self, pipeline: &Pipeline<FrameProducts>, out: &OutputStats, server: &Server) {
        if self.last.elapsed() >= self.interval {
            self.report(pipeline, out, server);
        }
    }

    fn report(&mut self, pipeline: &Pipeline<FrameProducts>, out: &OutputStats, server: &Server) {
        let stats = pipeline.stats();
        let queues: Vec<String> = pipeline.queue_depths().map(|d| d.to_string()).collect();
        let secs = self.last.elapsed().as_secs_f64().max(1e-6);
        let frames_in = stats.frames_in.load(Ordering::Relaxed);
        let frames_out = stats.frames_out.load(Ordering::Relaxed);
        let fps_in = (frames_in - self.frames_in) as f64 / secs;
        let fps_out = (frames_out - self.frames_out) as f64 / secs;
        let mut stages = String::new();
        for s in &stats.stages {
            let l = s.busy.take_summary();
            stages.push_str(&format!(
                " {}[p50 {:.1} p99 {:.1} max {:.1} ms, drop {}, err {}]",
                s.name,
                l.p50_us as f64 / 1e3,
                l.p99_us as f64 / 1e3,
                l.max_us as f64 / 1e3,
                s.dropped_after.load(Ordering::Relaxed),
                s.errors.load(Ordering::Relaxed)
            ));
        }
        let e2e = stats.end_to_end.take_summary();
        let wall = out.wall_distance_mm();
        let in_flight = frames_in.saturating_sub(frames_out + stats.dropped());
        let s = server.stats();
        let camera = self.camera.as_ref().map_or(String::new(), |c| format!("; {}", c.summary()));
        tracing::info!(
            "health: fps in {fps_in:.1} out {fps_out:.1}{camera}; in flight {in_flight}/{}; queues [{}]; input drops {}; source errors {};{stages}; end-to-end p50 {:.1} p99 {:.1} max {:.1} ms; wall {wall:.1} mm; low-confidence {:.1} %; degraded {} (implausible {}, stage failed {}); clients {} (drops {}, refused {})",
            stats.pool_size,
            queues.join(" "),
            stats.dropped_at_input.load(Ordering::Relaxed),
            stats.source_errors.load(Ordering::Relaxed),
            e2e.p50_us as f64 / 1e3,
            e2e.p99_us as f64 / 1e3,
            e2e.max_us as f64 / 1e3,
            out.low_confidence_bp.load(Ordering::Relaxed) as f64 / 100.0,
            out.degraded.load(Ordering::Relaxed),
            out.implausible.load(Ordering::Relaxed),
            out.stage_failed.load(Ordering::Relaxed),
            s.clients.load(Ordering::Relaxed),
            s.client_drops.load(Ordering::Relaxed),
            s.refused.load(Ordering::Relaxed),
        );
        let (near, far) = out.working_range_mm;
        if wall > 0.0 && !(near..=far).contains(&wall) {
            tracing::warn!(
                wall_mm = wall,
                "the wall is outside the {near:.0}..{far:.0} mm of the depth table in force: depth will be missing"
            );
        }
        self.last = Instant::now();
        self.frames_in = frames_in;
        self.frames_out = frames_out;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use brickseg::capture::{Pacing, ReplayOptions};
    use brickseg::pipeline::StageError;

    /// Refuses every frame, naming it.
    struct Refuses;

    impl Stage<FrameProducts> for Refuses {
        fn name(&self) -> &'static str {
            "refuses"
        }
        fn process(&mut self, slot: &mut Slot<FrameProducts>) -> Result<(), StageError> {
            Err(StageError { stage: "refuses", message: format!("frame {} is refused", slot.frame.counter) })
        }
    }

    /// Remembers the counter of each frame it sees.
    struct Sees(std::sync::Arc<std::sync::Mutex<Vec<u64>>>);

    impl Stage<FrameProducts> for Sees {
        fn name(&self) -> &'static str {
            "sees"
        }
        fn process(&mut self, slot: &mut Slot<FrameProducts>) -> Result<(), StageError> {
            self.0.lock().unwrap().push(slot.frame.counter);
            Ok(())
        }
    }

    /// `--check-config` runs the source's first frame through every stage (issue 16 item 3):
    /// a stage that refuses it fails the check, naming the stage.
    #[test]
    fn the_config_check_runs_the_first_frame_through_every_stage() {
        let capture = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/captures/red-clean.bsc"));
        let options = ReplayOptions { pacing: Pacing::AsFastAsPossible, looping: false };
        let mut first = brickseg::frame::Frame::default();
        brickseg::capture::CaptureReader::open(capture).unwrap().next_frame(&mut first).unwrap();
        let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let mut source = CaptureSource::open(capture, options).unwrap();
        let mut stages: Vec<Box<dyn Stage<FrameProducts>>> =
            vec![Box::new(Sees(seen.clone())), Box::new(Sees(seen.clone()))];
        first_frame_through(&mut source, &mut stages).unwrap();
        assert_eq!(*seen.lock().unwrap(), vec![first.counter; 2]);
        let mut source = CaptureSource::open(capture, options).unwrap();
        let mut stages: Vec<Box<dyn Stage<FrameProducts>>> =
            vec![Box::new(Sees(seen.clone())), Box::new(Refuses)];
        let err = first_frame_through(&mut source, &mut stages).unwrap_err().to_string();
        assert!(err.contains("refuses") && err.contains(&format!("frame {}", first.counter)), "{err}");
    }
}
