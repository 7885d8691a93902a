//! `dockctl status`'s health lines: one per scanner (its conditions, flagged beams, cut-off
//! paths, monitoring case, interrupted fields), one per station's marker health.

use dock_api::health::{HealthJson, MarkerHealthJson, MarkerHealthState};
use dock_api::method::status::ScannerStatus;

/// Path numbers as `1,3` (`-` for none).
fn paths(p: &[u8]) -> String {
    if p.is_empty() {
        return "-".into();
    }
    p.iter().map(u8::to_string).collect::<Vec<_>>().join(",")
}

/// The scanner's health line, `None` before its first scan.
pub fn scanner_line(sc: &ScannerStatus) -> Option<String> {
    let h = sc.health.as_ref()?;
    let beams = format!(
        "beams flagged: contamination warning {}, contamination {}",
        h.beams_contamination_warning
            .map_or("-".into(), |n| n.to_string()),
        h.beams_contamination.map_or("-".into(), |n| n.to_string())
    );
    if !h.general_system_state {
        return Some(format!(
            "  health unknown: the scanner sends no general system state block  {beams}"
        ));
    }
    Some(format!(
        "  health {}  {}  {beams}{}",
        h.level(),
        conditions(h),
        rest(h)
    ))
}

/// The conditions at fault (with how long), or "no condition".
fn conditions(h: &HealthJson) -> String {
    let since = h.since_ms;
    let held = [
        since.run_mode,
        since.standby,
        since.contamination_warning,
        since.contamination_error,
        since.reference_contour,
        since.manipulation,
        since.application_error,
        since.device_error,
    ];
    let faults: Vec<String> = h
        .conditions()
        .iter()
        .zip(held)
        .filter_map(|((name, v), ms)| {
            let fault = match *name {
                "run_mode" => *v == Some(false),
                _ => *v == Some(true),
            };
            let what = if *name == "run_mode" {
                "safety function not running".to_string()
            } else {
                (*name).to_string()
            };
            fault.then(|| format!("{what} for {:.1} s", ms as f64 / 1000.0))
        })
        .collect();
    if faults.is_empty() {
        "no condition".into()
    } else {
        faults.join(", ")
    }
}

/// Cut-off paths, monitoring case and interrupted fields.
fn rest(h: &HealthJson) -> String {
    let mut s = String::new();
    if let Some(c) = &h.cut_off_paths {
        s += &format!(
            "  cut-off paths safe {} non-safe {} reset required {}",
            paths(&c.safe),
            paths(&c.non_safe),
            paths(&c.reset_required)
        );
    }
    if let Some(m) = h.monitoring_case {
        s += &format!("  monitoring case {}/{}/{}/{}", m[0], m[1], m[2], m[3]);
    }
    if let Some(f) = &h.fields_interrupted {
        s += &format!("  fields interrupted {}", paths(f));
    }
    s
}

/// A station's marker health line.
pub fn marker_line(station: &str, m: &MarkerHealthJson) -> String {
    let margin = m.margin.map_or("-".into(), |v| format!("{v:.2}"));
    match m.state {
        MarkerHealthState::Degraded => format!(
            "station {station}: markers degraded: marker {} face {} bit {} margin {margin} (clean or replace the tape, see docs/markers.md)",
            m.marker.as_deref().unwrap_or("?"),
            m.face.map_or("?".into(), |f| f.to_string()),
            m.bit.map_or("?".into(), |b| b.to_string()),
        ),
        MarkerHealthState::Unreadable => format!(
            "station {station}: marker {} unreadable (not read in the station's last detections)",
            m.marker.as_deref().unwrap_or("?")
        ),
        s => format!(
            "station {station}: markers {}  weakest margin {margin}",
            s.name()
        ),
    }
}
