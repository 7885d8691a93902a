//! `dockctl`: inspect and detect over pcap captures, talk to the daemon, plot.
//!
//! One module per subcommand; `main` only parses the command line and dispatches.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod inspect;

/// Command line for dockd.
#[derive(Debug, Parser)]
#[command(name = "dockctl", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Decode a capture: one JSON line per reassembled scan, a summary on stderr.
    Inspect(inspect::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("dockctl: {err:#}");
            ExitCode::from(2)
        }
    }
}
