//! The JSON of a detect line: what `dockctl detect` prints and what the API's `scan`
//! notifications and `stations` / `markers` replies carry (fields in `docs/api.md`); the
//! rounding every written number goes through. The `scan` method's bigger picture is
//! [`crate::picture::ScanPicture`].
//!
//! # Format (JSON Lines)
//!
//! `dockctl detect` writes one [`DetectLine`] per completed scan, as one JSON object on one line
//! (UTF-8, terminated by `\n`), in capture order:
//!
//! ```json
//! {"scanner":"front","scan_number":42,"sequence":42,"timestamp":"2026-12-13T10:00:01.260Z",
//!  "segments":[{"code":7,"from":[1.0,0.75],"to":[1.0,0.54],"points":61}],
//!  "markers":[{"station":"AS1","marker":"left","x":1.06,"y":0.60,"yaw":-1.571}],
//!  "stations":[{"station":"AS1","markers":["left","right"],
//!    "pose":{"x":1.0,"y":0.0,"yaw":-1.5708},"rms":0.0021,"points":240,
//!    "dock":{"x":0.45,"y":0.0,"yaw":0.0},"dock_filtered":{"x":0.45,"y":0.0,"yaw":0.0},
//!    "correction":{"dx":0.45,"dy":0.0,"dyaw":0.0}}]}
//! ```
//! (wrapped here for reading; on the wire each object is a single line).
//!
//! - `scanner`: the configured scanner name; `scan_number`, `sequence`: from the device's
//!   data-output header.
//! - `timestamp`: the device's date and time (days since 1972-01-01 and ms since midnight) as
//!   RFC 3339 UTC with milliseconds. A scanner without time synchronisation counts days from
//!   power-on, so the date then lies in the 1970s.
//! - `segments`: the coded faces found, in base_link (m): `code` read from `from` to `to`,
//!   `points` the beams on the face.
//! - `markers`: each marker found: its `centre` in base_link (`x`, `y`, m) and `yaw`, the
//!   station's x axis as that marker alone shows it (rad).
//! - `stations`: each station fitted: `markers` used (names), `pose` (the station frame in
//!   base_link), `rms` (RMS point-to-face distance of the fit, m), `points` (beams used), `dock`
//!   (the docking pose in base_link for this scan), `dock_filtered` (its moving average over the
//!   station's `filter_window`), `correction` (what the vehicle must still move, in the docking
//!   pose's axes: `dx`, `dy` in m, `dyaw` in rad), and `scanners`, the scanners whose scans the
//!   fit used (this line's scanner first, then others fused because their scans were fresh).
//!
//! All lengths are metres, all angles radians, counter-clockwise, wrapped to (−π, π]. Lengths
//! are rounded to the micrometre and angles to the microradian ([`LENGTH_QUANTUM_M`],
//! [`ANGLE_QUANTUM_RAD`]), three orders of magnitude below the detector's accuracy, so lines
//! stay short and diff well. Empty lists are written as `[]`, never left out.

use serde::{Deserialize, Serialize};

/// Lengths are rounded to this (1 µm), far below the detector's accuracy (~0.1 mm).
pub const LENGTH_QUANTUM_M: f64 = 1e-6;
/// Angles are rounded to this (1 µrad, 0.00006°), far below the detector's accuracy.
pub const ANGLE_QUANTUM_RAD: f64 = 1e-6;
/// `rms` is rounded to this (0.1 µm): it is often well below a millimetre.
pub const RMS_QUANTUM_M: f64 = 1e-7;

/// One detect line: everything found in one scan (plus fresh scans of other scanners).
/// The default is an empty line, for `Pipeline::on_instance_into` to fill.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DetectLine {
    /// Configured scanner name.
    pub scanner: String,
    /// The device's scan number.
    pub scan_number: u32,
    /// The device's per-channel sequence number.
    pub sequence: u32,
    /// Device time as RFC 3339 UTC with milliseconds, e.g. `2026-12-13T10:00:01.260Z`.
    pub timestamp: String,
    /// Coded faces found, in base_link.
    pub segments: Vec<FaceJson>,
    /// Markers found.
    pub markers: Vec<MarkerJson>,
    /// Stations fitted.
    pub stations: Vec<StationJson>,
    /// The poses of this line refer to the instant `timestamp + pose_offset_s` (s, scanner
    /// clock): the scan's last beam, `(beams − 1) × interbeam period` after its first
    /// (`timestamp`). Every beam was moved to that instant with the vehicle's twist
    /// (`StationJson::motion`). An addition to the contract (written last).
    #[serde(default)]
    pub pose_offset_s: f64,
    /// The instant `timestamp + pose_offset_s` on the host's clock, as RFC 3339 UTC with
    /// microseconds (see `host_timestamp`): the scanner's clock filter's mapping
    /// (`crate::clock`; the daemon's wall clock, `dockctl detect`'s capture stamps), from
    /// the first scan on (until the filter is locked, the first 32 scans and after a jump of
    /// the scanner's clock, with the larger bound of `ClockSync::estimate`). Absent for a scan
    /// the filter held back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_time: Option<String>,
}

