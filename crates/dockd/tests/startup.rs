//! The `dockd` binary's start-up: `--check`, and what it says when it cannot start (once each,
//! with the exit status `--help` documents).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn example() -> String {
    std::fs::read_to_string(root().join("config/dockd.toml")).unwrap()
}

/// Runs dockd with `args` and the configuration `text` (written to a fresh temporary file).
fn dockd(name: &str, text: &str, args: &[&str]) -> (Output, String) {
    let dir = std::env::temp_dir().join(format!("dockd-startup-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dockd.toml");
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .args(args)
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let stderr = String::from_utf8(out.stderr.clone()).unwrap();
    (out, stderr)
}

#[test]
fn check_accepts_the_example_silently() {
    let (out, stderr) = dockd("ok", &example(), &["--check"]);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.is_empty(), "{stderr}");
    assert!(String::from_utf8_lossy(&out.stdout).ends_with("dockd.toml: ok\n"));
}

#[test]
fn an_invalid_configuration_is_said_once_with_status_2() {
    let text = example().replace("127.0.0.1:6060", "127.0.0.1:66060");
    for args in [&["--check"][..], &[]] {
        let (out, stderr) = dockd("invalid", &text, args);
        assert_eq!(out.status.code(), Some(2), "{stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(stderr.starts_with("dockd: "), "{stderr}");
        assert!(
            stderr.contains("scanner[0].listen: invalid socket address syntax"),
            "{stderr}"
        );
        assert!(stderr.contains("a port 0–65535"), "{stderr}");
    }
}

#[test]
fn check_refuses_a_loopback_listen_the_scanner_could_never_send_to() {
    let text = example().replace(
        "# [scanner.cola2]\n# address = \"192.168.1.10:2122\"     # the scanner's CoLa2 service\n# host = \"192.168.1.100\"",
        "[scanner.cola2]\naddress = \"192.168.1.10:2122\"\nhost = \"192.168.1.100\"",
    );
    let (out, stderr) = dockd("unreachable", &text, &["--check"]);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("but dockd listens on 127.0.0.1:6060, which never receives datagrams"),
        "{stderr}"
    );
}

#[test]
fn check_warns_about_an_address_this_machine_does_not_have() {
    // 192.0.2.0/24 is reserved for documentation (RFC 5737): no machine has it.
    let text = example().replace("127.0.0.1:6060", "192.0.2.7:6060");
    let (out, stderr) = dockd("foreign", &text, &["--check"]);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("warning: ") && stderr.contains("scanner[0].listen 192.0.2.7:6060"),
        "{stderr}"
    );
}

#[test]
fn a_port_in_use_is_said_once_with_status_1() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let text = example()
        .replace("127.0.0.1:7070", &format!("127.0.0.1:{port}"))
        .replace("127.0.0.1:6060", "127.0.0.1:0");
    let (out, stderr) = dockd("taken", &text, &[]);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    let said = format!("cannot listen for the API on 127.0.0.1:{port}");
    assert_eq!(stderr.matches(&said).count(), 1, "{stderr}");
    assert!(stderr.contains("(check [api] listen)"), "{stderr}");
}

/// Every `dockd … --check …` command the documents show, as they show it (the configuration
/// path replaced by the shipped example's): each one checks the file and exits 0.
#[test]
fn every_check_command_of_the_docs_works_as_written() {
    let example = root().join("config/dockd.toml");
    let example = example.to_str().unwrap();
    let mut commands = Vec::new();
    for entry in std::fs::read_dir(root().join("docs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "md") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        // Inline code spans (joined across line breaks) and the lines of code blocks.
        let joined = text.split_whitespace().collect::<Vec<_>>().join(" ");
        let spans = joined.split('`').skip(1).step_by(2).map(str::to_string);
        let lines = text
            .lines()
            .map(|l| l.split(" #").next().unwrap().to_string());
        for candidate in spans.chain(lines) {
            let c = candidate.trim();
            let c = c.strip_prefix("sudo ").unwrap_or(c);
            // `dockd --check` alone names the option in a sentence; a command names the file.
            if c.starts_with("dockd ") && c.contains("--check") && c != "dockd --check" {
                commands.push((path.clone(), c.to_string()));
            }
        }
    }
    assert!(commands.len() >= 4, "{commands:?}");
    assert!(
        commands
            .iter()
            .any(|(_, c)| c.starts_with("dockd --check ")),
        "the short form is documented: {commands:?}"
    );
    for (doc, command) in commands {
        let args: Vec<String> = command
            .split_whitespace()
            .skip(1)
            .map(|a| match a {
                "/etc/dockd/dockd.toml" | "FILE" => example.to_string(),
                a => a.to_string(),
            })
            .collect();
        let out = Command::new(env!("CARGO_BIN_EXE_dockd"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}: `{command}`: {stderr}",
            doc.display()
        );
        assert!(
            String::from_utf8_lossy(&out.stdout).ends_with("dockd.toml: ok\n"),
            "{command}"
        );
    }
}

#[test]
fn the_configuration_is_given_once() {
    let example = root().join("config/dockd.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&example)
        .arg(&example)
        .arg("--check")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--check")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--config"));
}
