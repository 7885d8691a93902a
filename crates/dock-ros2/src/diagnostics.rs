//! dockd's `status` to `diagnostic_msgs/DiagnosticArray`: pure, no I/O.
//!
//! The bridge keeps the latest `status` notification (dockd sends one on every change and every
//! second) and publishes `diagnostics` from it once a second, and at once when a status's
//! level changes ([`levels`]): per scanner one status named
//! `dockd: scanner <name>`, per station with a marker health one named `dockd: station <name>`.
//! The levels (docs/ros2.md, "Diagnostics"):
//!
//! - scanner ERROR: the scanner reports a contamination error, an application or device error
//!   or manipulation (`health`), or dockd has had no scan from it for its silence timeout
//!   (`state` "silent");
//! - scanner WARN: a contamination warning, standby, the reference contour flag or the safety
//!   function not running; or since the last diagnostics a counter of trouble grew (incomplete,
//!   malformed, rejected, replayed, evicted or dropped scans, pipeline errors);
//! - scanner STALE: no scan yet (`state` "waiting"), or no `status` from dockd for
//!   [`STALE_AFTER`] (dockd stopped or unreachable);
//! - station: `ok` OK, `degraded` WARN, `unreadable` ERROR, `unknown` STALE.
//!
//! The view types read only what they use and default what is missing, so the bridge works
//! with a dockd that sends more or fewer fields.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::Deserialize;

use crate::msg::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};

/// How long without a `status` notification before every status turns STALE (dockd sends
/// one at least every second).
pub const STALE_AFTER: Duration = Duration::from_secs(3);

/// Scanners and stations in one DiagnosticArray at most (more are left out, and said so in
/// the log): each costs a status of a few hundred bytes, a dockd has a handful.
pub const MAX_ENTRIES: usize = 64;

/// What the bridge reads of dockd's `status`.
#[derive(Clone, Debug, Default, Deserialize)]
pub struct StatusView {
    /// Per scanner.
    #[serde(default)]
    pub scanners: Vec<ScannerView>,
    /// Per station detected, its markers' health.
    #[serde(default)]
    pub marker_health: BTreeMap<String, MarkerHealthView>,
}

/// What the bridge reads of a scanner's entry in `status`.
#[derive(Clone, Debug, Default, Deserialize)]
#[allow(missing_docs)]
pub struct ScannerView {
    pub name: String,
    /// "waiting", "streaming" or "silent".
    #[serde(default)]
    pub state: String,
    #[serde(default)]
    pub last_scan_age_ms: Option<u64>,
    #[serde(default)]
    pub scan_rate_hz: f64,
    #[serde(flatten)]
    pub counters: Counters,
    #[serde(default)]
    pub health: Option<HealthView>,
    #[serde(default)]
    pub identity: Option<IdentityView>,
}

/// A scanner's counters in `status` (all counted since dockd started).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[allow(missing_docs)]
#[serde(default)]
pub struct Counters {
    pub scans: u64,
    pub incomplete: u64,
    pub malformed: u64,
    pub rejected: u64,
    pub rejected_source: u64,
    pub replayed: u64,
    pub evicted: u64,
    pub dropped: u64,
    pub pipeline_errors: u64,
}

