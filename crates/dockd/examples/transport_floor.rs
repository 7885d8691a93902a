//! The floor under the latency bench (`benches/latency.rs`): what loopback transport and a
//! one-thread reader cost on their own, with a publisher that does nothing but write.
//!
//! Opens `--subscribers` connected pairs, over TCP on 127.0.0.1 (the server side non-blocking,
//! `TCP_NODELAY`, and a 16 KiB send buffer, as the daemon sets on accepted sockets) or over
//! Unix socket pairs; or (`--transport multicast`) one sending UDP socket and `--subscribers`
//! UDP sockets that have joined one multicast group on 127.0.0.1, to show what one datagram per
//! notification for all subscribers would cost instead of one stream each. One reader thread
//! reads every client side. By default (`--reader tokio`) it does so as the bench's `poll`
//! rounds do (`subscribe_poll`): a current-thread tokio runtime, one task per subscriber
//! looping on `BufReader::read_until(b'\n')`, the time taken right after each line;
//! `--reader epoll` reads them from one level-triggered epoll set instead, one `read` per
//! readiness, to show what the runtime adds to the reading. Every `--period-us` (default
//! 30 303 µs, the microScan3's 33 Hz) the main thread writes the same `--bytes`-byte line to
//! every subscriber, one non-blocking `write` each (one `send` to the group for multicast), and
//! nothing else; then it waits until all of that scan's lines have been read.
//!
//! It prints, on one line: the publisher's CPU time for the walk over the subscribers (per
//! write and per scan), the latency from just before the walk to each subscriber's complete
//! line (p50 / p99 / max over all lines), the slowest and the fastest subscriber of each scan
//! (p50 / p99 over scans), the reader thread's CPU time per line, and the writes that did not
//! take the whole line and the lines that never arrived (both should be 0). What the bench
//! measures beyond these figures is the daemon's.
//!
//! CPU time is the thread's own clock (`clock_gettime(CLOCK_THREAD_CPUTIME_ID)`, ns).
//!
//! ```sh
//! cargo build --release -p dockd --example transport_floor
//! target/release/examples/transport_floor --transport unix --subscribers 1000
//! target/release/examples/transport_floor --transport multicast --reader epoll --subscribers 100
//! ```

use std::io::{ErrorKind, Write};
use std::net::{Ipv4Addr, Shutdown, SocketAddrV4, TcpListener, UdpSocket};
use std::os::unix::net::UnixStream;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError, mpsc};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use tokio::io::{AsyncBufReadExt, AsyncRead};

/// The send buffer the daemon sets on accepted API sockets (`server::CLIENT_SEND_BUFFER`).
const SEND_BUFFER: u32 = 16 * 1024;
/// How every line starts; the scan index follows, in [`DIGITS`] decimal digits.
const PREFIX: &[u8] = b"{\"scan\":";
/// Digits of the scan index in a line.
const DIGITS: usize = 10;
/// What follows the index, before the padding.
const PAD: &[u8] = b",\"pad\":\"";
/// How every line ends.
const END: &[u8] = b"\"}\n";
/// The shortest line: prefix, index, padding key and end.
const MIN_BYTES: usize = PREFIX.len() + DIGITS + PAD.len() + END.len();
/// Most subscribers.
const MAX_SUBSCRIBERS: usize = 10_000;
/// Most scans.
const MAX_SCANS: usize = 1_000_000;
/// Most lines kept (subscribers × scans; 24 bytes each).
const MAX_LINES: usize = 20_000_000;
/// The main thread's sleep between two looks at the reader's line count.
const POLL: Duration = Duration::from_micros(500);
/// How long a scan's lines may make no progress before the run gives up.
const STALL: Duration = Duration::from_secs(2);
/// Most looks at the line count for one scan (bounds the wait even if lines trickle in).
const MAX_POLLS: usize = 20_000;
/// How long the reader thread may take to set up its runtime and sockets.
const READY_TIMEOUT: Duration = Duration::from_secs(10);
/// How long the reader's tasks may take to see end of file once the sockets are shut down.
const STOP_TIMEOUT: Duration = Duration::from_secs(5);

