//! `status`: version, uptime, per-scanner state and counters, CoLa2 state, API counters.

use std::net::SocketAddr;
use std::sync::atomic::Ordering::Relaxed;

use serde::{Deserialize, Serialize};
use tokio::time::Instant;

use super::millis;
use crate::state::{Cola2State, DeviceInfo, ScannerState, Shared, lock};

/// `status` takes no parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// The `status` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Status {
    /// dockd's version.
    pub version: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Configured stations.
    pub stations: Vec<String>,
    /// Per scanner, in configuration order.
    pub scanners: Vec<ScannerStatus>,
    /// The API server.
    pub api: ApiStatus,
}

/// One scanner in `status`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScannerStatus {
    /// Configured name.
    pub name: String,
    /// The bound UDP address (the real port when the configuration said 0).
    pub listen: SocketAddr,
    /// "waiting" (nothing yet), "streaming", or "silent" (no scan for the silence timeout).
    pub state: String,
    /// Milliseconds since the last complete scan, null before the first.
    pub last_scan_age_ms: Option<u64>,
    /// Complete scans per second over the last ~second.
    pub scan_rate_hz: f64,
    /// Datagrams received (from any source).
    pub datagrams: u64,
    /// Complete scans.
    pub scans: u64,
    /// Scans dropped incomplete.
    pub incomplete: u64,
    /// Datagrams that could not be parsed.
    pub malformed: u64,
    /// Datagrams refused by the reassembler (inconsistent with their scan, over a limit).
    pub rejected: u64,
    /// Datagrams from an address other than `source`.
    pub rejected_source: u64,
    /// Duplicate fragments.
    pub duplicates: u64,
    /// Complete scans dropped because the pipeline was behind.
    pub dropped: u64,
    /// Complete scans the pipeline could not use.
    pub pipeline_errors: u64,
    /// Scans in which a station was found.
    pub detections: u64,
    /// Last datagram in → `scan` notification queued for every subscriber, over the last
    /// scans (µs): p50, p99, max. Null before the first scan.
    pub latency_us: Option<Latency>,
    /// CoLa2 start-up, when configured.
    pub cola2: Option<Cola2Report>,
}

/// Percentiles of the in-daemon latency (µs).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Latency {
    /// Median.
    pub p50: u32,
    /// 99th percentile.
    pub p99: u32,
    /// Largest.
    pub max: u32,
}

/// The CoLa2 part of a scanner's status.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cola2Report {
    /// The scanner's CoLa2 address.
    pub address: SocketAddr,
    /// Current state.
    pub state: Cola2State,
    /// Milliseconds in this state.
    pub since_ms: u64,
    /// Start-up attempts so far.
    pub attempts: u64,
    /// Re-arms after silence.
    pub rearms: u64,
    /// The last failure.
    pub last_error: Option<String>,
    /// What the device said about itself.
    pub device: Option<DeviceInfo>,
}

/// The API server in `status`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ApiStatus {
    /// Clients connected now.
    pub clients: usize,
    /// Clients accepted since start.
    pub accepted: u64,
    /// Connections refused at the client cap.
    pub refused: u64,
    /// Requests answered.
    pub requests: u64,
    /// Requests answered with an error.
    pub errors: u64,
    /// Notifications slow subscribers lost.
    pub lost_notifications: u64,
    /// Successful reloads (SIGHUP).
    pub reloads: u64,
    /// Rejected reloads (old configuration kept).
    pub reload_failures: u64,
}

/// Builds the status now.
pub fn execute(_: Params, shared: &Shared) -> Status {
    snapshot(shared, Instant::now())
}

/// The status at `now` (also what `status` notifications carry).
pub fn snapshot(shared: &Shared, now: Instant) -> Status {
    let a = &shared.api;
    Status {
        version: env!("CARGO_PKG_VERSION").to_string(),
        uptime_s: now.saturating_duration_since(shared.started).as_secs_f64(),
        stations: shared.station_names(),
        scanners: shared.scanners.iter().map(|s| scanner(s, now)).collect(),
        api: ApiStatus {
            clients: a.clients.load(Relaxed),
            accepted: a.accepted.load(Relaxed),
            refused: a.refused.load(Relaxed),
            requests: a.requests.load(Relaxed),
            errors: a.errors.load(Relaxed),
            lost_notifications: a.lost.load(Relaxed),
            reloads: a.reloads.load(Relaxed),
            reload_failures: a.reload_failures.load(Relaxed),
        },
    }
}

/// The state word of a scanner.
pub fn scanner_state(s: &ScannerState, now: Instant) -> &'static str {
    match s.last_scan_age(now) {
        None => "waiting",
        Some(age) if age > s.silence => "silent",
        Some(_) => "streaming",
    }
}

fn scanner(s: &ScannerState, now: Instant) -> ScannerStatus {
    let c = &s.counters;
    let cola2 = lock(&s.cola2).as_ref().map(|c| Cola2Report {
        address: c.address,
        state: c.state,
        since_ms: millis(now.saturating_duration_since(c.since)),
        attempts: c.attempts,
        rearms: c.rearms,
        last_error: c.last_error.clone(),
        device: c.device.clone(),
    });
    ScannerStatus {
        name: s.name.clone(),
        listen: s.listen,
        state: scanner_state(s, now).to_string(),
        last_scan_age_ms: s.last_scan_age(now).map(millis),
        scan_rate_hz: (s.scan_rate(now) * 10.0).round() / 10.0,
        datagrams: c.datagrams.load(Relaxed),
        scans: c.scans.load(Relaxed),
        incomplete: c.incomplete.load(Relaxed),
        malformed: c.malformed.load(Relaxed),
        rejected: c.rejected.load(Relaxed),
        rejected_source: c.rejected_source.load(Relaxed),
        duplicates: c.duplicates.load(Relaxed),
        dropped: c.dropped.load(Relaxed),
        pipeline_errors: c.pipeline_errors.load(Relaxed),
        detections: c.detections.load(Relaxed),
        latency_us: s
            .latency_percentiles()
            .map(|(p50, p99, max)| Latency { p50, p99, max }),
        cola2,
    }
}
