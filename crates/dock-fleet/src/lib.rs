//! The fleet as seen on the broker: what every vehicle's dockd published under
//! `dockd/<vehicle>/` (see `docs/fleet.md`), folded into one view.
//!
//! [`Fleet`] is pure: it takes each message with the time it came (`now`, from the caller's
//! clock) and never touches a socket, so that the binary (`dockctl-fleet`, run as
//! `dockctl fleet`) and tests share it. Payloads are the API's JSON, read back into the API's
//! own types (`dock_contract`); a message that does not parse is counted and otherwise ignored.

#![forbid(unsafe_code)]

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use dock_contract::method::stations::StationEntry;
use dock_contract::method::status::Status;
use dock_contract::method::verify::Verify;
use serde::Serialize;

/// The topic filters that cover everything dockd publishes.
pub const FILTERS: [&str; 4] = [
    "dockd/+/online",
    "dockd/+/status",
    "dockd/+/stations/+",
    "dockd/+/verify/+",
];

/// Most vehicles followed: anyone who may publish on the broker can invent vehicles; a real
/// fleet has tens to hundreds. Messages of further vehicles are counted as refused.
pub const MAX_VEHICLES: usize = 1000;

/// Most stations followed per vehicle: dockd's own limit of stations in one configuration.
pub const MAX_STATIONS_PER_VEHICLE: usize = 64;

/// What one message was.
#[derive(Debug, PartialEq, Eq)]
pub enum Outcome {
    /// It changed the view.
    Changed,
    /// Not a dockd topic (ignored, not counted).
    Ignored,
}

/// Why a message was refused (counted in [`FleetView::refused`]).
#[derive(Debug, thiserror::Error)]
pub enum Refused {
    /// The payload is not what the topic carries.
    #[error("{topic}: payload is not {expected}: {why}")]
    Payload {
        /// The topic.
        topic: String,
        /// What it should carry.
        expected: &'static str,
        /// The parser's reason.
        why: String,
    },
    /// A limit on vehicles or stations was reached.
    #[error("{topic}: more than {max} {what}; not followed")]
    TooMany {
        /// The topic.
        topic: String,
        /// "vehicles" or "stations of one vehicle".
        what: &'static str,
        /// The limit.
        max: usize,
    },
}

/// One vehicle.
#[derive(Debug, Default)]
struct Vehicle {
    online: Option<bool>,
    last_seen: Duration,
    status: Option<Status>,
    stations: BTreeMap<String, (Duration, StationEntry)>,
    verify: BTreeMap<String, (Duration, Verify)>,
}

/// Everything received so far, by vehicle.
#[derive(Debug, Default)]
pub struct Fleet {
    vehicles: BTreeMap<String, Vehicle>,
    refused: u64,
}

impl Fleet {
    /// Folds in one message received at `now` (any monotonic clock, the same for every call).
    pub fn on_message(
        &mut self,
        topic: &str,
        payload: &[u8],
        now: Duration,
    ) -> Result<Outcome, Refused> {
        let r = self.apply(topic, payload, now);
        if r.is_err() {
            self.refused += 1;
        }
        r
    }

    fn apply(&mut self, topic: &str, payload: &[u8], now: Duration) -> Result<Outcome, Refused> {
        let parts: Vec<&str> = topic.split('/').collect();
        let (vehicle, rest) = match parts.as_slice() {
            ["dockd", v, rest @ ..] if !v.is_empty() && !rest.is_empty() => (*v, rest),
            _ => return Ok(Outcome::Ignored),
        };
        let bad = |expected, why: String| Refused::Payload {
            topic: topic.to_string(),
            expected,
            why,
        };
        if !self.vehicles.contains_key(vehicle) && self.vehicles.len() >= MAX_VEHICLES {
            return Err(Refused::TooMany {
                topic: topic.to_string(),
                what: "vehicles",
                max: MAX_VEHICLES,
            });
        }
        let v = self.vehicles.entry(vehicle.to_string()).or_default();
        match rest {
            ["online"] => {
                v.online = Some(match payload {
                    b"true" => true,
                    b"false" => false,
                    _ => {
                        return Err(bad(
                            "true or false",
                            String::from_utf8_lossy(payload).into(),
                        ));
                    }
                });
            }
            ["status"] => {
                let s =
                    serde_json::from_slice(payload).map_err(|e| bad("a status", e.to_string()))?;
                v.status = Some(s);
            }
            ["stations", station] => {
                let e: StationEntry = serde_json::from_slice(payload)
                    .map_err(|e| bad("a station entry", e.to_string()))?;
                insert_capped(&mut v.stations, station, (now, e), topic)?;
            }
            ["verify", station] => {
                let r: Verify = serde_json::from_slice(payload)
                    .map_err(|e| bad("a verify result", e.to_string()))?;
                insert_capped(&mut v.verify, station, (now, r), topic)?;
            }
            _ => return Ok(Outcome::Ignored),
        }
        // The broker's last will is the broker speaking, not the vehicle: it says when the
        // vehicle was lost, so it does count as the last time anything was heard of it.
        v.last_seen = now;
        Ok(Outcome::Changed)
    }

