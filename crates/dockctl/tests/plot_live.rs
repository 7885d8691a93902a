//! `dockctl plot --addr` and `dockctl scan --addr` against a dockd running in this process,
//! fed the datagrams of `fixtures/both-legs/capture.pcap` over loopback: the live picture names
//! the station and its markers, and is the very picture the offline `plot` draws of the same
//! scan (both draw one `ScanPicture` with one routine).

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;

mod common;
use common::{dockctl, fixture};

/// Generous bound on any wait here (a loaded 2-core CI machine).
const PATIENCE: Duration = Duration::from_secs(20);

fn out_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dockctl-live-{}-{name}.svg", std::process::id()))
}

/// The both-legs configuration on loopback, with a token file of this test's own.
fn loopback_config() -> dock_config::Config {
    let mut config = common::loopback_config();
    let dir = std::env::temp_dir().join(format!("dockctl-plot-{}", std::process::id()));
    config.api.token_file = Some(dir.join("token"));
    config
}

/// Byte range of the identification in the datagram header (sick-protocol.md §1): one value
/// per scan.
const IDENTIFICATION: std::ops::Range<usize> = 12..16;

/// Sends the capture's datagrams to `to`, each scan's at once and scans `SCAN_GAP` apart: twice
/// the device's 30 ms, so that even an unoptimized pipeline on a loaded machine drops none (a
/// dropped scan would change the moving average the pictures show).
fn replay(capture: &Path, to: SocketAddr) -> usize {
    const SCAN_GAP: Duration = Duration::from_millis(60);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut reader = capture::CaptureReader::open(capture).unwrap();
    let mut n = 0;
    let mut scan = None;
    while let Some(d) = reader.next_datagram() {
        let payload = d.unwrap().payload;
        let id = payload.get(IDENTIFICATION).map(<[u8]>::to_vec);
        if scan.is_some() && scan != id {
            std::thread::sleep(SCAN_GAP);
        }
        scan = id;
        sock.send_to(&payload, to).unwrap();
        n += 1;
    }
    n
}

#[test]
fn live_plot_names_station_and_markers_and_matches_the_offline_plot() {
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

    // No scan yet: both commands fail with the daemon's reason.
    let o = dockctl(&["scan", "--addr", &api]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no scan") && err.contains("-32005"), "{err}");
    let early = out_path("early");
    let o = dockctl(&["plot", "--addr", &api, "-o", early.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(!early.exists(), "no file for a failed plot");
    let o = dockctl(&[
        "plot",
        "--addr",
        &api,
        "--scanner",
        "rear",
        "-o",
        early.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("unknown scanner \"rear\""), "{err}");

    let capture = fixture("both-legs/capture.pcap");
    assert_eq!(replay(&capture, udp), 160);
    // Wait until the last of the capture's 20 scans went through the pipeline.
    let deadline = Instant::now() + PATIENCE;
    let reply: Value = loop {
        let o = dockctl(&["scan", "--addr", &api, "--json"]);
        if o.status.success() {
            let v: Value = serde_json::from_slice(&o.stdout).unwrap();
            if v["detect"]["scan_number"] == 20 {
                break v;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the daemon never reached scan 20"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let status: Value =
        serde_json::from_slice(&dockctl(&["status", "--addr", &api, "--json"]).stdout).unwrap();
    let front = &status["scanners"][0];
    assert_eq!(front["scans"], 20, "{front}");
    assert_eq!(front["dropped"], 0, "the pipeline fell behind: {front}");
    assert_eq!(reply["beams"], 2751);
    assert_eq!(reply["detect"]["stations"][0]["station"], "AS1");

    // The human-readable form names the faces and markers.
    let o = dockctl(&["scan", "--addr", &api]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "2751 beams",
        "face 101 = 5",
        "marker AS1/left",
        "station AS1",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in:\n{text}");
    }

    let live = out_path("live");
    let o = dockctl(&["plot", "--addr", &api, "-o", live.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("latest scan") && stderr.contains("scan 20"),
        "{stderr}"
    );
    let live_svg = std::fs::read_to_string(&live).expect("svg written");
    for needle in [
        "AS1/left",
        "AS1/right",
        "AS1 (rms",
        "111 = 7",
        "101 = 5",
        "010 = 2",
        "dock",
    ] {
        assert!(live_svg.contains(needle), "missing {needle:?}");
    }

    // The offline plot of the same scan (detect line 19, the 20th) is the same picture but
    // for where it says it came from.
    let offline = out_path("offline");
    let o = dockctl(&[
        "plot",
        "--config",
        fixture("both-legs/dockd.toml").to_str().unwrap(),
        capture.to_str().unwrap(),
        "--scan",
        "19",
        "-o",
        offline.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let offline_svg = std::fs::read_to_string(&offline).expect("svg written");
    std::fs::remove_file(&live).ok();
    std::fs::remove_file(&offline).ok();
    let live_svg = live_svg.replace(&format!("dockd {api}"), "SOURCE");
    let offline_svg = offline_svg.replace("capture.pcap", "SOURCE");
    assert!(
        live_svg == offline_svg,
        "live and offline pictures of scan 20 differ"
    );

    token.cancel();
    rt.block_on(async { tokio::time::timeout(PATIENCE, task).await })
        .expect("daemon stops")
        .expect("daemon task");
}
