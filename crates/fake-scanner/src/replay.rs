//! Sending recorded datagrams with their recorded timing.
//!
//! The schedule is absolute: datagram i goes out at `start + (t_i − t_0) / speed`, so a late
//! wake-up never shifts the datagrams after it (no drift over long captures).

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::time::Duration;

use std::net::UdpSocket;
use std::time::Instant;

use crate::Datagram;
use crate::faults::{FaultConfig, FaultCounts, FaultInjector};

/// Pause between the end of one loop and the start of the next (one scan cycle).
pub const LOOP_GAP: Duration = Duration::from_millis(30);
/// Most distinct sources a replay opens sockets for (one local socket per recorded source).
pub const MAX_SOURCES: usize = 64;
/// Most loops a replay may run.
pub const MAX_LOOPS: u32 = 1_000_000;

/// How fast to replay.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Speed {
    /// Recorded timing divided by this factor (1.0 = real time).
    Factor(f64),
    /// As fast as the socket takes them.
    Max,
}

/// Where each recorded datagram goes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Targets {
    /// By recorded source address (checked first).
    pub by_source: BTreeMap<Ipv4Addr, SocketAddr>,
    /// By recorded destination port.
    pub by_port: BTreeMap<u16, SocketAddr>,
    /// Everything else; `None` skips unmapped datagrams (counted).
    pub default: Option<SocketAddr>,
}

impl Targets {
    /// The target of a datagram.
    pub fn route(&self, src: SocketAddrV4, dst: SocketAddrV4) -> Option<SocketAddr> {
        self.by_source
            .get(src.ip())
            .or_else(|| self.by_port.get(&dst.port()))
            .copied()
            .or(self.default)
    }

    fn all(&self) -> impl Iterator<Item = SocketAddr> + '_ {
        self.by_source
            .values()
            .chain(self.by_port.values())
            .chain(self.default.iter())
            .copied()
    }
}

/// Options of one replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Timing.
    pub speed: Speed,
    /// Number of passes over the capture (at least 1).
    pub loops: u32,
    /// Where datagrams go.
    pub targets: Targets,
    /// Faults to inject while sending.
    pub faults: FaultConfig,
    /// Seed of the fault injector.
    pub seed: u64,
}

/// What a replay did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReplayStats {
    /// Datagrams sent.
    pub sent: u64,
    /// Datagrams with no target (no `--to`, no matching `--map`).
    pub unmapped: u64,
    /// Datagrams the socket refused (e.g. nobody listening: ICMP port unreachable).
    pub send_errors: u64,
    /// Largest lateness of a send against its schedule.
    pub max_late: Duration,
    /// Faults injected, when enabled.
    pub faults: Option<FaultCounts>,
}

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// This build only sends to loopback (a rule of the workplace it was made in).
    #[error("target {0} is not a loopback address; fake-scanner only sends to 127.0.0.0/8 or ::1")]
    NotLoopback(SocketAddr),
    /// No target at all.
    #[error("no target: give --to HOST:PORT or --map")]
    NoTarget,
    /// Bad options.
    #[error("{0}")]
    Options(String),
    /// A socket could not be opened.
    #[error("cannot open a UDP socket: {0}")]
    Socket(std::io::Error),
    /// The capture has more distinct sources than [`MAX_SOURCES`].
    #[error("capture has more than {MAX_SOURCES} distinct source addresses")]
    TooManySources,
}

/// Checks that every target is loopback.
pub fn check_targets(t: &Targets) -> Result<(), ReplayError> {
    let mut any = false;
    for a in t.all() {
        any = true;
        if !a.ip().is_loopback() {
            return Err(ReplayError::NotLoopback(a));
        }
    }
    if any {
        Ok(())
    } else {
        Err(ReplayError::NoTarget)
    }
}

/// Replays `datagrams` (in the order given, times as recorded) to their targets.
///
/// The sending runs on a blocking thread of the tokio runtime: `std::thread::sleep` wakes
/// within ~0.1 ms, where tokio's millisecond timer (or spinning, which a loaded machine
/// preempts for whole time slices) would miss the 1 ms budget. Needs the feature `net`.
#[cfg(feature = "net")]
pub async fn replay(
    datagrams: &[Datagram],
    opts: &ReplayOptions,
) -> Result<ReplayStats, ReplayError> {
    let (d, o) = (datagrams.to_vec(), opts.clone());
    match tokio::task::spawn_blocking(move || replay_blocking(&d, &o)).await {
        Ok(r) => r,
        Err(e) => Err(ReplayError::Options(format!("replay thread failed: {e}"))),
    }
}

