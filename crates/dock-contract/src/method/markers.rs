//! `markers`: the latest markers each scanner saw, with `scanner` and `age_ms`.

use serde::{Deserialize, Serialize};

use crate::json::MarkerJson;

/// `markers` takes no parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// The `markers` result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Markers {
    /// Marker objects as in a detect line, plus `scanner` and `age_ms`.
    pub markers: Vec<MarkerEntry>,
}

/// A marker object of a detect line ([`MarkerJson`]) with the scanner that saw it and its age.
///
/// The members are written in alphabetical order, the order the API has always sent them in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerEntry {
    /// Milliseconds since the scan came in.
    pub age_ms: u64,
    /// Marker name.
    pub marker: String,
    /// The scanner whose scan showed it.
    pub scanner: String,
    /// Station name.
    pub station: String,
    /// The marker's `centre` in base_link (m).
    pub x: f64,
    /// The marker's `centre` in base_link (m).
    pub y: f64,
    /// The station's x axis in base_link as this marker alone shows it (rad).
    pub yaw: f64,
}

impl MarkerEntry {
    /// The entry of a detect line's marker, seen by `scanner` `age_ms` ago.
    pub fn new(m: &MarkerJson, scanner: &str, age_ms: u64) -> MarkerEntry {
        MarkerEntry {
            age_ms,
            marker: m.marker.clone(),
            scanner: scanner.to_string(),
            station: m.station.clone(),
            x: m.x,
            y: m.y,
            yaw: m.yaw,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_write_the_bytes_the_map_did() {
        let m = MarkerJson {
            station: "AS1".into(),
            marker: "left".into(),
            x: 2.13345,
            y: 0.576442,
            yaw: -1.610653,
        };
        // Before it was typed: the marker object as a sorted map with two members added.
        let mut o = match serde_json::to_value(&m).unwrap() {
            serde_json::Value::Object(o) => o,
            _ => unreachable!(),
        };
        o.insert("scanner".into(), "front".into());
        o.insert("age_ms".into(), 4.into());
        let typed = serde_json::to_string(&MarkerEntry::new(&m, "front", 4)).unwrap();
        assert_eq!(typed, serde_json::to_string(&o).unwrap());
    }
}
