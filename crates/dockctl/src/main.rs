//! `dockctl`: inspect and detect over pcap captures, talk to the daemon, plot.
//!
//! One module per subcommand; `main` only parses the command line and dispatches.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod calibrate;
mod client;
mod detect;
mod fleet;
mod health;
mod inspect;
mod odometry;
mod out;
mod plot;
mod scans;

/// The exit status every subcommand documents (`--help`; docs/api.md has the same table).
const EXIT_STATUS: &str = "Exit status: 0 done (also when the reader of the output went away, \
     e.g. `| head`); 1 nothing to show (no station or marker detected yet); 2 error: bad usage, \
     an unreadable file or configuration, dockd not reachable or its answer not understood; \
     3 dockd answered with an error (e.g. verify/teach timed out waiting for detections, \
     unknown station or scanner).";

/// The exit status of `dockctl fleet` (that of `dockctl-fleet`, which it runs).
const FLEET_EXIT_STATUS: &str = "Exit status: 0 done (also when the reader of the output went \
     away); 2 error: bad usage, the broker not reachable or refusing the connection, or \
     dockctl-fleet not found beside dockctl or on PATH.";

/// Command line for dockctl.
#[derive(Debug, Parser)]
#[command(name = "dockctl", version, about, after_help = EXIT_STATUS)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Decode a capture: one JSON line per reassembled scan, a summary on stderr.
    #[command(after_help = EXIT_STATUS)]
    Inspect(inspect::Args),
    /// Run the daemon's detection pipeline over a capture: one detect line per completed scan.
    #[command(after_help = EXIT_STATUS)]
    Detect(detect::Args),
    /// Measure from a capture what dockd will calibrate itself: `calibrate tape`.
    #[command(after_help = EXIT_STATUS)]
    Calibrate(calibrate::Args),
    /// Draw one scan (of a capture, or a daemon's latest) as SVG: points, segments, bits,
    /// markers, station, docking pose.
    #[command(after_help = EXIT_STATUS)]
    Plot(plot::Args),
    /// Daemon: version, uptime, per-scanner state and counters, CoLa2 state.
    #[command(after_help = EXIT_STATUS)]
    Status(client::StatusArgs),
    /// Daemon: the latest station poses, docking poses and corrections.
    #[command(after_help = EXIT_STATUS)]
    Stations(client::StationsArgs),
    /// Daemon: the latest markers of each scanner.
    #[command(after_help = EXIT_STATUS)]
    Markers(client::MarkersArgs),
    /// Daemon: the latest scan of a scanner (points, segments, coded faces, threshold).
    #[command(after_help = EXIT_STATUS)]
    Scan(client::ScanArgs),
    /// Daemon: average N fresh detections of a station (mean correction and spread).
    #[command(after_help = EXIT_STATUS)]
    Verify(client::VerifyArgs),
    /// Daemon: measure the `dock` entry that makes the current pose the docking pose.
    #[command(after_help = EXIT_STATUS)]
    Teach(client::TeachArgs),
    /// Daemon: clear a station's filter window.
    #[command(after_help = EXIT_STATUS)]
    Reset(client::ResetArgs),
    /// Daemon: subscribe and print notifications (scans, stations, status).
    #[command(after_help = EXIT_STATUS)]
    Watch(client::WatchArgs),
    /// Fleet: every vehicle's dockd on an MQTT broker (runs dockctl-fleet).
    #[command(after_help = FLEET_EXIT_STATUS)]
    Fleet(fleet::Args),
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
        Command::Fleet(args) => fleet::run(args),
    };
    match result {
        Ok(code) => code,
        // The reader went away (`dockctl watch | head`): nothing more to say to anyone.
        Err(err) if out::is_broken_pipe(&err) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("dockctl: {err:#}");
            if client::daemon_refusal(&err).is_some() {
                ExitCode::from(3)
            } else {
                ExitCode::from(2)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::CommandFactory;

    use super::*;

    #[test]
    fn every_help_documents_the_exit_status() {
        let mut cli = Cli::command();
        let top = cli.render_long_help().to_string();
        assert!(top.contains("Exit status: 0 done"), "{top}");
        let names: Vec<String> = cli
            .get_subcommands()
            .map(|c| c.get_name().to_string())
            .filter(|n| n != "help")
            .collect();
        assert_eq!(names.len(), 13, "{names:?}");
        for name in names {
            let sub = cli.find_subcommand_mut(&name).unwrap();
            let help = sub.render_long_help().to_string();
            if name == "fleet" {
                assert!(help.contains("Exit status: 0 done"), "{name}: {help}");
                continue;
            }
            assert!(
                help.contains("3 dockd answered with an error"),
                "{name}: {help}"
            );
        }
    }
}
