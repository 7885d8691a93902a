//! `[vehicle]`: the physical limits of the vehicle that carries the scanners. dockd never uses
//! a motion outside them: a twist beyond them restarts the station track, and the track's
//! check of every new station pose allows what these limits let the vehicle do in a scan.

use std::ops::Range;

use serde::Deserialize;
use toml::Spanned;

use crate::error::{ConfigError, ErrorKind};
use crate::locate;

/// `[vehicle]` as written (m/s, degrees).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawVehicle {
    pub max_speed_m_s: Option<Spanned<f64>>,
    pub max_turn_rate_deg_s: Option<Spanned<f64>>,
    pub max_accel_m_s2: Option<Spanned<f64>>,
    pub max_angular_accel_deg_s2: Option<Spanned<f64>>,
}

/// The vehicle's limits, in SI units (m/s, rad/s, m/s², rad/s²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleConfig {
    /// Fastest the vehicle drives (m/s, default 2.0).
    pub max_speed: f64,
    /// Fastest it turns (rad/s, default 120°/s).
    pub max_turn_rate: f64,
    /// Largest change of speed it makes in normal driving, speeding up or braking (m/s²,
    /// default 0.5); a harder change (an emergency stop, a bump) is a change the track does
    /// not follow but restarts on.
    pub max_accel: f64,
    /// Largest change of turn rate in normal driving (rad/s², default 60°/s²).
    pub max_angular_accel: f64,
}

/// Defaults of `[vehicle]`, in the file's units.
pub mod vehicle_defaults {
    /// `vehicle.max_speed_m_s`: faster than the usual AGV (1–1.5 m/s), slower than the
    /// 3–6 m/s a wrong track invents from a pose jump.
    pub const MAX_SPEED_M_S: f64 = 2.0;
    /// `vehicle.max_turn_rate_deg_s`: a differential-drive AGV turning on the spot.
    pub const MAX_TURN_RATE_DEG_S: f64 = 120.0;
    /// `vehicle.max_accel_m_s2`: AGV drives ramp at 0.3–0.5 m/s² to keep loads in place.
    pub const MAX_ACCEL_M_S2: f64 = 0.5;
    /// `vehicle.max_angular_accel_deg_s2`: from standing to 30°/s in half a second.
    pub const MAX_ANGULAR_ACCEL_DEG_S2: f64 = 60.0;
}

impl Default for VehicleConfig {
    fn default() -> VehicleConfig {
        use vehicle_defaults::*;
        VehicleConfig {
            max_speed: MAX_SPEED_M_S,
            max_turn_rate: MAX_TURN_RATE_DEG_S.to_radians(),
            max_accel: MAX_ACCEL_M_S2,
            max_angular_accel: MAX_ANGULAR_ACCEL_DEG_S2.to_radians(),
        }
    }
}

/// Largest `vehicle.max_speed_m_s` (m/s): 20 m/s is 72 km/h, beyond any indoor vehicle, and
/// keeps a limit from switching the check off.
pub const MAX_SPEED_LIMIT_M_S: f64 = 20.0;
/// Largest `vehicle.max_turn_rate_deg_s`: two turns a second.
pub const MAX_TURN_RATE_LIMIT_DEG_S: f64 = 720.0;
/// Largest `vehicle.max_accel_m_s2`: 2 g, beyond any braking on wheels.
pub const MAX_ACCEL_LIMIT_M_S2: f64 = 20.0;
/// Largest `vehicle.max_angular_accel_deg_s2`.
pub const MAX_ANGULAR_ACCEL_LIMIT_DEG_S2: f64 = 3600.0;

/// Validates `[vehicle]` (absent: the defaults); every value must be finite, positive and at
/// most its limit. `text` and `origin` place an error.
pub(crate) fn vehicle(
    text: &str,
    origin: &str,
    raw: Option<&RawVehicle>,
) -> Result<VehicleConfig, ConfigError> {
    use vehicle_defaults::*;
    let Some(raw) = raw else {
        return Ok(VehicleConfig::default());
    };
    let key = |v: &Option<Spanned<f64>>, name: &str, default: f64, max: f64, unit: &str| {
        let Some(v) = v else { return Ok(default) };
        let value = *v.get_ref();
        if value.is_finite() && value > 0.0 && value <= max {
            return Ok(value);
        }
        let kind = if value.is_finite() {
            ErrorKind::OutOfRange {
                value: value.to_string(),
                expected: format!("above 0 and at most {max}{unit}"),
            }
        } else {
            ErrorKind::NotFinite { value }
        };
        Err(error(text, origin, v.span(), name, kind))
    };
    Ok(VehicleConfig {
        max_speed: key(
            &raw.max_speed_m_s,
            "vehicle.max_speed_m_s",
            MAX_SPEED_M_S,
            MAX_SPEED_LIMIT_M_S,
            " m/s",
        )?,
        max_turn_rate: key(
            &raw.max_turn_rate_deg_s,
            "vehicle.max_turn_rate_deg_s",
            MAX_TURN_RATE_DEG_S,
            MAX_TURN_RATE_LIMIT_DEG_S,
            "°/s",
        )?
        .to_radians(),
        max_accel: key(
            &raw.max_accel_m_s2,
            "vehicle.max_accel_m_s2",
            MAX_ACCEL_M_S2,
            MAX_ACCEL_LIMIT_M_S2,
            " m/s²",
        )?,
        max_angular_accel: key(
            &raw.max_angular_accel_deg_s2,
            "vehicle.max_angular_accel_deg_s2",
            MAX_ANGULAR_ACCEL_DEG_S2,
            MAX_ANGULAR_ACCEL_LIMIT_DEG_S2,
            "°/s²",
        )?
        .to_radians(),
    })
}

fn error(text: &str, origin: &str, span: Range<usize>, key: &str, kind: ErrorKind) -> ConfigError {
    ConfigError {
        origin: origin.to_string(),
        location: Some(locate::location(text, span.start)),
        key: key.to_string(),
        kind: Box::new(kind),
    }
}
