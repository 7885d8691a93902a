//! UDP intake: one task per scanner reads its socket, drops datagrams from other sources than
//! the configured `source` or the sender it locked onto ([`dock_api::source_lock`]), refuses
//! replayed scans, reassembles instances (expiry driven by a timer armed for the first instant
//! something can expire) and hands complete scans to the pipeline
//! worker through a bounded queue. Each wake-up drains the socket (at most
//! [`limits::DATAGRAMS_PER_WAKE`] datagrams into one reused buffer), so a scan's datagrams cost
//! one wake-up rather than one each. The task never waits for the worker: when the queue is full
//! the scan is dropped and counted. The intake tasks run on the pipeline thread, beside the
//! worker ([`crate::worker::spawn`]), so handing a scan over wakes no other thread; while the
//! pipeline runs, the next datagrams wait in the socket's receive buffer.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

use bytes::Bytes;
use dock_api::source_lock::{Admit, Locked, ScanStamp, SourceLock, Verdict};
use dock_config::SourceFilter;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};
use sick_proto::{Instance, InstanceError, InstanceLayout};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{debug, info, warn};

use crate::limits;
use crate::state::{Repeats, ScannerCounters, ScannerState, Shared, lock};

/// The shortest wait the expiry timer is armed for.
const MIN_EXPIRY_WAIT: Duration = Duration::from_millis(1);

/// A complete scan on its way to the pipeline.
#[derive(Debug)]
pub struct Job {
    /// Index of the scanner in the configuration.
    pub scanner: usize,
    /// The reassembled instance.
    pub bytes: Bytes,
    /// What the intake's parse of it found (for the source lock), so that the pipeline views
    /// the bytes again without parsing them a second time; or why they are no instance.
    pub layout: Result<InstanceLayout, InstanceError>,
    /// When its last datagram arrived (the latency benchmark measures from here).
    pub received: Instant,
    /// The same moment on the host's wall clock (the detect line's `host_time`).
    pub wall: SystemTime,
}

/// Per-kind log limiters, so that a flood of one kind of bad datagram logs once per period.
#[derive(Debug, Default)]
struct Logs {
    source: Repeats,
    malformed: Repeats,
    rejected: Repeats,
    evicted: Repeats,
    replayed: Repeats,
    incomplete: Repeats,
    dropped: Repeats,
    socket: Repeats,
}

/// One scanner's intake between datagrams: its reassembler, source lock and log limiters.
struct Intake<'a> {
    shared: &'a Shared,
    scanner: usize,
    me: &'a ScannerState,
    reassembler: Reassembler<SocketAddr>,
    lock: SourceLock,
    logs: Logs,
    jobs: mpsc::Sender<Job>,
}

/// Reads one scanner's socket until `shutdown`.
pub async fn run(
    shared: Arc<Shared>,
    scanner: usize,
    socket: UdpSocket,
    reassembly: Limits,
    jobs: mpsc::Sender<Job>,
    shutdown: CancellationToken,
) {
    let me = &shared.scanners[scanner];
    let config = shared.config();
    let sc = &config.scanners[scanner];
    // With [scanner.cola2] the scanner's address is known: its CoLa2 address.
    let filter = sc.source.or_else(|| {
        sc.cola2.as_ref().map(|c| SourceFilter {
            ip: c.address.ip(),
            port: None,
        })
    });
    let mut intake = Intake {
        shared: &shared,
        scanner,
        me,
        reassembler: Reassembler::new(reassembly),
        lock: SourceLock::new(filter, sc.source_release),
        logs: Logs::default(),
        jobs,
    };
    drop(config);
    let mut buf = vec![0u8; limits::MAX_DATAGRAM];
    // Armed only while something can expire (a scan in flight, a locked sender), for the
    // first instant it can: no wake-ups of its own while a scanner streams complete scans.
    let expiry = tokio::time::sleep_until(Instant::now());
    tokio::pin!(expiry);
    let mut due = None;
    // Made once: a fresh future per wake-up would register with the token every time.
    let cancelled = shutdown.cancelled();
    tokio::pin!(cancelled);
    loop {
        let next = intake.next_expiry();
        if let Some(at) = next
            && due != next
        {
            // Never in the past after a pass of `expire` (which drops what was due by then),
            // so that a deadline that did not move cannot spin.
            expiry
                .as_mut()
                .reset(at.max(Instant::now() + MIN_EXPIRY_WAIT));
        }
        due = next;
        tokio::select! {
            _ = &mut cancelled => return,
            _ = &mut expiry, if due.is_some() => {
                intake.expire(Instant::now());
                // Fired: re-armed at the next pass whatever the next deadline is.
                due = None;
            }
            r = socket.readable() => {
                if let Err(e) = r {
                    intake.socket_error(&e).await;
                    continue;
                }
                // Drain what the socket holds (bounded), one wake-up for the whole scan.
                for _ in 0..limits::DATAGRAMS_PER_WAKE {
                    match socket.try_recv_from(&mut buf) {
                        Ok((n, from)) => {
                            intake.datagram(from, &buf[..n], Instant::now(), SystemTime::now());
                        }
                        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                        Err(e) => {
                            intake.socket_error(&e).await;
                            break;
                        }
                    }
                }
            }
        }
    }
}