impl Counters {
    /// The counters of trouble, by name.
    fn troubles(&self) -> [(&'static str, u64); 8] {
        [
            ("incomplete", self.incomplete),
            ("malformed", self.malformed),
            ("rejected", self.rejected),
            ("rejected_source", self.rejected_source),
            ("replayed", self.replayed),
            ("evicted", self.evicted),
            ("dropped", self.dropped),
            ("pipeline_errors", self.pipeline_errors),
        ]
    }
}

/// A scanner's `health` in `status`: the conditions as it reports them (`None`: the scans carry
/// no general system state block).
#[derive(Clone, Debug, Default, Deserialize)]
#[allow(missing_docs)]
#[serde(default)]
pub struct HealthView {
    pub general_system_state: bool,
    pub run_mode: Option<bool>,
    pub standby: Option<bool>,
    pub contamination_warning: Option<bool>,
    pub contamination_error: Option<bool>,
    pub reference_contour: Option<bool>,
    pub manipulation: Option<bool>,
    pub application_error: Option<bool>,
    pub device_error: Option<bool>,
    pub beams_contamination_warning: Option<u32>,
    pub beams_contamination: Option<u32>,
    pub monitoring_case: Option<[u8; 4]>,
    pub fields_interrupted: Option<Vec<u8>>,
}

/// What the device said about itself (CoLa2), as far as the diagnostics show it.
#[derive(Clone, Debug, Default, Deserialize)]
#[allow(missing_docs)]
#[serde(default)]
pub struct IdentityView {
    pub serial: Option<String>,
    pub firmware: Option<String>,
}

/// A station's `marker_health` in `status`.
#[derive(Clone, Debug, Default, Deserialize)]
#[allow(missing_docs)]
#[serde(default)]
pub struct MarkerHealthView {
    /// "ok", "degraded", "unreadable", "unknown".
    pub state: String,
    pub marker: Option<String>,
    pub face: Option<usize>,
    pub bit: Option<u32>,
    pub margin: Option<f64>,
}

/// The conditions that make a scanner ERROR, then those that make it WARN, when set (and
/// `run_mode` WARN when clear).
fn conditions(h: &HealthView) -> [(&'static str, Option<bool>, u8); 8] {
    use DiagnosticStatus as D;
    [
        ("device error", h.device_error, D::ERROR),
        ("application error", h.application_error, D::ERROR),
        ("contamination error", h.contamination_error, D::ERROR),
        ("manipulation", h.manipulation, D::ERROR),
        ("contamination warning", h.contamination_warning, D::WARN),
        ("standby", h.standby, D::WARN),
        ("reference contour", h.reference_contour, D::WARN),
        (
            "safety function not running",
            h.run_mode.map(|r| !r),
            D::WARN,
        ),
    ]
}

/// The level and the reasons, worst first.
struct Verdict {
    level: u8,
    reasons: Vec<String>,
}

impl Verdict {
    fn add(&mut self, level: u8, reason: String) {
        // STALE ranks below ERROR: a status that says "no scan yet" still says an error.
        let rank = |l: u8| match l {
            DiagnosticStatus::ERROR => 3,
            DiagnosticStatus::STALE => 2,
            DiagnosticStatus::WARN => 1,
            _ => 0,
        };
        if rank(level) > rank(self.level) {
            self.level = level;
        }
        self.reasons.push(reason);
    }

    fn message(&self) -> String {
        if self.reasons.is_empty() {
            "OK".into()
        } else {
            self.reasons.join("; ")
        }
    }
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue {
        key: key.to_owned(),
        value: value.to_string(),
    }
}

/// One scanner's status; `before` its counters at the last diagnostics (trouble since then
/// is a warning).
pub fn scanner_status(s: &ScannerView, before: Option<&Counters>) -> DiagnosticStatus {
    use DiagnosticStatus as D;
    let mut v = Verdict {
        level: D::OK,
        reasons: Vec::new(),
    };
    match s.state.as_str() {
        "silent" => v.add(
            D::ERROR,
            format!("no scan for {} ms", s.last_scan_age_ms.unwrap_or(0)),
        ),
        "waiting" => v.add(D::STALE, "no scan yet".into()),
        _ => {}
    }
    let mut values = vec![
        kv("state", &s.state),
        kv("scan_rate_hz", format!("{:.1}", s.scan_rate_hz)),
    ];
    if let Some(h) = &s.health {
        health(h, &mut v, &mut values);
    }
    values.push(kv("scans", s.counters.scans));
    for (name, n) in s.counters.troubles() {
        let grew = before.map_or(0, |b| {
            let was = b
                .troubles()
                .into_iter()
                .find(|t| t.0 == name)
                .map_or(0, |t| t.1);
            n.saturating_sub(was)
        });
        if grew > 0 {
            v.add(D::WARN, format!("{grew} more {name}"));
        }
        values.push(kv(name, n));
    }
    let identity = s.identity.as_ref();
    if let Some(fw) = identity.and_then(|i| i.firmware.as_deref()) {
        values.push(kv("firmware", fw));
    }
    DiagnosticStatus {
        level: v.level,
        name: format!("dockd: scanner {}", s.name),
        message: v.message(),
        hardware_id: identity
            .and_then(|i| i.serial.clone())
            .unwrap_or_else(|| s.name.clone()),
        values,
    }
}

/// The scanner's health into the verdict and the values.
fn health(h: &HealthView, v: &mut Verdict, values: &mut Vec<KeyValue>) {
    if !h.general_system_state {
        values.push(kv("general_system_state", "not sent by the scanner"));
        return;
    }
    for (what, set, level) in conditions(h) {
        if set == Some(true) {
            v.add(level, what.into());
        }
        values.push(kv(
            what,
            set.map_or("unknown", |s| if s { "yes" } else { "no" }),
        ));
    }
    let flagged = [
        ("beams contamination warning", h.beams_contamination_warning),
        ("beams contamination", h.beams_contamination),
    ];
    for (what, n) in flagged {
        if let Some(n) = n {
            values.push(kv(what, n));
        }
    }
    if let Some(m) = h.monitoring_case {
        values.push(kv("monitoring case", format!("{m:?}")));
    }
    if let Some(p) = &h.fields_interrupted {
        values.push(kv("fields interrupted", format!("{p:?}")));
    }
}

/// One station's status from its marker health.
pub fn station_status(station: &str, m: &MarkerHealthView) -> DiagnosticStatus {
    use DiagnosticStatus as D;
    let (level, message) = match m.state.as_str() {
        "ok" => (D::OK, "markers read with margin".to_owned()),
        "degraded" => (
            D::WARN,
            format!(
                "marker {} face {} bit {} reads near the threshold: clean or replace the tape",
                m.marker.as_deref().unwrap_or("?"),
                m.face.map_or("?".into(), |f| f.to_string()),
                m.bit.map_or("?".into(), |b| b.to_string()),
            ),
        ),
        "unreadable" => (
            D::ERROR,
            format!(
                "marker {} is no longer read",
                m.marker.as_deref().unwrap_or("?")
            ),
        ),
        _ => (D::STALE, "too few detections to tell".to_owned()),
    };
    let mut values = vec![kv("marker_health", &m.state)];
    if let Some(margin) = m.margin {
        values.push(kv("margin", format!("{margin:.3}")));
    }
    DiagnosticStatus {
        level,
        name: format!("dockd: station {station}"),
        message,
        hardware_id: String::new(),
        values,
    }
}

/// Each status's level from the conditions `s` shows (the scanners' state and health, the
/// stations' marker health; not the counters, which need the last diagnostics), in the order
/// of [`diagnostic_array`]: a change is published at once, not at the next second.
pub fn levels(s: &StatusView) -> Vec<(String, u8)> {
    let scanners = s.scanners.iter().take(MAX_ENTRIES).map(|sc| {
        let d = scanner_status(sc, None);
        (d.name, d.level)
    });
    let stations = s.marker_health.iter().map(|(n, m)| {
        let d = station_status(n, m);
        (d.name, d.level)
    });
    scanners.chain(stations).take(MAX_ENTRIES).collect()
}

/// The DiagnosticArray of the latest `status` (`age`: how long ago it came; `None`: none
/// yet), stamped `at`; `before`: each scanner's counters at the last diagnostics, updated.
pub fn diagnostic_array(
    latest: Option<(&StatusView, Duration)>,
    before: &mut BTreeMap<String, Counters>,
    at: Time,
) -> DiagnosticArray {
    let mut status = Vec::new();
    match latest {
        Some((s, age)) => {
            for sc in s.scanners.iter().take(MAX_ENTRIES) {
                let mut d = scanner_status(sc, before.get(&sc.name));
                if age > STALE_AFTER {
                    d.level = DiagnosticStatus::STALE;
                    d.message = format!("no status from dockd for {} s", age.as_secs());
                }
                before.insert(sc.name.clone(), sc.counters);
                status.push(d);
            }
            let room = MAX_ENTRIES.saturating_sub(status.len());
            for (station, m) in s.marker_health.iter().take(room) {
                let mut d = station_status(station, m);
                if age > STALE_AFTER {
                    d.level = DiagnosticStatus::STALE;
                }
                status.push(d);
            }
        }
        None => status.push(DiagnosticStatus {
            level: DiagnosticStatus::STALE,
            name: "dockd".into(),
            message: "no status from dockd yet".into(),
            hardware_id: String::new(),
            values: Vec::new(),
        }),
    }
    DiagnosticArray {
        header: Header {
            stamp: at,
            frame_id: String::new(),
        },
        status,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use DiagnosticStatus as D;

    fn view(text: &str) -> StatusView {
        serde_json::from_str(text).unwrap()
    }

    const STREAMING: &str = r#"{"scanners":[{"name":"front","state":"streaming","scan_rate_hz":33.0,"scans":100,"incomplete":1,"last_scan_age_ms":12}]}"#;

    #[test]
    fn a_streaming_scanner_without_health_is_ok_and_new_trouble_warns() {
        let s = view(STREAMING);
        let mut before = BTreeMap::new();
        let a = diagnostic_array(Some((&s, Duration::ZERO)), &mut before, Time::default());
        let d = &a.status[0];
        assert_eq!((d.level, d.name.as_str()), (D::OK, "dockd: scanner front"));
        assert_eq!(d.hardware_id, "front");
        assert!(d.values.contains(&kv("incomplete", 1)));
        let mut more = s.clone();
        more.scanners[0].counters.incomplete = 4;
        let a = diagnostic_array(Some((&more, Duration::ZERO)), &mut before, Time::default());
        assert_eq!(
            (a.status[0].level, a.status[0].message.as_str()),
            (D::WARN, "3 more incomplete")
        );
        let a = diagnostic_array(Some((&more, Duration::ZERO)), &mut before, Time::default());
        assert_eq!(a.status[0].level, D::OK, "no new trouble since");
    }

    #[test]
    fn health_conditions_set_the_level_as_sicks_driver_does() {
        let with = |h: &str| {
            let text = STREAMING.replace(
                r#""last_scan_age_ms":12"#,
                &format!(r#""last_scan_age_ms":12,"health":{h}"#),
            );
            scanner_status(&view(&text).scanners[0], None)
        };
        let ok =
            with(r#"{"general_system_state":true,"run_mode":true,"contamination_warning":false}"#);
        assert_eq!(ok.level, D::OK);
        let w = with(
            r#"{"general_system_state":true,"run_mode":true,"contamination_warning":true,"beams_contamination_warning":12}"#,
        );
        assert_eq!(
            (w.level, w.message.as_str()),
            (D::WARN, "contamination warning")
        );
        assert!(w.values.contains(&kv("beams contamination warning", 12)));
        let e = with(
            r#"{"general_system_state":true,"run_mode":true,"contamination_warning":true,"contamination_error":true}"#,
        );
        assert_eq!(
            (e.level, e.message.as_str()),
            (D::ERROR, "contamination error; contamination warning")
        );
        let e = with(r#"{"general_system_state":true,"run_mode":false,"device_error":true}"#);
        assert_eq!(e.level, D::ERROR);
        assert!(
            e.message.contains("safety function not running"),
            "{}",
            e.message
        );
        let none = with(r#"{"general_system_state":false}"#);
        assert_eq!(none.level, D::OK);
        assert!(
            none.values
                .contains(&kv("general_system_state", "not sent by the scanner"))
        );
    }

    #[test]
    fn silence_waiting_and_a_quiet_dockd_are_said() {
        let silent = STREAMING.replace("streaming", "silent");
        let d = scanner_status(&view(&silent).scanners[0], None);
        assert_eq!(
            (d.level, d.message.as_str()),
            (D::ERROR, "no scan for 12 ms")
        );
        let waiting = STREAMING.replace("streaming", "waiting");
        assert_eq!(
            scanner_status(&view(&waiting).scanners[0], None).level,
            D::STALE
        );
        let s = view(STREAMING);
        let a = diagnostic_array(
            Some((&s, Duration::from_secs(5))),
            &mut BTreeMap::new(),
            Time::default(),
        );
        assert_eq!(
            (a.status[0].level, a.status[0].message.as_str()),
            (D::STALE, "no status from dockd for 5 s")
        );
        let a = diagnostic_array(None, &mut BTreeMap::new(), Time::default());
        assert_eq!((a.status.len(), a.status[0].level), (1, D::STALE));
    }

    #[test]
    fn levels_follow_the_conditions_not_the_counters() {
        let s = view(STREAMING);
        let mut more = s.clone();
        more.scanners[0].counters.incomplete = 9;
        assert_eq!(levels(&s), levels(&more));
        assert_eq!(levels(&s), [("dockd: scanner front".to_string(), D::OK)]);
        let warn = STREAMING.replace(
            r#""last_scan_age_ms":12"#,
            r#""last_scan_age_ms":12,"health":{"general_system_state":true,"contamination_warning":true}"#,
        );
        assert_eq!(levels(&view(&warn))[0].1, D::WARN);
    }

    #[test]
    fn stations_report_their_marker_health() {
        let s = view(
            r#"{"scanners":[],"marker_health":{"AS1":{"state":"degraded","marker":"left","face":2,"bit":1,"margin":0.31},"AS2":{"state":"ok"},"AS3":{"state":"unreadable","marker":"right"}}}"#,
        );
        let a = diagnostic_array(
            Some((&s, Duration::ZERO)),
            &mut BTreeMap::new(),
            Time::default(),
        );
        let levels: Vec<(u8, &str)> = a
            .status
            .iter()
            .map(|d| (d.level, d.name.as_str()))
            .collect();
        assert_eq!(
            levels,
            [
                (D::WARN, "dockd: station AS1"),
                (D::OK, "dockd: station AS2"),
                (D::ERROR, "dockd: station AS3")
            ]
        );
        assert!(
            a.status[0].message.contains("marker left face 2 bit 1"),
            "{}",
            a.status[0].message
        );
        assert!(a.status[0].values.contains(&kv("margin", "0.310")));
    }
}