    /// The view at `now` (ages from the times the messages came).
    pub fn view(&self, now: Duration) -> FleetView {
        let ago =
            |t: Duration| u64::try_from(now.saturating_sub(t).as_millis()).unwrap_or(u64::MAX);
        FleetView {
            vehicles: self
                .vehicles
                .iter()
                .map(|(name, v)| VehicleView {
                    vehicle: name.clone(),
                    online: v.online,
                    last_seen_ms: ago(v.last_seen),
                    scanners: v.status.as_ref().map_or_else(Vec::new, |s| {
                        s.scanners
                            .iter()
                            .map(|sc| ScannerView {
                                name: sc.name.clone(),
                                state: sc.state,
                                scan_rate_hz: sc.scan_rate_hz,
                            })
                            .collect()
                    }),
                    stations: v
                        .stations
                        .values()
                        .map(|(t, e)| StationView {
                            received_ms: ago(*t),
                            entry: e.clone(),
                        })
                        .collect(),
                    verify: v.verify.values().map(|(_, r)| r.clone()).collect(),
                })
                .collect(),
            refused: self.refused,
        }
    }
}

fn insert_capped<T>(
    map: &mut BTreeMap<String, T>,
    key: &str,
    value: T,
    topic: &str,
) -> Result<(), Refused> {
    if !map.contains_key(key) && map.len() >= MAX_STATIONS_PER_VEHICLE {
        return Err(Refused::TooMany {
            topic: topic.to_string(),
            what: "stations of one vehicle",
            max: MAX_STATIONS_PER_VEHICLE,
        });
    }
    map.insert(key.to_string(), value);
    Ok(())
}

/// The fleet at one moment: what `dockctl fleet --json` prints, one line per change.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FleetView {
    /// By vehicle name.
    pub vehicles: Vec<VehicleView>,
    /// Messages refused so far (bad payload, over a limit).
    pub refused: u64,
}

/// One vehicle in the view.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VehicleView {
    /// The vehicle name (`mqtt.vehicle` of its dockd).
    pub vehicle: String,
    /// Its retained `online` (false: its dockd stopped or the broker lost it); null before any.
    pub online: Option<bool>,
    /// Milliseconds since any message of it came.
    pub last_seen_ms: u64,
    /// Its scanners, from its latest `status`.
    pub scanners: Vec<ScannerView>,
    /// The latest entry of each station it has seen, by name.
    pub stations: Vec<StationView>,
    /// The latest `verify` result of each station, by name.
    pub verify: Vec<Verify>,
}

/// A scanner in the view (from `status`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ScannerView {
    /// Name.
    pub name: String,
    /// "waiting", "streaming" or "silent".
    pub state: dock_contract::method::status::StreamState,
    /// Scans per second.
    pub scan_rate_hz: f64,
}

/// A station in the view: the API's entry as published, and when it came.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StationView {
    /// Milliseconds since the message came (its `age_ms` is the age when it was sent).
    pub received_ms: u64,
    /// The entry, as the vehicle's `stations` method returns it.
    #[serde(flatten)]
    pub entry: StationEntry,
}