/// The floor that loopback transport and a one-thread reader put under the latency bench.
#[derive(Parser, Debug)]
#[command(name = "transport_floor")]
struct Args {
    /// Loopback transport between publisher and subscribers.
    #[arg(long, value_enum, default_value_t = Transport::Tcp)]
    transport: Transport,
    /// Connected subscribers, all read by one thread.
    #[arg(long, default_value_t = 100)]
    subscribers: usize,
    /// Scans (lines written to every subscriber).
    #[arg(long, default_value_t = 1000)]
    scans: usize,
    /// Bytes per line, the final newline included.
    #[arg(long, default_value_t = 600)]
    bytes: usize,
    /// Time between two scans, in µs (default: the microScan3's 33 Hz).
    #[arg(long, default_value_t = 30_303)]
    period_us: u64,
    /// How the reader thread reads the subscribers.
    #[arg(long, value_enum, default_value_t = ReaderKind::Tokio)]
    reader: ReaderKind,
}

/// How the one reader thread reads.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ReaderKind {
    /// As the bench's `poll` rounds: a current-thread tokio runtime, a task per subscriber
    /// on `read_until` (edge-triggered: every line costs a second read that finds nothing).
    Tokio,
    /// One level-triggered `epoll` set: one `read` per readiness, into a buffer per
    /// subscriber.
    Epoll,
}

/// A loopback transport.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Transport {
    /// TCP on 127.0.0.1, as the daemon's API.
    Tcp,
    /// Unix stream socket pairs.
    Unix,
    /// One UDP datagram per scan to a multicast group on 127.0.0.1 that every subscriber's
    /// socket has joined (the `[feed]` transport).
    Multicast,
}

/// The publisher's end of a pair: non-blocking.
#[derive(Debug)]
enum Server {
    /// An accepted TCP connection.
    Tcp(std::net::TcpStream),
    /// One end of a Unix socket pair.
    Unix(UnixStream),
    /// The sending socket and the group; one server stands for all subscribers.
    Multicast(UdpSocket, SocketAddrV4),
}

impl Server {
    /// One `write` of `line`: how much of it the socket took.
    fn write(&mut self, line: &[u8]) -> std::io::Result<usize> {
        match self {
            Server::Tcp(s) => s.write(line),
            Server::Unix(s) => s.write(line),
            Server::Multicast(s, group) => s.send_to(line, *group),
        }
    }

    /// Ends the stream (the subscriber reads end of file; a multicast subscriber an empty
    /// datagram).
    fn shutdown(&self) -> std::io::Result<()> {
        match self {
            Server::Tcp(s) => s.shutdown(Shutdown::Write),
            Server::Unix(s) => s.shutdown(Shutdown::Write),
            Server::Multicast(s, group) => s.send_to(&[], *group).map(drop),
        }
    }
}

/// A subscriber's end of a pair, handed to the reader thread (blocking until it is there).
#[derive(Debug)]
enum Client {
    /// The connecting side of a TCP connection.
    Tcp(std::net::TcpStream),
    /// The other end of a Unix socket pair.
    Unix(UnixStream),
    /// A socket bound to the group's port that has joined the group on 127.0.0.1.
    Multicast(UdpSocket),
}

/// The calling thread's CPU time so far (ns).
fn thread_cpu_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// The reader thread and what it records.
#[derive(Debug)]
struct Reader {
    /// What it has read.
    lines: Lines,
    /// Tells the thread that the sockets have been shut down (so is dropping it).
    stop: tokio::sync::oneshot::Sender<()>,
    /// The thread; it returns once every subscriber has read end of file.
    thread: JoinHandle<anyhow::Result<ReaderReport>>,
}

/// The lines the reader has read, shared by its subscribers' tasks and the main thread.
#[derive(Clone, Debug)]
struct Lines {
    /// Every complete line: its scan index and when its subscriber had read it.
    records: Arc<Mutex<Vec<(u32, Instant)>>>,
    /// Lines recorded so far.
    count: Arc<AtomicUsize>,
}