/// A coded face found in the scan, in base_link (a detect line's `segments` entry: the
/// API calls them segments, see `docs/api.md`; every one is a face of a model's length with a model code).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceJson {
    /// The code read from `from` to `to` (most significant bit at `from`).
    pub code: u32,
    /// Start of the face (m).
    pub from: [f64; 2],
    /// End of the face (m).
    pub to: [f64; 2],
    /// Beams on the face.
    pub points: usize,
}

/// A marker found in the scan.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerJson {
    /// Station name.
    pub station: String,
    /// Marker name.
    pub marker: String,
    /// The marker's `centre` in base_link (m).
    pub x: f64,
    /// The marker's `centre` in base_link (m).
    pub y: f64,
    /// The station's x axis in base_link as this marker alone shows it (rad).
    pub yaw: f64,
}

/// A station fitted to the faces found.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StationJson {
    /// Station name.
    pub station: String,
    /// Names of the markers used.
    pub markers: Vec<String>,
    /// The station frame in base_link.
    pub pose: PoseJson,
    /// RMS point-to-face distance of the fit (m).
    pub rms: f64,
    /// Beams used by the fit.
    pub points: usize,
    /// The docking pose in base_link from this scan.
    pub dock: PoseJson,
    /// The moving average of `dock` over the station's filter window.
    pub dock_filtered: PoseJson,
    /// What the vehicle must still move, from `dock_filtered`.
    pub correction: CorrectionJson,
    /// Names of the scanners whose scans the fit used (this one first). An addition to the
    /// station object of docs/api.md; readers that do not know it may ignore it.
    #[serde(default)]
    pub scanners: Vec<String>,
    /// True when this scan's docking pose jumped from the filter's mean by more than its gate
    /// (`dock_detect::filter::GATE_M`, `GATE_RAD`) and waits for the next detection to confirm
    /// it: `dock_filtered` and `correction` are then still the mean before it, and `verify`
    /// and `teach` skip the scan. Written only when true (an addition to the original station object).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held: bool,
    /// Where the twist the scan was compensated with came from. An addition to the contract.
    #[serde(default)]
    pub motion: MotionSource,
    /// The twist the scan's beams were moved to the line's instant with, and the filter's
    /// window carried with (base_link, m/s and rad/s). An addition to the contract.
    #[serde(default)]
    pub twist: TwistJson,
    /// The tape range bias the fit subtracted from this scan's tape points, along their beams
    /// (m): self-calibrated from the mixed-code faces (0 until enough faces were seen), or the
    /// configured `tape_range_correction_m`. See `docs/markers.md`.
    #[serde(default)]
    pub tape_bias: f64,
    /// Standard error of `tape_bias` (m); null when it is configured or not yet measured.
    #[serde(default)]
    pub tape_bias_std: Option<f64>,
    /// Why `motion` is what it is for this station: which estimate was used, or why none was.
    /// An addition to the contract.
    #[serde(default)]
    pub motion_state: MotionState,
    /// While `motion_state` is `restarted`: what restarted this station's track. An addition
    /// to the contract.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion_restart_reason: Option<RestartReason>,
    /// Restarts of this station's track so far (all reasons). An addition to the contract.
    #[serde(default)]
    pub motion_restarts: u64,
    /// Fresh odometry is in use, and this station's poses show a different motion for several
    /// scans (e.g. odometry says 0.3 m/s while the station stands still). The odometry is
    /// still used; this says it is in doubt. An addition to the contract.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub motion_disagrees: bool,
    /// The health of the station's markers' tape over its last detections (written by the
    /// daemon after the fit, see `dock_api::health::MarkerHealthJson`). Absent when not
    /// tracked (`dockctl detect`, the studies).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker_health: Option<crate::health::MarkerHealthJson>,
}

/// Why a station object's motion is what it is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionState {
    /// Fresh odometry moved the beams.
    Odometry,
    /// The station track's twist moved the beams: it is significant and within the vehicle's
    /// limits, and the newest poses fit it.
    Track,
    /// The track has enough poses and they show no significant motion: the vehicle stands.
    Standing,
    /// Too few poses yet (a new track, or one after a gap): no motion is used.
    #[default]
    NotSignificant,
    /// The track restarted (see `motion_restart_reason`) and is not significant again yet: no
    /// motion is used until it is.
    Restarted,
    /// The track estimate is off (`[detector] motion_track = false`) and no odometry is fresh.
    Off,
}