/// [`replay`] without a runtime: blocks the calling thread until everything is sent.
pub fn replay_blocking(
    datagrams: &[Datagram],
    opts: &ReplayOptions,
) -> Result<ReplayStats, ReplayError> {
    check_targets(&opts.targets)?;
    if opts.loops == 0 || opts.loops > MAX_LOOPS {
        return Err(ReplayError::Options(format!(
            "--loop {}: need 1..={MAX_LOOPS}",
            opts.loops
        )));
    }
    if let Speed::Factor(f) = opts.speed
        && !(f > 0.0 && f.is_finite())
    {
        return Err(ReplayError::Options(format!(
            "--speed {f}: need a number > 0"
        )));
    }
    opts.faults.validate().map_err(ReplayError::Options)?;

    // One local socket per recorded source, so a receiver can tell the sources apart.
    let mut sockets: BTreeMap<SocketAddrV4, UdpSocket> = BTreeMap::new();
    let mut sources: Vec<SocketAddrV4> = datagrams.iter().map(|d| d.src).collect();
    if opts.faults.garbage > 0.0 {
        sources.push(opts.faults.garbage_src);
    }
    sources.sort();
    sources.dedup();
    if sources.len() > MAX_SOURCES {
        return Err(ReplayError::TooManySources);
    }
    for s in sources {
        let sock = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).map_err(ReplayError::Socket)?;
        sockets.insert(s, sock);
    }

    let mut stats = ReplayStats::default();
    let Some(first) = datagrams.first() else {
        return Ok(stats);
    };
    let t0 = first.time;
    let span = datagrams.iter().map(|d| d.time).max().unwrap_or(t0) - t0;
    let mut injector = opts
        .faults
        .any()
        .then(|| FaultInjector::new(opts.faults.clone(), opts.seed));
    let start = Instant::now();
    let mut batch = Vec::new();
    for l in 0..opts.loops {
        let loop_offset = (span + LOOP_GAP) * l;
        for d in datagrams {
            // Relative schedule time; clamp times that go backwards in the capture.
            let at = loop_offset + d.time.saturating_sub(t0);
            // Only the injector needs its own copy of the datagram; otherwise send the
            // recorded one as it is.
            let Some(inj) = injector.as_mut() else {
                send_one(d, at, start, opts, &sockets, &mut stats);
                continue;
            };
            inj.push(
                Datagram {
                    time: at,
                    ..d.clone()
                },
                &mut batch,
            );
            for out in batch.drain(..) {
                send_one(&out, out.time, start, opts, &sockets, &mut stats);
            }
        }
    }
    if let Some(inj) = injector {
        let mut rest = Vec::new();
        let counts = inj.finish(&mut rest);
        for out in rest {
            send_one(&out, out.time, start, opts, &sockets, &mut stats);
        }
        stats.faults = Some(counts);
    }
    Ok(stats)
}

/// Sleeps until `target` (absolute, so lateness never accumulates).
pub fn sleep_until(target: Instant) {
    let now = Instant::now();
    if target > now {
        std::thread::sleep(target - now);
    }
}

/// Sends `d` at `at` after `start` (its schedule time, which may differ from the recorded one).
fn send_one(
    d: &Datagram,
    at: Duration,
    start: Instant,
    opts: &ReplayOptions,
    sockets: &BTreeMap<SocketAddrV4, UdpSocket>,
    stats: &mut ReplayStats,
) {
    let Some(to) = opts.targets.route(d.src, d.dst) else {
        stats.unmapped += 1;
        return;
    };
    if let Speed::Factor(f) = opts.speed {
        let target = start + at.div_f64(f);
        sleep_until(target);
        stats.max_late = stats
            .max_late
            .max(Instant::now().saturating_duration_since(target));
    }
    let Some(sock) = sockets.get(&d.src) else {
        stats.unmapped += 1;
        return;
    };
    match sock.send_to(&d.payload, to) {
        Ok(_) => stats.sent += 1,
        Err(e) => {
            stats.send_errors += 1;
            tracing::debug!(cause = %e, %to, "send failed");
        }
    }
}

/// Most datagrams read from one capture (about 2 GB of scanner data; a day at 34 Hz is less).
pub const MAX_CAPTURE_DATAGRAMS: usize = 2_000_000;

/// Why a capture could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The capture crate could not read the file.
    #[error("{}: {error}", path.display())]
    Capture {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong, with the record number (said in this message, so not a `source`).
        error: capture::CaptureError,
    },
    /// More than [`MAX_CAPTURE_DATAGRAMS`] UDP datagrams.
    #[error("{path}: more than {MAX_CAPTURE_DATAGRAMS} UDP datagrams")]
    TooLarge {
        /// The file.
        path: std::path::PathBuf,
    },
}

/// The UDP datagrams of a pcap/pcapng file, in file order, and how many frames were skipped
/// (not IPv4/UDP, fragments, cut short).
pub fn load_capture(path: &std::path::Path) -> Result<(Vec<Datagram>, u64), LoadError> {
    let err = |error| LoadError::Capture {
        path: path.to_owned(),
        error,
    };
    let mut reader = capture::CaptureReader::open(path).map_err(err)?;
    let mut out = Vec::new();
    while let Some(d) = reader.next_datagram() {
        let d = d.map_err(err)?;
        if out.len() == MAX_CAPTURE_DATAGRAMS {
            return Err(LoadError::TooLarge {
                path: path.to_owned(),
            });
        }
        out.push(Datagram {
            time: d.timestamp,
            src: d.src,
            dst: d.dst,
            payload: d.payload,
        });
    }
    Ok((out, reader.skipped().total()))
}
