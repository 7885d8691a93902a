//! `verify`: the paper's verification phase. Waits for `scans` fresh detections of the station
//! and returns the mean correction, its standard deviation, the count and the markers used.
//!
//! Each sample is the correction of one scan's unfiltered docking pose, so the spread is the
//! real scan-to-scan spread (the filtered value's spread would understate it).

use std::collections::BTreeSet;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio::sync::broadcast::error::RecvError;
use tokio::time::Instant;

use super::{millis, unknown_station};
use crate::json::{ANGLE_QUANTUM_RAD, LENGTH_QUANTUM_M, round_to};
use crate::rpc::{RpcError, code};
use crate::state::{Shared, StationSample};
use crate::stats::{circular_mean_std, mean_std};

/// Default number of detections to wait for.
pub const DEFAULT_SCANS: u32 = 10;
/// Default time to wait for them, in milliseconds (10 scans at 33 Hz take 0.3 s).
pub const DEFAULT_TIMEOUT_MS: u64 = 2000;

/// `verify` parameters.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The station.
    pub station: String,
    /// How many fresh detections to average (1 ..= `api.max_verify_scans`, default 10).
    #[serde(default = "default_scans")]
    pub scans: u32,
    /// How long to wait for them, in ms (1 ..= `api.max_verify_timeout`, default 2000).
    #[serde(default = "default_timeout")]
    pub timeout_ms: u64,
}

fn default_scans() -> u32 {
    DEFAULT_SCANS
}
fn default_timeout() -> u64 {
    DEFAULT_TIMEOUT_MS
}

/// A correction as the API writes it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Metres, along the docking pose's x axis.
    pub dx: f64,
    /// Metres, along the docking pose's y axis.
    pub dy: f64,
    /// Radians.
    pub dyaw: f64,
}

impl Correction {
    /// Rounded like the detect lines: micrometres and microradians.
    pub fn rounded(dx: f64, dy: f64, dyaw: f64) -> Self {
        Correction {
            dx: round_to(dx, LENGTH_QUANTUM_M),
            dy: round_to(dy, LENGTH_QUANTUM_M),
            dyaw: round_to(dyaw, ANGLE_QUANTUM_RAD),
        }
    }
}

/// The `verify` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Verify {
    /// The station.
    pub station: String,
    /// Detections averaged (= the `scans` asked for).
    pub count: u32,
    /// Mean correction.
    pub mean: Correction,
    /// Sample standard deviation of the per-scan corrections.
    pub std: Correction,
    /// Markers seen in any of the detections.
    pub markers: Vec<String>,
    /// Scanners whose scans contributed.
    pub scanners: Vec<String>,
    /// How long the measurement took.
    pub elapsed_ms: u64,
}

/// Checks the shared measurement parameters.
pub fn check(
    shared: &Shared,
    method: &str,
    scans: u32,
    timeout_ms: u64,
) -> Result<Duration, RpcError> {
    let max_scans = shared.caps.max_scans;
    if scans == 0 || scans > max_scans {
        return Err(RpcError::invalid_params(
            method,
            format!("\"scans\" must be 1 ..= {max_scans}, found {scans}"),
        ));
    }
    let max = millis(shared.caps.max_timeout);
    if timeout_ms == 0 || timeout_ms > max {
        return Err(RpcError::invalid_params(
            method,
            format!("\"timeout_ms\" must be 1 ..= {max}, found {timeout_ms}"),
        ));
    }
    Ok(Duration::from_millis(timeout_ms))
}

/// Collects `scans` fresh samples of `station` (scanner name with each), or fails at the
/// timeout saying how many came.
pub async fn collect(
    shared: &Shared,
    station: &str,
    scans: u32,
    timeout: Duration,
) -> Result<Vec<(String, StationSample)>, RpcError> {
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
                .with_data(serde_json::json!({ "count": got.len() })));
            }
            Ok(Ok(det)) => {
                // A pose the filter holds back may be a wrong fit: it does not count.
                for s in det
                    .stations
                    .iter()
                    .filter(|s| s.station == station && !s.held)
                {
                    got.push((det.scanner.clone(), s.clone()));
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

/// What the vehicle must still move, for a docking pose `(x, y, yaw)` in base_link: the
/// detector's own [`dock_detect::correction`] (contract §2), as the API writes it.
pub fn correction(x: f64, y: f64, yaw: f64) -> Correction {
    let c = dock_detect::correction(&dock_detect::geometry::pose(x, y, yaw));
    Correction {
        dx: c.dx,
        dy: c.dy,
        dyaw: c.dyaw,
    }
}

/// Runs the measurement.
pub async fn execute(p: Params, shared: &Shared) -> Result<Verify, RpcError> {
    let timeout = check(shared, "verify", p.scans, p.timeout_ms)?;
    if !shared.has_station(&p.station) {
        return Err(unknown_station(shared, &p.station));
    }
    let started = Instant::now();
    let samples = collect(shared, &p.station, p.scans, timeout).await?;
    let cs: Vec<Correction> = samples
        .iter()
        .map(|(_, s)| correction(s.dock.x, s.dock.y, s.dock.yaw))
        .collect();
    let (mdx, sdx) = mean_std(&cs.iter().map(|c| c.dx).collect::<Vec<_>>());
    let (mdy, sdy) = mean_std(&cs.iter().map(|c| c.dy).collect::<Vec<_>>());
    let (myaw, syaw) = circular_mean_std(&cs.iter().map(|c| c.dyaw).collect::<Vec<_>>());
    let markers: BTreeSet<&str> = samples
        .iter()
        .flat_map(|(_, s)| s.markers.iter().map(String::as_str))
        .collect();
    let scanners: BTreeSet<&str> = samples.iter().map(|(n, _)| n.as_str()).collect();
    Ok(Verify {
        station: p.station,
        count: p.scans,
        mean: Correction::rounded(mdx, mdy, myaw),
        std: Correction::rounded(sdx, sdy, syaw),
        markers: markers.into_iter().map(String::from).collect(),
        scanners: scanners.into_iter().map(String::from).collect(),
        elapsed_ms: millis(started.elapsed()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn docked_reads_zero_and_axes_follow_the_dock_yaw() {
        assert_eq!(
            correction(0.0, 0.0, 0.0),
            Correction {
                dx: 0.0,
                dy: 0.0,
                dyaw: 0.0
            }
        );
        // Docking pose 1 m to the left, facing left: 1 m straight ahead in its own axes.
        let c = correction(0.0, 1.0, FRAC_PI_2);
        assert!((c.dx - 1.0).abs() < 1e-12 && c.dy.abs() < 1e-12, "{c:?}");
    }
}
