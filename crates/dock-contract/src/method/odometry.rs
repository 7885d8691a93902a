//! `odometry`: the vehicle's twist, pushed by the vehicle (the ROS 2 bridge, fleet software):
//! its params, its result, the limits a sample is checked against, and the facts of a refusal.
//! The checks themselves are `dock_api::method::odometry`.

use std::time::Duration;

use serde::{Deserialize, Deserializer, Serialize};

use crate::json::TwistJson;

/// Largest |vx| and |vy| accepted (m/s): faster than any AGV drives (industrial AGVs and AMRs
/// stop at about 2 m/s), so a larger value is a unit or sign mistake, not a measurement.
pub const MAX_SPEED_M_S: f64 = 4.0;

/// Largest |wz| accepted (rad/s, about 172°/s): a differential drive turning on the spot at
/// 1 m/s wheel speed with 0.6 m track turns 3.3 rad/s; docking turns at a few degrees a second.
pub const MAX_TURN_RATE_RAD_S: f64 = 3.0;

/// A sample whose `time` is older than this at receipt is refused as stale: it cannot describe
/// the scan being taken now (the pipeline uses a sample only within
/// the pipeline's `ODOMETRY_FRESH` of a scan), and an age this large says the sender's clock
/// is not the daemon's (sync them, e.g. with chrony) or its queue is backed up.
pub const MAX_AGE: Duration = Duration::from_millis(500);

/// A sample whose `time` is ahead of the daemon's receipt by more than this is refused: clocks
/// of one host agree, and two hosts synced by NTP or PTP agree to well under a millisecond.
pub const FUTURE_TOLERANCE: Duration = Duration::from_millis(50);

/// `odometry` params. A `null` value (what serde_json and many JSON writers put for NaN; JSON
/// has no NaN) is taken as not finite and refused by name.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Forward speed in base_link (m/s).
    #[serde(deserialize_with = "nullable")]
    pub vx: f64,
    /// Leftward speed in base_link (m/s).
    #[serde(deserialize_with = "nullable")]
    pub vy: f64,
    /// Turn rate, counter-clockwise (rad/s).
    #[serde(deserialize_with = "nullable")]
    pub wz: f64,
    /// The measurement instant on the daemon host's clock, Unix seconds.
    #[serde(deserialize_with = "nullable")]
    pub time: f64,
}

fn nullable<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The `odometry` result.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Accepted {
    /// True when the sample passed every check and was queued for the pipeline; false when it
    /// passed but the queue to the pipeline was full and it was dropped (counted as
    /// `odometry.dropped`). A refused sample is an error.
    pub accepted: bool,
    /// The sample's age at receipt (s): the daemon's clock minus `time` (negative when `time`
    /// is slightly ahead).
    pub age_s: f64,
}

/// Why a sample was refused, as `data.reason` and the `status` counter name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// A value is NaN, infinite or null.
    NotFinite,
    /// A speed or turn rate beyond its limit.
    TooFast,
    /// `time` older than [`MAX_AGE`] at receipt.
    Stale,
    /// `time` ahead of the receipt by more than [`FUTURE_TOLERANCE`].
    Future,
    /// `time` older than the previous accepted sample's.
    OutOfOrder,
}

/// The `data` of a refused sample (`ErrorData::Odometry`): the field, its value and the limit
/// it broke, in the check's units: m/s, rad/s, or seconds of age / lead; for `out_of_order`,
/// `value` is the sample's time and `limit` the previous accepted one's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RefusedSample {
    /// What was wrong.
    pub reason: Reason,
    /// `vx`, `vy`, `wz` or `time`.
    pub field: String,
    /// The value checked (null for a value that is not finite).
    pub value: Option<f64>,
    /// The limit it broke.
    pub limit: Option<f64>,
}

/// Refusals per reason, in `status` (`odometry.rejected_by`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RejectedBy {
    /// A value NaN, infinite or null.
    pub not_finite: u64,
    /// Beyond [`MAX_SPEED_M_S`] or [`MAX_TURN_RATE_RAD_S`].
    pub too_fast: u64,
    /// Older than [`MAX_AGE`] at receipt.
    pub stale: u64,
    /// Ahead of the receipt by more than [`FUTURE_TOLERANCE`].
    pub future: u64,
    /// Older than the previous accepted sample.
    pub out_of_order: u64,
    /// Sent on a connection that had not passed `auth`.
    pub unauthenticated: u64,
    /// Sent while another connection owns the odometry.
    #[serde(default)]
    pub not_owner: u64,
}

impl RejectedBy {
    /// All reasons together.
    pub fn total(&self) -> u64 {
        self.not_finite
            + self.too_fast
            + self.stale
            + self.future
            + self.out_of_order
            + self.unauthenticated
            + self.not_owner
    }
}

/// The `odometry` part of `status`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OdometryStatus {
    /// Samples accepted since start.
    pub accepted: u64,
    /// Samples that passed the checks but found the queue to the pipeline full (answered
    /// `accepted: false`).
    #[serde(default)]
    pub dropped: u64,
    /// Samples refused since start, all reasons together.
    pub rejected: u64,
    /// Refusals per reason.
    pub rejected_by: RejectedBy,
    /// Age of the newest accepted sample's `time` now (s); null before the first. Above
    /// `pipeline::ODOMETRY_FRESH` (0.1 s) the scans fall back to the track estimate.
    pub last_age_s: Option<f64>,
    /// The newest accepted twist (base_link, m/s and rad/s); null before the first.
    pub last_twist: Option<TwistJson>,
}
