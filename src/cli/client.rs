//! `brickseg client`: connect to a running brickseg, print what arrives, optionally record it.

use std::io::{ErrorKind, Write};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use brickseg::output::client::ResultClient;
use brickseg::output::protocol::{FLAG_DEGRADED, FLAG_OUT_OF_RANGE, Message, SUB_CONFIDENCE};
use brickseg::output::server::Endpoint;
use clap::Args;

#[derive(Debug, Args)]
pub struct ClientArgs {
    /// Server address: HOST:PORT, tcp://HOST:PORT, unix:///PATH or /PATH.
    #[arg(long, default_value = "127.0.0.1:7878")]
    pub connect: Endpoint,
    /// Ask for the confidence map too.
    #[arg(long)]
    pub confidence: bool,
    /// Stop after this many results.
    #[arg(long)]
    pub count: Option<u64>,
    /// Append every message received, byte for byte, to this file (the protocol stream).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Give up when the server sends nothing for this many seconds (0: wait forever). A running
    /// brickseg sends its hello at once and a result per frame.
    #[arg(long, value_name = "SECONDS", default_value_t = 10.0)]
    pub timeout: f64,
}

pub fn run(args: &ClientArgs) -> anyhow::Result<()> {
    let options = if args.confidence { SUB_CONFIDENCE } else { 0 };
    if !(args.timeout.is_finite() && args.timeout >= 0.0) {
        anyhow::bail!("--timeout {} is not a number of seconds >= 0", args.timeout);
    }
    let mut client = ResultClient::connect(&args.connect, options)
        .with_context(|| format!("connecting to {}", args.connect))?;
    let timeout = (args.timeout > 0.0).then(|| Duration::from_secs_f64(args.timeout));
    client
        .set_read_timeout(timeout)
        .with_context(|| format!("setting the read timeout on {}", args.connect))?;
    // stdout closed by the reader (`brickseg client | head -2`) ends the client quietly.
    let stdout = std::io::stdout();
    let mut stdout = stdout.lock();
    match receive(args, &mut client, &mut stdout) {
        Err(e) if e.is::<StdoutClosed>() => Ok(()),
        other => other,
    }
}

/// Whoever read our stdout stopped reading (a closed pipe).
#[derive(Debug, thiserror::Error)]
#[error("stdout was closed")]
struct StdoutClosed;

fn stdout_err(e: std::io::Error) -> anyhow::Error {
    if e.kind() == ErrorKind::BrokenPipe {
        anyhow::Error::new(StdoutClosed)
    } else {
        anyhow::Error::new(e).context("writing to stdout")
    }
}

fn receive(args: &ClientArgs, client: &mut ResultClient, stdout: &mut impl Write) -> anyhow::Result<()> {
    let mut record = match &args.record {
        Some(path) => Some(std::io::BufWriter::new(
            std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
        )),
        None => None,
    };
    let mut results = 0u64;
    while args.count.is_none_or(|n| results < n) {
        let msg = client.next_message().with_context(|| format!("receiving from {}", args.connect))?;
        if let Some(out) = &mut record {
            out.write_all(client.last_raw())?;
        }
        match msg {
            Message::Hello { width, height } => {
                writeln!(stdout, "hello: {width}x{height} results").map_err(stdout_err)?
            }
            Message::Result(r) => {
                results += 1;
                let h = &r.header;
                let brick = r.mask.iter().filter(|&&m| m != 0).count() as f64 / r.mask.len().max(1) as f64;
                writeln!(
                    stdout,
                    "#{:<6} t {:>12} us  latency {:>6.2} ms  brick {:5.1} %  wall {:6.1} mm  dropped {}{}{}",
                    h.sequence,
                    h.device_timestamp_us,
                    h.latency_us as f64 / 1000.0,
                    100.0 * brick,
                    h.wall_distance_mm,
                    h.dropped,
                    if h.flags & FLAG_DEGRADED != 0 { "  DEGRADED" } else { "" },
                    if h.flags & FLAG_OUT_OF_RANGE != 0 { "  OUT-OF-RANGE" } else { "" },
                )
                .map_err(stdout_err)?;
            }
            other => anyhow::bail!("the server sent a client message: {other:?}"),
        }
    }
    if let Some(mut out) = record {
        out.flush()?;
    }
    Ok(())
}