/// What restarted a station track.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RestartReason {
    /// The pose moved farther from the prediction than the vehicle can drive in the time
    /// between (at `vehicle.max_speed_m_s` and `max_turn_rate_deg_s`): a pose jump, e.g. a
    /// relocated vehicle or a capture of several approaches.
    Jump,
    /// The pose is off the prediction by more than the fit's noise and the vehicle's
    /// acceleration limits allow: the motion changed (a stop, a start, a change of turn rate).
    Change,
    /// The track's twist is beyond the vehicle's limits.
    Limits,
}

/// Where a scan's twist came from, in order of preference.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MotionSource {
    /// Odometry pushed by the vehicle (the `odometry` method), fresh.
    Odometry,
    /// dockd's own estimate from consecutive fitted poses of a station.
    Track,
    /// Neither: the vehicle is taken to stand still.
    #[default]
    None,
}

/// A twist in base_link as written in JSON: m/s (rounded to [`LENGTH_QUANTUM_M`] per second)
/// and rad/s (to [`ANGLE_QUANTUM_RAD`] per second).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistJson {
    /// Forward speed (m/s).
    pub vx: f64,
    /// Leftward speed (m/s).
    pub vy: f64,
    /// Turn rate (rad/s).
    pub wz: f64,
}

/// A pose: translation (m) and yaw (rad, (−π, π]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Yaw (rad).
    pub yaw: f64,
}

/// The correction in the docking pose's axes (docs/concepts.md, "The correction, exactly").
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CorrectionJson {
    /// Along the docking pose's x axis (m).
    pub dx: f64,
    /// Along its y axis (m).
    pub dy: f64,
    /// Rotation still needed (rad).
    pub dyaw: f64,
}

impl CorrectionJson {
    /// From the components, wrapped and rounded.
    pub fn new(dx: f64, dy: f64, dyaw: f64) -> CorrectionJson {
        CorrectionJson {
            dx: length(dx),
            dy: length(dy),
            dyaw: angle(dyaw),
        }
    }
}

/// `code` as `bits` binary digits, most significant first.
pub fn bit_string(code: u32, bits: u32) -> String {
    (0..bits)
        .rev()
        .map(|k| if (code >> k) & 1 == 1 { '1' } else { '0' })
        .collect()
}

/// An angle wrapped to (−π, π]; not finite stays as it is. The same arithmetic as the
/// detector's `dock_detect::wrap_angle` (`dock-api` tests that the two agree bit for bit), so
/// that this crate needs no detector.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let two_pi = std::f64::consts::TAU;
    let mut w = a.rem_euclid(two_pi); // [0, 2π)
    if w > std::f64::consts::PI {
        w -= two_pi;
    }
    w
}

/// Rounds `v` to a multiple of `quantum` (a power of ten), never to −0.
pub fn round_to(v: f64, quantum: f64) -> f64 {
    // Dividing by the (exact) power of ten gives the double nearest the decimal, which prints
    // short ("1.230601"); multiplying by the inexact quantum would not.
    let scale = (1.0 / quantum).round();
    let r = (v * scale).round() / scale;
    // Rounding can leave -0.0, which prints as "-0.0"; zero is zero.
    if r == 0.0 { 0.0 } else { r }
}

/// A length (m) as written in JSON: rounded to [`LENGTH_QUANTUM_M`].
pub fn length(v: f64) -> f64 {
    round_to(v, LENGTH_QUANTUM_M)
}

/// An RMS (m) as written in JSON: rounded to [`RMS_QUANTUM_M`].
pub fn rms(v: f64) -> f64 {
    round_to(v, RMS_QUANTUM_M)
}

/// An angle (rad) as written in JSON: wrapped to (−π, π] and rounded to [`ANGLE_QUANTUM_RAD`].
/// Rounding may carry an angle just below π up to π, never past it.
pub fn angle(a: f64) -> f64 {
    let r = round_to(wrap_angle(a), ANGLE_QUANTUM_RAD);
    // −π rounds to a value just beyond −π; the interval is (−π, π], so that is +π.
    if r <= -std::f64::consts::PI {
        std::f64::consts::PI
    } else {
        r.min(std::f64::consts::PI)
    }
}

