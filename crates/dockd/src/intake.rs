//! UDP intake: one task per scanner reads its socket, drops datagrams from other sources,
//! reassembles instances (expiry driven by a timer) and hands complete scans to the pipeline
//! worker through a bounded queue. The task never waits for the worker: when the queue is full
//! the scan is dropped and counted, so a slow pipeline can never stall the socket.

use std::sync::Arc;
use std::time::SystemTime;

use bytes::Bytes;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{debug, warn};

use crate::limits;
use crate::state::{Repeats, ScannerCounters, Shared};

/// A complete scan on its way to the pipeline.
#[derive(Debug)]
pub struct Job {
    /// Index of the scanner in the configuration.
    pub scanner: usize,
    /// The reassembled instance.
    pub bytes: Bytes,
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
    incomplete: Repeats,
    dropped: Repeats,
    socket: Repeats,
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
    let c = &me.counters;
    let mut reassembler = Reassembler::new(reassembly);
    let mut buf = vec![0u8; limits::MAX_DATAGRAM];
    let mut expiry = tokio::time::interval(limits::EXPIRE_PERIOD);
    expiry.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut logs = Logs::default();
    let since_start = |t: Instant| t.saturating_duration_since(shared.started);
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = expiry.tick() => {
                let now = Instant::now();
                for e in reassembler.expire(since_start(now)) {
                    ScannerCounters::bump(&c.incomplete);
                    if let Some(suppressed) = logs.incomplete.check(now) {
                        warn!(scanner = %me.name, identification = e.identification,
                            received = e.received, total = e.total_length, suppressed,
                            "incomplete scan dropped");
                    }
                }
            }
            r = socket.recv_from(&mut buf) => {
                let now = Instant::now();
                let wall = SystemTime::now();
                let (n, from) = match r {
                    Ok(v) => v,
                    Err(e) => {
                        if let Some(suppressed) = logs.socket.check(now) {
                            warn!(scanner = %me.name, cause = %e, suppressed, "udp receive failed");
                        }
                        // Errors such as ECONNREFUSED from a stale ICMP are transient; a short
                        // pause keeps a persistent one from spinning.
                        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
                        continue;
                    }
                };
                ScannerCounters::bump(&c.datagrams);
                if let Some(want) = me.source
                    && from.ip().to_canonical() != want.to_canonical()
                {
                    ScannerCounters::bump(&c.rejected_source);
                    if let Some(suppressed) = logs.source.check(now) {
                        warn!(scanner = %me.name, %from, expected = %want, suppressed,
                            "datagram from unexpected source rejected");
                    }
                    continue;
                }
                match reassembler.push(from, &buf[..n], since_start(now)) {
                    Outcome::Complete(scan) => {
                        ScannerCounters::bump(&c.scans);
                        me.record_scan(now);
                        let job = Job { scanner, bytes: scan.bytes, received: now, wall };
                        if jobs.try_send(job).is_err() {
                            ScannerCounters::bump(&c.dropped);
                            if let Some(suppressed) = logs.dropped.check(now) {
                                warn!(scanner = %me.name, suppressed,
                                    "pipeline behind, scan dropped");
                            }
                        }
                    }
                    Outcome::Pending { .. } => {}
                    Outcome::Duplicate { identification, .. } => {
                        ScannerCounters::bump(&c.duplicates);
                        debug!(scanner = %me.name, identification, "duplicate fragment");
                    }
                    Outcome::Rejected { identification, reason, .. } => {
                        ScannerCounters::bump(&c.rejected);
                        if let Some(suppressed) = logs.rejected.check(now) {
                            warn!(scanner = %me.name, %from, identification, cause = %reason,
                                suppressed, "datagram rejected");
                        }
                    }
                    Outcome::Malformed { error, .. } => {
                        ScannerCounters::bump(&c.malformed);
                        if let Some(suppressed) = logs.malformed.check(now) {
                            warn!(scanner = %me.name, %from, cause = %error, suppressed,
                                "malformed datagram");
                        }
                    }
                }
            }
        }
    }
}
