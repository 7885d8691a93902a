//! `verify`: the paper's verification phase. Waits for `scans` fresh detections of the station
//! and returns the mean correction, its standard deviation, the count and the markers used
//! (computed by `dock_api::method::verify::Verify::from_samples`). A window in which the
//! vehicle moved (its mean twist beyond `dock_api::method::verify::STILL_M_S` /
//! `STILL_RAD_S` and the station's pose displaced, `check_still`) fails it with
//! `VEHICLE_MOVING`.

use std::time::Duration;

use dock_api::method::verify::{self, Params, StationSample, Verify};
use dock_api::prelude::VerifyExt;
use dock_api::rpc::{ErrorData, RpcError, code};
use tokio::sync::broadcast::error::RecvError;
use tokio::time::Instant;

use super::unknown_station;
use crate::state::Shared;

/// Checks the shared measurement parameters against the configured caps.
pub fn check(
    shared: &Shared,
    method: &str,
    scans: u32,
    timeout_ms: u64,
) -> Result<Duration, RpcError> {
    let caps = &shared.caps;
    verify::check(method, scans, timeout_ms, caps.max_scans, caps.max_timeout)
}

/// Collects `scans` fresh samples of `station`, or fails at the timeout saying how many came.
pub async fn collect(
    shared: &Shared,
    station: &str,
    scans: u32,
    timeout: Duration,
) -> Result<Vec<StationSample>, RpcError> {
    // Subscribe before anything else so that every detection from now on counts.
    let mut rx = shared.detections.subscribe();
    let deadline = Instant::now() + timeout;
    let mut got = Vec::with_capacity(scans as usize);
    while got.len() < scans as usize {
        match tokio::time::timeout_at(deadline, rx.recv()).await {
            Err(_) => {
                return Err(RpcError::new(
                    code::TIMEOUT,
                    format!(
                        "only {} of {scans} detections of station {station:?} within {} ms; \
                         check that the station is in view (`stations`, `status`) or raise \
                         \"timeout_ms\"",
                        got.len(),
                        timeout.as_millis()
                    ),
                )
                .with_data(ErrorData::Count { count: got.len() }));
            }
            Ok(Ok(line)) => {
                // A pose the filter holds back may be a wrong fit: it does not count.
                for s in line
                    .stations
                    .iter()
                    .filter(|s| s.station == station && !s.held)
                {
                    got.push(StationSample {
                        scanner: line.scanner.clone(),
                        markers: s.markers.clone(),
                        pose: s.pose,
                        dock: s.dock,
                        motion: s.motion,
                        twist: s.twist,
                    });
                }
            }
            // Missed detections are simply not counted; later ones still are.
            Ok(Err(RecvError::Lagged(_))) => {}
            Ok(Err(RecvError::Closed)) => {
                return Err(RpcError::new(
                    code::SHUTTING_DOWN,
                    "the daemon is shutting down",
                ));
            }
        }
    }
    got.truncate(scans as usize);
    Ok(got)
}

/// Runs the measurement.
pub async fn execute(p: Params, shared: &Shared) -> Result<Verify, RpcError> {
    let timeout = check(shared, "verify", p.scans, p.timeout_ms)?;
    if !shared.has_station(&p.station) {
        return Err(unknown_station(shared, &p.station));
    }
    let started = Instant::now();
    let samples = collect(shared, &p.station, p.scans, timeout).await?;
    // The paper's verification needs a vehicle standing still.
    verify::check_still("verify", &p.station, &samples)?;
    let result = Verify::from_samples(p.station, &samples, started.elapsed());
    if shared.mqtt.is_some() {
        // For the bridge's `verify/<station>` topic; nobody listening is not an error.
        let _ = shared.verified.send(std::sync::Arc::new(result.clone()));
    }
    Ok(result)
}