/// The view as a table for a terminal.
pub fn table(view: &FleetView) -> String {
    let mut out = String::new();
    if view.vehicles.is_empty() {
        out.push_str("no vehicles yet\n");
    }
    for v in &view.vehicles {
        let online = match v.online {
            Some(true) => "online",
            Some(false) => "OFFLINE",
            None => "?",
        };
        let scanners: Vec<String> = v
            .scanners
            .iter()
            .map(|s| format!("{} {} {:.1} Hz", s.name, s.state, s.scan_rate_hz))
            .collect();
        let _ = writeln!(
            out,
            "{}  {online}  last seen {:.1} s ago  {}",
            v.vehicle,
            v.last_seen_ms as f64 / 1000.0,
            scanners.join(", ")
        );
        for s in &v.stations {
            let c = &s.entry.correction;
            let _ = writeln!(
                out,
                "  {}  dx {:+.3} m  dy {:+.3} m  dyaw {:+.2} deg  markers {}  {:.1} s ago{}",
                s.entry.station,
                c.dx,
                c.dy,
                c.dyaw.to_degrees(),
                s.entry.markers.join(","),
                (s.received_ms + s.entry.age_ms) as f64 / 1000.0,
                if s.entry.held { "  (held)" } else { "" }
            );
        }
    }
    if view.refused > 0 {
        let _ = writeln!(out, "({} messages refused)", view.refused);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const ENTRY: &str = r#"{"age_ms":3,"correction":{"dx":1.5,"dy":0.05,"dyaw":-0.035},"dock":{"x":1.5,"y":0.05,"yaw":-0.035},"dock_filtered":{"x":1.5,"y":0.05,"yaw":-0.035},"markers":["left","right"],"points":160,"pose":{"x":1.5,"y":0.6,"yaw":1.5},"rms":0.002,"scanners":["front"],"station":"AS1"}"#;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn messages_fold_into_vehicles_with_their_stations() {
        let mut f = Fleet::default();
        assert_eq!(
            f.on_message("dockd/agv-1/online", b"true", ms(0)).unwrap(),
            Outcome::Changed
        );
        f.on_message("dockd/agv-1/stations/AS1", ENTRY.as_bytes(), ms(100))
            .unwrap();
        f.on_message("dockd/agv-2/online", b"false", ms(50))
            .unwrap();
        assert_eq!(
            f.on_message("other/x", b"1", ms(0)).unwrap(),
            Outcome::Ignored
        );
        assert_eq!(
            f.on_message("dockd/agv-1/unknown", b"1", ms(0)).unwrap(),
            Outcome::Ignored
        );
        let v = f.view(ms(300));
        assert_eq!(v.vehicles.len(), 2);
        assert_eq!(
            (v.vehicles[0].online, v.vehicles[0].last_seen_ms),
            (Some(true), 200)
        );
        let s = &v.vehicles[0].stations[0];
        assert_eq!((s.entry.correction.dx, s.received_ms), (1.5, 200));
        assert_eq!(v.vehicles[1].online, Some(false));
        let text = table(&v);
        assert!(text.contains("agv-1  online"), "{text}");
        assert!(
            text.contains("AS1  dx +1.500 m  dy +0.050 m  dyaw -2.01 deg"),
            "{text}"
        );
        assert!(text.contains("agv-2  OFFLINE"), "{text}");
    }

    #[test]
    fn bad_payloads_are_refused_and_counted_not_fatal() {
        let mut f = Fleet::default();
        let e = f.on_message("dockd/a/online", b"yes", ms(0)).unwrap_err();
        assert!(e.to_string().contains("not true or false"), "{e}");
        let e = f
            .on_message("dockd/a/stations/AS1", b"{\"x\":1}", ms(0))
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("dockd/a/stations/AS1: payload is not a station entry"),
            "{e}"
        );
        assert!(f.on_message("dockd/a/status", &[0xff, 0], ms(0)).is_err());
        assert_eq!(f.view(ms(0)).refused, 3);
    }

    #[test]
    fn vehicles_and_stations_are_capped() {
        let mut f = Fleet::default();
        for i in 0..MAX_VEHICLES {
            f.on_message(&format!("dockd/v{i}/online"), b"true", ms(0))
                .unwrap();
        }
        let e = f
            .on_message("dockd/one-more/online", b"true", ms(0))
            .unwrap_err();
        assert!(
            matches!(
                e,
                Refused::TooMany {
                    what: "vehicles",
                    ..
                }
            ),
            "{e}"
        );
        // A vehicle already followed still gets its messages.
        f.on_message("dockd/v0/online", b"false", ms(0)).unwrap();
        for i in 0..MAX_STATIONS_PER_VEHICLE {
            let entry = ENTRY.replace("AS1", &format!("S{i}"));
            f.on_message(&format!("dockd/v1/stations/S{i}"), entry.as_bytes(), ms(0))
                .unwrap();
        }
        let e = f
            .on_message("dockd/v1/stations/S-extra", ENTRY.as_bytes(), ms(0))
            .unwrap_err();
        assert!(matches!(e, Refused::TooMany { .. }), "{e}");
        assert_eq!(f.view(ms(0)).refused, 2);
    }
}
