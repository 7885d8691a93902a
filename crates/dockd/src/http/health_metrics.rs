//! The health families of `/metrics`, from the same `status` snapshot as the rest
//! ([`super::metrics`]): each scanner's conditions, flagged beams, monitoring cases and CoLa2
//! identity, and each station's marker health.
//!
//! - `dockd_scanner_condition{scanner,condition}` 0/1, per general system state condition
//!   (absent while the scanner's scans carry no general system state block);
//! - `dockd_scanner_general_system_state{scanner}` 1 when the latest scan carried the block;
//! - `dockd_scanner_beams_flagged{scanner,flag}`: beams of the latest scan with the
//!   contamination warning / contamination status bit;
//! - `dockd_scanner_monitoring_case{scanner,table}`: the current case of tables 1–4;
//! - `dockd_scanner_info{scanner,type_code,serial,firmware,...} 1` once CoLa2 read the identity;
//! - `dockd_marker_health{station,state}` 1 for the station's current state (0 for the others),
//!   `dockd_marker_margin{station}`: its weakest face's mean margin.

use dock_api::health::MarkerHealthState;
use dock_api::method::status::Status;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::gauge::ConstGauge;

/// A label set of two.
type Two = [(&'static str, String); 2];

/// Writes one gauge family whose values carry two labels.
fn gauges(
    encoder: &mut DescriptorEncoder<'_>,
    name: &'static str,
    help: &'static str,
    values: &[(Two, i64)],
) -> Result<(), std::fmt::Error> {
    let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
    for (labels, v) in values {
        ConstGauge::new(*v).encode(family.encode_family(labels)?)?;
    }
    Ok(())
}

/// Writes the health families of `status`.
pub(super) fn encode(
    encoder: &mut DescriptorEncoder<'_>,
    status: &Status,
) -> Result<(), std::fmt::Error> {
    let (mut conditions, mut beams, mut cases, mut blocks) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for s in &status.scanners {
        let Some(h) = &s.health else { continue };
        let two = |k: &'static str, v: &str| [("scanner", s.name.clone()), (k, v.to_string())];
        blocks.push((
            [("scanner", s.name.clone())],
            i64::from(h.general_system_state),
        ));
        for (name, v) in h.conditions() {
            if let Some(v) = v {
                conditions.push((two("condition", name), i64::from(v)));
            }
        }
        for (flag, n) in [
            ("contamination_warning", h.beams_contamination_warning),
            ("contamination", h.beams_contamination),
        ] {
            if let Some(n) = n {
                beams.push((two("flag", flag), i64::from(n)));
            }
        }
        for (t, case) in h.monitoring_case.iter().flatten().enumerate() {
            cases.push((two("table", &(t + 1).to_string()), i64::from(*case)));
        }
    }
    gauges(
        encoder,
        "dockd_scanner_condition",
        "The scanner's general system state conditions as its latest scan reports them (1 set).",
        &conditions,
    )?;
    {
        let mut family = encoder.encode_descriptor(
            "dockd_scanner_general_system_state",
            "1 when the scanner's latest scan carried the general system state block.",
            None,
            MetricType::Gauge,
        )?;
        for (labels, v) in &blocks {
            ConstGauge::new(*v).encode(family.encode_family(labels)?)?;
        }
    }
    gauges(
        encoder,
        "dockd_scanner_beams_flagged",
        "Beams of the scanner's latest scan with a contamination status bit, by bit.",
        &beams,
    )?;
    gauges(
        encoder,
        "dockd_scanner_monitoring_case",
        "The scanner's current monitoring case number, by table (1-4).",
        &cases,
    )?;
    identity(encoder, status)?;
    markers(encoder, status)
}

/// `dockd_scanner_info`, for each scanner whose identity CoLa2 read.
fn identity(encoder: &mut DescriptorEncoder<'_>, status: &Status) -> Result<(), std::fmt::Error> {
    let mut family = encoder.encode_descriptor(
        "dockd_scanner",
        "The scanner's identity as read over CoLa2 (type code, serial number, firmware, part \
         number, device and project name, configuration checksum).",
        None,
        MetricType::Info,
    )?;
    for s in &status.scanners {
        let Some(d) = &s.identity else { continue };
        let v = |o: &Option<String>| o.clone().unwrap_or_default();
        let labels: Vec<(&'static str, String)> = vec![
            ("scanner", s.name.clone()),
            ("type_code", v(&d.type_code)),
            ("serial", v(&d.serial)),
            ("firmware", v(&d.firmware)),
            ("part_number", v(&d.part_number)),
            ("device_name", v(&d.device_name)),
            ("project_name", v(&d.project_name)),
            ("config_checksum", v(&d.config_checksum)),
        ];
        family.encode_info(&labels)?;
    }
    Ok(())
}

/// `dockd_marker_health` and `dockd_marker_margin`, per station with a marker health.
fn markers(encoder: &mut DescriptorEncoder<'_>, status: &Status) -> Result<(), std::fmt::Error> {
    const STATES: [MarkerHealthState; 4] = [
        MarkerHealthState::Unknown,
        MarkerHealthState::Ok,
        MarkerHealthState::Degraded,
        MarkerHealthState::Unreadable,
    ];
    let mut states = Vec::new();
    let mut margins = Vec::new();
    for (station, h) in &status.marker_health {
        for s in STATES {
            let labels = [
                ("station", station.clone()),
                ("state", s.name().to_string()),
            ];
            states.push((labels, i64::from(h.state == s)));
        }
        if let Some(m) = h.margin {
            margins.push(([("station", station.clone())], m));
        }
    }
    gauges(
        encoder,
        "dockd_marker_health",
        "1 for the station's current marker health state (unknown, ok, degraded, unreadable).",
        &states,
    )?;
    let mut family = encoder.encode_descriptor(
        "dockd_marker_margin",
        "The weakest face's mean margin over its last detections (fraction of half the \
         tape/paper contrast).",
        None,
        MetricType::Gauge,
    )?;
    for (labels, v) in &margins {
        ConstGauge::new(*v).encode(family.encode_family(labels)?)?;
    }
    Ok(())
}
