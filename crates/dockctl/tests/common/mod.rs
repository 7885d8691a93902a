//! What the live `dockctl` tests share: the shipped fixtures, the binary under test, and the
//! both-legs configuration moved onto loopback.

#![allow(dead_code)] // each test binary uses its own part of this

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `fixtures/NAME` of the repository.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(name)
}

/// Runs this build's `dockctl` with `args` to its end.
pub fn dockctl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .output()
        .expect("dockctl runs")
}

/// Runs this build's `dockctl` with `args` and `$RUNTIME_DIRECTORY` set to `runtime_dir`
/// (where it looks for the daemon's token by default, as under systemd).
pub fn dockctl_in(args: &[&str], runtime_dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .env("RUNTIME_DIRECTORY", runtime_dir)
        .output()
        .expect("dockctl runs")
}

/// `fixtures/both-legs/dockd.toml` with every listen address on an OS-chosen loopback port.
pub fn loopback_config() -> dock_config::Config {
    let text = std::fs::read_to_string(fixture("both-legs/dockd.toml")).expect("fixture config");
    let text: Vec<String> = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("listen") {
                "listen = \"127.0.0.1:0\"".to_string()
            } else {
                l.to_string()
            }
        })
        .collect();
    dock_config::parse(&text.join("\n"), "both-legs on loopback").expect("fixture config parses")
}
