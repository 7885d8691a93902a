//! Sending recorded datagrams with their recorded timing.
//!
//! The schedule is absolute: datagram i goes out at `start + (t_i − t_0) / speed`, so a late
//! wake-up never shifts the datagrams after it (no drift over long captures).

use std::collections::BTreeMap;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::time::Duration;

use std::net::UdpSocket;
use std::time::Instant;

use sick_proto::datagram;
use sick_proto::wire::data_header;

use crate::Datagram;
use crate::faults::{FaultConfig, FaultCounts, FaultInjector};

/// Pause between the end of one loop and the start of the next (one scan cycle).
pub const LOOP_GAP: Duration = Duration::from_millis(30);
/// Most distinct sources a replay opens sockets for (one local socket per recorded source).
pub const MAX_SOURCES: usize = 64;
/// Most loops a counted replay may run.
pub const MAX_LOOPS: u32 = 1_000_000;
/// [`ReplayOptions::loops`] that replays until the process is stopped (Ctrl-C, SIGTERM: the
/// replay installs no handler, so either ends it at once). The loop counter runs to
/// `u32::MAX`: at one 30 ms scan a loop at the least, over four years.
pub const FOREVER: u32 = 0;

/// How a looped capture goes on in its later loops: as a device that keeps running, not as a
/// recording played again. Loop `l` shifts every scan's identification, sequence and scan
/// number by `l` times the capture's span of them and its data-header time by the loop's
/// offset in the schedule, so that a receiver sees numbers and a device clock that only go
/// forward (dockd's source lock refuses scans whose numbers or time jump back as a replay,
/// and its clock filter re-locks on a jumping device clock).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Continuation {
    /// Distinct identifications a loop spans (max − min + 1).
    identifications: u32,
    /// Scan (and sequence) numbers a loop spans.
    numbers: u32,
}

impl Continuation {
    /// The spans of `datagrams` (a capture of one or more scanners).
    pub fn of(datagrams: &[Datagram]) -> Continuation {
        let span = |v: &mut dyn Iterator<Item = u32>| {
            let (lo, hi) = v.fold((u32::MAX, 0), |(lo, hi), x| (lo.min(x), hi.max(x)));
            if lo > hi { 0 } else { hi - lo + 1 }
        };
        let ids = &mut datagrams
            .iter()
            .filter_map(|d| field_u32(&d.payload, IDENTIFICATION));
        let numbers = &mut datagrams
            .iter()
            .filter(|d| first_fragment(&d.payload))
            .filter_map(|d| header_u32(&d.payload, data_header::field::SCAN_NUMBER));
        Continuation {
            identifications: span(ids),
            numbers: span(numbers),
        }
    }

    /// `d` as loop `l` sends it, `offset` after the first loop.
    pub fn apply(&self, d: &Datagram, l: u32, offset: Duration) -> Datagram {
        let mut out = d.clone();
        let p = &mut out.payload;
        add_u32(p, IDENTIFICATION, self.identifications.wrapping_mul(l));
        if first_fragment(p) {
            let shift = self.numbers.wrapping_mul(l);
            let at = |f: usize| datagram::HEADER_LEN + f;
            add_u32(p, at(data_header::field::SEQUENCE), shift);
            add_u32(p, at(data_header::field::SCAN_NUMBER), shift);
            let (days_at, ms_at) = (
                at(data_header::field::DATE_DAYS),
                at(data_header::field::TIME_MS),
            );
            if let (Some(days), Some(ms)) = (p.get(days_at..days_at + 2), field_u32(p, ms_at)) {
                let days = u16::from_le_bytes([days[0], days[1]]);
                let unix = sick_proto::stamp_to_unix_ms(days, ms)
                    .saturating_add(u64::try_from(offset.as_millis()).unwrap_or(u64::MAX));
                let (days, ms) = sick_proto::unix_ms_to_stamp(unix);
                p[days_at..days_at + 2].copy_from_slice(&days.to_le_bytes());
                p[ms_at..ms_at + 4].copy_from_slice(&ms.to_le_bytes());
            }
        }
        out
    }
}

/// Where the identification is in a datagram (sick-protocol.md §1).
const IDENTIFICATION: usize = 12;

fn field_u32(p: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(p.get(at..at + 4)?.try_into().ok()?))
}

fn header_u32(p: &[u8], field: usize) -> Option<u32> {
    field_u32(p, datagram::HEADER_LEN + field)
}

fn add_u32(p: &mut [u8], at: usize, by: u32) {
    if let Some(v) = field_u32(p, at) {
        p[at..at + 4].copy_from_slice(&v.wrapping_add(by).to_le_bytes());
    }
}

/// Whether the datagram is a scan's first fragment (offset 0: it holds the data header).
fn first_fragment(p: &[u8]) -> bool {
    field_u32(p, 16) == Some(0) && p.len() >= datagram::HEADER_LEN + data_header::DATA_HEADER_LEN
}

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
    /// Number of passes over the capture, or [`FOREVER`].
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
    if opts.loops > MAX_LOOPS {
        return Err(ReplayError::Options(format!(
            "--loop {}: need 1..={MAX_LOOPS}, or 0 (--forever)",
            opts.loops
        )));
    }
    let last_loop = match opts.loops {
        FOREVER => u32::MAX,
        n => n - 1,
    };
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
    let continuation = Continuation::of(datagrams);
    for l in 0..=last_loop {
        let loop_offset = (span + LOOP_GAP) * l;
        for d in datagrams {
            let later;
            let d = if l == 0 {
                d
            } else {
                later = continuation.apply(d, l, loop_offset);
                &later
            };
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