/// A point (m) as written in JSON.
pub fn point(x: f64, y: f64) -> [f64; 2] {
    [length(x), length(y)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn angles_wrap_to_minus_pi_exclusive_pi_inclusive() {
        assert_eq!(angle(PI), PI);
        assert_eq!(angle(-PI), PI);
        assert_eq!(angle(3.0 * PI), PI);
        assert!((angle(-PI + 0.5) - (-PI + 0.5)).abs() < 1e-6);
        assert!((angle(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert_eq!(angle(-1e-9), 0.0);
        assert!(angle(-1e-9).is_sign_positive());
        for k in -20..=20 {
            let a = angle(f64::from(k) * 0.7);
            assert!(a > -PI && a <= PI, "{a}");
        }
    }

    #[test]
    fn lengths_round_to_the_micrometre() {
        assert_eq!(length(1.000_000_4), 1.0);
        assert_eq!(length(-0.000_000_4), 0.0);
        assert_eq!(rms(0.002_100_04), 0.002_1);
        assert_eq!(
            serde_json::to_string(&length(1.230_600_999_999_999_8)).unwrap(),
            "1.230601"
        );
        assert_eq!(
            serde_json::to_string(&angle(-1.518_430_999_999_999_9)).unwrap(),
            "-1.518431"
        );
    }

    #[test]
    fn detect_line_serializes_with_the_documented_keys_in_order() {
        let line = DetectLine {
            scanner: "front".into(),
            scan_number: 42,
            sequence: 42,
            timestamp: "2026-12-13T10:00:01.260Z".into(),
            segments: vec![FaceJson {
                code: 7,
                from: [1.0, 0.75],
                to: [1.0, 0.54],
                points: 61,
            }],
            markers: vec![MarkerJson {
                station: "AS1".into(),
                marker: "left".into(),
                x: 1.06,
                y: 0.6,
                yaw: -1.571,
            }],
            stations: vec![StationJson {
                station: "AS1".into(),
                markers: vec!["left".into(), "right".into()],
                pose: PoseJson {
                    x: 1.0,
                    y: 0.0,
                    yaw: -1.25,
                },
                rms: 0.0021,
                points: 240,
                dock: PoseJson {
                    x: 0.45,
                    y: 0.0,
                    yaw: 0.0,
                },
                dock_filtered: PoseJson {
                    x: 0.45,
                    y: 0.0,
                    yaw: 0.0,
                },
                correction: CorrectionJson::new(0.45, 0.0, 0.0),
                scanners: vec!["front".into()],
                held: false,
                motion: MotionSource::Track,
                twist: TwistJson {
                    vx: 0.5,
                    vy: 0.0,
                    wz: -0.01,
                },
                tape_bias: 0.003,
                tape_bias_std: Some(0.0001),
                ..Default::default()
            }],
            pose_offset_s: 0.022,
            host_time: None,
        };
        let text = serde_json::to_string(&line).unwrap();
        let expected = concat!(
            r#"{"scanner":"front","scan_number":42,"sequence":42,"timestamp":"2026-12-13T10:00:01.260Z","#,
            r#""segments":[{"code":7,"from":[1.0,0.75],"to":[1.0,0.54],"points":61}],"#,
            r#""markers":[{"station":"AS1","marker":"left","x":1.06,"y":0.6,"yaw":-1.571}],"#,
            r#""stations":[{"station":"AS1","markers":["left","right"],"#,
            r#""pose":{"x":1.0,"y":0.0,"yaw":-1.25},"rms":0.0021,"points":240,"#,
            r#""dock":{"x":0.45,"y":0.0,"yaw":0.0},"dock_filtered":{"x":0.45,"y":0.0,"yaw":0.0},"#,
            r#""correction":{"dx":0.45,"dy":0.0,"dyaw":0.0},"scanners":["front"],"#,
            r#""motion":"track","twist":{"vx":0.5,"vy":0.0,"wz":-0.01},"#,
            r#""tape_bias":0.003,"tape_bias_std":0.0001,"motion_state":"not_significant","#,
            r#""motion_restarts":0}],"pose_offset_s":0.022}"#
        );
        assert_eq!(text, expected);
        let back: DetectLine = serde_json::from_str(&text).unwrap();
        assert_eq!(back, line);
        // The daemon's host time comes last, and only when set.
        let mut hosted = line.clone();
        hosted.host_time = Some("2026-12-13T10:00:01.261234Z".into());
        let text = serde_json::to_string(&hosted).unwrap();
        assert!(
            text.ends_with(r#"],"pose_offset_s":0.022,"host_time":"2026-12-13T10:00:01.261234Z"}"#),
            "{text}"
        );
        // A held pose says so; readers of the documented object read it back as not held.
        let mut held = line.clone();
        held.stations[0].held = true;
        let text = serde_json::to_string(&held).unwrap();
        assert!(
            text.contains(r#""scanners":["front"],"held":true,"motion""#),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<DetectLine>(&text).unwrap(), held);
    }
}
