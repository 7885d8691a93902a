//! The detect line's numbers from the detector's types and the clocks: what the contract
//! ([`dock_contract::json`]) cannot make without the detector, `time` or the protocol crate.
//! [`dock_api::json`](crate::json) re-exports the contract's module with these beside it;
//! `use dock_api::prelude::*` brings the extension traits into scope.

use std::fmt::Write as _;

use dock_contract::json::{ANGLE_QUANTUM_RAD, PoseJson, TwistJson, angle, length, round_to};

/// [`TwistJson`] from the detector's twist.
pub trait TwistJsonExt {
    /// From the detector's twist, rounded.
    fn from_twist(t: &dock_detect::Twist) -> TwistJson;
}

impl TwistJsonExt for TwistJson {
    fn from_twist(t: &dock_detect::Twist) -> TwistJson {
        TwistJson {
            vx: length(t.vx),
            vy: length(t.vy),
            wz: round_to(t.wz, ANGLE_QUANTUM_RAD),
        }
    }
}

/// [`PoseJson`] from the detector's pose.
pub trait PoseJsonExt {
    /// From a pose, wrapped and rounded.
    fn from_pose(pose: &dock_detect::Pose) -> PoseJson;
}

impl PoseJsonExt for PoseJson {
    fn from_pose(pose: &dock_detect::Pose) -> PoseJson {
        PoseJson {
            x: length(pose.translation.x),
            y: length(pose.translation.y),
            yaw: angle(pose.rotation.angle()),
        }
    }
}

/// The device's date and time as RFC 3339 UTC with milliseconds.
///
/// `date_days` counts days since 1972-01-01 and `time_ms` milliseconds since midnight, as in the
/// data-output header. A `time_ms` past midnight (not sent by a healthy device) carries into
/// the next day rather than being refused: the timestamp is information, not a check.
pub fn device_timestamp(date_days: u16, time_ms: u32) -> String {
    let mut s = String::new();
    device_timestamp_into(&mut s, date_days, time_ms);
    s
}

/// [`device_timestamp`] into `out` (overwritten, its buffer kept).
pub fn device_timestamp_into(out: &mut String, date_days: u16, time_ms: u32) {
    use time::macros::format_description;
    let unix_ms = sick_proto::stamp_to_unix_ms(date_days, time_ms);
    let format =
        format_description!("[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z");
    // The range is 1972 to ~2151, always four-digit years, so neither step can fail; keep a
    // readable fallback anyway rather than a panic.
    let at = time::OffsetDateTime::from_unix_timestamp_nanos(i128::from(unix_ms) * 1_000_000);
    if !at.is_ok_and(|at| format_into(out, at, format)) {
        out.clear();
        let _ = write!(out, "1972-01-01+{date_days}d+{time_ms}ms");
    }
}

/// Formats `at` into `out` (cleared first) with time's formatter; false if it failed.
fn format_into(
    out: &mut String,
    at: time::OffsetDateTime,
    format: &[time::format_description::BorrowedFormatItem<'_>],
) -> bool {
    out.clear();
    // Room for the longest of our formats in one step (a fresh string would grow three times).
    out.reserve(32);
    at.format_into(&mut StringWriter(out), format).is_ok()
}

/// `io::Write` into a `String`, for time's `format_into` (which writes ASCII pieces): no
/// `String` of its own per call, unlike `format`.
struct StringWriter<'a>(&'a mut String);

impl std::io::Write for StringWriter<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let s = std::str::from_utf8(buf)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidData, e))?;
        self.0.push_str(s);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

/// A host wall-clock instant as RFC 3339 UTC with microseconds, e.g.
/// `2026-12-13T10:00:01.260123Z` (a detect line's `host_time`). Before 1970 (a clock set
/// wrong) it writes the epoch rather than failing.
pub fn host_timestamp(at: std::time::SystemTime) -> String {
    let mut s = String::new();
    host_timestamp_into(&mut s, at);
    s
}

/// [`host_timestamp`] into `out` (overwritten, its buffer kept).
pub fn host_timestamp_into(out: &mut String, at: std::time::SystemTime) {
    use time::macros::format_description;
    let format =
        format_description!("[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:6]Z");
    let since = at.duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    let t = time::OffsetDateTime::from_unix_timestamp_nanos(since.as_nanos() as i128);
    if !t.is_ok_and(|t| format_into(out, t, format)) {
        out.clear();
        let _ = write!(out, "1970-01-01+{}us", since.as_micros());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_timestamp_has_microseconds() {
        let at = std::time::UNIX_EPOCH + std::time::Duration::from_nanos(1_765_620_001_260_123_999);
        assert_eq!(host_timestamp(at), "2025-12-13T10:00:01.260123Z");
        assert_eq!(
            host_timestamp(std::time::UNIX_EPOCH),
            "1970-01-01T00:00:00.000000Z"
        );
    }

    #[test]
    fn timestamp_counts_from_1972_in_utc_with_milliseconds() {
        assert_eq!(device_timestamp(0, 0), "1972-01-01T00:00:00.000Z");
        // 2026-12-13 is 20 070 days after 1972-01-01.
        assert_eq!(
            device_timestamp(20_070, 36_001_260),
            "2026-12-13T10:00:01.260Z"
        );
        assert_eq!(
            device_timestamp(0, 86_400_000 + 1),
            "1972-01-02T00:00:00.001Z"
        );
        assert!(device_timestamp(u16::MAX, u32::MAX).starts_with("21"));
    }

    #[test]
    fn the_contract_wraps_angles_as_the_detector_does() {
        let mut a = -40.0f64;
        while a < 40.0 {
            assert_eq!(
                dock_contract::json::wrap_angle(a).to_bits(),
                dock_detect::wrap_angle(a).to_bits(),
                "{a}"
            );
            a += 0.001_234_567;
        }
        for a in [
            f64::NAN,
            f64::INFINITY,
            -f64::INFINITY,
            std::f64::consts::PI,
            -std::f64::consts::PI,
            0.0,
            -0.0,
        ] {
            assert_eq!(
                dock_contract::json::wrap_angle(a).to_bits(),
                dock_detect::wrap_angle(a).to_bits()
            );
        }
    }
}
