//! The checks of an `odometry` sample; its DTOs are the contract's
//! ([`dock_contract::method::odometry`], re-exported here).
//!
//! `odometry`: the vehicle's twist, pushed by the vehicle (the ROS 2 bridge, fleet software),
//! so that motion compensation uses the wheel odometry rather than dockd's own track estimate.
//!
//! Params `{vx, vy, wz, time}`: the twist in base_link (m/s, m/s, rad/s) and `time`, the instant
//! it was measured on the daemon host's clock, as Unix seconds (a float: a ROS header stamp is
//! `sec + nanosec · 1e-9`). A control method: it changes what dockd computes, so the connection
//! must have passed `auth`.
//!
//! Every sample is checked here ([`check_twist`], [`Gate::check`]): all four values finite,
//! speeds within [`MAX_SPEED_M_S`] and [`MAX_TURN_RATE_RAD_S`], `time` at most [`MAX_AGE`] older
//! than the daemon's receipt and at most [`FUTURE_TOLERANCE`] ahead of it, and not older than
//! the previous accepted sample. A refusal is an [`OdometryError`]: the JSON-RPC error
//! [`code::ODOMETRY_REJECTED`] with [`ErrorData::Odometry`] naming the field, its value and the
//! limit; the [`Gate`] counts each reason for `status`.

use dock_detect::Twist;

use dock_contract::json::{TwistJson, round_to};
pub use dock_contract::method::odometry::*;
use dock_contract::rpc::{ErrorData, RpcError, code};

use crate::json_ext::TwistJsonExt;

/// A refused sample: which field, its value, the limit it broke.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum OdometryError {
    /// A value is not finite.
    #[error("odometry refused: {field} is not a finite number (NaN, infinite or null)")]
    NotFinite {
        /// `vx`, `vy`, `wz` or `time`.
        field: &'static str,
    },
    /// A speed or turn rate beyond its limit.
    #[error(
        "odometry refused: |{field}| = {} {unit} exceeds the limit {limit} {unit} (base_link, SI \
         units: m/s and rad/s)", value.abs()
    )]
    TooFast {
        /// `vx`, `vy` or `wz`.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The limit ([`MAX_SPEED_M_S`] or [`MAX_TURN_RATE_RAD_S`]).
        limit: f64,
        /// "m/s" or "rad/s".
        unit: &'static str,
    },
    /// `time` too old at receipt.
    #[error(
        "odometry refused: time is {age_s:.3} s old at receipt, more than {limit_s} s; `time` is \
         the measurement instant on the daemon host's clock in Unix seconds (is the sender's \
         clock synchronized with the daemon's?)"
    )]
    Stale {
        /// Receipt minus `time` (s).
        age_s: f64,
        /// [`MAX_AGE`] (s).
        limit_s: f64,
    },
    /// `time` ahead of the receipt.
    #[error(
        "odometry refused: time is {ahead_s:.3} s ahead of the daemon's clock, more than \
         {limit_s} s; `time` is the measurement instant on the daemon host's clock in Unix \
         seconds"
    )]
    Future {
        /// `time` minus receipt (s).
        ahead_s: f64,
        /// [`FUTURE_TOLERANCE`] (s).
        limit_s: f64,
    },
    /// `time` older than the previous accepted sample.
    #[error(
        "odometry refused: time {time:.6} is older than the previous accepted sample's \
         {previous:.6} (samples must come in time order)"
    )]
    OutOfOrder {
        /// The sample's `time`.
        time: f64,
        /// The previous accepted sample's `time`.
        previous: f64,
    },
}

impl OdometryError {
    /// The reason, as counted.
    pub fn reason(&self) -> Reason {
        match self {
            OdometryError::NotFinite { .. } => Reason::NotFinite,
            OdometryError::TooFast { .. } => Reason::TooFast,
            OdometryError::Stale { .. } => Reason::Stale,
            OdometryError::Future { .. } => Reason::Future,
            OdometryError::OutOfOrder { .. } => Reason::OutOfOrder,
        }
    }

