//! Latency and CPU of the running daemon, end to end on loopback.
//!
//! Starts the real `dockd` binary on the both-legs fixture's configuration (every port chosen by
//! the OS), connects subscribers to the `scans` topic, and sends the fixture's scans at the
//! device's 33 Hz. For each scan it measures from just before the last datagram is sent to the
//! moment each subscriber has read the complete `scan` notification, and reports p50 / p99 /
//! max; then the daemon's own figure (last datagram in → notification queued for every
//! subscriber, from `status`) and its CPU (user + system time from `/proc/PID/stat` over the
//! wall time of the run).
//!
//! A round may add `:B` browsers (`1:poll:10`): B live streams of the commissioning page
//! (`GET /events` on the daemon's `[http]` server, read and discarded by one thread each), to
//! show what open pages cost the pipeline; every round's daemon has `[http]`, so rounds with
//! and without browsers differ only in the streams.
//!
//! Each round gets a fresh daemon, so that the in-daemon window and the CPU time hold that
//! round's scans only. The rounds (`DOCKD_BENCH_ROUNDS`, comma-separated, default
//! `1:poll,1:poll:10,100:poll,100:threads`) are a number of subscribers and how the bench reads them:
//! - `poll`: all subscribers from one thread (a current-thread tokio runtime on non-blocking
//!   sockets), so the bench adds one runnable thread, not one per subscriber, and what is
//!   measured is mostly the daemon;
//! - `threads`: one blocking OS thread per subscriber, as a naive client fleet on the same
//!   machine would; on 2 cores those threads compete with the daemon for the CPU.
//!
//! Run: `cargo bench -p dockd --bench latency` (`DOCKD_BENCH_SCANS` sets the scans per round,
//! default 300; `DOCKD_BENCH_BIN` runs another `dockd` binary instead of this build's).

#[path = "../tests/loopback/mod.rs"]
mod loopback;

use std::io::{BufRead, BufReader, Write};
use std::net::{Shutdown, SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use sick_proto::wire::data_header::field;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt};

/// Byte range of the identification in the datagram header (sick-protocol.md §1).
const IDENTIFICATION: std::ops::Range<usize> = 12..16;
/// The device's scan period.
const PERIOD: Duration = Duration::from_micros(30_303);
/// The subscribe request every subscriber sends.
const SUBSCRIBE: &[u8] =
    b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\"]},\"id\":1}\n";

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn start_daemon() -> (Child, SocketAddr, SocketAddr, SocketAddr) {
    let text = std::fs::read_to_string(root().join("fixtures/both-legs/dockd.toml"))
        .expect("fixture config");
    let text = loopback::loopback(&text)
        // Room for 100 subscribers and more, above the default cap of 64.
        .replacen("[api]\n", "[api]\nmax_clients = 256\n", 1)
        .replacen("[codes]", "[http]\nlisten = \"127.0.0.1:0\"\n\n[codes]", 1);
    assert!(
        text.contains("max_clients = 256"),
        "the fixture has an [api] table"
    );
    let path = std::env::temp_dir().join(format!("dockd-bench-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    // Another build of the daemon (e.g. an older commit's) can be measured with the same bench.
    let bin = std::env::var_os("DOCKD_BENCH_BIN")
        .map_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_dockd")), PathBuf::from);
    let mut child = Command::new(bin)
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
            if line.contains("dockd running") || line.contains("http=") {
                let _ = tx.send(line);
            }
        }
    });
    let http_line = rx.recv_timeout(Duration::from_secs(30)).expect("http");
    let line = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("dockd running");
    let field = |line: &str, k: &str| {
        let at = line.find(&format!("{k}=")).unwrap() + k.len() + 1;
        line[at..]
            .split([' ', ','])
            .next()
            .unwrap()
            .parse::<SocketAddr>()
            .unwrap()
    };
    (
        child,
        field(&line, "api"),
        field(&line, "udp"),
        field(&http_line, "http"),
    )
}

fn stop_daemon(mut child: Child) {
    let _ = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status();
    let _ = child.wait();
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

/// How the bench reads its subscribers.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Readers {
    /// One thread, non-blocking sockets.
    Poll,
    /// One blocking thread per subscriber.
    Threads,
}

/// What a subscriber reports: a `scan` notification read (scan index, when), or a `lost`
/// notification (how many).
enum Event {
    Scan(usize, Instant),
    Lost(usize),
}

