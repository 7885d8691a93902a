//! The pipeline worker's part of health: each scanner's conditions from its scans
//! ([`dock_api::health`]) and each station's marker health ([`dock_api::marker_health`]),
//! updated on every scan, logged once per change (one line each way), counted in
//! `ScannerCounters::health_changes` and announced to the `status` monitor (which sends the
//! `status` notification); `status`, `/metrics` and MQTT read them from the scan records and
//! the station objects.
//!
//! Per scan this copies a few fixed-size values and walks the beams' status bytes once; it
//! allocates nothing in steady state (a marker's name is written into the station object's
//! reused buffer; the marker tracker is rebuilt only when a reload swaps the detector).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use dock_api::health::{HealthChanges, HealthTracker, MarkerHealthJson, ScanHealth};
use dock_api::marker_health::{MarkerHealth, MarkerHealthParams, MarkerHealthTracker};
use dock_api::{DetectLine, Pipeline};
use dock_detect::Detector;
use tracing::{info, warn};

use crate::state::{Shared, lock};

/// The worker's health state: one tracker per scanner, one marker tracker per detector.
#[derive(Debug)]
pub struct HealthWork {
    scanners: Vec<HealthTracker>,
    markers: Option<(Arc<Detector>, MarkerHealthTracker)>,
}

impl HealthWork {
    /// For `scanners` scanners.
    pub fn new(scanners: usize) -> HealthWork {
        HealthWork {
            scanners: vec![HealthTracker::default(); scanners],
            markers: None,
        }
    }

    /// Takes in scanner `scanner`'s scan at `now` (since the daemon started): its health, and
    /// the marker health of the stations of `line` (written into their station objects).
    /// Returns the scanner's tracker after it, for the scan record.
    pub fn on_scan(
        &mut self,
        shared: &Shared,
        scanner: usize,
        instance: &sick_proto::Instance<'_>,
        now: Duration,
        pipeline: &Pipeline,
        line: &mut DetectLine,
    ) -> HealthTracker {
        let changed_markers = self.markers(scanner, pipeline, line);
        let Some(tracker) = self.scanners.get_mut(scanner) else {
            return HealthTracker::default();
        };
        let first = tracker.latest().is_none();
        let ch = tracker.update(ScanHealth::from_instance(instance), now);
        let name = shared
            .scanners
            .get(scanner)
            .map_or("?", |s| s.name.as_str());
        if first {
            log_first(name, tracker);
        } else {
            log_changes(name, &ch, tracker);
        }
        if (first && tracker.latest().is_some_and(|h| h.conditions != 0x01))
            || ch.any()
            || changed_markers
        {
            if let Some(s) = shared.scanners.get(scanner) {
                s.counters.health_changes.fetch_add(1, Relaxed);
            }
            shared.changed.notify_one();
        }
        *tracker
    }

    /// Marker health of `line`'s stations from scanner `scanner`'s features; whether a
    /// station's verdict changed (logged).
    fn markers(&mut self, scanner: usize, pipeline: &Pipeline, line: &mut DetectLine) -> bool {
        if line.stations.is_empty() {
            return false;
        }
        let detector = pipeline.detector();
        let stale = self
            .markers
            .as_ref()
            .is_none_or(|(d, _)| !Arc::ptr_eq(d, detector));
        if stale {
            let params = MarkerHealthParams::of(detector.params());
            let tracker = MarkerHealthTracker::new(detector.stations(), params);
            self.markers = Some((detector.clone(), tracker));
        }
        let (Some((_, tracker)), Some(features)) =
            (self.markers.as_mut(), pipeline.features(scanner))
        else {
            return false;
        };
        let mut changed = false;
        for st in &mut line.stations {
            let Some(si) = detector
                .stations()
                .iter()
                .position(|m| m.name == st.station)
            else {
                continue;
            };
            let model = &detector.stations()[si];
            let before = tracker.health(si);
            let used = |m: usize| {
                model
                    .markers
                    .get(m)
                    .is_some_and(|mm| st.markers.iter().any(|n| *n == mm.name))
            };
            let after = tracker.detected(detector.params(), si, features, used);
            if before.state != after.state || before.marker != after.marker {
                log_marker(&model.name, model, &after);
                changed = true;
            }
            MarkerHealthTracker::write(&after, model, &mut st.marker_health);
        }
        changed
    }
}

/// The log at a scanner's first scan: a missing block, and any fault already standing.
fn log_first(scanner: &str, t: &HealthTracker) {
    let Some(h) = t.latest() else { return };
    if !h.general_system_state {
        warn!(
            scanner,
            "the scans carry no general system state block: health conditions unknown"
        );
        return;
    }
    for c in dock_api::health::Condition::ALL {
        let set = h.condition(c);
        if c.is_fault_when(set) {
            warn!(
                scanner,
                condition = c.name(),
                value = set,
                "scanner condition"
            );
        }
    }
}

/// One line per condition that changed, one for the block appearing or going away.
fn log_changes(scanner: &str, ch: &HealthChanges, t: &HealthTracker) {
    if ch.block {
        let present = t.latest().is_some_and(|h| h.general_system_state);
        if present {
            info!(
                scanner,
                "the scans carry the general system state block again"
            );
        } else {
            warn!(
                scanner,
                "the scans carry no general system state block: health conditions unknown"
            );
        }
    }
    for c in ch.iter() {
        let held_ms = dock_api::method::millis(c.held);
        let name = c.condition.name();
        if c.condition.is_fault_when(c.set) {
            warn!(
                scanner,
                condition = name,
                value = c.set,
                held_ms,
                "scanner condition set"
            );
        } else {
            info!(
                scanner,
                condition = name,
                value = c.set,
                held_ms,
                "scanner condition cleared"
            );
        }
    }
}

/// One line per change of a station's verdict.
fn log_marker(station: &str, model: &dock_detect::StationModel, h: &MarkerHealth) {
    let marker = h
        .marker
        .and_then(|m| model.markers.get(m))
        .map_or("", |m| m.name.as_str());
    let state = h.state.name();
    match h.state {
        dock_api::health::MarkerHealthState::Degraded
        | dock_api::health::MarkerHealthState::Unreadable => {
            warn!(station, state, marker, face = ?h.face, bit = ?h.bit, margin = ?h.margin,
                "marker health")
        }
        _ => info!(station, state, margin = ?h.margin, "marker health"),
    }
}

/// Per station detected since start, its latest station object's marker health (for `status`).
pub fn marker_health(shared: &Shared) -> BTreeMap<String, MarkerHealthJson> {
    let latest = lock(&shared.latest);
    latest
        .stations
        .iter()
        .filter_map(|(name, r)| {
            let s = r.record.line.stations.get(r.index)?;
            Some((name.clone(), s.marker_health.clone()?))
        })
        .collect()
}

/// Whether any scanner's health or marker health changed since `seen` (the sum of their
/// `health_changes` counters the caller saw last, updated).
pub fn changed_since(shared: &Shared, seen: &mut u64) -> bool {
    let now: u64 = shared
        .scanners
        .iter()
        .map(|s| s.counters.health_changes.load(Relaxed))
        .sum();
    let changed = now != *seen;
    *seen = now;
    changed
}
