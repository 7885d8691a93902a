//! Latency and CPU of the running daemon, end to end on loopback.
//!
//! Starts the real `dockd` binary on the shipped AS1 fixture's configuration (every port chosen
//! by the OS), connects 1 and then 100 subscribers to the `scans` topic, and sends the fixture's
//! scans at the device's 33 Hz. For each scan it measures from just before the last datagram
//! is sent to the moment each subscriber has read the complete `scan` notification, and
//! reports p50 / p99 / max. The daemon's CPU per scanner is its user + system time (from
//! `/proc/PID/stat`) over the wall time of the 1-subscriber run.
//!
//! Run: `cargo bench -p dockd --bench latency` (set `DOCKD_BENCH_SCANS` to change the number of
//! scans per run, default 300).

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Byte range of the identification in the datagram header (sick-protocol.md §1).
const IDENTIFICATION: std::ops::Range<usize> = 12..16;
/// The device's scan period.
const PERIOD: Duration = Duration::from_micros(30_303);

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn start_daemon() -> (Child, SocketAddr, SocketAddr) {
    let text = std::fs::read_to_string(root().join("fixtures/both-legs/dockd.toml"))
        .expect("fixture config");
    let text: String = text
        .lines()
        .map(|l| {
            if l.trim_start().starts_with("listen") {
                "listen = \"127.0.0.1:0\""
            } else {
                l
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
        // Room for the 100 subscribers (and the first run's one) above the default cap of 64.
        .replacen("[api]\n", "[api]\nmax_clients = 256\n", 1);
    assert!(
        text.contains("max_clients = 256"),
        "the fixture has an [api] table"
    );
    let path = std::env::temp_dir().join(format!("dockd-bench-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_dockd"))
        .arg("--config")
        .arg(&path)
        .env("RUST_LOG", "warn,dockd=info")
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .expect("dockd starts");
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if line.contains("dockd running") {
                let _ = tx.send(line);
            }
        }
    });
    let line = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("dockd running");
    let field = |k: &str| {
        let at = line.find(&format!("{k}=")).unwrap() + k.len() + 1;
        line[at..]
            .split([' ', ','])
            .next()
            .unwrap()
            .parse::<SocketAddr>()
            .unwrap()
    };
    (child, field("api"), field("udp"))
}

fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    // USER_HZ is 100 on every Linux this runs on.
    ticks / 100.0
}

