//! `stations`: the latest station objects (as in a detect line) with `age_ms` and `scanners`;
//! also what `stations` notifications carry.

use serde::{Deserialize, Serialize};

use crate::health::MarkerHealthJson;
use crate::json::{CorrectionJson, MotionSource, PoseJson, StationJson, TwistJson};

/// `stations` optionally narrows to one station.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Only this station.
    #[serde(default)]
    pub station: Option<String>,
}

/// The `stations` result, and the params of a `stations` notification.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stations {
    /// One entry per station detected at least once since start (or reload), by name.
    pub stations: Vec<StationEntry>,
}

/// A station object of a detect line ([`StationJson`]) with its age.
///
/// The members are written in alphabetical order: that is the order the API has always sent
/// them in (it once built this object as a sorted JSON map), and clients may diff the bytes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationEntry {
    /// Milliseconds since the scan that produced it came in.
    pub age_ms: u64,
    /// What the vehicle must still move, from `dock_filtered`.
    pub correction: CorrectionJson,
    /// The docking pose in base_link from this scan.
    pub dock: PoseJson,
    /// The moving average of `dock` over the station's filter window.
    pub dock_filtered: PoseJson,
    /// The filter holds this scan's pose back as a possible outlier ([`StationJson::held`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held: bool,
    /// The health of the station's markers' tape ([`StationJson::marker_health`]); absent when
    /// not tracked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marker_health: Option<MarkerHealthJson>,
    /// Names of the markers used.
    pub markers: Vec<String>,
    /// Where the scan's twist came from ([`StationJson::motion`]).
    #[serde(default)]
    pub motion: MotionSource,
    /// Beams used by the fit.
    pub points: usize,
    /// The station frame in base_link.
    pub pose: PoseJson,
    /// RMS point-to-face distance of the fit (m).
    pub rms: f64,
    /// Names of the scanners whose scans the fit used.
    pub scanners: Vec<String>,
    /// Station name.
    pub station: String,
    /// The tape range bias the fit removed (m), [`StationJson::tape_bias`].
    #[serde(default)]
    pub tape_bias: f64,
    /// Its standard error (m), null when configured or not yet measured.
    #[serde(default)]
    pub tape_bias_std: Option<f64>,
    /// The scan's twist ([`StationJson::twist`]).
    #[serde(default)]
    pub twist: TwistJson,
}

impl StationEntry {
    /// The entry of a detect line's station object, `age_ms` after its scan came in.
    pub fn new(s: &StationJson, age_ms: u64) -> StationEntry {
        StationEntry {
            age_ms,
            correction: s.correction,
            dock: s.dock,
            dock_filtered: s.dock_filtered,
            held: s.held,
            marker_health: s.marker_health.clone(),
            markers: s.markers.clone(),
            motion: s.motion,
            points: s.points,
            pose: s.pose,
            rms: s.rms,
            scanners: s.scanners.clone(),
            station: s.station.clone(),
            tape_bias: s.tape_bias,
            tape_bias_std: s.tape_bias_std,
            twist: s.twist,
        }
    }
}

/// The params of a `stations` notification about one detect line's stations, borrowed from
/// it: writes the same bytes as the [`Stations`] of `StationEntry::new(s, 0)` for each of them,
/// without copying a name (the daemon sends one per detection).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct StationsOf<'a> {
    /// The line's station objects.
    #[serde(serialize_with = "entries_of")]
    pub stations: &'a [StationJson],
}

/// [`StationEntry`]'s members, in its order, borrowed from the station object.
#[derive(Serialize)]
struct EntryOf<'a> {
    age_ms: u64,
    correction: &'a CorrectionJson,
    dock: &'a PoseJson,
    dock_filtered: &'a PoseJson,
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    held: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    marker_health: &'a Option<MarkerHealthJson>,
    markers: &'a [String],
    motion: MotionSource,
    points: usize,
    pose: &'a PoseJson,
    rms: f64,
    scanners: &'a [String],
    station: &'a str,
    tape_bias: f64,
    tape_bias_std: Option<f64>,
    twist: &'a TwistJson,
}

fn entries_of<S: serde::Serializer>(stations: &&[StationJson], ser: S) -> Result<S::Ok, S::Error> {
    ser.collect_seq(stations.iter().map(|s| EntryOf {
        age_ms: 0,
        correction: &s.correction,
        dock: &s.dock,
        dock_filtered: &s.dock_filtered,
        held: s.held,
        marker_health: &s.marker_health,
        markers: &s.markers,
        motion: s.motion,
        points: s.points,
        pose: &s.pose,
        rms: s.rms,
        scanners: &s.scanners,
        station: &s.station,
        tape_bias: s.tape_bias,
        tape_bias_std: s.tape_bias_std,
        twist: &s.twist,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::json::{CorrectionJson, PoseJson};

    /// The entry as the API built it before it was typed: the station object as a sorted JSON
    /// map with `age_ms` and `scanners` inserted. The typed entry must write the same bytes.
    fn as_map(s: &StationJson, age_ms: u64) -> String {
        let mut o = match serde_json::to_value(s).unwrap() {
            serde_json::Value::Object(o) => o,
            _ => unreachable!(),
        };
        o.insert("age_ms".into(), age_ms.into());
        o.insert("scanners".into(), s.scanners.clone().into());
        serde_json::to_string(&o).unwrap()
    }

    #[test]
    fn entries_write_the_bytes_the_map_did() {
        let pose = PoseJson {
            x: 1.25,
            y: -0.003,
            yaw: -1.25,
        };
        let mut s = StationJson {
            station: "AS1".into(),
            markers: vec!["left".into(), "right".into()],
            pose,
            rms: 0.0028595,
            points: 162,
            dock: pose,
            dock_filtered: pose,
            correction: CorrectionJson::new(1.5, 0.05, -0.035),
            scanners: vec!["front".into(), "rear".into()],
            held: false,
            motion: MotionSource::None,
            twist: TwistJson::default(),
            tape_bias: 0.003,
            tape_bias_std: Some(0.0001),
            marker_health: None,
        };
        for held in [false, true] {
            s.held = held;
            let typed = serde_json::to_string(&StationEntry::new(&s, 17)).unwrap();
            assert_eq!(typed, as_map(&s, 17));
            let back: StationEntry = serde_json::from_str(&typed).unwrap();
            assert_eq!(back, StationEntry::new(&s, 17));
        }
    }

    #[test]
    fn borrowed_notification_params_write_the_same_bytes() {
        let pose = PoseJson {
            x: 2.0499,
            y: -0.0216,
            yaw: -1.6055,
        };
        let mut a = StationJson {
            station: "AS1".into(),
            markers: vec!["left".into(), "right".into()],
            pose,
            rms: 0.00285,
            points: 162,
            dock: pose,
            dock_filtered: pose,
            correction: CorrectionJson::new(1.4994, 0.0501, -0.035),
            scanners: vec!["front".into()],
            held: false,
            motion: MotionSource::Track,
            twist: TwistJson::default(),
            tape_bias: 0.0,
            tape_bias_std: None,
            marker_health: None,
        };
        let mut b = a.clone();
        b.station = "AS2".into();
        b.held = true;
        b.tape_bias_std = Some(0.0002);
        a.markers.clear();
        for stations in [vec![], vec![a.clone()], vec![a, b]] {
            let owned = Stations {
                stations: stations.iter().map(|s| StationEntry::new(s, 0)).collect(),
            };
            let borrowed = StationsOf {
                stations: &stations,
            };
            assert_eq!(
                serde_json::to_string(&borrowed).unwrap(),
                serde_json::to_string(&owned).unwrap()
            );
        }
    }
}