impl Lines {
    /// Records `line`, read by a subscriber `at`, if it is a complete line of a scan.
    fn record(&self, line: &[u8], at: Instant) {
        if let Some(k) = scan_of(line) {
            self.records
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push((k, at));
            self.count.fetch_add(1, Ordering::Release);
        }
    }
}

/// What the reader thread hands back when it stops.
#[derive(Debug)]
struct ReaderReport {
    /// Its CPU time from the moment all subscribers were being read to the end (ns).
    cpu_ns: u64,
    /// Tasks that had not seen end of file in time and were aborted.
    aborted: usize,
}

/// What the publisher did.
#[derive(Debug)]
struct Published {
    /// Per scan: the instant just before the walk.
    t0: Vec<Instant>,
    /// Per scan: the walk's CPU time (ns).
    cpu_ns: Vec<u64>,
    /// Writes attempted, over all scans.
    attempted: usize,
    /// Lines written whole, over all scans.
    sent: usize,
    /// Writes that did not take the whole line.
    short: usize,
    /// The scan whose lines stopped arriving, if any (the run ends there).
    stalled: Option<usize>,
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    anyhow::ensure!(
        (1..=MAX_SUBSCRIBERS).contains(&args.subscribers),
        "--subscribers must be 1 to {MAX_SUBSCRIBERS}"
    );
    anyhow::ensure!(
        (1..=MAX_SCANS).contains(&args.scans),
        "--scans must be 1 to {MAX_SCANS}"
    );
    anyhow::ensure!(
        args.subscribers * args.scans <= MAX_LINES,
        "--subscribers × --scans must be at most {MAX_LINES}"
    );
    anyhow::ensure!(
        args.bytes >= MIN_BYTES,
        "--bytes must be at least {MIN_BYTES}"
    );
    anyhow::ensure!(args.period_us > 0, "--period-us must be positive");
    let (mut servers, clients) = connect(args.transport, args.subscribers)?;
    let reader = spawn_reader(clients, args.reader, args.subscribers * args.scans)?;
    let published = publish(&mut servers, &args, &reader.lines.count)?;
    for s in &servers {
        s.shutdown().context("shut down a subscriber's socket")?;
    }
    let _ = reader.stop.send(());
    let report = match reader.thread.join() {
        Ok(r) => r?,
        Err(_) => anyhow::bail!("the reader thread panicked"),
    };
    let records = std::mem::take(
        &mut *reader
            .lines
            .records
            .lock()
            .unwrap_or_else(PoisonError::into_inner),
    );
    drop(servers);
    print_summary(&args, &published, &report, &records);
    Ok(())
}

/// `n` connected pairs over `transport`: the publisher's ends and the subscribers' ends.
fn connect(transport: Transport, n: usize) -> anyhow::Result<(Vec<Server>, Vec<Client>)> {
    let mut servers = Vec::with_capacity(n);
    let mut clients = Vec::with_capacity(n);
    match transport {
        Transport::Tcp => {
            let listener = TcpListener::bind("127.0.0.1:0").context("listen on 127.0.0.1")?;
            let addr = listener.local_addr().context("listener address")?;
            for i in 0..n {
                let c = std::net::TcpStream::connect(addr)
                    .with_context(|| format!("connect subscriber {i} to {addr}"))?;
                // The connection is complete, so it waits in the backlog: accept returns at once.
                let (s, _) = listener.accept().context("accept a subscriber")?;
                s.set_nonblocking(true).context("non-blocking socket")?;
                s.set_nodelay(true).context("TCP_NODELAY")?;
                // As the daemon's `limit_send_buffer`: the option belongs to the socket, so it
                // is set through a duplicate descriptor.
                tokio::net::TcpSocket::from_std_stream(s.try_clone().context("dup socket")?)
                    .set_send_buffer_size(SEND_BUFFER)
                    .context("SO_SNDBUF")?;
                servers.push(Server::Tcp(s));
                clients.push(Client::Tcp(c));
            }
        }
        Transport::Multicast => {
            let group = SocketAddrV4::new(GROUP, multicast_port()?);
            for i in 0..n {
                clients.push(Client::Multicast(
                    join(group).with_context(|| format!("subscriber {i} joins {group}"))?,
                ));
            }
            let s = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).context("bind the sender")?;
            rustix::net::sockopt::set_ip_multicast_if(&s, &Ipv4Addr::LOCALHOST)
                .context("IP_MULTICAST_IF")?;
            rustix::net::sockopt::set_ip_multicast_ttl(&s, 0).context("IP_MULTICAST_TTL")?;
            s.set_nonblocking(true).context("non-blocking socket")?;
            servers.push(Server::Multicast(s, group));
        }
        Transport::Unix => {
            for _ in 0..n {
                let (s, c) = UnixStream::pair().context("Unix socket pair")?;
                s.set_nonblocking(true).context("non-blocking socket")?;
                servers.push(Server::Unix(s));
                clients.push(Client::Unix(c));
            }
        }
    }
    Ok((servers, clients))
}

