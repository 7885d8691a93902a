//! `verify`: the paper's verification phase. The daemon waits for `scans` fresh detections of
//! the station; [`Verify::from_samples`] returns the mean correction, its standard deviation,
//! the count and the markers used.
//!
//! Each sample is the correction of one scan's unfiltered docking pose, so the spread is the
//! real scan-to-scan spread (the filtered value's spread would understate it).

use std::collections::BTreeSet;
use std::time::Duration;

use crate::stats::{circular_mean_std, mean_std};
use dock_contract::json::{
    ANGLE_QUANTUM_RAD, CorrectionJson, LENGTH_QUANTUM_M, MotionSource, PoseJson, TwistJson,
    round_to,
};
use dock_contract::method::millis;
pub use dock_contract::method::verify::*;
use dock_contract::rpc::{ErrorData, RpcError, code};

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
    /// Where the scan's twist came from.
    pub motion: MotionSource,
    /// The vehicle's twist during the scan.
    pub twist: TwistJson,
}

/// `verify` needs a vehicle standing still (the paper's verification phase): a scan whose twist
/// is faster than this (m/s, either axis) fails it. The station track's own threshold
/// ([`crate::pipeline::TRACK_STILL_M_S`], 10 mm/s, about 9 σ of its noise), below which the
/// track says exactly zero; odometry standing still reads below it too.
pub const STILL_M_S: f64 = crate::pipeline::TRACK_STILL_M_S;
/// See [`STILL_M_S`]: 0.5°/s ([`crate::pipeline::TRACK_STILL_RAD_S`]).
pub const STILL_RAD_S: f64 = crate::pipeline::TRACK_STILL_RAD_S;

/// The station's pose in base_link must also have moved by more than this (2 mm, about 6 σ of
/// one scan's fitted position, `verify`'s typical `std` of 0.3 mm, times √2 for two scans)
/// between the window's first and last scan for `verify` to say the vehicle moved: the station
/// track's first estimates, from three poses, can read tens of mm/s on a vehicle standing
/// still, and the poses themselves show it did not move.
pub const STILL_DISPLACEMENT_M: f64 = 0.002;
/// See [`STILL_DISPLACEMENT_M`]: 0.2° (the yaw of a fit is good to about 0.03°).
pub const STILL_DISPLACEMENT_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;

/// A `verify` that saw the vehicle move: the mean twist of the window's scans was beyond
/// [`STILL_M_S`] / [`STILL_RAD_S`] in some axis, and the station's pose moved by more than
/// [`STILL_DISPLACEMENT_M`] / [`STILL_DISPLACEMENT_RAD`] from the first scan to the last.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "the vehicle moved during `{method}` of station {station:?}: its mean twist over the {count} \
     scans was vx {vx} m/s, vy {vy} m/s, wz {wz} rad/s ({moving} of them moving, {source}); \
     standing still is below {still_m_s} m/s and {still_rad_s:.5} rad/s. Stop the vehicle and \
     {method} again",
    vx = twist.vx, vy = twist.vy, wz = twist.wz, source = motion_word(motion),
    still_m_s = STILL_M_S, still_rad_s = STILL_RAD_S
)]
pub struct Moved {
    /// The measurement: `verify` or `teach`.
    pub method: &'static str,
    /// The station.
    pub station: String,
    /// Scans in the window.
    pub count: usize,
    /// Of those, scans whose own twist was beyond the thresholds.
    pub moving: usize,
    /// Where the twist of the fastest scan came from.
    pub motion: MotionSource,
    /// The mean twist over the window (rounded like the detect lines).
    pub twist: TwistJson,
}

fn motion_word(m: &MotionSource) -> &'static str {
    match m {
        MotionSource::Odometry => "from odometry",
        MotionSource::Track => "from the station track",
        MotionSource::None => "no motion source",
    }
}

