//! The command line: flags reach the library, mistakes give one readable line and exit 2.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn fake() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_fake-scanner"));
    c.current_dir(root()).env_remove("RUST_BACKTRACE");
    c
}

#[test]
fn replay_maps_by_destination_port_and_reports_what_it_did() {
    let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let port = rx.local_addr().unwrap().port();
    // Read while the replay runs: at --max the socket buffer would overflow otherwise.
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let mut n = 0;
        while n < 160 && rx.recv_from(&mut buf).is_ok() {
            n += 1;
        }
        n
    });
    let out = fake()
        .args([
            "replay",
            "fixtures/two-scanners/capture.pcap",
            "--speed",
            "4",
            "--map",
        ])
        .arg(format!("6061=127.0.0.1:{port}"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    // 20 rear scans of 8 datagrams each go to the map; the 160 front ones have no target.
    assert!(
        stderr.contains("160 datagrams sent, 160 unmapped"),
        "{stderr}"
    );
    assert_eq!(reader.join().unwrap(), 160);
}

#[test]
fn mistakes_give_one_line_and_exit_code_2() {
    for (args, expect) in [
        (
            vec![
                "replay",
                "fixtures/both-legs/capture.pcap",
                "--to",
                "127.0.0.1:9",
                "--loop",
                "1000001",
            ],
            "--loop 1000001: need 1..=1000000, or 0 (--forever)",
        ),
        (
            vec![
                "replay",
                "fixtures/both-legs/capture.pcap",
                "--to",
                "10.1.2.3:6060",
            ],
            "not a loopback address",
        ),
        (
            vec!["replay", "fixtures/README.md", "--to", "127.0.0.1:9"],
            "fixtures/README.md",
        ),
        (
            vec![
                "synth",
                "fixtures/scenes/nope.toml",
                "--out",
                "/nonexistent",
            ],
            "cannot read scene fixtures/scenes/nope.toml",
        ),
        (
            vec![
                "synth",
                "fixtures/scenes/both-legs.toml",
                "--out",
                "/nonexistent",
                "--drop",
                "1.5",
            ],
            "drop must be a probability",
        ),
    ] {
        let out = fake().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(
            stderr.starts_with("fake-scanner: ") && stderr.contains(expect),
            "{args:?}: {stderr}"
        );
        assert_eq!(stderr.trim_end().lines().count(), 1, "{args:?}: {stderr}");
    }
}

/// `--forever` (and `--loop 0`) plays the capture past its end again and again, and SIGTERM
/// stops it at once.
#[test]
fn replay_forever_loops_until_sigterm() {
    // fixtures/two-scanners: 320 datagrams, 1.2 s at --speed 1; at --speed 8 a loop is 0.15 s.
    const PER_LOOP: usize = 320;
    for flag in [&["--forever"][..], &["--loop", "0"]] {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        let mut child = fake()
            .args([
                "replay",
                "fixtures/two-scanners/capture.pcap",
                "--speed",
                "8",
            ])
            .arg("--to")
            .arg(rx.local_addr().unwrap().to_string())
            .args(flag)
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let mut buf = [0u8; 2048];
        let mut n = 0;
        // Three loops' worth: more than a counted replay of one loop would ever send.
        while n < 3 * PER_LOOP && rx.recv_from(&mut buf).is_ok() {
            n += 1;
        }
        assert_eq!(n, 3 * PER_LOOP, "{flag:?}: still sending after 3 loops");
        assert_eq!(child.try_wait().unwrap(), None, "{flag:?}: still running");
        let kill = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(kill.success());
        let deadline = std::time::Instant::now() + Duration::from_secs(5);
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            assert!(
                std::time::Instant::now() < deadline,
                "{flag:?}: SIGTERM did not stop it"
            );
            std::thread::sleep(Duration::from_millis(20));
        };
        assert!(
            !status.success(),
            "{flag:?}: ended by the signal, {status:?}"
        );
    }
}