/// The multicast group of the `multicast` transport.
const GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 76, 1);

/// A UDP port free on 127.0.0.1 right now, for the group.
fn multicast_port() -> anyhow::Result<u16> {
    let s = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).context("find a free port")?;
    Ok(s.local_addr().context("free port")?.port())
}

/// A socket bound to `group`'s address and port (shared with the other subscribers) that has
/// joined the group on 127.0.0.1, with a receive buffer for a few lines.
fn join(group: SocketAddrV4) -> anyhow::Result<UdpSocket> {
    use rustix::net::{AddressFamily, SocketType, sockopt};
    let fd = rustix::net::socket(AddressFamily::INET, SocketType::DGRAM, None)?;
    sockopt::set_socket_reuseaddr(&fd, true)?;
    rustix::net::bind(&fd, &std::net::SocketAddr::V4(group))?;
    sockopt::set_ip_add_membership(&fd, group.ip(), &Ipv4Addr::LOCALHOST)?;
    Ok(UdpSocket::from(fd))
}

/// Starts the reader thread on `clients` (room for `capacity` lines); returns once it reads
/// them all.
fn spawn_reader(clients: Vec<Client>, kind: ReaderKind, capacity: usize) -> anyhow::Result<Reader> {
    let lines = Lines {
        records: Arc::new(Mutex::new(Vec::with_capacity(capacity))),
        count: Arc::new(AtomicUsize::new(0)),
    };
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let thread = std::thread::Builder::new()
        .name("reader".into())
        .spawn({
            let lines = lines.clone();
            move || match kind {
                ReaderKind::Tokio => read_all(clients, lines, ready_tx, stop_rx),
                ReaderKind::Epoll => read_epoll(clients, lines, ready_tx, stop_rx),
            }
        })
        .context("spawn the reader thread")?;
    match ready_rx.recv_timeout(READY_TIMEOUT) {
        Ok(()) => Ok(Reader {
            lines,
            stop,
            thread,
        }),
        Err(mpsc::RecvTimeoutError::Disconnected) => Err(match thread.join() {
            Ok(Err(e)) => e.context("reader thread"),
            Ok(Ok(_)) => anyhow::anyhow!("the reader thread stopped before it was ready"),
            Err(_) => anyhow::anyhow!("the reader thread panicked"),
        }),
        Err(mpsc::RecvTimeoutError::Timeout) => {
            anyhow::bail!("the reader thread not ready after {READY_TIMEOUT:?}")
        }
    }
}