/// Follows one subscriber's notifications: returns the event a line means, keeping the scan
/// index aligned across `lost` notifications. Lines are matched by the daemon's fixed prefix,
/// as bytes, so that the reader spends as little as it can per line.
#[derive(Default)]
struct Follow {
    next: usize,
}

impl Follow {
    fn line(&mut self, line: &[u8], at: Instant) -> Option<Event> {
        if line.starts_with(b"{\"jsonrpc\":\"2.0\",\"method\":\"scan\"") {
            self.next += 1;
            Some(Event::Scan(self.next - 1, at))
        } else if line.starts_with(b"{\"jsonrpc\":\"2.0\",\"method\":\"lost\"") {
            let lost = std::str::from_utf8(line)
                .ok()
                .and_then(|l| l.split("\"lost\":").nth(1))
                .and_then(|r| r.split([',', '}']).next())
                .and_then(|n| n.parse::<usize>().ok())
                .unwrap_or(0);
            self.next += lost;
            Some(Event::Lost(lost))
        } else {
            None
        }
    }
}

/// The subscribers of one round, being read; dropping it disconnects them all.
struct Subscribers {
    stop: Box<dyn FnOnce()>,
}

impl Drop for Subscribers {
    fn drop(&mut self) {
        let stop = std::mem::replace(&mut self.stop, Box::new(|| {}));
        stop();
    }
}

/// Connects and subscribes `n` clients, read by one thread each; returns once all are
/// subscribed.
fn subscribe_threads(api: SocketAddr, n: usize, tx: mpsc::Sender<Event>) -> Subscribers {
    let mut handles = Vec::new();
    let mut threads = Vec::new();
    for _ in 0..n {
        let mut s = TcpStream::connect(api).unwrap();
        s.set_nodelay(true).unwrap();
        s.write_all(SUBSCRIBE).unwrap();
        handles.push(s.try_clone().unwrap());
        let mut r = BufReader::new(s);
        let mut first = String::new();
        r.read_line(&mut first).unwrap();
        let tx = tx.clone();
        threads.push(std::thread::spawn(move || {
            let mut follow = Follow::default();
            let mut line = Vec::new();
            loop {
                line.clear();
                match r.read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {}
                }
                let at = Instant::now();
                if let Some(e) = follow.line(&line, at)
                    && tx.send(e).is_err()
                {
                    return;
                }
            }
        }));
    }
    Subscribers {
        stop: Box::new(move || {
            for h in handles {
                let _ = h.shutdown(Shutdown::Both);
            }
            for t in threads {
                let _ = t.join();
            }
        }),
    }
}

/// Connects and subscribes `n` clients, all read by one thread running a current-thread tokio
/// runtime; returns once all are subscribed.
fn subscribe_poll(api: SocketAddr, n: usize, tx: mpsc::Sender<Event>) -> Subscribers {
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async move {
            let mut tasks = tokio::task::JoinSet::new();
            for _ in 0..n {
                let mut s = tokio::net::TcpStream::connect(api).await.unwrap();
                s.set_nodelay(true).unwrap();
                s.write_all(SUBSCRIBE).await.unwrap();
                let mut r = tokio::io::BufReader::new(s);
                let mut line = Vec::new();
                r.read_until(b'\n', &mut line).await.unwrap();
                assert!(line.ends_with(b"\n"), "subscribe answered");
                let tx = tx.clone();
                tasks.spawn(async move {
                    let mut follow = Follow::default();
                    loop {
                        line.clear();
                        if !matches!(r.read_until(b'\n', &mut line).await, Ok(n) if n > 0) {
                            return;
                        }
                        let at = Instant::now();
                        if let Some(e) = follow.line(&line, at)
                            && tx.send(e).is_err()
                        {
                            return;
                        }
                    }
                });
            }
            let _ = ready_tx.send(());
            let _ = stop_rx.await;
            tasks.abort_all();
            while tasks.join_next().await.is_some() {}
        });
    });
    ready_rx.recv().expect("subscribers connected");
    Subscribers {
        stop: Box::new(move || {
            let _ = stop_tx.send(());
            let _ = thread.join();
        }),
    }
}