    /// The JSON-RPC error: [`code::ODOMETRY_REJECTED`] with the facts as data.
    pub fn to_rpc(&self) -> RpcError {
        let (field, value, limit) = match *self {
            OdometryError::NotFinite { field } => (field, None, None),
            OdometryError::TooFast {
                field,
                value,
                limit,
                ..
            } => (field, Some(value), Some(limit)),
            OdometryError::Stale { age_s, limit_s } => ("time", Some(age_s), Some(limit_s)),
            OdometryError::Future { ahead_s, limit_s } => ("time", Some(ahead_s), Some(limit_s)),
            OdometryError::OutOfOrder { time, previous } => ("time", Some(time), Some(previous)),
        };
        RpcError::new(code::ODOMETRY_REJECTED, self.to_string()).with_data(ErrorData::Odometry(
            Box::new(RefusedSample {
                reason: self.reason(),
                field: field.to_string(),
                value,
                limit,
            }),
        ))
    }
}

/// The twist of a sample, when its three values are finite and within the limits (the checks
/// that need no clock; `dockctl detect --odometry` applies them to a recorded file).
pub fn check_twist(vx: f64, vy: f64, wz: f64) -> Result<Twist, OdometryError> {
    for (field, v) in [("vx", vx), ("vy", vy), ("wz", wz)] {
        if !v.is_finite() {
            return Err(OdometryError::NotFinite { field });
        }
    }
    for (field, v, limit, unit) in [
        ("vx", vx, MAX_SPEED_M_S, "m/s"),
        ("vy", vy, MAX_SPEED_M_S, "m/s"),
        ("wz", wz, MAX_TURN_RATE_RAD_S, "rad/s"),
    ] {
        if v.abs() > limit {
            return Err(OdometryError::TooFast {
                field,
                value: v,
                limit,
                unit,
            });
        }
    }
    Ok(Twist { vx, vy, wz })
}

/// Every check of one sample received at `received` (the daemon's clock, Unix seconds), after
/// a previous accepted sample at `previous`.
pub fn check(p: &Params, received: f64, previous: Option<f64>) -> Result<Twist, OdometryError> {
    let twist = check_twist(p.vx, p.vy, p.wz)?;
    if !p.time.is_finite() {
        return Err(OdometryError::NotFinite { field: "time" });
    }
    let age = received - p.time;
    if age > MAX_AGE.as_secs_f64() {
        return Err(OdometryError::Stale {
            age_s: age,
            limit_s: MAX_AGE.as_secs_f64(),
        });
    }
    if -age > FUTURE_TOLERANCE.as_secs_f64() {
        return Err(OdometryError::Future {
            ahead_s: -age,
            limit_s: FUTURE_TOLERANCE.as_secs_f64(),
        });
    }
    if let Some(previous) = previous.filter(|&prev| p.time < prev) {
        return Err(OdometryError::OutOfOrder {
            time: p.time,
            previous,
        });
    }
    Ok(twist)
}

/// The daemon's odometry checks over time: the previous accepted sample and the counters.
#[derive(Clone, Debug, Default)]
pub struct Gate {
    /// The previous accepted sample: its `time`, its twist, and its instant on the daemon's
    /// monotonic clock.
    last: Option<(f64, Twist, f64)>,
    accepted: u64,
    dropped: u64,
    rejected: RejectedBy,
}

impl Gate {
    /// Checks a sample received at `received` (Unix seconds on the wall clock) and
    /// `received_mono` (seconds on the daemon's monotonic clock), and counts the outcome.
    ///
    /// The sample's instant for the order check is `received_mono` minus its age on the wall
    /// clock, so that a step of the host's clock between two samples (which moves the
    /// sender's stamps and the receipt alike) neither refuses the samples after a step back
    /// nor lets a sample from before a step forward pass as new.
    pub fn check(
        &mut self,
        p: &Params,
        received: f64,
        received_mono: f64,
    ) -> Result<Twist, OdometryError> {
        let at = received_mono - (received - p.time);
        let r = check(p, received, None).and_then(|twist| match self.last {
            Some((previous, _, last_at)) if at < last_at => Err(OdometryError::OutOfOrder {
                time: p.time,
                previous,
            }),
            _ => Ok(twist),
        });
        match &r {
            Ok(twist) => {
                self.last = Some((p.time, *twist, at));
                self.accepted += 1;
            }
            Err(e) => {
                let r = &mut self.rejected;
                *match e.reason() {
                    Reason::NotFinite => &mut r.not_finite,
                    Reason::TooFast => &mut r.too_fast,
                    Reason::Stale => &mut r.stale,
                    Reason::Future => &mut r.future,
                    Reason::OutOfOrder => &mut r.out_of_order,
                } += 1;
            }
        }
        r
    }

    /// Counts a sample refused because its connection had not passed `auth`.
    pub fn unauthenticated(&mut self) {
        self.rejected.unauthenticated += 1;
    }

