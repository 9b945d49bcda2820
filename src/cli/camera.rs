//! Commands that talk to a camera: `devices`, `camera configure`, `record`. Each takes
//! `--simulated` (the `uvc` crate's simulated D435, for trying things without hardware) and
//! `--usb-trace FILE` (every transfer, setup packet and data in hex: what you want when
//! debugging on the robot).

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Context;
use brickseg::camera::{CameraOptions, CameraSource};
use brickseg::capture::{CaptureWriter, WriterOptions};
use brickseg::frame::Frame;
use brickseg::source::FrameSource;
use clap::{Args, Subcommand};
use uvc::depth_config::DepthConfig;
use uvc::device::{Camera, HwmPipe};
use uvc::sim::schedule::ScheduledFault;
use uvc::sim::{SimD435, SimOptions};
use uvc::stream::Powered;
use uvc::transport::rusb::Usb;
use uvc::transport::trace::TraceTransport;
use uvc::{Connector, Transport};

/// Which camera, and how to watch the USB traffic.
#[derive(Debug, Clone, Args)]
pub struct CameraSelect {
    /// Use the simulated D435 instead of a camera on the bus.
    #[arg(long)]
    pub simulated: bool,
    /// Open the camera with this serial (the first D435/D435i/D415 found otherwise).
    #[arg(long)]
    pub serial: Option<String>,
    /// Log every USB transfer (setup packet, data in hex) to this file.
    #[arg(long, value_name = "FILE")]
    pub usb_trace: Option<PathBuf>,
    /// With --simulated: inject a fault into the simulated camera, NAME[:ARG...][@SECONDS]
    /// after it is opened (default 1 s): stall:STREAM, short:STREAM[:BYTES], err:STREAM,
    /// timeout:STREAM, wedged:STREAM, drop:STREAM:N, late:STREAM:MS, short-metadata:STREAM,
    /// disconnect, xu-stall:N, xu-timeout:N, status:HEX (STREAM: depth or color). Repeatable.
    #[arg(long = "simulated-fault", value_name = "SPEC")]
    pub faults: Vec<ScheduledFault>,
}

#[derive(Debug, Subcommand)]
pub enum CameraCommand {
    /// Write the depth table (depth units, clamps, disparity shift) and read it back.
    Configure(ConfigureArgs),
}

#[derive(Debug, Args)]
pub struct ConfigureArgs {
    #[command(flatten)]
    pub camera: CameraSelect,
    /// TOML with depth_units_um, clamp_min, clamp_max, disparity_shift and an optional preset;
    /// brickseg's values (100 um, 1000..2460, shift 86) when omitted.
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// An advanced-mode JSON as the RealSense Viewer saves it, written after the preset and
    /// before the depth table (each group read back; the colour sensor's controls are left).
    #[arg(long, value_name = "FILE")]
    pub preset_json: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct DevicesArgs {
    #[command(flatten)]
    pub camera: CameraSelect,
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    #[command(flatten)]
    pub camera: CameraSelect,
    /// Frames to record.
    #[arg(long)]
    pub frames: u64,
    /// The capture file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Take the streams and the depth table from this daemon config's `[camera]` section
    /// (default: 848x480 at 30 fps, 100 um units, 100..246 mm, disparity shift 86).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// One opened camera: its transport and how to reopen it after a disconnect.
pub struct Opened {
    pub transport: Box<dyn Transport>,
    pub connector: Arc<dyn Connector>,
    pub label: String,
}

fn traced(transport: Box<dyn Transport>, trace: &Option<PathBuf>) -> anyhow::Result<Box<dyn Transport>> {
    Ok(match trace {
        Some(path) => {
            let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
            Box::new(TraceTransport::new(transport, Box::new(std::io::BufWriter::new(file))))
        }
        None => transport,
    })
}

/// Opens the selected camera (the first one on the bus, or the simulated one).
pub fn open(select: &CameraSelect) -> anyhow::Result<Opened> {
    anyhow::ensure!(
        select.faults.is_empty() || select.simulated,
        "--simulated-fault needs the simulated camera (--simulated, or source.kind = \"simulated\")"
    );
    if select.simulated {
        let sim = SimD435::new(SimOptions { realtime: true, ..SimOptions::default() });
        let transport = Box::new(sim.open().context("opening the simulated D435")?);
        for scheduled in &select.faults {
            let (sim, scheduled) = (sim.clone(), scheduled.clone());
            std::thread::Builder::new()
                .name("sim-fault".into())
                .spawn(move || {
                    std::thread::sleep(scheduled.at);
                    tracing::warn!(spec = %scheduled.spec, "simulated fault injected");
                    sim.inject(scheduled.fault);
                })
                .context("starting a fault injection thread")?;
        }
        return Ok(Opened {
            transport: traced(transport, &select.usb_trace)?,
            connector: Arc::new(sim.connector()),
            label: "simulated D435".into(),
        });
    }
    let usb = Usb::new().context("initialising libusb")?;
    let found = usb.list().context("listing USB devices")?;
    anyhow::ensure!(!found.is_empty(), "no RealSense D435, D435i or D415 on the USB bus");
    let info = &found[0];
    if found.len() > 1 && select.serial.is_none() {
        tracing::warn!(
            count = found.len(),
            "several cameras found: opening the first; pass --serial to choose"
        );
    }
    let transport = Box::new(usb.open(info).with_context(|| {
        format!("opening the {} on bus {} address {}", info.model, info.bus, info.address)
    })?);
    let connector = Arc::new(Usb::new().context("initialising libusb")?.connector(select.serial.clone()));
    Ok(Opened {
        transport: traced(transport, &select.usb_trace)?,
        connector,
        label: format!("{} on bus {} address {}", info.model, info.bus, info.address),
    })
}

/// Opens the selected camera as a frame source, checking the serial when one was asked for.
pub fn open_source(select: &CameraSelect, options: CameraOptions) -> anyhow::Result<(CameraSource, String)> {
    let opened = open(select)?;
    let source = CameraSource::open(opened.transport, opened.connector, options)?;
    let d = source.description();
    if let Some(want) = &select.serial {
        anyhow::ensure!(
            *want == d.device.serial,
            "{} has serial {}, not the requested {want}",
            opened.label,
            d.device.serial
        );
    }
    let label = format!("{} ({} serial {})", opened.label, d.device.model, d.device.serial);
    Ok((source, label))
}

fn depth_config(path: &Option<PathBuf>) -> anyhow::Result<DepthConfig> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            DepthConfig::from_toml(&text).with_context(|| format!("{}", p.display()))
        }
        None => Ok(DepthConfig::default()),
    }
}

