//! `status`: version, uptime, per-scanner state and counters, CoLa2 state, API counters.

use std::sync::atomic::Ordering::Relaxed;

use dock_api::method::millis;
use dock_api::method::status::{
    ApiStatus, Cola2Report, HttpStatus, Latency, Params, ScannerStatus, SourceStatus,
    StationMotionStatus, Status, StreamState, TapeStatusJson,
};
use dock_api::prelude::TapeStatusJsonExt;
use tokio::time::Instant;

use crate::state::{ScannerState, Shared, lock};

/// Builds the status now.
pub fn execute(_: Params, shared: &Shared) -> Status {
    snapshot(shared, Instant::now())
}

/// The status at `now` (also what `status` notifications carry).
pub fn snapshot(shared: &Shared, now: Instant) -> Status {
    // Its own statement: the lock on `latest` ends here, before `marker_health` takes it.
    let motion = lock(&shared.latest)
        .stations
        .values()
        .filter_map(|r| r.station().map(StationMotionStatus::of))
        .collect();
    let a = &shared.api;
    Status {
        version: env!("CARGO_PKG_VERSION").to_string(),
        uptime_s: now.saturating_duration_since(shared.started).as_secs_f64(),
        stations: shared.station_names(),
        scanners: shared
            .scanners
            .iter()
            .map(|s| scanner(s, shared.started, now))
            .collect(),
        api: ApiStatus {
            clients: a.clients.load(Relaxed),
            accepted: a.accepted.load(Relaxed),
            refused: a.refused.load(Relaxed),
            requests: a.requests.load(Relaxed),
            errors: a.errors.load(Relaxed),
            lost_notifications: a.lost.load(Relaxed),
            reloads: a.reloads.load(Relaxed),
            reload_failures: a.reload_failures.load(Relaxed),
            idle_closed: a.idle_closed.load(Relaxed),
            evicted: a.evicted.load(Relaxed),
            auth_failures: a.auth_failures.load(Relaxed),
            unauthenticated: a.unauthenticated.load(Relaxed),
        },
        http: http(shared),
        mqtt: shared
            .mqtt
            .as_ref()
            .map(crate::mqtt::state::MqttState::report),
        odometry: lock(&shared.odometry).status(std::time::SystemTime::now()),
        motion,
        marker_health: crate::health::marker_health(shared),
    }
}

/// The HTTP server's part, when it runs.
fn http(shared: &Shared) -> Option<HttpStatus> {
    let h = &shared.http;
    Some(HttpStatus {
        listen: shared.http_listen?,
        clients: h.clients.load(Relaxed),
        accepted: h.accepted.load(Relaxed),
        refused: h.refused.load(Relaxed),
        evicted: h.evicted.load(Relaxed),
        misdirected: h.misdirected.load(Relaxed),
        requests: h.requests.load(Relaxed),
        errors: h.errors.load(Relaxed),
        connection_errors: h.connection_errors.load(Relaxed),
        stalled: h.stalled.load(Relaxed),
        live_clients: h.live_clients.load(Relaxed),
        frames: h.frames.load(Relaxed),
        skipped_frames: h.skipped_frames.load(Relaxed),
    })
}

/// Whether a scanner's scans arrive.
pub fn scanner_state(s: &ScannerState, now: Instant) -> StreamState {
    match s.last_scan_age(now) {
        None => StreamState::Waiting,
        Some(age) if age > s.silence => StreamState::Silent,
        Some(_) => StreamState::Streaming,
    }
}

fn scanner(s: &ScannerState, started: Instant, now: Instant) -> ScannerStatus {
    let c = &s.counters;
    // The pipeline thread's state after the scanner's latest scan comes with its record.
    let record = lock(&s.latest_scan).clone();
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
        state: scanner_state(s, now),
        last_scan_age_ms: s.last_scan_age(now).map(millis),
        scan_rate_hz: (s.scan_rate(now) * 10.0).round() / 10.0,
        datagrams: c.datagrams.load(Relaxed),
        scans: c.scans.load(Relaxed),
        incomplete: c.incomplete.load(Relaxed),
        malformed: c.malformed.load(Relaxed),
        rejected: c.rejected.load(Relaxed),
        rejected_source: c.rejected_source.load(Relaxed),
        replayed: c.replayed.load(Relaxed),
        evicted: c.evicted.load(Relaxed),
        source: lock(&s.locked).map(|l| {
            let at = |d| started + d;
            SourceStatus {
                addr: l.addr,
                serial: l.serial,
                locked_ms: millis(now.saturating_duration_since(at(l.since))),
                last_seen_ms: millis(now.saturating_duration_since(at(l.last_seen))),
            }
        }),
        duplicates: c.duplicates.load(Relaxed),
        dropped: c.dropped.load(Relaxed),
        pipeline_errors: c.pipeline_errors.load(Relaxed),
        detections: c.detections.load(Relaxed),
        latency_us: s
            .latency_percentiles()
            .map(|(p50, p99, max)| Latency { p50, p99, max }),
        cola2,
        tape: record
            .as_ref()
            .and_then(|r| r.tape)
            .map(TapeStatusJson::from_tape),
        clock: record.as_ref().and_then(|r| crate::clock::status(&r.clock)),
        health: record
            .as_ref()
            .and_then(|r| r.health.to_json(now.saturating_duration_since(started))),
        identity: lock(&s.cola2).as_ref().and_then(|c| c.device.clone()),
    }
}
