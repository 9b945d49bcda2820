//! Command-line interface: `brickseg <command>`. Each command group lives in its own file with
//! its clap `Args` and a `run` function; this file only lists them.

mod capture;
mod client;
mod preprocess;

use clap::{Parser, Subcommand};

/// brickseg: brick/mortar segmentation for a mortar-raking robot (Intel RealSense D435).
#[derive(Debug, Parser)]
#[command(name = "brickseg", version, about)]
pub struct Cli {
    /// Log filter (tracing's EnvFilter syntax), e.g. "info" or "brickseg=debug".
    #[arg(long, global = true, default_value = "info", env = "BRICKSEG_LOG")]
    pub log: String,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Inspect, export and import capture files.
    #[command(subcommand)]
    Capture(capture::CaptureCommand),
    /// Connect to a running brickseg and print (and optionally record) the results it sends.
    Client(client::ClientArgs),
    /// Run the depth filters, alignment and feature planes on a capture (or one depth image).
    Preprocess(preprocess::PreprocessArgs),
}

/// Runs one parsed command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match &cli.command {
        Command::Capture(cmd) => capture::run(cmd),
        Command::Client(args) => client::run(args),
        Command::Preprocess(args) => preprocess::run(args),
    }
}
