//! `dockd --config FILE`: the daemon. Parses the command line, sets up logging, binds, reports
//! ready to systemd, and runs until SIGTERM; everything else is in the library.

#![forbid(unsafe_code)]

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{CommandFactory, Parser};
use dockd::server::Bound;
use dockd::shutdown::Signals;
use dockd::systemd;
use tokio_util::sync::CancellationToken;

/// dockd: finds coded markers on docking stations in SICK safety scanner data and serves the
/// docking correction over a JSON-RPC TCP API.
#[derive(Debug, Parser)]
#[command(
    name = "dockd",
    version,
    about,
    after_help = "Exit status: 0 stopped by SIGTERM/SIGINT, or --check found the file good \
                  (warnings about addresses not on this machine go to stderr); 1 cannot start \
                  (a port taken, an address not on this machine); 2 the configuration is \
                  invalid (a key, a secret file that breaks the rule of docs/deployment.md, \
                  more clients than file descriptors), or a usage error."
)]
struct Args {
    /// The configuration file (see docs/configuration.md).
    #[arg(long, short, value_name = "FILE", required_unless_present_any = ["file", "generate_assets"])]
    config: Option<PathBuf>,
    /// The configuration file, given without --config (`dockd --check FILE`).
    #[arg(value_name = "FILE", conflicts_with = "config")]
    file: Option<PathBuf>,
    /// Check the configuration and exit: validate it, and warn about addresses that are not
    /// this machine's.
    #[arg(long)]
    check: bool,
    /// Write the man page and the bash, zsh and fish completions into DIR and exit (for
    /// packaging: scripts/package.sh).
    #[arg(long, value_name = "DIR", hide = true, exclusive = true)]
    generate_assets: Option<PathBuf>,
}

/// Says why dockd cannot start, once, on stderr (the journal under systemd, where the log
/// goes too: logging it as well would say it twice).
fn fail(what: impl std::fmt::Display, code: u8) -> ExitCode {
    eprintln!("dockd: {what}");
    ExitCode::from(code)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(dir) = &args.generate_assets {
        return match cli_assets::write(Args::command(), dir) {
            Ok(_) => ExitCode::SUCCESS,
            Err(e) => fail(format_args!("cannot write into {}: {e}", dir.display()), 2),
        };
    }
    // clap requires one of the two (or --generate-assets, handled above).
    let Some(path) = args.config.or(args.file) else {
        return fail("no configuration file given (--config FILE)", 2);
    };
    let config = match dock_config::load(&path) {
        Ok(c) => c,
        Err(e) => return fail(e, 2),
    };
    if args.check {
        let group = dockd::check::group_warning(&config);
        for w in dockd::check::address_warnings(&config, dockd::check::is_local)
            .into_iter()
            .chain(group)
        {
            eprintln!("dockd: warning: {}: {w}", path.display());
        }
        println!("{}: ok", path.display());
        return ExitCode::SUCCESS;
    }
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
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => return fail(format_args!("cannot start the runtime: {e}"), 1),
    };
    runtime.block_on(async move {
        let signals = match Signals::register() {
            Ok(s) => s,
            Err(e) => return fail(format_args!("cannot install signal handlers: {e}"), 1),
        };
        let bound = match Bound::bind(config).await {
            Ok(b) => b,
            Err(e) => {
                let code = e.exit_code();
                return fail(e, code);
            }
        };
        let ports: Vec<String> = bound
            .scanner_addrs()
            .iter()
            .map(|a| a.to_string())
            .collect();
        let shutdown = CancellationToken::new();
        tokio::spawn(signals.run(shutdown.clone(), bound.reloader(), path.clone()));
        systemd::ready(&format!("api {} udp {}", bound.api_addr(), ports.join(",")));
        bound.run(shutdown).await;
        ExitCode::SUCCESS
    })
}