fn percentile(sorted: &[Duration], p: f64) -> Duration {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn run(api: SocketAddr, udp: SocketAddr, scans: &[Vec<Vec<u8>>], subscribers: usize, pid: u32) {
    let (tx, rx) = mpsc::channel::<(usize, Instant)>();
    let (lost_tx, lost_rx) = mpsc::channel::<usize>();
    let mut readers = Vec::new();
    for _ in 0..subscribers {
        let mut s = TcpStream::connect(api).unwrap();
        s.set_nodelay(true).unwrap();
        s.write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\"]},\"id\":1}\n")
            .unwrap();
        let mut r = BufReader::new(s);
        let mut first = String::new();
        r.read_line(&mut first).unwrap();
        let tx = tx.clone();
        let lost_tx = lost_tx.clone();
        readers.push(std::thread::spawn(move || {
            let mut line = String::new();
            let mut k = 0usize;
            loop {
                line.clear();
                match r.read_line(&mut line) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
                if line.contains("\"method\":\"scan\"") {
                    if tx.send((k, Instant::now())).is_err() {
                        return;
                    }
                    k += 1;
                } else if line.contains("\"method\":\"lost\"") {
                    // Skipped notifications: keep the scan index aligned.
                    let lost = line
                        .split("\"lost\":")
                        .nth(1)
                        .and_then(|r| r.split([',', '}']).next())
                        .and_then(|n| n.parse::<usize>().ok())
                        .unwrap_or(0);
                    k += lost;
                    let _ = lost_tx.send(lost);
                }
            }
        }));
    }
    drop(tx);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut sent_at = Vec::with_capacity(scans.len());
    let cpu0 = cpu_seconds(pid);
    let wall0 = Instant::now();
    let mut next = Instant::now();
    for ds in scans {
        let (last, rest) = ds.split_last().unwrap();
        for d in rest {
            sock.send_to(d, udp).unwrap();
        }
        sent_at.push(Instant::now());
        sock.send_to(last, udp).unwrap();
        next += PERIOD;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    std::thread::sleep(Duration::from_millis(200));
    let wall = wall0.elapsed().as_secs_f64();
    let cpu = cpu_seconds(pid) - cpu0;
    let mut lat = Vec::new();
    let mut per_scan_max = vec![Duration::ZERO; scans.len()];
    let mut received = 0usize;
    // Readers on a loaded machine may lag: drain until everything came or 2 s pass quietly.
    let expected = scans.len() * subscribers;
    while received < expected {
        let Ok((k, at)) = rx.recv_timeout(Duration::from_secs(2)) else {
            break;
        };
        if let Some(t0) = sent_at.get(k) {
            let l = at.saturating_duration_since(*t0);
            lat.push(l);
            per_scan_max[k] = per_scan_max[k].max(l);
            received += 1;
        }
    }
    let lost: usize = lost_rx.try_iter().sum();
    lat.sort();
    per_scan_max.sort();
    if lat.is_empty() {
        println!("subscribers {subscribers}: no notifications received");
        return;
    }
    println!(
        "subscribers {subscribers:>3}: {received} notifications of {} scans ({lost} lost); latency p50 {:>7.3} ms  p99 {:>7.3} ms  max {:>7.3} ms; slowest subscriber per scan p50 {:>7.3} ms  p99 {:>7.3} ms",
        scans.len(),
        percentile(&lat, 0.5).as_secs_f64() * 1e3,
        percentile(&lat, 0.99).as_secs_f64() * 1e3,
        lat.last().unwrap().as_secs_f64() * 1e3,
        percentile(&per_scan_max, 0.5).as_secs_f64() * 1e3,
        percentile(&per_scan_max, 0.99).as_secs_f64() * 1e3,
    );
    // The daemon's own view: last datagram in → notification queued (no client scheduling).
    let mut st = TcpStream::connect(api).unwrap();
    st.write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"status\",\"id\":1}\n")
        .unwrap();
    let mut line = String::new();
    BufReader::new(st).read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    let l = &v["result"]["scanners"][0]["latency_us"];
    println!(
        "subscribers {subscribers:>3}: in-daemon latency (last {} scans) p50 {} us  p99 {} us  max {} us; dropped {}",
        dockd::limits::LATENCY_WINDOW.min(scans.len()),
        l["p50"],
        l["p99"],
        l["max"],
        v["result"]["scanners"][0]["dropped"]
    );
    println!(
        "subscribers {subscribers:>3}: daemon CPU {:.1} % of one core over {:.1} s at 33 Hz (one scanner)",
        100.0 * cpu / wall,
        wall
    );
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` would pass nothing: run either way.
    let n: usize = std::env::var("DOCKD_BENCH_SCANS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let mut reader = capture::CaptureReader::open(root().join("fixtures/both-legs/capture.pcap"))
        .expect("fixture capture");
    // Group the capture's datagrams into scans by identification.
    let mut frames: Vec<Vec<Vec<u8>>> = Vec::new();
    let mut last_id = None;
    while let Some(d) = reader.next_datagram() {
        let p = d.expect("capture reads").payload;
        let id = p.get(IDENTIFICATION).map(|b| b.to_vec());
        if id != last_id {
            frames.push(Vec::new());
            last_id = id;
        }
        frames.last_mut().unwrap().push(p);
    }
    let (mut child, api, udp) = start_daemon();
    for (round, subs) in [1usize, 100].into_iter().enumerate() {
        // Fresh identifications for every scan, so none is taken for a duplicate.
        let scans: Vec<Vec<Vec<u8>>> = (0..n)
            .map(|k| {
                let id = (100_000 * (round as u32 + 1) + k as u32).to_le_bytes();
                frames[k % frames.len()]
                    .iter()
                    .map(|d| {
                        let mut d = d.clone();
                        d[IDENTIFICATION].copy_from_slice(&id);
                        d
                    })
                    .collect()
            })
            .collect();
        run(api, udp, &scans, subs, child.id());
    }
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    let _ = child.wait();
}
