//! The `scans` fan-out of the daemon, in process: every subscriber gets every `scan`
//! notification, all byte for byte the same line, whose params are the detect line exactly as
//! `dockctl detect` writes it (the DTO's own field order); and shutdown ends every client's task
//! while the clients are still connected.

mod loopback;

use std::time::Duration;

use dock_api::pipeline::Pipeline;
use dockd::server::Bound;
use sick_proto::Instance;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::net::{TcpStream, UdpSocket};
use tokio_util::sync::CancellationToken;

/// Enough clients that several connection tasks run on each runtime thread at once.
const SUBSCRIBERS: usize = 20;
/// Scans sent; the first is compared with the offline pipeline's line.
const SCANS: usize = 3;
/// Byte range of the identification in the datagram header (sick-protocol.md §1).
const IDENTIFICATION: std::ops::Range<usize> = 12..16;
/// Generous for an unoptimized pipeline (about 25 ms per scan) on a loaded 2-core machine.
const WAIT: Duration = Duration::from_secs(20);

fn fixture(file: &str) -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/both-legs")
        .join(file)
}

/// The fixture's configuration with every port chosen by the OS.
fn config() -> dock_config::Config {
    let text = std::fs::read_to_string(fixture("dockd.toml")).unwrap();
    let text = loopback::loopback(&text);
    dock_config::parse(&text, "both-legs fixture").unwrap()
}

/// The capture's first `SCANS` scans, as the datagrams of each.
fn scans() -> Vec<Vec<Vec<u8>>> {
    let mut reader = capture::CaptureReader::open(fixture("capture.pcap")).unwrap();
    let mut frames: Vec<Vec<Vec<u8>>> = Vec::new();
    let mut last_id = None;
    while let Some(d) = reader.next_datagram() {
        let p = d.unwrap().payload;
        let id = p.get(IDENTIFICATION).map(<[u8]>::to_vec);
        if id != last_id {
            if frames.len() == SCANS {
                break;
            }
            frames.push(Vec::new());
            last_id = id;
        }
        frames.last_mut().unwrap().push(p);
    }
    assert_eq!(frames.len(), SCANS, "the fixture holds {SCANS} scans");
    frames
}

/// What `dockctl detect` writes for the first scan: the pipeline's line, serialized.
fn offline_first_line(cfg: &dock_config::Config, datagrams: &[Vec<u8>]) -> String {
    let mut r: Reassembler<u8> = Reassembler::new(Limits::default());
    let bytes = datagrams
        .iter()
        .find_map(|d| match r.push(0, d, Duration::ZERO) {
            Outcome::Complete(c) => Some(c.bytes),
            _ => None,
        })
        .expect("the first scan reassembles");
    let mut p = Pipeline::new(cfg).unwrap();
    let line = p
        .on_instance(0, &Instance::parse(&bytes).unwrap(), Duration::ZERO)
        .unwrap();
    serde_json::to_string(&line).unwrap()
}

async fn next_line(lines: &mut Lines<BufReader<TcpStream>>) -> String {
    tokio::time::timeout(WAIT, lines.next_line())
        .await
        .expect("a line within the wait")
        .unwrap()
        .expect("the daemon keeps the connection open")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_subscriber_gets_the_same_detect_line_and_shutdown_ends_them_all() {
    let cfg = config();
    let scans = scans();
    let expected = format!(
        "{{\"jsonrpc\":\"2.0\",\"method\":\"scan\",\"params\":{}}}",
        offline_first_line(&cfg, &scans[0])
    );
    let mut cfg = cfg;
    let token_dir = std::env::temp_dir().join(format!("dockd-fanout-{}", std::process::id()));
    cfg.api.token_file = Some(token_dir.join("token"));
    let bound = Bound::bind(cfg).await.unwrap();
    let api = bound.api_addr();
    let udp = bound.scanner_addrs()[0];
    let shutdown = CancellationToken::new();
    let daemon = tokio::spawn(bound.run(shutdown.clone()));
    // A failed assertion stops the daemon too, so the test fails instead of hanging.
    let _stop_on_drop = shutdown.clone().drop_guard();

    let mut clients = Vec::new();
    for _ in 0..SUBSCRIBERS {
        let mut s = TcpStream::connect(api).await.unwrap();
        s.write_all(
            b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\"]},\"id\":1}\n",
        )
        .await
        .unwrap();
        let mut lines = BufReader::new(s).lines();
        let answer = next_line(&mut lines).await;
        assert!(answer.contains("\"subscribed\":[\"scans\"]"), "{answer}");
        clients.push(lines);
    }
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    for scan in &scans {
        for d in scan {
            sock.send_to(d, udp).await.unwrap();
        }
        // One scan at a time, so that the unoptimized pipeline never drops one.
        tokio::time::sleep(Duration::from_millis(60)).await;
    }
    let mut got: Vec<Vec<String>> = Vec::new();
    for lines in &mut clients {
        let mut mine = Vec::new();
        for _ in 0..SCANS {
            mine.push(next_line(lines).await);
        }
        got.push(mine);
    }
    // The daemon adds the host's receipt time, which the offline pipeline cannot know.
    assert_eq!(
        without_marker_health(&without_host_time(&got[0][0])),
        expected,
        "the first scan's notification"
    );
    for (i, mine) in got.iter().enumerate() {
        assert_eq!(
            mine, &got[0],
            "subscriber {i} got other lines than subscriber 0"
        );
        for line in mine {
            assert!(line.starts_with("{\"jsonrpc\":\"2.0\",\"method\":\"scan\",\"params\":{\"scanner\":\"front\",\"scan_number\":"), "{line}");
        }
    }
    let numbers: Vec<u64> = got[0]
        .iter()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["params"]["scan_number"].as_u64().unwrap()
        })
        .collect();
    assert!(
        numbers.windows(2).all(|w| w[0] < w[1]),
        "scans in order: {numbers:?}"
    );

    // Each client task holds a child of the daemon's token: cancelling the daemon's ends them
    // all, though every client is still connected and waiting.
    shutdown.cancel();
    tokio::time::timeout(WAIT, daemon)
        .await
        .expect("the daemon stops with its clients connected")
        .unwrap();
    for lines in &mut clients {
        let end = tokio::time::timeout(WAIT, lines.next_line()).await;
        assert!(
            matches!(end, Ok(Ok(None)) | Ok(Err(_))),
            "the daemon closed the connection: {end:?}"
        );
    }
}

/// `line` without its `"host_time":"…"` member (the last of a detect line when present).
fn without_host_time(line: &str) -> String {
    const KEY: &str = ",\"host_time\":\"";
    let Some(at) = line.find(KEY) else {
        return line.to_string();
    };
    let rest = &line[at + KEY.len()..];
    let end = rest
        .find('"')
        .map_or(line.len(), |j| at + KEY.len() + j + 1);
    format!("{}{}", &line[..at], &line[end..])
}

/// `line` without its station objects' `"marker_health":{…}` members: the daemon tracks the
/// markers' health over detections, which the offline pipeline does not.
fn without_marker_health(line: &str) -> String {
    const KEY: &str = ",\"marker_health\":{";
    let mut out = String::with_capacity(line.len());
    let mut rest = line;
    while let Some(at) = rest.find(KEY) {
        out.push_str(&rest[..at]);
        let body = &rest[at + KEY.len()..];
        let mut depth = 1usize;
        let mut end = body.len();
        for (i, c) in body.char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &body[end..];
    }
    out.push_str(rest);
    out
}