/// The reader thread: a current-thread runtime with one task per subscriber, as the bench's
/// `subscribe_poll`; tells `ready` once all are being read and, once told to `stop`, returns
/// when all have read end of file (or aborts them after [`STOP_TIMEOUT`]).
fn read_all(
    clients: Vec<Client>,
    lines: Lines,
    ready: mpsc::Sender<()>,
    stop: tokio::sync::oneshot::Receiver<()>,
) -> anyhow::Result<ReaderReport> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("reader runtime")?;
    rt.block_on(async move {
        let mut tasks = tokio::task::JoinSet::new();
        for c in clients {
            let lines = lines.clone();
            match c {
                Client::Tcp(s) => {
                    s.set_nonblocking(true).context("non-blocking socket")?;
                    let s = tokio::net::TcpStream::from_std(s).context("register socket")?;
                    s.set_nodelay(true).context("TCP_NODELAY")?;
                    tasks.spawn(follow(s, lines));
                }
                Client::Unix(s) => {
                    s.set_nonblocking(true).context("non-blocking socket")?;
                    let s = tokio::net::UnixStream::from_std(s).context("register socket")?;
                    tasks.spawn(follow(s, lines));
                }
                Client::Multicast(s) => {
                    s.set_nonblocking(true).context("non-blocking socket")?;
                    let s = tokio::net::UdpSocket::from_std(s).context("register socket")?;
                    tasks.spawn(follow_datagrams(s, lines));
                }
            }
        }
        let cpu0 = thread_cpu_ns();
        let _ = ready.send(());
        // Sent, or dropped, once the publisher's side is shut down (or gone).
        let _ = stop.await;
        let drained = tokio::time::timeout(STOP_TIMEOUT, async {
            while tasks.join_next().await.is_some() {}
        })
        .await
        .is_ok();
        let aborted = if drained { 0 } else { tasks.len() };
        tasks.abort_all();
        while tasks.join_next().await.is_some() {}
        let cpu_ns = thread_cpu_ns().saturating_sub(cpu0);
        Ok(ReaderReport { cpu_ns, aborted })
    })
}

/// The `epoll` reader: all subscribers in one level-triggered set, one `read` (or `recv`) per
/// readiness; a stream's bytes collect in its own buffer until a newline, a datagram is a line.
/// Tells `ready` once all are registered; returns when every subscriber has read end of file
/// (an empty datagram), or [`STOP_TIMEOUT`] after `stop`.
fn read_epoll(
    clients: Vec<Client>,
    lines: Lines,
    ready: mpsc::Sender<()>,
    mut stop: tokio::sync::oneshot::Receiver<()>,
) -> anyhow::Result<ReaderReport> {
    use rustix::event::epoll;
    let ep = epoll::create(epoll::CreateFlags::CLOEXEC).context("epoll_create")?;
    let fds: Vec<std::os::fd::OwnedFd> = clients
        .into_iter()
        .map(|c| match c {
            Client::Tcp(s) => s.into(),
            Client::Unix(s) => s.into(),
            Client::Multicast(s) => s.into(),
        })
        .collect();
    for (i, fd) in fds.iter().enumerate() {
        epoll::add(
            &ep,
            fd,
            epoll::EventData::new_u64(i as u64),
            epoll::EventFlags::IN,
        )
        .context("epoll_ctl")?;
    }
    let mut pending: Vec<Vec<u8>> = vec![Vec::new(); fds.len()];
    let mut open = fds.len();
    let mut buf = vec![0u8; 65_536];
    let mut events = Vec::with_capacity(fds.len().min(1024));
    let tick = rustix::time::Timespec {
        tv_sec: 0,
        tv_nsec: 100_000_000,
    };
    let cpu0 = thread_cpu_ns();
    let _ = ready.send(());
    let mut stopped_at = None::<Instant>;
    while open > 0 && stopped_at.is_none_or(|t| t.elapsed() < STOP_TIMEOUT) {
        if stopped_at.is_none()
            && !matches!(
                stop.try_recv(),
                Err(tokio::sync::oneshot::error::TryRecvError::Empty)
            )
        {
            stopped_at = Some(Instant::now());
        }
        events.clear();
        epoll::wait(
            &ep,
            rustix::buffer::spare_capacity(&mut events),
            Some(&tick),
        )
        .context("epoll_wait")?;
        for e in &events {
            let i = e.data.u64() as usize;
            let n = rustix::io::read(&fds[i], &mut buf[..]).unwrap_or(0);
            let at = Instant::now();
            if n == 0 {
                epoll::delete(&ep, &fds[i]).context("epoll_ctl delete")?;
                open -= 1;
                continue;
            }
            let bytes = &mut pending[i];
            bytes.extend_from_slice(&buf[..n]);
            while let Some(end) = bytes.iter().position(|&b| b == b'\n') {
                lines.record(&bytes[..=end], at);
                bytes.drain(..=end);
            }
        }
    }
    Ok(ReaderReport {
        cpu_ns: thread_cpu_ns().saturating_sub(cpu0),
        aborted: open,
    })
}

