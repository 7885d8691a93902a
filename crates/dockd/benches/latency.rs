//! Latency and CPU of the running daemon, end to end on loopback.
//!
//! Starts the real `dockd` binary on the both-legs fixture's configuration (every port chosen by
//! the OS), connects subscribers to the `stations` topic (the latency target's case; a round may take
//! `scans` instead), and sends the fixture's scene (rendered by the fake scanner for as many
//! scans as the round has) at the device's 33 Hz. For each scan it measures from just before
//! the last datagram is sent to the moment each subscriber has read the complete notification
//! about it, and reports p50 / p99 / max; then the daemon's own figure (last datagram in →
//! `scan` notification queued, from `status`) and its CPU (user + system time from
//! `/proc/PID/stat` over the wall time of the run). A `stations` notification carries no scan
//! number: the k-th is paired with the k-th scan in which `dockctl detect` found a station.
//!
//! A round may add `:B` browsers (`1:poll:10`): B live streams of the commissioning page
//! (`GET /events` on the daemon's `[http]` server, read and discarded by one thread each), to
//! show what open pages cost the pipeline; every round's daemon has `[http]`, so rounds with
//! and without browsers differ only in the streams.
//!
//! Each round gets a fresh daemon, so that the in-daemon window and the CPU time hold that
//! round's scans only. The rounds (`DOCKD_BENCH_ROUNDS`, comma-separated,
//! `SUBSCRIBERS:poll|threads[:BROWSERS[:stations|scans|beams[:tcp|unix]]]`, default
//! `1:poll,100:poll,1000:poll,100:poll:0:stations:unix,1:poll:0:scans,100:poll:0:scans,1:poll:10,100:threads`) are a
//! number of subscribers, how the bench reads them, open pages, the topic (`beams`: the ROS 2
//! bridge's subscription, `scans` and `beams`; the summary gives what it adds per scan over a
//! `scans` round with as many subscribers, against the paced pipeline) and the transport
//! (`tcp`, the default: `[api] listen`; `unix`: the daemon's `[api] socket`, poll readers
//! only):
//! - `poll`: all subscribers from one thread (a current-thread tokio runtime on non-blocking
//!   sockets), so the bench adds one runnable thread, not one per subscriber, and what is
//!   measured is mostly the daemon;
//! - `threads`: one blocking OS thread per subscriber, as a naive client fleet on the same
//!   machine would; on 2 cores those threads compete with the daemon for the CPU.
//!
//! Before the rounds it writes the same scans to a pcap and runs the release `dockctl detect` on
//! it (the binary next to this build's `dockd`, or `DOCKD_BENCH_DOCKCTL`), and at the end
//! prints each round's daemon CPU per scan, in-daemon p99, client p99, losses and RSS against
//! that offline CPU per scan (the daemon's per-scan CPU and latency targets).
//!
//! With the `paced_pipeline` example built too, it also runs that on the same capture (the
//! pipeline alone, one scan per period in one thread) and gives each round's daemon CPU against
//! it: what the daemon adds to the work at the same pace.
//!
//! Run: `cargo build --release -p dockctl && cargo build --release -p dockd --example
//! paced_pipeline && cargo bench -p dockd --bench latency`
//! (`DOCKD_BENCH_SCANS` sets the scans per round, default 1000; `DOCKD_BENCH_BIN` runs another
//! `dockd` binary instead of this build's; `DOCKD_BENCH_PERF=DIR` records a `perf` profile of
//! the daemon per round into DIR; `DOCKD_BENCH_WRAP="valgrind --tool=callgrind
//! --instr-atstart=no"` runs the daemon under that command, instrumenting the sending
//! only, for instruction counts that the machine's load does not change).

#[path = "../tests/loopback/mod.rs"]
mod loopback;

use std::io::{BufRead, BufReader, Write};
use std::net::{Shutdown, SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use tokio::io::{AsyncBufReadExt, AsyncWriteExt};

/// The device's scan period.
const PERIOD: Duration = Duration::from_micros(30_303);
/// The topic a round's subscribers subscribe to.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Topic {
    /// `stations`: one notification per scan in which a station was found (the latency target's case).
    Stations,
    /// `scans`: one notification per processed scan, the whole detect line.
    Scans,
    /// `scans` and `beams` (what the ROS 2 bridge subscribes to for its `LaserScan`): per
    /// scan a detect line and the scan's beams; the latency is the `beams` notification's.
    Beams,
}