/// Whether the station's pose moved from the first sample to the last.
fn displaced(samples: &[StationSample]) -> bool {
    let (Some(a), Some(b)) = (samples.first(), samples.last()) else {
        return false;
    };
    let d = (b.pose.x - a.pose.x).hypot(b.pose.y - a.pose.y);
    let dyaw = dock_contract::json::wrap_angle(b.pose.yaw - a.pose.yaw).abs();
    d > STILL_DISPLACEMENT_M || dyaw > STILL_DISPLACEMENT_RAD
}

fn beyond(t: &TwistJson) -> bool {
    t.vx.abs() > STILL_M_S || t.vy.abs() > STILL_M_S || t.wz.abs() > STILL_RAD_S
}

/// Whether the vehicle stood still while `samples` of `station` were taken for `method`
/// (`verify` or `teach`, both need it): their mean twist
/// is within [`STILL_M_S`] and [`STILL_RAD_S`], or the station's pose did not move (within
/// [`STILL_DISPLACEMENT_M`], [`STILL_DISPLACEMENT_RAD`]) from the first scan to the last. The
/// mean, not every scan: a vehicle that drives for part of the window moves it well past the
/// thresholds, while one stray estimate of the station track does not.
pub fn check_still(
    method: &'static str,
    station: &str,
    samples: &[StationSample],
) -> Result<(), Moved> {
    let n = samples.len().max(1) as f64;
    let mean = |f: fn(&TwistJson) -> f64| samples.iter().map(|s| f(&s.twist)).sum::<f64>() / n;
    let twist = TwistJson {
        vx: round_to(mean(|t| t.vx), LENGTH_QUANTUM_M),
        vy: round_to(mean(|t| t.vy), LENGTH_QUANTUM_M),
        wz: round_to(mean(|t| t.wz), ANGLE_QUANTUM_RAD),
    };
    if !beyond(&twist) || !displaced(samples) {
        return Ok(());
    }
    let speed = |t: &TwistJson| t.vx.hypot(t.vy);
    let fastest = samples
        .iter()
        .max_by(|a, b| speed(&a.twist).total_cmp(&speed(&b.twist)))
        .map_or(MotionSource::None, |s| s.motion);
    Err(Moved {
        method,
        station: station.to_string(),
        count: samples.len(),
        moving: samples.iter().filter(|s| beyond(&s.twist)).count(),
        motion: fastest,
        twist,
    })
}

impl From<Moved> for RpcError {
    fn from(m: Moved) -> RpcError {
        RpcError::new(code::VEHICLE_MOVING, m.to_string()).with_data(ErrorData::Motion {
            motion: m.motion,
            twist: m.twist,
        })
    }
}

/// [`Verify`] from the samples of a measurement (`use dock_api::prelude::*`).
pub trait VerifyExt {
    /// The result of a measurement of `station` from its samples, which took `elapsed`.
    fn from_samples(station: String, samples: &[StationSample], elapsed: Duration) -> Verify;
}