/// One subscriber: reads lines as the bench's `subscribe_poll` does, the time taken right
/// after each, until end of file or an error.
async fn follow<S: AsyncRead + Unpin>(s: S, lines: Lines) {
    let mut r = tokio::io::BufReader::new(s);
    let mut line = Vec::new();
    loop {
        line.clear();
        if !matches!(r.read_until(b'\n', &mut line).await, Ok(n) if n > 0) {
            return;
        }
        lines.record(&line, Instant::now());
    }
}

/// One multicast subscriber: one datagram per line, until an empty one or an error.
async fn follow_datagrams(s: tokio::net::UdpSocket, lines: Lines) {
    let mut buf = vec![0u8; 65_536];
    loop {
        let n = match s.recv(&mut buf).await {
            Ok(n) if n > 0 => n,
            _ => return,
        };
        lines.record(&buf[..n], Instant::now());
    }
}

/// The scan index of a complete line; `None` for anything else.
fn scan_of(line: &[u8]) -> Option<u32> {
    if !line.ends_with(b"\n") {
        return None;
    }
    let digits = line.strip_prefix(PREFIX)?.get(..DIGITS)?;
    digits.iter().try_fold(0u32, |k, &d| {
        d.is_ascii_digit()
            .then(|| k.checked_mul(10)?.checked_add(u32::from(d - b'0')))
            .flatten()
    })
}

/// A line of `bytes` bytes for scan 0 ([`stamp`] sets the index).
fn template(bytes: usize) -> Vec<u8> {
    let mut line = Vec::with_capacity(bytes);
    line.extend_from_slice(PREFIX);
    line.resize(PREFIX.len() + DIGITS, b'0');
    line.extend_from_slice(PAD);
    line.resize(bytes - END.len(), b'x');
    line.extend_from_slice(END);
    line
}

/// Writes scan index `k` into `line`.
fn stamp(line: &mut [u8], k: usize) -> anyhow::Result<()> {
    let mut at = &mut line[PREFIX.len()..PREFIX.len() + DIGITS];
    write!(at, "{k:0width$}", width = DIGITS).context("scan index too long")?;
    anyhow::ensure!(at.is_empty(), "scan index too short");
    Ok(())
}

