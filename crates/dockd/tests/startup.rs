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

/// Runs dockd on the example with `[api] token_file = token`; its exit status and stderr,
/// within 10 s (killed after: a start that hangs fails the test).
fn with_token_file(token: &Path) -> (Option<i32>, String) {
    let text = example().replacen(
        "[api]\n",
        &format!("[api]\ntoken_file = {:?}\n", token.display().to_string()),
        1,
    );
    let dir = token.parent().unwrap();
    let path = dir.join("dockd.toml");
    std::fs::write(&path, text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("dockd did not refuse {} within 10 s", token.display());
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    (code, stderr)
}

/// A token file that is a symlink, a FIFO, another user's, readable by others or too short:
/// dockd refuses to start with status 2 and one line naming the file and the rule; the FIFO
/// does not hang it.
#[test]
fn a_token_file_that_breaks_the_rule_stops_the_start_with_status_2() {
    use std::os::unix::fs::PermissionsExt;
    let dir = std::env::temp_dir().join(format!("dockd-startup-{}-tokens", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
    let good = "0123456789abcdef0123456789abcdef\n";
    let file = |name: &str, text: &str, mode: u32| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p
    };
    let link = dir.join("link");
    std::os::unix::fs::symlink("/proc/sys/kernel/ostype", &link).unwrap();
    let fifo = dir.join("fifo");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    std::fs::set_permissions(&fifo, std::fs::Permissions::from_mode(0o600)).unwrap();
    let mut cases = vec![
        (link, "is a symbolic link"),
        (fifo, "is not a regular file (a FIFO)"),
        (file("open", good, 0o644), "mode 0644"),
        (
            file("short", "0123456789\n", 0o600),
            "10 characters, fewer than the 32",
        ),
    ];
    let theirs = file("theirs", good, 0o600);
    if std::os::unix::fs::chown(&theirs, Some(65534), None).is_ok() {
        cases.push((theirs, "owned by uid 65534"));
    }
    for (token, rule) in &cases {
        let (code, stderr) = with_token_file(token);
        assert_eq!(code, Some(2), "{}: {stderr}", token.display());
        let lines: Vec<&str> = stderr
            .lines()
            .filter(|l| l.starts_with("dockd: "))
            .collect();
        assert_eq!(lines.len(), 1, "{stderr}");
        assert!(
            lines[0].contains(&format!("api.token_file {}: ", token.display()))
                && lines[0].contains(rule),
            "{}: {stderr}",
            token.display()
        );
    }
    assert!(cases.len() >= 4);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Under `prlimit --nofile=200`, `[http] max_clients = 1000` cannot be served beside the API's
/// 64: dockd refuses to start (status 2) and names both caps and the limit.
#[test]
fn caps_beyond_the_descriptor_limit_stop_the_start_naming_every_cap() {
    if Command::new("prlimit").arg("--version").output().is_err() {
        panic!("prlimit (util-linux) is needed for this test");
    }
    let text = example().replacen(
        "[codes]",
        "[http]\nlisten = \"127.0.0.1:0\"\nmax_clients = 1000\n\n[codes]",
        1,
    );
    let dir = std::env::temp_dir().join(format!("dockd-startup-{}-nofile", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("dockd.toml");
    std::fs::write(
        &path,
        text.replace("127.0.0.1:7070", "127.0.0.1:0")
            .replace("127.0.0.1:6060", "127.0.0.1:0"),
    )
    .unwrap();
    let out = Command::new("prlimit")
        .arg("--nofile=200")
        .arg(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    let line = stderr
        .lines()
        .find(|l| l.starts_with("dockd: "))
        .unwrap_or_default();
    assert!(
        line.contains("api.max_clients = 64 + http.max_clients = 1000")
            && line.contains("may open only 200"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
