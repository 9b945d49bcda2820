//! The `brickseg` binary: installs logging, parses the command line, runs the command and maps
//! failures to an exit code (1 for any error, with its chain of causes on stderr).

mod cli;

use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("brickseg: error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
