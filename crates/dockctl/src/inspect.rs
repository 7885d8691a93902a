//! `dockctl inspect CAPTURE.pcap [--beams]`.

use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `dockctl inspect`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The capture file (pcap or pcapng).
    pub capture: PathBuf,
    /// Also print the per-beam arrays `distance_mm`, `reflectivity`, `status`.
    #[arg(long)]
    pub beams: bool,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    anyhow::bail!("inspect {}: not built yet (issue 2)", args.capture.display())
}