impl Intake<'_> {
    /// A failed receive, logged (rate-limited). Errors such as ECONNREFUSED from a stale ICMP
    /// are transient; a short pause keeps a persistent one from spinning.
    async fn socket_error(&mut self, e: &std::io::Error) {
        if let Some(suppressed) = self.logs.socket.check(Instant::now()) {
            warn!(scanner = %self.me.name, cause = %e, suppressed, "udp receive failed");
        }
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }

    fn since_start(&self, t: Instant) -> Duration {
        t.saturating_duration_since(self.shared.started)
    }

    /// The first instant at which [`Intake::expire`] has something to do: a scan in flight
    /// timing out, or the locked sender's silence reaching the release time.
    fn next_expiry(&self) -> Option<Instant> {
        let at = self
            .reassembler
            .next_expiry()
            .into_iter()
            .chain(self.lock.release_at())
            .min()?;
        Some(self.shared.started + at)
    }

    /// Drops stale partial scans and releases the lock on a sender silent for too long.
    fn expire(&mut self, now: Instant) {
        let (me, c) = (self.me, &self.me.counters);
        for e in self.reassembler.expire(self.since_start(now)) {
            ScannerCounters::bump(&c.incomplete);
            if let Some(suppressed) = self.logs.incomplete.check(now) {
                warn!(scanner = %me.name, identification = e.identification,
                    received = e.received, total = e.total_length, suppressed,
                    "incomplete scan dropped");
            }
        }
        if let Some((gone, silent)) = self.lock.expire(self.since_start(now)) {
            self.released(gone, silent);
        }
    }

    /// A datagram was admitted: what `status` shows of the lock (`source.last_seen_ms`)
    /// follows the locked sender's latest datagram, not the moment the lock was taken.
    fn seen(&self) {
        if let Some(l) = self.lock.locked() {
            *lock(&self.me.locked) = Some(l);
        }
    }

    fn released(&self, gone: Locked, silent: Duration) {
        *lock(&self.me.locked) = None;
        info!(scanner = %self.me.name, source = %gone.addr, serial = gone.serial,
            silent_ms = silent.as_millis() as u64, "source lock released after silence");
    }

    /// One datagram from `from`: through the source lock, then the reassembler.
    fn datagram(&mut self, from: SocketAddr, bytes: &[u8], now: Instant, wall: SystemTime) {
        let (me, c) = (self.me, &self.me.counters);
        ScannerCounters::bump(&c.datagrams);
        match self.lock.admit(from, self.since_start(now)) {
            Admit::Accept => self.seen(),
            Admit::Released { previous, silent } => self.released(previous, silent),
            Admit::Reject { locked } => {
                ScannerCounters::bump(&c.rejected_source);
                if let Some(suppressed) = self.logs.source.check(now) {
                    let expected = match (locked, self.lock.filter()) {
                        (Some(l), _) => l.to_string(),
                        (None, Some(f)) => f.to_string(),
                        (None, None) => "?".to_string(),
                    };
                    warn!(scanner = %me.name, %from, %expected, suppressed,
                        "datagram from unexpected source rejected");
                }
                return;
            }
        }
        match self.reassembler.push(from, bytes, self.since_start(now)) {
            Outcome::Complete(scan) => self.complete(from, scan.bytes, now, wall),
            Outcome::Pending { .. } => {}
            Outcome::Evicted {
                identification,
                evicted,
                ..
            } => {
                ScannerCounters::bump(&c.evicted);
                if let Some(suppressed) = self.logs.evicted.check(now) {
                    warn!(scanner = %me.name, %from, identification,
                        evicted = evicted.identification, evicted_bytes = evicted.received,
                        suppressed, "reassembly slots full, least promising scan evicted");
                }
            }
            Outcome::Duplicate { identification, .. } => {
                ScannerCounters::bump(&c.duplicates);
                debug!(scanner = %me.name, identification, "duplicate fragment");
            }
            Outcome::Rejected {
                identification,
                reason,
                ..
            } => {
                ScannerCounters::bump(&c.rejected);
                if let Some(suppressed) = self.logs.rejected.check(now) {
                    warn!(scanner = %me.name, %from, identification, cause = %reason,
                        suppressed, "datagram rejected");
                }
            }
            Outcome::Malformed { error, .. } => {
                ScannerCounters::bump(&c.malformed);
                if let Some(suppressed) = self.logs.malformed.check(now) {
                    warn!(scanner = %me.name, %from, cause = %error, suppressed,
                        "malformed datagram");
                }
            }
        }
    }

    /// A complete scan: checked against the lock (an unparseable one goes on to the pipeline,
    /// which counts it, but never takes the lock), then queued for the pipeline.
    fn complete(&mut self, from: SocketAddr, bytes: Bytes, now: Instant, wall: SystemTime) {
        let (me, c) = (self.me, &self.me.counters);
        let layout = Instance::parse(&bytes).map(|i| i.layout());
        if let Ok(l) = &layout {
            let stamp = ScanStamp::of(l.header());
            match self.lock.on_scan(from, stamp, self.since_start(now)) {
                Verdict::Accept => {}
                Verdict::Locked(l) => {
                    *lock(&me.locked) = Some(l);
                    info!(scanner = %me.name, source = %l.addr, serial = l.serial,
                        "locked onto source");
                }
                Verdict::Rebased => {
                    info!(scanner = %me.name, source = %from, scan_number = stamp.scan_number,
                        "source restarted its scan numbers");
                }
                Verdict::OtherSender { locked } => {
                    ScannerCounters::bump(&c.rejected_source);
                    if let Some(suppressed) = self.logs.source.check(now) {
                        warn!(scanner = %me.name, %from, expected = %locked, suppressed,
                            "scan from unexpected source rejected");
                    }
                    return;
                }
                Verdict::WrongSerial { expected, found } => {
                    ScannerCounters::bump(&c.rejected_source);
                    if let Some(suppressed) = self.logs.source.check(now) {
                        warn!(scanner = %me.name, %from, expected, found, suppressed,
                            "scan with another serial number rejected");
                    }
                    return;
                }
                Verdict::Replayed { newest, found } => {
                    ScannerCounters::bump(&c.replayed);
                    if let Some(suppressed) = self.logs.replayed.check(now) {
                        warn!(scanner = %me.name, %from, newest, scan_number = found,
                            suppressed, "replayed scan refused");
                    }
                    return;
                }
            }
        }
        ScannerCounters::bump(&c.scans);
        me.record_scan(now);
        let job = Job {
            scanner: self.scanner,
            bytes,
            layout,
            received: now,
            wall,
        };
        if self.jobs.try_send(job).is_err() {
            ScannerCounters::bump(&c.dropped);
            if let Some(suppressed) = self.logs.dropped.check(now) {
                warn!(scanner = %me.name, suppressed, "pipeline behind, scan dropped");
            }
        }
    }
}
