//! `dockctl detect` and `inspect` on a capture that holds no scan of a configured scanner:
//! exit 1 ("nothing to show"), at most three lines on stderr, one naming the ports the capture
//! holds and those the configuration expects, instead of a warning per datagram.

mod common;

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::{dockctl, fixture};

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dockctl-noscans-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A capture of 20 UDP datagrams to port 6060 that are not SICK data output.
fn junk_capture(dir: &Path) -> PathBuf {
    let path = dir.join("junk.pcap");
    let file = std::fs::File::create(&path).unwrap();
    let mut w = capture::PcapUdpWriter::new(file).unwrap();
    let src = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 10), 50000);
    let dst = SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 100), 6060);
    for i in 0..20u64 {
        let payload = format!("not a scanner datagram {i}").repeat(8);
        w.write(
            Duration::from_millis(1_700_000_000_000 + 30 * i),
            src,
            dst,
            payload.as_bytes(),
        )
        .unwrap();
    }
    path
}

fn stderr_of(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn detect_and_inspect_on_datagrams_that_are_no_scans_say_so_in_three_lines_and_exit_1() {
    let dir = temp("junk");
    let cap = junk_capture(&dir);
    let config = fixture("both-legs/dockd.toml");
    let cases = [
        vec![
            "detect",
            "--config",
            config.to_str().unwrap(),
            cap.to_str().unwrap(),
        ],
        vec!["inspect", cap.to_str().unwrap()],
    ];
    for args in cases {
        let o = dockctl(&args);
        let err = stderr_of(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?}");
        assert!(err.lines().count() <= 3, "{args:?}: {err}");
        let said = err
            .lines()
            .find(|l| l.contains("no scan to show"))
            .unwrap_or_else(|| panic!("{args:?}: {err}"));
        assert!(said.contains("port 6060 (20 datagrams)"), "{said}");
        if args[0] == "detect" {
            assert!(said.contains("expects port 6060 (scanner front)"), "{said}");
        }
        assert!(
            err.contains("malformed"),
            "the first problem is named: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn detect_on_a_capture_for_other_ports_names_both_and_exits_1() {
    let dir = temp("ports");
    // The both-legs configuration with its scanner on port 7000; the capture is on 6060/6061.
    let text = std::fs::read_to_string(fixture("both-legs/dockd.toml"))
        .unwrap()
        .replace("127.0.0.1:6060", "127.0.0.1:7000");
    let config = dir.join("dockd.toml");
    std::fs::write(&config, text).unwrap();
    let cap = fixture("two-scanners/capture.pcap");
    let o = dockctl(&[
        "detect",
        "--config",
        config.to_str().unwrap(),
        cap.to_str().unwrap(),
    ]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.lines().count() <= 3, "{err}");
    assert!(
        err.contains(
            "the capture holds port 6060 (160 datagrams), port 6061 (160 datagrams); \
                      the configuration expects port 7000 (scanner front)"
        ),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_capture_with_scans_still_exits_0_with_its_summary() {
    let o = dockctl(&[
        "detect",
        "--config",
        fixture("both-legs/dockd.toml").to_str().unwrap(),
        fixture("both-legs/capture.pcap").to_str().unwrap(),
    ]);
    let err = stderr_of(&o);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("summary: datagrams="), "{err}");
    assert!(!err.contains("no scan to show"), "{err}");
}