    /// Counts a sample refused because another connection owns the odometry.
    pub fn not_owner(&mut self) {
        self.rejected.not_owner += 1;
    }

    /// The sample just accepted was dropped (the queue to the pipeline was full): counted as
    /// dropped instead.
    pub fn dropped(&mut self) {
        self.accepted = self.accepted.saturating_sub(1);
        self.dropped += 1;
    }

    /// The counters, and the newest sample's age at `now` (Unix seconds).
    pub fn status(&self, now: f64) -> OdometryStatus {
        OdometryStatus {
            accepted: self.accepted,
            dropped: self.dropped,
            rejected: self.rejected.total(),
            rejected_by: self.rejected,
            last_age_s: self.last.map(|(t, ..)| round_to(now - t, 1e-6)),
            last_twist: self.last.map(|(_, tw, _)| TwistJson::from_twist(&tw)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(vx: f64, vy: f64, wz: f64, time: f64) -> Params {
        Params { vx, vy, wz, time }
    }

    const NOW: f64 = 1_797_156_000.25;

    #[test]
    fn a_plausible_sample_passes() {
        let t = check(&p(0.5, -0.02, 0.087, NOW - 0.01), NOW, Some(NOW - 0.03)).unwrap();
        assert_eq!(
            t,
            Twist {
                vx: 0.5,
                vy: -0.02,
                wz: 0.087
            }
        );
        // Exactly at the limits, and the same time as the previous one, still pass.
        check(
            &p(MAX_SPEED_M_S, -MAX_SPEED_M_S, -MAX_TURN_RATE_RAD_S, NOW),
            NOW,
            Some(NOW),
        )
        .unwrap();
        check(&p(0.0, 0.0, 0.0, NOW - MAX_AGE.as_secs_f64()), NOW, None).unwrap();
    }

    #[test]
    fn each_bad_value_is_named_with_its_limit() {
        for (i, field) in ["vx", "vy", "wz", "time"].into_iter().enumerate() {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut v = [0.1, 0.0, 0.0, NOW];
                v[i] = bad;
                let e = check(&p(v[0], v[1], v[2], v[3]), NOW, None).unwrap_err();
                assert_eq!(e, OdometryError::NotFinite { field });
                assert!(e.to_string().contains(field), "{e}");
            }
        }
        let e = check(&p(4.5, 0.0, 0.0, NOW), NOW, None).unwrap_err();
        assert_eq!(e.reason(), Reason::TooFast);
        let rpc = e.to_rpc();
        assert_eq!(rpc.code, code::ODOMETRY_REJECTED);
        assert_eq!(
            rpc.data,
            Some(ErrorData::Odometry(Box::new(RefusedSample {
                reason: Reason::TooFast,
                field: "vx".into(),
                value: Some(4.5),
                limit: Some(MAX_SPEED_M_S),
            })))
        );
        assert!(rpc.message.contains("|vx| = 4.5 m/s") && rpc.message.contains("limit 4"));
        let e = check(&p(0.0, -5.0, 0.0, NOW), NOW, None).unwrap_err();
        assert!(
            matches!(e, OdometryError::TooFast { field: "vy", .. }),
            "{e}"
        );
        let e = check(&p(0.0, 0.0, -3.5, NOW), NOW, None).unwrap_err();
        assert!(
            matches!(
                e,
                OdometryError::TooFast {
                    field: "wz",
                    unit: "rad/s",
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn stale_future_and_out_of_order_times_are_refused() {
        let e = check(&p(0.1, 0.0, 0.0, NOW - 0.6), NOW, None).unwrap_err();
        let OdometryError::Stale { age_s, limit_s } = e else {
            panic!("{e:?}")
        };
        assert!((age_s - 0.6).abs() < 1e-6 && limit_s == 0.5, "{e}");
        let e = check(&p(0.1, 0.0, 0.0, NOW + 0.06), NOW, None).unwrap_err();
        assert_eq!(e.reason(), Reason::Future, "{e}");
        // Within the tolerance ahead: fine.
        check(&p(0.1, 0.0, 0.0, NOW + 0.04), NOW, None).unwrap();
        let e = check(&p(0.1, 0.0, 0.0, NOW - 0.02), NOW, Some(NOW - 0.01)).unwrap_err();
        assert_eq!(
            e,
            OdometryError::OutOfOrder {
                time: NOW - 0.02,
                previous: NOW - 0.01
            }
        );
        let rpc = e.to_rpc();
        assert!(
            matches!(&rpc.data, Some(ErrorData::Odometry(d)) if d.reason == Reason::OutOfOrder && d.field == "time"),
            "{rpc:?}"
        );
    }

    #[test]
    fn the_gate_counts_each_reason_and_remembers_the_last_accepted() {
        let mut g = Gate::default();
        const MONO: f64 = 100.0;
        g.check(&p(0.2, 0.0, 0.0, NOW - 0.01), NOW, MONO).unwrap();
        g.check(&p(0.2, 0.0, 0.0, NOW - 0.02), NOW, MONO)
            .unwrap_err(); // out of order
        g.check(&p(f64::NAN, 0.0, 0.0, NOW), NOW, MONO).unwrap_err();
        g.check(&p(9.0, 0.0, 0.0, NOW), NOW, MONO).unwrap_err();
        g.check(&p(0.2, 0.0, 0.0, NOW - 2.0), NOW, MONO)
            .unwrap_err();
        g.check(&p(0.2, 0.0, 0.0, NOW + 1.0), NOW, MONO)
            .unwrap_err();
        g.unauthenticated();
        // A refused sample does not move the order check: this one is newer than the accepted.
        g.check(&p(0.3, 0.0, 0.1, NOW - 0.005), NOW, MONO).unwrap();
        let s = g.status(NOW + 0.1);
        assert_eq!(s.accepted, 2);
        assert_eq!(s.rejected, 6);
        assert_eq!(
            s.rejected_by,
            RejectedBy {
                not_finite: 1,
                too_fast: 1,
                stale: 1,
                future: 1,
                out_of_order: 1,
                unauthenticated: 1,
                not_owner: 0,
            }
        );
        assert!((s.last_age_s.unwrap() - 0.105).abs() < 1e-5, "{s:?}");
        assert_eq!(s.last_twist.unwrap().wz, 0.1);
    }

    #[test]
    fn the_order_check_follows_the_monotonic_clock_across_a_wall_clock_step() {
        let mut g = Gate::default();
        // 20 ms apart on both clocks.
        g.check(&p(0.2, 0.0, 0.0, NOW - 0.005), NOW, 10.0).unwrap();
        // The host's clock steps back 2 s: the sender's stamps and the receipt both move.
        let stepped = NOW - 2.0 + 0.02;
        g.check(&p(0.2, 0.0, 0.0, stepped - 0.005), stepped, 10.02)
            .unwrap();
        // After a step forward by 2 s, a sample whose stamp is 2 s ahead of the previous one but
        // which is older than it on the monotonic clock is out of order.
        let ahead = stepped + 2.0 + 0.02;
        let e = g
            .check(&p(0.2, 0.0, 0.0, ahead - 0.026), ahead, 10.04)
            .unwrap_err();
        assert_eq!(e.reason(), Reason::OutOfOrder, "{e}");
        g.check(&p(0.2, 0.0, 0.0, ahead - 0.005), ahead, 10.04)
            .unwrap();
        assert_eq!(g.status(ahead).accepted, 3);
        g.dropped();
        let s = g.status(ahead);
        assert_eq!((s.accepted, s.dropped), (2, 1));
    }

    #[test]
    fn params_take_null_as_not_finite_and_need_every_field() {
        let v = serde_json::json!({"vx": null, "vy": 0.0, "wz": 0.0, "time": NOW});
        let params: Params = serde_json::from_value(v).unwrap();
        assert!(params.vx.is_nan());
        let e = check(&params, NOW, None).unwrap_err();
        assert_eq!(e, OdometryError::NotFinite { field: "vx" });
        let e =
            serde_json::from_value::<Params>(serde_json::json!({"vx": 0.0, "vy": 0.0, "wz": 0.0}))
                .unwrap_err();
        assert!(e.to_string().contains("time"), "{e}");
        let e = serde_json::from_value::<Params>(
            serde_json::json!({"vx": 0.0, "vy": 0.0, "wz": 0.0, "time": NOW, "vz": 1.0}),
        )
        .unwrap_err();
        assert!(e.to_string().contains("vz"), "{e}");
    }

    #[test]
    fn the_error_data_round_trips_through_json() {
        let rpc = check(&p(0.0, 0.0, 0.0, NOW - 1.0), NOW, None)
            .unwrap_err()
            .to_rpc();
        let text = serde_json::to_string(&rpc).unwrap();
        assert!(text.contains(r#""reason":"stale""#), "{text}");
        let back: RpcError = serde_json::from_str(&text).unwrap();
        assert_eq!(back, rpc);
    }
}