impl VerifyExt for Verify {
    fn from_samples(station: String, samples: &[StationSample], elapsed: Duration) -> Verify {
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
    use serde_json::json;
    use std::f64::consts::FRAC_PI_2;

    fn sample(vx: f64, wz: f64, motion: MotionSource) -> StationSample {
        moved_sample(vx, wz, motion, 0.0)
    }

    /// A sample whose station pose lies `by` metres nearer than at 1 m.
    fn moved_sample(vx: f64, wz: f64, motion: MotionSource, by: f64) -> StationSample {
        let pose = PoseJson {
            x: 1.0 - by,
            y: 0.0,
            yaw: 0.0,
        };
        StationSample {
            scanner: "front".into(),
            markers: vec!["left".into()],
            pose,
            dock: pose,
            motion,
            twist: TwistJson { vx, vy: 0.0, wz },
        }
    }

    #[test]
    fn standing_still_passes_even_with_one_stray_track_estimate() {
        let mut w: Vec<_> = (0..10)
            .map(|_| sample(0.0, 0.0, MotionSource::None))
            .collect();
        // One estimate of 40 mm/s among ten: a mean of 4 mm/s, below the 10 mm/s threshold.
        w[4] = sample(0.04, 0.0, MotionSource::Track);
        assert_eq!(check_still("verify", "AS1", &w), Ok(()));
    }

    #[test]
    fn verify_and_teach_share_their_parameters_with_their_own_defaults() {
        use crate::method::Method;
        let p = json!({"station": "AS1"});
        let Ok(Method::Verify(v)) = Method::parse("verify", Some(p.clone())) else {
            panic!("verify parses");
        };
        let Ok(Method::Teach(t)) = Method::parse("teach", Some(p)) else {
            panic!("teach parses");
        };
        assert_eq!((v.scans, v.timeout_ms), (DEFAULT_SCANS, DEFAULT_TIMEOUT_MS));
        assert_eq!(
            (t.scans, t.timeout_ms),
            (
                crate::method::teach::DEFAULT_SCANS,
                crate::method::teach::DEFAULT_TIMEOUT_MS
            )
        );
        let given = json!({"station": "AS1", "scans": 7, "timeout_ms": 900});
        let Ok(Method::Teach(t)) = Method::parse("teach", Some(given)) else {
            panic!("teach parses");
        };
        assert_eq!((t.station.as_str(), t.scans, t.timeout_ms), ("AS1", 7, 900));
        let unknown = json!({"station": "AS1", "defaults": 1});
        assert!(Method::parse("teach", Some(unknown)).is_err());
    }

    #[test]
    fn a_moving_window_fails_with_the_mean_twist_and_a_typed_error() {
        // 0.1 m/s for 8 of 10 scans 30 ms apart: the station comes 24 mm nearer.
        let w: Vec<_> = (0..10)
            .map(|k| {
                let m = if k < 2 {
                    MotionSource::None
                } else {
                    MotionSource::Track
                };
                let f = if k < 2 { 0.0 } else { 1.0 };
                let by = 0.1 * 0.03 * (k.max(1) - 1) as f64;
                moved_sample(0.1 * f, -0.035 * f, m, by)
            })
            .collect();
        let e = check_still("verify", "AS1", &w).unwrap_err();
        assert_eq!((e.count, e.moving, e.motion), (10, 8, MotionSource::Track));
        assert!((e.twist.vx - 0.08).abs() < 1e-9 && (e.twist.wz + 0.028).abs() < 1e-9);
        assert!(
            e.to_string().contains("the vehicle moved during `verify`"),
            "{e}"
        );
        // `teach` checks the same window the same way and says it was `teach`.
        let t = check_still("teach", "AS1", &w).unwrap_err();
        assert_eq!((t.count, t.moving, t.twist), (e.count, e.moving, e.twist));
        assert!(t.to_string().contains("during `teach`"), "{t}");
        // Turning on the spot (1.15°/s for 0.3 s) moves it too.
        let mut turning: Vec<_> = (0..5)
            .map(|_| sample(0.0, 0.02, MotionSource::Track))
            .collect();
        turning[4].pose.yaw = 0.02 * 0.3;
        assert!(check_still("verify", "AS1", &turning).is_err());
        // A track that reads motion while the station's pose stays put (its first estimates
        // from three poses): standing still.
        let noisy: Vec<_> = (0..3)
            .map(|_| sample(0.05, 0.0, MotionSource::Track))
            .collect();
        assert_eq!(check_still("verify", "AS1", &noisy), Ok(()));
        // On the wire: the code and the twist, read back as the same typed data.
        let rpc = RpcError::from(e);
        assert_eq!(rpc.code, code::VEHICLE_MOVING);
        let text = serde_json::to_string(&rpc).unwrap();
        let back: RpcError = serde_json::from_str(&text).unwrap();
        assert_eq!(back, rpc, "{text}");
        assert!(
            matches!(back.data, Some(ErrorData::Motion { .. })),
            "{text}"
        );
    }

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
