//! `dockd --config FILE`: the daemon. Parses the command line, sets up logging, binds, reports
//! ready to systemd, and runs until SIGTERM; everything else is in the library.

#![forbid(unsafe_code)]

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dockd::server::Bound;
use dockd::shutdown::Signals;
use dockd::systemd;
use tokio_util::sync::CancellationToken;
use tracing::error;

/// dockd: finds coded markers on docking stations in SICK safety scanner data and serves the
/// docking correction over a JSON-RPC TCP API.
#[derive(Debug, Parser)]
#[command(name = "dockd", version, about)]
struct Args {
    /// The configuration file (see docs/configuration.md).
    #[arg(long, short, value_name = "FILE")]
    config: PathBuf,
    /// Check the configuration and exit.
    #[arg(long)]
    check: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_target(false)
        // Logs go to stderr (the journal under systemd); colour only on a terminal.
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    let config = match dock_config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            error!(cause = %e, "invalid configuration");
            eprintln!("dockd: {e}");
            return ExitCode::from(2);
        }
    };
    if args.check {
        println!("{}: ok", args.config.display());
        return ExitCode::SUCCESS;
    }
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("dockd: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    runtime.block_on(async move {
        let signals = match Signals::register() {
            Ok(s) => s,
            Err(e) => {
                error!(cause = %e, "cannot install signal handlers");
                return ExitCode::FAILURE;
            }
        };
        let bound = match Bound::bind(config).await {
            Ok(b) => b,
            Err(e) => {
                error!(cause = %e, "cannot start");
                eprintln!("dockd: {e}");
                return ExitCode::FAILURE;
            }
        };
        let ports: Vec<String> = bound
            .scanner_addrs()
            .iter()
            .map(|a| a.to_string())
            .collect();
        let shutdown = CancellationToken::new();
        tokio::spawn(signals.run(shutdown.clone(), bound.reloader(), args.config.clone()));
        systemd::ready(&format!("api {} udp {}", bound.api_addr(), ports.join(",")));
        bound.run(shutdown).await;
        ExitCode::SUCCESS
    })
}