pub fn devices(args: &DevicesArgs) -> anyhow::Result<()> {
    let opened = open(&args.camera)?;
    let camera = Camera::open(opened.transport, HwmPipe::Xu).context("opening the camera")?;
    // A status request pending around the commands, as librealsense's invoke_powered keeps.
    let _powered = Powered::up(&camera).context("powering the camera up")?;
    let info = camera.info().context("reading the camera's identity")?;
    println!("{}", opened.label);
    println!("  model          {} (product id {:#06x})", info.model, info.product_id);
    println!("  serial         {}", info.serial);
    println!("  firmware       {}", info.firmware);
    println!("  usb link       {:?}", info.link);
    println!("  advanced mode  {}", if info.advanced_mode { "on" } else { "off" });
    match info.depth_table {
        Some(t) => println!(
            "  depth table    units {} um, clamp {}..{}, disparity shift {}",
            t.depth_units, t.depth_clamp_min, t.depth_clamp_max, t.disparity_shift
        ),
        None => println!("  depth table    (needs advanced mode)"),
    }
    Ok(())
}

pub fn configure(args: &ConfigureArgs) -> anyhow::Result<()> {
    let mut cfg = depth_config(&args.depth)?;
    if let Some(file) = &args.preset_json {
        cfg.preset_json = Some(file.clone());
        cfg.load_preset_json(std::path::Path::new(".")).map_err(anyhow::Error::msg)?;
    }
    let opened = open(&args.camera)?;
    let camera = Camera::open(opened.transport, HwmPipe::Xu).context("opening the camera")?;
    // A status request pending around the commands, as librealsense's invoke_powered keeps;
    // again for the camera that comes back if enabling advanced mode resets it.
    let powered = Powered::up(&camera).context("powering the camera up")?;
    let camera = camera
        .ensure_advanced_mode(&*opened.connector, std::time::Duration::from_secs(10), HwmPipe::Xu)
        .context("enabling advanced mode")?;
    drop(powered);
    let _powered = Powered::up(&camera).context("powering the camera up")?;
    let t = camera.configure(&cfg).context("writing the depth configuration")?;
    if let Some(json) = &cfg.viewer_json {
        println!(
            "{}: {} written, each group read back ({} colour-sensor and gain controls left as they are)",
            opened.label,
            args.preset_json.as_ref().map_or_else(String::new, |p| p.display().to_string()),
            json.not_applied.len()
        );
    }
    println!(
        "{}: depth table written and read back: units {} um, clamp {}..{}, disparity shift {}",
        opened.label, t.depth_units, t.depth_clamp_min, t.depth_clamp_max, t.disparity_shift
    );
    Ok(())
}

pub fn record(args: &RecordArgs) -> anyhow::Result<()> {
    // Ctrl-C or a SIGTERM ends the recording as reaching --frames does: the streams stop and
    // the file gets its index, instead of the process dying mid-write.
    let interrupted = Arc::new(AtomicBool::new(false));
    // A second one ends the process at once (exit 1), for a camera that stopped answering.
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register_conditional_shutdown(signal, 1, interrupted.clone())
            .and_then(|_| signal_hook::flag::register(signal, interrupted.clone()))
            .context("installing signal handlers")?;
    }
    let options = match &args.config {
        Some(path) => brickseg::config::Config::load(path)?.camera,
        None => CameraOptions::default(),
    };
    let (mut source, label) = open_source(&args.camera, options)?;
    let desc = source.description().clone();
    let mut writer = CaptureWriter::create(&args.out, &desc, WriterOptions::default())
        .with_context(|| format!("creating {}", args.out.display()))?;
    source.start()?;
    let mut frame = Frame::default();
    let mut n = 0;
    let result = (|| -> anyhow::Result<()> {
        while n < args.frames && !interrupted.load(Ordering::SeqCst) && source.next_frame(&mut frame)? {
            writer.write_frame(&frame)?;
            n += 1;
        }
        Ok(())
    })();
    if interrupted.load(Ordering::SeqCst) {
        eprintln!("interrupted: stopping the streams and finishing {}", args.out.display());
    }
    // Whatever happened, stop the camera and finish the file: every frame written stays readable.
    let stopped = source.stop();
    writer.finish()?;
    result?;
    stopped?;
    println!("recorded {n} frames from {label} into {}", args.out.display());
    if let Some(status) = source.camera_status() {
        // Lost frames are the camera's (frame-counter gaps): what `[camera] usb_transfers` is for.
        println!("{}", status.summary());
    }
    Ok(())
}
