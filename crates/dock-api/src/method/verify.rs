//! `verify`: the paper's verification phase. The daemon waits for `scans` fresh detections of
//! the station; [`Verify::from_samples`] returns the mean correction, its standard deviation,
//! the count and the markers used.
//!
//! Each sample is the correction of one scan's unfiltered docking pose, so the spread is the
//! real scan-to-scan spread (the filtered value's spread would understate it).

use std::collections::BTreeSet;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::millis;
use crate::json::{ANGLE_QUANTUM_RAD, CorrectionJson, LENGTH_QUANTUM_M, PoseJson, round_to};
use crate::rpc::RpcError;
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

/// One station in one detection, the numbers `verify` and `teach` average.
#[derive(Clone, Debug, PartialEq)]
pub struct StationSample {
    /// Scanner whose scan it came from.
    pub scanner: String,
    /// Markers used.
    pub markers: Vec<String>,
    /// Station frame in base_link, this scan.
    pub pose: PoseJson,
    /// Docking pose in base_link, this scan (unfiltered).
    pub dock: PoseJson,
}

impl CorrectionJson {
    /// Rounded like the detect lines (micrometres and microradians), without wrapping: for
    /// means and spreads, which are already in range.
    pub fn rounded(dx: f64, dy: f64, dyaw: f64) -> Self {
        CorrectionJson {
            dx: round_to(dx, LENGTH_QUANTUM_M),
            dy: round_to(dy, LENGTH_QUANTUM_M),
            dyaw: round_to(dyaw, ANGLE_QUANTUM_RAD),
        }
    }
}

/// The `verify` result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verify {
    /// The station.
    pub station: String,
    /// Detections averaged (= the `scans` asked for).
    pub count: u32,
    /// Mean correction.
    pub mean: CorrectionJson,
    /// Sample standard deviation of the per-scan corrections.
    pub std: CorrectionJson,
    /// Markers seen in any of the detections.
    pub markers: Vec<String>,
    /// Scanners whose scans contributed.
    pub scanners: Vec<String>,
    /// How long the measurement took.
    pub elapsed_ms: u64,
}

impl Verify {
    /// The result of a measurement of `station` from its samples, which took `elapsed`.
    pub fn from_samples(station: String, samples: &[StationSample], elapsed: Duration) -> Verify {
        let cs: Vec<CorrectionJson> = samples
            .iter()
            .map(|s| correction(s.dock.x, s.dock.y, s.dock.yaw))
            .collect();
        let (mdx, sdx) = mean_std(&cs.iter().map(|c| c.dx).collect::<Vec<_>>());
        let (mdy, sdy) = mean_std(&cs.iter().map(|c| c.dy).collect::<Vec<_>>());
        let (myaw, syaw) = circular_mean_std(&cs.iter().map(|c| c.dyaw).collect::<Vec<_>>());
        let scanners: BTreeSet<&str> = samples.iter().map(|s| s.scanner.as_str()).collect();
        Verify {
            station,
            count: u32::try_from(samples.len()).unwrap_or(u32::MAX),
            mean: CorrectionJson::rounded(mdx, mdy, myaw),
            std: CorrectionJson::rounded(sdx, sdy, syaw),
            markers: markers_of(samples),
            scanners: scanners.into_iter().map(String::from).collect(),
            elapsed_ms: millis(elapsed),
        }
    }
}

/// The markers seen in any of the samples, sorted.
pub fn markers_of(samples: &[StationSample]) -> Vec<String> {
    let markers: BTreeSet<&str> = samples
        .iter()
        .flat_map(|s| s.markers.iter().map(String::as_str))
        .collect();
    markers.into_iter().map(String::from).collect()
}

/// Checks the measurement parameters of `verify` and `teach` against the configured caps and
/// returns the timeout.
pub fn check(
    method: &str,
    scans: u32,
    timeout_ms: u64,
    max_scans: u32,
    max_timeout: Duration,
) -> Result<Duration, RpcError> {
    if scans == 0 || scans > max_scans {
        return Err(RpcError::invalid_params(
            method,
            format!("\"scans\" must be 1 ..= {max_scans}, found {scans}"),
        ));
    }
    let max = millis(max_timeout);
    if timeout_ms == 0 || timeout_ms > max {
        return Err(RpcError::invalid_params(
            method,
            format!("\"timeout_ms\" must be 1 ..= {max}, found {timeout_ms}"),
        ));
    }
    Ok(Duration::from_millis(timeout_ms))
}

/// What the vehicle must still move, for a docking pose `(x, y, yaw)` in base_link: the
/// detector's own [`dock_detect::correction`] (see `docs/concepts.md`), unrounded.
pub fn correction(x: f64, y: f64, yaw: f64) -> CorrectionJson {
    let c = dock_detect::correction(&dock_detect::geometry::pose(x, y, yaw));
    CorrectionJson {
        dx: c.dx,
        dy: c.dy,
        dyaw: c.dyaw,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn docked_reads_zero_and_axes_follow_the_dock_yaw() {
        assert_eq!(
            correction(0.0, 0.0, 0.0),
            CorrectionJson {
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