/// `n` open commissioning pages: live streams read and discarded, one thread each, until the
/// returned guard is dropped.
fn browsers(http: SocketAddr, n: usize) -> impl Drop {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering::Relaxed};
    struct Browsers(
        Arc<AtomicBool>,
        Arc<AtomicU64>,
        Vec<std::thread::JoinHandle<()>>,
    );
    impl Drop for Browsers {
        fn drop(&mut self) {
            self.0.store(true, Relaxed);
            for t in self.2.drain(..) {
                let _ = t.join();
            }
            if self.1.load(Relaxed) > 0 {
                println!(
                    "  (browsers read {} KB of live frames)",
                    self.1.load(Relaxed) / 1024
                );
            }
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let threads = (0..n)
        .map(|_| {
            let (stop, bytes) = (stop.clone(), bytes.clone());
            let mut s = TcpStream::connect(http).expect("http connect");
            s.write_all(b"GET /events HTTP/1.1\r\nhost: bench\r\n\r\n")
                .unwrap();
            s.set_read_timeout(Some(Duration::from_millis(100)))
                .unwrap();
            std::thread::spawn(move || {
                let mut buf = vec![0u8; 64 * 1024];
                while !stop.load(Relaxed) {
                    if let Ok(n) = std::io::Read::read(&mut s, &mut buf) {
                        if n == 0 {
                            break;
                        }
                        bytes.fetch_add(n as u64, Relaxed);
                    }
                }
            })
        })
        .collect();
    Browsers(stop, bytes, threads)
}

fn round(scans: &[Vec<Vec<u8>>], subscribers: usize, readers: Readers, pages: usize) {
    let (child, api, udp, http) = start_daemon();
    let pages_guard = browsers(http, pages);
    let pid = child.id();
    let (tx, rx) = mpsc::channel::<Event>();
    let subs = match readers {
        Readers::Poll => subscribe_poll(api, subscribers, tx),
        Readers::Threads => subscribe_threads(api, subscribers, tx),
    };
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut sent_at = Vec::with_capacity(scans.len());
    let cpu0 = cpu_seconds(pid);
    let bench_cpu0 = cpu_seconds(std::process::id());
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
    let bench_cpu = cpu_seconds(std::process::id()) - bench_cpu0;
    let mut lat = Vec::new();
    let mut per_scan_max = vec![Duration::ZERO; scans.len()];
    let mut per_scan_min = vec![Duration::MAX; scans.len()];
    let mut received = 0usize;
    let mut lost = 0usize;
    // Readers on a loaded machine may lag: drain until everything came or 2 s pass quietly.
    let expected = scans.len() * subscribers;
    while received + lost < expected {
        match rx.recv_timeout(Duration::from_secs(2)) {
            Ok(Event::Scan(k, at)) => {
                if let Some(t0) = sent_at.get(k) {
                    let l = at.saturating_duration_since(*t0);
                    lat.push(l);
                    per_scan_max[k] = per_scan_max[k].max(l);
                    per_scan_min[k] = per_scan_min[k].min(l);
                    received += 1;
                }
            }
            Ok(Event::Lost(n)) => lost += n,
            Err(_) => break,
        }
    }
    let label = format!("{subscribers:>3} subscribers, {readers:?} readers, {pages:>2} browsers");
    if lat.is_empty() {
        println!("{label}: no notifications received");
    } else {
        lat.sort();
        per_scan_max.sort();
        // A scan every subscriber lost has no fastest subscriber.
        per_scan_min.retain(|d| *d != Duration::MAX);
        per_scan_min.sort();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        println!(
            "{label}: {received} notifications of {} scans ({lost} lost); client latency p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms; slowest subscriber per scan p50 {:.3} ms  p99 {:.3} ms; fastest per scan p50 {:.3} ms  p99 {:.3} ms",
            scans.len(),
            ms(percentile(&lat, 0.5)),
            ms(percentile(&lat, 0.99)),
            ms(*lat.last().unwrap()),
            ms(percentile(&per_scan_max, 0.5)),
            ms(percentile(&per_scan_max, 0.99)),
            ms(percentile(&per_scan_min, 0.5)),
            ms(percentile(&per_scan_min, 0.99)),
        );
    }
    // The daemon's own view: last datagram in → notification queued (no client scheduling).
    let mut st = TcpStream::connect(api).unwrap();
    st.write_all(b"{\"jsonrpc\":\"2.0\",\"method\":\"status\",\"id\":1}\n")
        .unwrap();
    let mut line = String::new();
    BufReader::new(st).read_line(&mut line).unwrap();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    let s = &v["result"]["scanners"][0];
    let l = &s["latency_us"];
    println!(
        "{label}: in-daemon latency (last {} scans) p50 {} us  p99 {} us  max {} us; dropped {}",
        dockd::limits::LATENCY_WINDOW.min(scans.len()),
        l["p50"],
        l["p99"],
        l["max"],
        s["dropped"]
    );
    // Per scan, so that the cost of each extra subscriber can be read off two rounds.
    let per_scan_us = |c: f64| 1e6 * c / scans.len() as f64;
    println!(
        "{label}: daemon CPU {:.1} % of one core over {wall:.1} s at 33 Hz (one scanner), {:.0} us per scan; the bench's own (sender and readers) {:.0} us per scan",
        100.0 * cpu / wall,
        per_scan_us(cpu),
        per_scan_us(bench_cpu),
    );
    drop(subs);
    drop(pages_guard);
    stop_daemon(child);
}

fn rounds() -> Vec<(usize, Readers, usize)> {
    let spec = std::env::var("DOCKD_BENCH_ROUNDS")
        .unwrap_or_else(|_| "1:poll,1:poll:10,100:poll,100:threads".into());
    spec.split(',')
        .map(|r| {
            let mut parts = r.trim().splitn(3, ':');
            let n = parts.next().unwrap_or("1");
            let how = parts.next().unwrap_or("poll");
            let pages: usize = parts.next().map_or(0, |b| {
                b.parse().unwrap_or_else(|_| {
                    panic!("DOCKD_BENCH_ROUNDS: {r:?}: {b:?} is not a number of browsers")
                })
            });
            let n = n.parse().unwrap_or_else(|_| {
                panic!("DOCKD_BENCH_ROUNDS: {r:?} is not SUBSCRIBERS:poll|threads[:BROWSERS]")
            });
            let how = match how {
                "poll" => Readers::Poll,
                "threads" => Readers::Threads,
                _ => panic!("DOCKD_BENCH_ROUNDS: {how:?} is neither poll nor threads"),
            };
            (n, how, pages)
        })
        .collect()
}

/// Where the data header's fields are in a first fragment's datagram.
fn header_field(field: usize) -> std::ops::Range<usize> {
    let at = sick_proto::datagram::HEADER_LEN + field;
    at..at + 4
}

/// Whether `d` is a scan's first fragment (the one that holds the data header).
fn first_fragment(d: &[u8]) -> bool {
    d.get(sick_proto::datagram::field::FRAGMENT_OFFSET) == Some(&[0u8; 4][..])
}

/// The time of day (ms) in the data header of a scan's datagrams.
fn first_time_ms(scan: &[Vec<u8>]) -> u32 {
    let d = scan
        .iter()
        .find(|d| first_fragment(d))
        .expect("a first fragment");
    u32::from_le_bytes(d[header_field(field::TIME_MS)].try_into().unwrap())
}

/// Gives a first fragment the sequence and scan number `number` and the time `time_ms`.
fn restamp(d: &mut [u8], number: u32, time_ms: u32) {
    if first_fragment(d) {
        d[header_field(field::SEQUENCE)].copy_from_slice(&number.to_le_bytes());
        d[header_field(field::SCAN_NUMBER)].copy_from_slice(&number.to_le_bytes());
        d[header_field(field::TIME_MS)].copy_from_slice(&time_ms.to_le_bytes());
    }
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
    for (i, (subs, readers, pages)) in rounds().into_iter().enumerate() {
        // Fresh identifications for every scan, so none is taken for a duplicate, and scan
        // numbers and times that go on as a device's do: the source lock refuses a stream
        // whose numbers jump back (a replay), as the cycled capture's would every 20 scans.
        let t0 = first_time_ms(&frames[0]);
        let scans: Vec<Vec<Vec<u8>>> = (0..n)
            .map(|k| {
                let id = (100_000 * (i as u32 + 1) + k as u32).to_le_bytes();
                frames[k % frames.len()]
                    .iter()
                    .map(|d| {
                        let mut d = d.clone();
                        d[IDENTIFICATION].copy_from_slice(&id);
                        restamp(&mut d, 1_000 + k as u32, t0 + 30 * k as u32);
                        d
                    })
                    .collect()
            })
            .collect();
        round(&scans, subs, readers, pages);
    }
}
