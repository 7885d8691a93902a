//! `dockctl`: inspect and detect over pcap captures, talk to the daemon, plot.
//!
//! One module per subcommand; `main` only parses the command line and dispatches.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod calibrate;
mod client;
mod detect;
mod inspect;
mod out;
mod plot;
mod scans;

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
    /// Run the daemon's detection pipeline over a capture: one detect line per completed scan.
    Detect(detect::Args),
    /// Measure from a capture what dockd will calibrate itself: `calibrate tape`.
    Calibrate(calibrate::Args),
    /// Draw one scan (of a capture, or a daemon's latest) as SVG: points, segments, bits,
    /// markers, station, docking pose.
    Plot(plot::Args),
    /// Daemon: version, uptime, per-scanner state and counters, CoLa2 state.
    Status(client::StatusArgs),
    /// Daemon: the latest station poses, docking poses and corrections.
    Stations(client::StationsArgs),
    /// Daemon: the latest markers of each scanner.
    Markers(client::MarkersArgs),
    /// Daemon: the latest scan of a scanner (points, segments, coded faces, threshold).
    Scan(client::ScanArgs),
    /// Daemon: average N fresh detections of a station (mean correction and spread).
    Verify(client::VerifyArgs),
    /// Daemon: measure the `dock` entry that makes the current pose the docking pose.
    Teach(client::TeachArgs),
    /// Daemon: clear a station's filter window.
    Reset(client::ResetArgs),
    /// Daemon: subscribe and print notifications (scans, stations, status).
    Watch(client::WatchArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect(args) => inspect::run(args),
        Command::Detect(args) => detect::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Calibrate(args) => calibrate::run(args),
        Command::Status(args) => client::status(args),
        Command::Stations(args) => client::stations(args),
        Command::Markers(args) => client::markers(args),
        Command::Scan(args) => client::scan(args),
        Command::Verify(args) => client::verify(args),
        Command::Teach(args) => client::teach(args),
        Command::Reset(args) => client::reset(args),
        Command::Watch(args) => client::watch(args),
    };
    match result {
        Ok(code) => code,
        // The reader went away (`dockctl watch | head`): nothing more to say to anyone.
        Err(err) if out::is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("dockctl: {err:#}");
            ExitCode::from(2)
        }
    }
}
