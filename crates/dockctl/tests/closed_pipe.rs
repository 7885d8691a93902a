//! Every subcommand that prints ends quietly (exit 0, no panic) when its reader goes away
//! (`dockctl … | head -1`), and the exit status tells "nothing to show" (1), "error" (2) and
//! "dockd refused" (3) apart, as `--help` and docs/api.md say.
//!
//! Two ways to close the pipe: standard output whose reader is closed before the command
//! starts (the first write fails, whatever the output's length), and a reader that takes one
//! line and then closes (`| head -1`), on outputs longer than a pipe buffer (64 KiB) so that
//! the writer is still writing when it happens. The daemon runs in this process on loopback,
//! fed `fixtures/both-legs/capture.pcap` in a loop while the commands run.

use std::io::{BufRead, BufReader, Read};
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

mod common;
use common::{dockctl, fixture, loopback_config};

/// Generous bound on any wait here (a loaded 2-core CI machine).
const PATIENCE: Duration = Duration::from_secs(30);

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Waits (bounded) for `child` and returns its status and stderr.
fn finish(mut child: Child) -> (ExitStatus, String) {
    let deadline = Instant::now() + PATIENCE;
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        if Instant::now() > deadline {
            child.kill().unwrap();
            panic!("dockctl did not end after its pipe closed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status, err)
}

/// Runs dockctl with a standard output whose reader is already closed.
fn closed_before(args: &[&str]) -> (ExitStatus, String) {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let child = Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    finish(child)
}

/// Runs dockctl, reads one line of its output, then closes the pipe (`| head -1`).
fn closed_after_one_line(args: &[&str]) -> (ExitStatus, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockctl"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let (status, err) = finish(child);
    (status, err, first)
}

fn assert_quiet(what: &str, (status, err): (ExitStatus, String)) {
    assert_eq!(status.code(), Some(0), "{what}: {err}");
    assert!(!err.contains("panicked"), "{what}: {err}");
    assert!(!err.contains("Broken pipe"), "{what}: {err}");
}

#[test]
fn offline_streams_end_quietly_when_the_reader_goes_away() {
    let capture = fixture("both-legs/capture.pcap");
    let config = fixture("both-legs/dockd.toml");
    // The approach fixture's detect lines are 81 KB, more than a pipe holds.
    let approach = fixture("approach/capture.pcap");
    let approach_config = fixture("approach/dockd.toml");
    let svg = ["plot", "-c", s(&config), s(&capture), "-o", "-"];
    for args in [
        &["inspect", s(&capture)][..],
        &["inspect", "--beams", s(&capture)],
        &["detect", "-c", s(&config), s(&capture)],
        &svg,
    ] {
        assert_quiet(&args.join(" "), closed_before(args));
    }
    for args in [
        &["inspect", "--beams", s(&capture)][..],
        &["detect", "-c", s(&approach_config), s(&approach)],
        &svg,
    ] {
        let (status, err, first) = closed_after_one_line(args);
        assert!(!first.is_empty(), "{args:?}: no output; {err}");
        assert_quiet(&args.join(" "), (status, err));
    }
}

/// Sends the capture's datagrams to `to` again and again, 30 ms between scans, until `stop`
/// (or a bounded number of rounds).
fn replay(to: SocketAddr, stop: Arc<AtomicBool>) {
    const ROUNDS: usize = 200;
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut reader = capture::CaptureReader::open(fixture("both-legs/capture.pcap")).unwrap();
    let datagrams: Vec<Vec<u8>> = std::iter::from_fn(|| reader.next_datagram())
        .map(|d| d.unwrap().payload.to_vec())
        .collect();
    for _ in 0..ROUNDS {
        for scan in datagrams.chunks(8) {
            if stop.load(Ordering::Relaxed) {
                return;
            }
            for d in scan {
                sock.send_to(d, to).unwrap();
            }
            std::thread::sleep(Duration::from_millis(30));
        }
    }
}

#[test]
fn daemon_commands_end_quietly_when_the_reader_goes_away_and_exit_statuses_differ() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let bound = rt
        .block_on(dockd::Bound::bind(loopback_config()))
        .expect("bind");
    let api = bound.api_addr().to_string();
    let udp = bound.scanner_addrs()[0];
    let token = dockd::CancellationToken::new();
    let task = rt.spawn(bound.run(token.clone()));
    // A panic before the end cancels the daemon, so the test fails instead of hanging.
    let _stop_on_drop = token.clone().drop_guard();

    // Before any scan: nothing to show (1, `scan` too), dockd refuses (3), dockd not there (2).
    let o = dockctl(&["stations", "--addr", &api]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let o = dockctl(&["stations", "--addr", &api, "--json"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let o = dockctl(&["scan", "--addr", &api]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let o = dockctl(&["verify", "AS1", "--addr", &api, "--timeout-ms", "100"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("-32001"), "verify timed out: {err}");
    assert!(
        err.contains("raise --timeout-ms"),
        "the flag, not the JSON key: {err}"
    );
    assert!(!err.contains("\"timeout_ms\""), "{err}");
    let o = dockctl(&["reset", "nowhere", "--addr", &api]);
    assert_eq!(o.status.code(), Some(3), "{o:?}");
    let closed = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let nobody = closed.local_addr().unwrap().to_string();
    drop(closed);
    let o = dockctl(&["status", "--addr", &nobody]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("cannot connect to dockd"), "{err}");

    let stop = Arc::new(AtomicBool::new(false));
    let feeder = {
        let stop = stop.clone();
        std::thread::spawn(move || replay(udp, stop))
    };
    let deadline = Instant::now() + PATIENCE;
    while !dockctl(&["stations", "--addr", &api]).status.success() {
        assert!(Instant::now() < deadline, "no station within {PATIENCE:?}");
        std::thread::sleep(Duration::from_millis(50));
    }

    for args in [
        &["status"][..],
        &["status", "--json"],
        &["stations"],
        &["stations", "--json"],
        &["markers"],
        &["scan"],
        &["scan", "--json"],
        &["verify", "AS1", "--scans", "3"],
        &["teach", "AS1", "--scans", "3"],
        &["reset", "AS1"],
        &["watch"],
        &["watch", "--json", "--topics", "scans,stations,status"],
        &["plot", "-o", "-"],
    ] {
        let mut args = args.to_vec();
        args.extend(["--addr", &api]);
        assert_quiet(&args.join(" "), closed_before(&args));
    }
    // `watch` never ends on its own: it must notice the reader going away while streaming.
    for args in [
        &["watch"][..],
        &["watch", "--topics", "scans,stations"],
        &["watch", "--json", "--topics", "scans"],
    ] {
        let mut args = args.to_vec();
        args.extend(["--addr", &api]);
        let (status, err, first) = closed_after_one_line(&args);
        assert!(!first.is_empty(), "{args:?}: {err}");
        assert_quiet(&args.join(" "), (status, err));
    }

    stop.store(true, Ordering::Relaxed);
    feeder.join().unwrap();
    token.cancel();
    rt.block_on(task).unwrap();
}
