//! The ground truth written beside a synthesized capture (`truth.jsonl`, one line per scan).
//!
//! All poses of a station are in base_link; the correction is computed from the exact docking
//! pose D exactly as docs/concepts.md ("The correction, exactly") computes it from the filtered one:
//! `(dx, dy) = R(D.yaw)^T (D.x, D.y)`, `dyaw = D.yaw`. Angles are radians in (−π, π].

use dock_detect::Pose;
use serde::{Deserialize, Serialize};

/// A pose as JSON: metres and radians.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseJson {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Yaw (rad, in (−π, π]).
    pub yaw: f64,
}

impl From<&Pose> for PoseJson {
    fn from(p: &Pose) -> Self {
        PoseJson {
            x: p.translation.x,
            y: p.translation.y,
            yaw: wrap(p.rotation.angle()),
        }
    }
}

/// The correction still to drive (docs/concepts.md, "The correction, exactly").
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Correction {
    /// Along the docking pose's x axis (m).
    pub dx: f64,
    /// Along the docking pose's y axis (m).
    pub dy: f64,
    /// Rotation (rad).
    pub dyaw: f64,
}

impl Correction {
    /// The correction for docking pose `d` in base_link. The same formula as
    /// `dock_detect::correction`, but from the rotation's stored cosine and sine rather than
    /// ones re-derived from its angle: switching changes the committed truth files' last digits.
    pub fn from_dock(d: &Pose) -> Correction {
        let t = d.rotation.inverse() * d.translation.vector;
        Correction {
            dx: t.x,
            dy: t.y,
            dyaw: wrap(d.rotation.angle()),
        }
    }
}

/// How many beams hit one face.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceTruth {
    /// The face's code.
    pub code: u32,
    /// Beams whose centre ray hit the face (mixed pixels excluded).
    pub beams: u32,
}

/// A marker's centre in base_link.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerTruth {
    /// Marker name.
    pub marker: String,
    /// Centre x in base_link (m).
    pub x: f64,
    /// Centre y in base_link (m).
    pub y: f64,
    /// Per face, in model order.
    pub faces: Vec<FaceTruth>,
}

/// One station as this scan sees it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationTruth {
    /// Station name.
    pub station: String,
    /// Station frame in base_link.
    pub pose: PoseJson,
    /// Marker centres in base_link.
    pub markers: Vec<MarkerTruth>,
    /// The docking pose in base_link.
    pub dock: PoseJson,
    /// The correction from the exact docking pose.
    pub correction: Correction,
}

/// One line of `truth.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScanTruth {
    /// Scanner name.
    pub scanner: String,
    /// Scan number in the data-output header.
    pub scan_number: u32,
    /// Sequence number in the data-output header.
    pub sequence: u32,
    /// Identification in the datagram headers.
    pub identification: u32,
    /// Seconds from the start of the capture to the start of this scan.
    pub time_s: f64,
    /// Device timestamp (when the instance was created), RFC 3339 with milliseconds.
    pub timestamp: String,
    /// The instant `vehicle` and `stations` refer to, seconds from the start of the capture:
    /// the scan's last beam, the instant of dockd's poses (`timestamp + pose_offset_s`, with
    /// `timestamp` the first beam). Written only for scenes in which the vehicle moves during
    /// the sweep (a twist); otherwise the vehicle stands still during the scan and the truth
    /// holds at its start, `time_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_s: Option<f64>,
    /// base_link in the world at `reference_s`, or at the start of the scan without it.
    pub vehicle: PoseJson,
    /// Every placed station.
    pub stations: Vec<StationTruth>,
    /// The motion profile at `reference_s` (profile scenes only, written last).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionTruth>,
}

/// Where a motion profile is at a scan's reference instant: the segment, when its motion
/// began (the last change: a stop, a start, a ramp's start or end, a new turn rate, a jump),
/// and the twist (base_link) at that instant.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionTruth {
    /// Index of the segment (`[[vehicle.segment]]`, from 0).
    pub segment: usize,
    /// Start of that segment, seconds from the start of the capture.
    pub change_s: f64,
    /// Forward speed (m/s).
    pub vx: f64,
    /// Leftward speed (m/s).
    pub vy: f64,
    /// Turn rate (rad/s).
    pub wz: f64,
}

/// Wraps an angle to (−π, π]: the detector's own wrap, so truth and detect lines agree on
/// the interval.
pub use dock_detect::wrap_angle as wrap;

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    #[test]
    fn correction_of_a_docked_vehicle_is_zero() {
        let c = Correction::from_dock(&Pose::identity());
        assert_eq!((c.dx, c.dy, c.dyaw), (0.0, 0.0, 0.0));
    }

    #[test]
    fn correction_is_in_the_docking_pose_axes() {
        // Dock 1 m to the left, turned +90°: in its own axes that is 1 m straight ahead.
        let d = Pose::new(Vector2::new(0.0, 1.0), std::f64::consts::FRAC_PI_2);
        let c = Correction::from_dock(&d);
        assert!((c.dx - 1.0).abs() < 1e-12 && c.dy.abs() < 1e-12);
        assert!((c.dyaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn wrap_gives_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((wrap(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap(0.5) - 0.5).abs() < 1e-12);
    }
}
