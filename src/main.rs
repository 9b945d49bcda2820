//! The `brickseg` binary: installs logging, parses the command line, runs the command and maps
//! failures to an exit code (1 for any error, with its causes on stderr).

mod cli;

use clap::Parser;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

fn main() -> std::process::ExitCode {
    let cli = cli::Cli::parse();
    if cli.command.only_prints() {
        // Rust starts with SIGPIPE ignored, which turns a closed stdout into a panic.
        // SAFETY: called before any thread starts; SIG_DFL is a valid disposition.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    let bad_filter = tracing_subscriber::EnvFilter::try_new(&cli.log).err();
    let filter = tracing_subscriber::EnvFilter::try_new(&cli.log)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    install_logging(cli.log_format, filter);
    if let Some(e) = bad_filter {
        tracing::warn!(filter = %cli.log, error = %e, "bad --log filter, using \"info\"");
    }
    match cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("brickseg: error: {}", error_chain(&err));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, each cause once: many errors already quote their
/// source in their own message, and printing the chain as is would repeat it.
fn error_chain(err: &anyhow::Error) -> String {
    let mut text = err.to_string();
    for cause in err.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// Text on stderr, JSON lines on stderr, or the systemd journal with structured fields.
/// `auto` picks the journal when systemd connected stderr to it (JOURNAL_STREAM is set), text
/// otherwise.
fn install_logging(format: cli::LogFormat, filter: tracing_subscriber::EnvFilter) {
    let registry = tracing_subscriber::registry().with(filter);
    let journal = match format {
        cli::LogFormat::Journald => true,
        cli::LogFormat::Auto => std::env::var_os("JOURNAL_STREAM").is_some(),
        _ => false,
    };
    if journal {
        match tracing_journald::layer() {
            Ok(layer) => return registry.with(layer).init(),
            // No journald socket: fall back to text on stderr, which systemd also collects.
            Err(e) => eprintln!("brickseg: journald unavailable ({e}), logging to stderr"),
        }
    }
    // Colour only on a terminal: log files and the journal get plain text.
    let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
    match format {
        cli::LogFormat::Json => {
            registry.with(tracing_subscriber::fmt::layer().json().with_writer(std::io::stderr)).init();
        }
        _ => registry
            .with(tracing_subscriber::fmt::layer().with_ansi(ansi).with_writer(std::io::stderr))
            .init(),
    }
}