impl Topic {
    /// The subscribe request every subscriber of this topic sends.
    fn subscribe(self) -> &'static [u8] {
        match self {
            Topic::Stations => {
                b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"stations\"]},\"id\":1}\n"
            }
            Topic::Scans => {
                b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\"]},\"id\":1}\n"
            }
            Topic::Beams => {
                b"{\"jsonrpc\":\"2.0\",\"method\":\"subscribe\",\"params\":{\"topics\":[\"scans\",\"beams\"]},\"id\":1}\n"
            }
        }
    }

    /// The fixed prefix of its notifications, as the daemon writes them.
    fn prefix(self) -> &'static [u8] {
        match self {
            Topic::Stations => b"{\"jsonrpc\":\"2.0\",\"method\":\"stations\"",
            Topic::Scans => b"{\"jsonrpc\":\"2.0\",\"method\":\"scan\"",
            Topic::Beams => b"{\"jsonrpc\":\"2.0\",\"method\":\"beams\"",
        }
    }
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The daemon's Unix socket in a bench run (`[api] socket`), for `unix` rounds.
fn socket_path() -> PathBuf {
    std::env::temp_dir().join(format!("dockd-bench-{}.sock", std::process::id()))
}

fn start_daemon() -> (Child, SocketAddr, SocketAddr, SocketAddr) {
    let text = std::fs::read_to_string(root().join("fixtures/both-legs/dockd.toml"))
        .expect("fixture config");
    let socket = format!("socket = {:?}\n", socket_path().display().to_string());
    let text = loopback::loopback(&text)
        // Room for 1000 subscribers and more, above the default cap of 64; the API on a Unix
        // socket too.
        .replacen(
            "[api]\n",
            &format!("[api]\nmax_clients = 1100\n{socket}"),
            1,
        )
        .replacen("[codes]", "[http]\nlisten = \"127.0.0.1:0\"\n\n[codes]", 1);
    assert!(
        text.contains("max_clients = 1100"),
        "the fixture has an [api] table"
    );
    let path = std::env::temp_dir().join(format!("dockd-bench-{}.toml", std::process::id()));
    std::fs::write(&path, text).unwrap();
    // Another build of the daemon (e.g. an older commit's) can be measured with the same bench.
    let bin = std::env::var_os("DOCKD_BENCH_BIN")
        .map_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_dockd")), PathBuf::from);
    // `DOCKD_BENCH_WRAP="valgrind --tool=callgrind ..."` (or heaptrack) runs the daemon under
    // that command; with callgrind the bench switches instrumentation on for the sending only.
    let wrap = std::env::var("DOCKD_BENCH_WRAP").unwrap_or_default();
    let mut words = wrap.split_whitespace();
    let mut command = match words.next() {
        Some(program) => {
            let mut c = Command::new(program);
            c.args(words).arg(bin);
            c
        }
        None => Command::new(bin),
    };
    let mut child = command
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

/// What a subscriber reports: a notification read (the index of the scan it is about, when),
/// or a `lost` notification (how many).
enum Event {
    Scan(usize, Instant),
    Lost(usize),
}

/// Follows one subscriber's notifications: returns the event a line means, keeping the scan
/// index aligned across `lost` notifications. Lines are matched by the daemon's fixed prefix,
/// as bytes, so that the reader spends as little as it can per line. A `stations` notification
/// carries no scan number: the k-th is about the k-th scan in which `dockctl detect` found a
/// station offline (`order`).
#[derive(Clone)]
struct Follow {
    topic: Topic,
    order: std::sync::Arc<Vec<usize>>,
    next: usize,
}

impl Follow {
    fn new(topic: Topic, order: std::sync::Arc<Vec<usize>>) -> Self {
        Follow {
            topic,
            order,
            next: 0,
        }
    }

    fn line(&mut self, line: &[u8], at: Instant) -> Option<Event> {
        if line.starts_with(self.topic.prefix()) {
            self.next += 1;
            let k = self.order.get(self.next - 1).copied().unwrap_or(usize::MAX);
            Some(Event::Scan(k, at))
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
fn subscribe_threads(
    api: SocketAddr,
    n: usize,
    follow: &Follow,
    tx: mpsc::Sender<Event>,
) -> Subscribers {
    let mut handles = Vec::new();
    let mut threads = Vec::new();
    for _ in 0..n {
        let mut s = TcpStream::connect(api).unwrap();
        s.set_nodelay(true).unwrap();
        s.write_all(follow.topic.subscribe()).unwrap();
        handles.push(s.try_clone().unwrap());
        let mut r = BufReader::new(s);
        let mut first = String::new();
        r.read_line(&mut first).unwrap();
        let tx = tx.clone();
        let mut follow = follow.clone();
        threads.push(std::thread::spawn(move || {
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

/// A subscriber's connection, over either transport.
trait Conn: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send {}
impl<T: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send> Conn for T {}

/// Connects to the daemon's API over `transport`.
async fn connect(api: SocketAddr, transport: Transport) -> Box<dyn Conn> {
    match transport {
        Transport::Tcp => {
            let s = tokio::net::TcpStream::connect(api).await.unwrap();
            s.set_nodelay(true).unwrap();
            Box::new(s)
        }
        Transport::Unix => Box::new(
            tokio::net::UnixStream::connect(socket_path())
                .await
                .expect("the daemon's Unix socket"),
        ),
    }
}

/// Connects and subscribes `n` clients, all read by one thread running a current-thread tokio
/// runtime; returns once all are subscribed.
fn subscribe_poll(
    api: SocketAddr,
    transport: Transport,
    n: usize,
    follow: &Follow,
    tx: mpsc::Sender<Event>,
) -> Subscribers {
    let follow = follow.clone();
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
                let mut s = connect(api, transport).await;
                s.write_all(follow.topic.subscribe()).await.unwrap();
                let mut r = tokio::io::BufReader::new(s);
                let mut line = Vec::new();
                r.read_until(b'\n', &mut line).await.unwrap();
                assert!(line.ends_with(b"\n"), "subscribe answered");
                let tx = tx.clone();
                let mut follow = follow.clone();
                tasks.spawn(async move {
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
            s.write_all(b"GET /events HTTP/1.1\r\nhost: localhost\r\n\r\n")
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

/// What one round measured, for the summary against the offline pipeline.
struct Measured {
    label: String,
    subscribers: usize,
    pages: usize,
    topic: Topic,
    client_p99: Option<Duration>,
    lost: usize,
    in_daemon_p99_us: Option<f64>,
    cpu_per_scan_us: f64,
    rss_kb: Option<u64>,
    /// Over the daemon's Unix socket.
    unix: bool,
}

/// With `DOCKD_BENCH_PERF=DIR`: `perf record -g` on the daemon for the round's sending, into
/// `DIR/dockd-S-B.data` (S subscribers, B browsers); read it with `perf report -i FILE`.
fn perf_record(pid: u32, subscribers: usize, pages: usize) -> Option<Child> {
    let dir = PathBuf::from(std::env::var_os("DOCKD_BENCH_PERF")?);
    let out = dir.join(format!("dockd-{subscribers}-{pages}.data"));
    let child = Command::new("perf")
        .args([
            "record",
            "-q",
            "-F",
            "1999",
            "-g",
            "-p",
            &pid.to_string(),
            "-o",
        ])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .map_err(|e| println!("DOCKD_BENCH_PERF: cannot start perf: {e}"))
        .ok()?;
    // perf needs a moment to attach before the first scan.
    std::thread::sleep(Duration::from_millis(500));
    Some(child)
}

/// Per thread of `pid`: (name, CPU seconds, context switches), from `/proc/PID/task`.
fn threads(pid: u32) -> Vec<(String, f64, u64)> {
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    dir.filter_map(Result::ok)
        .filter_map(|t| {
            let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
            let name = stat.split_once('(')?.1.rsplit_once(')')?.0.to_string();
            let f: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
            let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            let status = std::fs::read_to_string(t.path().join("status")).ok()?;
            let switches = status
                .lines()
                .filter(|l| l.contains("ctxt_switches"))
                .filter_map(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
                .sum();
            Some((name, ticks / 100.0, switches))
        })
        .collect()
}

/// (CPU seconds of the thread named `dockd-pipeline`, of all others, context switches of all)
/// between two [`threads`] snapshots.
fn thread_split(before: &[(String, f64, u64)], after: &[(String, f64, u64)]) -> (f64, f64, u64) {
    let sum = |v: &[(String, f64, u64)], pipeline: bool| -> f64 {
        v.iter()
            .filter(|t| (t.0 == "dockd-pipeline") == pipeline)
            .map(|t| t.1)
            .sum()
    };
    let switches = |v: &[(String, f64, u64)]| -> u64 { v.iter().map(|t| t.2).sum() };
    (
        sum(after, true) - sum(before, true),
        sum(after, false) - sum(before, false),
        switches(after).saturating_sub(switches(before)),
    )
}

/// A value of `/proc/PID/status` in kB (`VmRSS`, `VmHWM`).
fn status_kb(pid: u32, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// With the daemon under callgrind (`DOCKD_BENCH_WRAP`), switches its collection on or off.
fn callgrind(pid: u32, on: bool) {
    if std::env::var("DOCKD_BENCH_WRAP").is_ok_and(|w| w.contains("callgrind")) {
        let _ = Command::new("callgrind_control")
            .args(["-i", if on { "on" } else { "off" }, &pid.to_string()])
            .stdout(Stdio::null())
            .status();
    }
}

/// One round: `subscribers` on `topic` (`follow` pairs their notifications with the scans).
fn round(scans: &[Vec<Vec<u8>>], spec: Round, follow: &Follow) -> Measured {
    let Round {
        subscribers,
        readers,
        pages,
        topic,
        transport,
    } = spec;
    let (child, api, udp, http) = start_daemon();
    let pages_guard = browsers(http, pages);
    let pid = child.id();
    let (tx, rx) = mpsc::channel::<Event>();
    let subs = match readers {
        Readers::Poll => subscribe_poll(api, transport, subscribers, follow, tx),
        Readers::Threads => subscribe_threads(api, subscribers, follow, tx),
    };
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let perf = perf_record(pid, subscribers, pages);
    callgrind(pid, true);
    let mut sent_at = Vec::with_capacity(scans.len());
    let threads0 = threads(pid);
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
    callgrind(pid, false);
    if let Some(mut perf) = perf {
        let _ = Command::new("kill")
            .arg("-INT")
            .arg(perf.id().to_string())
            .status();
        let _ = perf.wait();
    }
    let wall = wall0.elapsed().as_secs_f64();
    let cpu = cpu_seconds(pid) - cpu0;
    let (pipeline_cpu, other_cpu, switches) = thread_split(&threads0, &threads(pid));
    let bench_cpu = cpu_seconds(std::process::id()) - bench_cpu0;
    let mut lat = Vec::new();
    let mut per_scan_max = vec![Duration::ZERO; scans.len()];
    let mut per_scan_min = vec![Duration::MAX; scans.len()];
    let mut received = 0usize;
    let mut lost = 0usize;
    // Readers on a loaded machine may lag: drain until everything came or 2 s pass quietly.
    let expected = follow.order.len() * subscribers;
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
    let label = format!(
        "{subscribers:>4} {topic:?} subscribers, {readers:?} readers, {pages:>2} browsers{}",
        match transport {
            Transport::Tcp => "",
            Transport::Unix => ", Unix socket",
        }
    );
    let client_p99 = (!lat.is_empty()).then(|| {
        let mut l = lat.clone();
        l.sort();
        percentile(&l, 0.99)
    });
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
            "{label}: {received} notifications of {} ({} scans; {lost} lost); client latency p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms; slowest subscriber per scan p50 {:.3} ms  p99 {:.3} ms; fastest per scan p50 {:.3} ms  p99 {:.3} ms",
            follow.order.len(),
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
    println!(
        "{label}: daemon threads: the pipeline thread {:.0} us per scan, the others {:.0} us (threads that exist at the end only; 0 for a build without a `dockd-pipeline` thread); {:.1} context switches per scan",
        1e6 * pipeline_cpu / scans.len() as f64,
        1e6 * other_cpu / scans.len() as f64,
        switches as f64 / scans.len() as f64,
    );
    let rss_kb = status_kb(pid, "VmRSS:");
    println!(
        "{label}: daemon RSS {} kB, peak {} kB",
        rss_kb.map_or("?".into(), |v| v.to_string()),
        status_kb(pid, "VmHWM:").map_or("?".into(), |v| v.to_string()),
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
    Measured {
        label,
        subscribers,
        pages,
        topic,
        client_p99,
        lost,
        in_daemon_p99_us: l["p99"].as_f64(),
        cpu_per_scan_us: per_scan_us(cpu),
        rss_kb,
        unix: transport == Transport::Unix,
    }
}

/// CPU time (user + system) of this process's waited-for children so far, in seconds.
fn children_cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let rest = stat.rsplit(')').next().unwrap_or("");
    let f: Vec<&str> = rest.split_whitespace().collect();
    // cutime and cstime are the 16th and 17th fields, the 14th and 15th after the name.
    let ticks: f64 = f.get(13).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(14).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    ticks / 100.0
}

/// How many times `dockctl detect` runs over the capture (the least CPU counts).
const OFFLINE_RUNS: usize = 5;

/// What `dockctl detect` did offline on the bench's scans.
struct Offline {
    /// CPU per scan, least of [`OFFLINE_RUNS`] runs, start-up included.
    cpu_per_scan_us: f64,
    /// The indices of the scans in which it found a station (what `stations` subscribers get).
    with_station: Vec<usize>,
    /// The same pipeline run in one thread at the scanner's pace (the `paced_pipeline`
    /// example): its CPU per scan, µs, when that example is built.
    paced_us: Option<f64>,
}

/// `dockctl detect` on a capture of exactly `scans` (the scanner's addresses of the fixture,
/// 100 µs between datagrams, a scan period between scans): one run for its lines (which scans
/// have a station), then [`OFFLINE_RUNS`] timed runs with its output discarded; `None` without
/// a release `dockctl`.
fn offline(scans: &[Vec<Vec<u8>>]) -> Option<Offline> {
    let bin = std::env::var_os("DOCKD_BENCH_DOCKCTL").map_or_else(
        || PathBuf::from(env!("CARGO_BIN_EXE_dockd")).with_file_name("dockctl"),
        PathBuf::from,
    );
    if !bin.exists() {
        println!(
            "offline: no {} (cargo build --release -p dockctl, or DOCKD_BENCH_DOCKCTL=path): no ratios",
            bin.display()
        );
        return None;
    }
    let path = std::env::temp_dir().join(format!("dockd-bench-{}.pcap", std::process::id()));
    let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
    let mut w = capture::PcapUdpWriter::new(file).unwrap();
    let src = "192.168.1.10:6060".parse().unwrap();
    let dst = "192.168.1.100:6060".parse().unwrap();
    let t0 = Duration::from_secs(1_797_000_000);
    for (k, ds) in scans.iter().enumerate() {
        for (j, d) in ds.iter().enumerate() {
            let t = t0 + PERIOD * k as u32 + Duration::from_micros(100 * j as u64);
            w.write(t, src, dst, d).unwrap();
        }
    }
    w.into_inner().flush().unwrap();
    let config = root().join("fixtures/both-legs/dockd.toml");
    let lines = Command::new(&bin)
        .arg("detect")
        .arg("--config")
        .arg(&config)
        .arg(&path)
        .stderr(Stdio::null())
        .output()
        .expect("dockctl runs");
    let with_station: Vec<usize> = String::from_utf8_lossy(&lines.stdout)
        .lines()
        .enumerate()
        .filter(|(_, l)| {
            serde_json::from_str::<serde_json::Value>(l)
                .is_ok_and(|v| v["stations"].as_array().is_some_and(|s| !s.is_empty()))
        })
        .map(|(k, _)| k)
        .collect();
    let mut best = f64::MAX;
    for _ in 0..OFFLINE_RUNS {
        let c0 = children_cpu_seconds();
        let out = Command::new(&bin)
            .arg("detect")
            .arg("--config")
            .arg(&config)
            .arg(&path)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .output()
            .expect("dockctl runs");
        assert!(out.status.success(), "dockctl detect failed: {out:?}");
        let summary = String::from_utf8_lossy(&out.stderr);
        assert!(
            summary.contains(&format!("scans={} ", scans.len())),
            "dockctl detect saw every scan: {summary}"
        );
        best = best.min(children_cpu_seconds() - c0);
    }
    let paced_us = paced(&config, &path);
    let _ = std::fs::remove_file(&path);
    let per_scan = 1e6 * best / scans.len() as f64;
    println!(
        "offline: dockctl detect on the same {} scans: {per_scan:.0} us CPU per scan (least of {OFFLINE_RUNS} runs, start-up included; CPU in 10 ms ticks); a station in {} of them",
        scans.len(),
        with_station.len()
    );
    Some(Offline {
        cpu_per_scan_us: per_scan,
        with_station,
        paced_us,
    })
}

/// The `paced_pipeline` example (next to this build's `dockd`, built by `cargo build --release
/// -p dockd --example paced_pipeline`) on the bench's capture: the pipeline's CPU per scan
/// in one thread, one scan per scan period, with no sockets or runtime; what the daemon's
/// pipeline thread could cost at best on this machine. `None` without the example.
fn paced(config: &std::path::Path, capture: &std::path::Path) -> Option<f64> {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_dockd"))
        .with_file_name("examples")
        .join("paced_pipeline");
    if !bin.exists() {
        println!(
            "paced: no {} (cargo build --release -p dockd --example paced_pipeline): no paced reference",
            bin.display()
        );
        return None;
    }
    let out = Command::new(&bin)
        .arg(config)
        .arg(capture)
        .stderr(Stdio::null())
        .output()
        .expect("paced_pipeline runs");
    assert!(out.status.success(), "paced_pipeline failed: {out:?}");
    let text = String::from_utf8_lossy(&out.stdout);
    // "... paced every 30303 us 290.0 us CPU per scan (3.02x)"
    let us = text
        .split("paced every ")
        .nth(1)
        .and_then(|rest| rest.split_whitespace().nth(2))
        .and_then(|v| v.parse().ok());
    println!("paced: {}", text.trim());
    us
}

/// The daemon's per-scan CPU and latency figures of every round against the offline pipeline's CPU per scan (and,
/// when measured, the daemon's CPU against the same pipeline paced in one thread).
fn summary(rounds: &[Measured], offline_us: f64, paced_us: Option<f64>) {
    println!("summary against dockctl detect offline ({offline_us:.0} us CPU per scan):");
    if let Some(p) = paced_us {
        println!("  (the same pipeline paced at 33 Hz in one thread: {p:.0} us CPU per scan)");
    }
    for m in rounds {
        let cpu_target = match (m.subscribers, m.pages, m.topic) {
            (1, 0, Topic::Stations) => " (target <= 1.3)",
            (100, 0, Topic::Stations) => " (target <= 2.5)",
            _ => "",
        };
        let client_target = match m.subscribers {
            100 => " (target <= 1 ms)",
            1000 => " (target <= 2 ms, none lost)",
            _ => "",
        };
        println!(
            "  {}: daemon CPU per scan {:.2} x offline{cpu_target}; in-daemon p99 {} x offline per-scan CPU (target <= 1.5); client p99 {}{client_target}; lost {}; RSS {}{}",
            m.label,
            m.cpu_per_scan_us / offline_us,
            m.in_daemon_p99_us
                .map_or("?".into(), |p| format!("{:.2}", p / offline_us)),
            m.client_p99
                .map_or("-".into(), |d| format!("{:.3} ms", d.as_secs_f64() * 1e3)),
            m.lost,
            m.rss_kb
                .map_or("?".into(), |k| format!("{:.1} MB", k as f64 / 1024.0)),
            if m.subscribers == 100 {
                " (target <= 20 MB)"
            } else {
                ""
            },
        );
        if let Some(p) = paced_us {
            println!(
                "  {}: daemon CPU per scan {:.2} x the paced pipeline",
                m.label,
                m.cpu_per_scan_us / p
            );
        }
    }
    beams_cost(rounds, paced_us);
}

/// What `beams` rounds add per scan over the `scans` round with as many subscribers (and
/// pages and transport): the cost of the scans' beams, against the paced pipeline's CPU per
/// scan (target: at most half of it for one subscriber).
fn beams_cost(rounds: &[Measured], paced_us: Option<f64>) {
    for (i, b) in rounds
        .iter()
        .enumerate()
        .filter(|(_, m)| m.topic == Topic::Beams)
    {
        // The nearest such round before it (rounds may alternate), else the first after.
        let like = |m: &&Measured| {
            m.topic == Topic::Scans
                && m.subscribers == b.subscribers
                && m.pages == b.pages
                && m.unix == b.unix
        };
        let before = rounds[..i].iter().rev().find(like);
        let Some(s) = before.or_else(|| rounds[i..].iter().find(like)) else {
            continue;
        };
        let added = b.cpu_per_scan_us - s.cpu_per_scan_us;
        let against = paced_us.map_or(String::new(), |p| {
            let target = if b.subscribers == 1 {
                " (target <= 50 %)"
            } else {
                ""
            };
            format!(", {:.0} % of the paced pipeline{target}", 100.0 * added / p)
        });
        println!(
            "  {}: beams add {added:.0} us CPU per scan over {}{against}",
            b.label, s.label
        );
    }
}

/// How a round's subscribers reach the daemon.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Transport {
    /// `[api] listen`, loopback TCP.
    Tcp,
    /// `[api] socket` (poll readers only).
    Unix,
}

/// One round of `DOCKD_BENCH_ROUNDS`:
/// `SUBSCRIBERS:poll|threads[:BROWSERS[:stations|scans|beams[:tcp|unix]]]`.
#[derive(Clone, Copy, Debug)]
struct Round {
    subscribers: usize,
    readers: Readers,
    pages: usize,
    topic: Topic,
    transport: Transport,
}

fn rounds() -> Vec<Round> {
    let spec = std::env::var("DOCKD_BENCH_ROUNDS").unwrap_or_else(|_| {
        "1:poll,100:poll,1000:poll,100:poll:0:stations:unix,1:poll:0:scans,100:poll:0:scans,1:poll:10,100:threads".into()
    });
    spec.split(',')
        .map(|r| {
            let mut parts = r.trim().splitn(5, ':');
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
            let topic = match parts.next().unwrap_or("stations") {
                "stations" => Topic::Stations,
                "scans" => Topic::Scans,
                "beams" => Topic::Beams,
                t => panic!("DOCKD_BENCH_ROUNDS: {t:?} is none of stations, scans, beams"),
            };
            let transport = match parts.next().unwrap_or("tcp") {
                "tcp" => Transport::Tcp,
                "unix" if how == Readers::Poll => Transport::Unix,
                "unix" => panic!("DOCKD_BENCH_ROUNDS: {r:?}: unix rounds use poll readers"),
                t => panic!("DOCKD_BENCH_ROUNDS: {t:?} is neither tcp nor unix"),
            };
            Round {
                subscribers: n,
                readers: how,
                pages,
                topic,
                transport,
            }
        })
        .collect()
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` would pass nothing: run either way.
    let n: usize = std::env::var("DOCKD_BENCH_SCANS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1000);
    // The both-legs fixture's scene, rendered for `n` scans: a capture of that length with the
    // station in view whose scan numbers, identifications and device times all advance (the
    // source lock refuses a scan number that jumps back, as a cycled 20-scan capture would).
    let scene = fake_scanner::scene::Scene::load(&root().join("fixtures/scenes/both-legs.toml"))
        .expect("scene loads");
    let scans: Vec<Vec<Vec<u8>>> = fake_scanner::synth::render(&scene, scene.seed, n)
        .map(|f| f.datagrams.into_iter().map(|d| d.payload).collect())
        .collect();
    let offline = offline(&scans);
    let every: Vec<usize> = (0..scans.len()).collect();
    let with_station = match &offline {
        Some(o) => o.with_station.clone(),
        None => {
            println!("stations rounds pair the k-th notification with the k-th scan (no dockctl)");
            every.clone()
        }
    };
    let (every, with_station) = (
        std::sync::Arc::new(every),
        std::sync::Arc::new(with_station),
    );
    let measured: Vec<Measured> = rounds()
        .into_iter()
        .map(|spec| {
            let order = match spec.topic {
                Topic::Scans | Topic::Beams => every.clone(),
                Topic::Stations => with_station.clone(),
            };
            round(&scans, spec, &Follow::new(spec.topic, order))
        })
        .collect();
    if let Some(offline) = offline {
        summary(&measured, offline.cpu_per_scan_us, offline.paced_us);
    }
}