/// The scans: each period, one write of the scan's line to every subscriber, then a wait for
/// all of them to have read it.
fn publish(servers: &mut [Server], args: &Args, count: &AtomicUsize) -> anyhow::Result<Published> {
    let period = Duration::from_micros(args.period_us);
    let mut line = template(args.bytes);
    // A subscriber that got part of a line has a broken stream: it gets no more.
    let mut whole = vec![true; servers.len()];
    let mut out = Published {
        t0: Vec::with_capacity(args.scans),
        cpu_ns: Vec::with_capacity(args.scans),
        attempted: 0,
        sent: 0,
        short: 0,
        stalled: None,
    };
    // Lines one whole write delivers: a multicast datagram reaches every subscriber.
    let fan = match args.transport {
        Transport::Multicast => args.subscribers,
        Transport::Tcp | Transport::Unix => 1,
    };
    let mut next = Instant::now();
    for k in 0..args.scans {
        next += period;
        if let Some(wait) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        stamp(&mut line, k)?;
        let cpu0 = thread_cpu_ns();
        let t0 = Instant::now();
        for (s, ok) in servers.iter_mut().zip(whole.iter_mut()) {
            if !*ok {
                continue;
            }
            out.attempted += 1;
            match s.write(&line) {
                Ok(n) if n == line.len() => out.sent += fan,
                Ok(_) => {
                    out.short += 1;
                    *ok = false;
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => out.short += 1,
                Err(e) => return Err(e).with_context(|| format!("write scan {k}")),
            }
        }
        let cpu1 = thread_cpu_ns();
        out.t0.push(t0);
        out.cpu_ns.push(cpu1.saturating_sub(cpu0));
        if !wait_for(count, out.sent) {
            out.stalled = Some(k);
            break;
        }
    }
    Ok(out)
}

/// Waits until `count` reaches `expected`, looking every [`POLL`]; false if it made no
/// progress for [`STALL`] (or after [`MAX_POLLS`] looks).
fn wait_for(count: &AtomicUsize, expected: usize) -> bool {
    let mut seen = count.load(Ordering::Acquire);
    let mut since = Instant::now();
    for _ in 0..MAX_POLLS {
        if seen >= expected {
            return true;
        }
        std::thread::sleep(POLL);
        let now = count.load(Ordering::Acquire);
        if now != seen {
            seen = now;
            since = Instant::now();
        } else if since.elapsed() > STALL {
            return false;
        }
    }
    count.load(Ordering::Acquire) >= expected
}

/// The `q` quantile of sorted durations, in ms (NaN if there are none).
fn ms(sorted: &[Duration], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)].as_secs_f64() * 1e3
}

/// Prints the run's one line (then, on stderr, how the run ended).
fn print_summary(args: &Args, p: &Published, reader: &ReaderReport, records: &[(u32, Instant)]) {
    let scans = p.t0.len();
    let mut all = Vec::with_capacity(records.len());
    let mut slowest = vec![None::<Duration>; scans];
    let mut fastest = vec![None::<Duration>; scans];
    for &(k, at) in records {
        let Some(t0) = p.t0.get(k as usize) else {
            continue;
        };
        let d = at.saturating_duration_since(*t0);
        all.push(d);
        let (s, f) = (&mut slowest[k as usize], &mut fastest[k as usize]);
        *s = Some(s.map_or(d, |s| s.max(d)));
        *f = Some(f.map_or(d, |f| f.min(d)));
    }
    all.sort_unstable();
    let mut slowest: Vec<Duration> = slowest.into_iter().flatten().collect();
    let mut fastest: Vec<Duration> = fastest.into_iter().flatten().collect();
    slowest.sort_unstable();
    fastest.sort_unstable();
    let walk_ns = p.cpu_ns.iter().sum::<u64>() as f64 / scans.max(1) as f64;
    let per_write = walk_ns * scans as f64 / p.attempted.max(1) as f64;
    let missing = p.sent.saturating_sub(all.len());
    println!(
        "transport_floor: {}, {} subscribers, {scans} scans of {} B every {} us: publisher CPU \
         {:.2} us per write ({:.1} us per scan); client latency p50 {:.3} ms p99 {:.3} ms max \
         {:.3} ms; slowest subscriber per scan p50 {:.3} ms p99 {:.3} ms; fastest per scan p50 \
         {:.3} ms; reader CPU {:.2} us per line; {} short writes, {missing} missing",
        match args.transport {
            Transport::Tcp => "tcp",
            Transport::Unix => "unix",
            Transport::Multicast => "multicast",
        },
        args.subscribers,
        args.bytes,
        args.period_us,
        per_write * 1e-3,
        walk_ns * 1e-3,
        ms(&all, 0.5),
        ms(&all, 0.99),
        ms(&all, 1.0),
        ms(&slowest, 0.5),
        ms(&slowest, 0.99),
        ms(&fastest, 0.5),
        reader.cpu_ns as f64 * 1e-3 / all.len().max(1) as f64,
        p.short,
    );
    eprintln!(
        "  (reader tasks aborted at the end: {}{})",
        reader.aborted,
        p.stalled
            .map(|k| format!("; lines stopped arriving at scan {k}, run cut short"))
            .unwrap_or_default()
    );
}
