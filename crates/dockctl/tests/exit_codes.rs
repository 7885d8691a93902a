//! The exit-status table of the README and of `--help`, for every subcommand: 0 done, 1 nothing
//! to show yet, 2 an error on dockctl's side (bad usage, dockd not reachable, a file it cannot
//! read), 3 dockd answered with an error. Against a dockd running in this process that has not
//! received a scan yet.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{dockctl_in, loopback_config};

/// Runs dockctl to its end, killing it after 20 s (`watch` never ends on its own).
fn run(args: &[&str], runtime: &Path) -> Option<i32> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .env("RUNTIME_DIRECTORY", runtime)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code();
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            child.wait().unwrap();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn every_subcommand_exits_as_the_table_says() {
    let dir = std::env::temp_dir().join(format!("dockctl-exit-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut config = loopback_config();
    config.api.token_file = Some(dir.join("token"));
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt.block_on(dockd::Bound::bind(config)).expect("bind");
    let api = bound.api_addr().to_string();
    let stop = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(stop.clone()));
    let _stop_on_drop = stop.clone().drop_guard();
    // A port nobody listens on: bound and dropped.
    let closed = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .to_string();
    let a = api.as_str();
    let pcap = common::fixture("both-legs/capture.pcap");
    let conf = common::fixture("both-legs/dockd.toml");
    let (pcap, conf) = (pcap.to_str().unwrap(), conf.to_str().unwrap());
    let cases: &[(&[&str], i32)] = &[
        // 0: done.
        (&["status", "--addr", a], 0),
        (&["status", "--addr", a, "--json"], 0),
        (&["reset", "--addr", a, "AS1"], 0),
        (
            &["watch", "--addr", a, "--topics", "status", "--count", "1"],
            0,
        ),
        (&["inspect", pcap], 0),
        (&["detect", "--config", conf, pcap], 0),
        // 1: nothing to show yet (no scan has reached this daemon).
        (&["stations", "--addr", a], 1),
        (&["stations", "--addr", a, "--json"], 1),
        (&["markers", "--addr", a], 1),
        (&["scan", "--addr", a], 1),
        (&["scan", "--addr", a, "--json"], 1),
        // 3: dockd answered with an error.
        (
            &[
                "verify",
                "--addr",
                a,
                "AS1",
                "--scans",
                "2",
                "--timeout-ms",
                "300",
            ],
            3,
        ),
        (
            &[
                "teach",
                "--addr",
                a,
                "AS1",
                "--scans",
                "2",
                "--timeout-ms",
                "300",
            ],
            3,
        ),
        (&["verify", "--addr", a, "NOPE", "--timeout-ms", "300"], 3),
        (&["scan", "--addr", a, "--scanner", "nope"], 3),
        // 2: bad usage, a file that cannot be read, dockd not reachable.
        (&["status", "--bogus"], 2),
        (&[], 2),
        (&["inspect", "/nonexistent.pcap"], 2),
        (&["detect", "--config", "/nonexistent.toml", pcap], 2),
        (
            &[
                "plot",
                "--config",
                conf,
                "/nonexistent.pcap",
                "-o",
                "/dev/null",
            ],
            2,
        ),
        (
            &["calibrate", "tape", "--config", conf, "/nonexistent.pcap"],
            2,
        ),
        (
            &["fleet", "--broker", &closed, "--once", "--wait-ms", "200"],
            2,
        ),
    ];
    let mut wrong = Vec::new();
    for (args, want) in cases {
        let got = run(args, &dir);
        if got != Some(*want) {
            wrong.push(format!("dockctl {}: {got:?}, want {want}", args.join(" ")));
        }
    }
    for sub in ["status", "stations", "markers", "scan", "watch"] {
        let got = run(&[sub, "--addr", &closed], &dir);
        if got != Some(2) {
            wrong.push(format!(
                "dockctl {sub} (dockd not reachable): {got:?}, want 2"
            ));
        }
    }
    for sub in [&["verify", "AS1"][..], &["teach", "AS1"], &["reset", "AS1"]] {
        let mut args = sub.to_vec();
        args.extend(["--addr", &closed]);
        let got = run(&args, &dir);
        if got != Some(2) {
            wrong.push(format!(
                "dockctl {args:?} (dockd not reachable): {got:?}, want 2"
            ));
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
    stop.cancel();
    rt.block_on(task).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the README and every subcommand's `--help` say is the table tested above.
#[test]
fn the_readme_and_every_help_state_the_table() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md"))
            .unwrap();
    let readme = readme.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        readme.contains(
            "Every `dockctl` command exits 0 when done, 1 when there is nothing to show yet, 2 on \
             an error on its side (dockd not reachable, bad usage) and 3 when dockd answered \
             with an error"
        ),
        "README's exit-status sentence"
    );
    let subs = [
        "inspect",
        "detect",
        "calibrate",
        "plot",
        "status",
        "stations",
        "markers",
        "scan",
        "verify",
        "teach",
        "reset",
        "watch",
    ];
    for sub in subs.iter().map(|s| Some(*s)).chain([None]) {
        let mut args: Vec<&str> = sub.into_iter().collect();
        args.push("--help");
        let o = dockctl_in(&args, Path::new("/nonexistent"));
        assert_eq!(o.status.code(), Some(0), "{args:?}");
        let help = String::from_utf8_lossy(&o.stdout)
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        for part in [
            "Exit status: 0 done",
            "1 nothing to show yet",
            "2 error: bad usage",
            "dockd not reachable",
            "3 dockd answered with an error",
        ] {
            assert!(
                help.contains(part),
                "{args:?} --help lacks {part:?}: {help}"
            );
        }
    }
}
