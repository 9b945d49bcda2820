//! `brickseg client`: connect to a running brickseg, print what arrives, optionally record it.

use std::io::Write;
use std::path::PathBuf;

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
}

pub fn run(args: &ClientArgs) -> anyhow::Result<()> {
    let options = if args.confidence { SUB_CONFIDENCE } else { 0 };
    let mut client = ResultClient::connect(&args.connect, options)
        .with_context(|| format!("connecting to {}", args.connect))?;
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
            Message::Hello { width, height } => println!("hello: {width}x{height} results"),
            Message::Result(r) => {
                results += 1;
                let h = &r.header;
                let brick = r.mask.iter().filter(|&&m| m != 0).count() as f64 / r.mask.len().max(1) as f64;
                println!(
                    "#{:<6} t {:>12} us  latency {:>6.2} ms  brick {:5.1} %  wall {:6.1} mm  dropped {}{}{}",
                    h.sequence,
                    h.device_timestamp_us,
                    h.latency_us as f64 / 1000.0,
                    100.0 * brick,
                    h.wall_distance_mm,
                    h.dropped,
                    if h.flags & FLAG_DEGRADED != 0 { "  DEGRADED" } else { "" },
                    if h.flags & FLAG_OUT_OF_RANGE != 0 { "  OUT-OF-RANGE" } else { "" },
                );
            }
            other => anyhow::bail!("the server sent a client message: {other:?}"),
        }
    }
    if let Some(mut out) = record {
        out.flush()?;
    }
    Ok(())
}
