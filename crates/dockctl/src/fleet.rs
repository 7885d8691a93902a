//! `dockctl fleet`: runs `dockctl-fleet` (crate `dock-fleet`), the MQTT fleet watcher, with the
//! same arguments, the way git and cargo run their external subcommands.
//!
//! The watcher is a program of its own because its MQTT client (rumqttc, also its blocking
//! `Client`) runs on tokio, and dockctl stays a small synchronous tool without it (checked by
//! `cargo tree -e normal -p dockctl | grep tokio` in docs/fleet.md).

use std::ffi::OsString;
use std::path::PathBuf;
use std::process::{Command, ExitCode};

use anyhow::Context;

/// The watcher's program name.
pub const PROGRAM: &str = "dockctl-fleet";

/// `dockctl fleet ARGS…` (see `dockctl fleet --help`, which is the watcher's own).
#[derive(Debug, clap::Args)]
#[command(disable_help_flag = true)]
pub struct Args {
    /// Passed to dockctl-fleet unchanged: --broker HOST:PORT [--json] [--once] [--wait-ms MS].
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ARGS"
    )]
    args: Vec<OsString>,
}

/// Beside this executable first (an install puts both in one folder), then on `PATH`.
fn program() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|me| Some(me.parent()?.join(PROGRAM)))
        .filter(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from(PROGRAM))
}

/// Runs the watcher and returns its exit code.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let program = program();
    let status = Command::new(&program)
        .args(&args.args)
        .status()
        .with_context(|| {
            format!(
                "cannot run {}: `dockctl fleet` needs the {PROGRAM} program of the dock-fleet \
                 crate beside dockctl or on PATH (cargo build -p dock-fleet)",
                program.display()
            )
        })?;
    Ok(ExitCode::from(
        status
            .code()
            .and_then(|c| u8::try_from(c).ok())
            .unwrap_or(2),
    ))
}
