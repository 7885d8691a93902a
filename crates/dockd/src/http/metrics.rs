//! `GET /metrics`: the OpenMetrics / Prometheus text exposition, written by `prometheus-client`
//! from a collector that reads the daemon's state at scrape time. There is no second set of
//! counters: every scanner and API number is taken from the same [`Status`] snapshot the
//! `status` method returns, the station numbers from the same latest records as `stations`,
//! and the latency histogram from the buckets the pipeline fills beside the `status` window.
//!
//! Names follow the Prometheus conventions: base units in the name (`_seconds`, `_meters`,
//! `_radians`), counters end in `_total` (prometheus-client appends it), labels `scanner` and
//! `station`.

use std::sync::Arc;

use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use dock_api::method::status::Status;
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;
use tokio::time::Instant;

use super::App;
use crate::cmd;
use crate::state::{Shared, lock};

/// The registry with the daemon's collector.
#[derive(Debug)]
pub struct Exposition {
    registry: Registry,
}

impl Exposition {
    /// The exposition of `shared`.
    pub fn new(shared: Arc<Shared>) -> Exposition {
        let mut registry = Registry::default();
        registry.register_collector(Box::new(DaemonCollector { shared }));
        Exposition { registry }
    }

    /// The text exposition now.
    pub fn encode(&self) -> Result<String, std::fmt::Error> {
        let mut out = String::with_capacity(8 * 1024);
        prometheus_client::encoding::text::encode(&mut out, &self.registry)?;
        Ok(out)
    }
}

/// `GET /metrics`.
pub(super) async fn handler(State(app): State<App>) -> Response {
    match app.metrics.encode() {
        Ok(text) => (
            [(
                header::CONTENT_TYPE,
                "application/openmetrics-text; version=1.0.0; charset=utf-8",
            )],
            text,
        )
            .into_response(),
        Err(_) => (
            StatusCode::INTERNAL_SERVER_ERROR,
            "cannot encode the metrics\n",
        )
            .into_response(),
    }
}

/// Reads the daemon's state at each scrape.
#[derive(Debug)]
struct DaemonCollector {
    shared: Arc<Shared>,
}

/// One label set per value: `(label, value)`.
type Labelled<V> = Vec<([(&'static str, String); 1], V)>;

/// The values of one metric family.
enum Values {
    /// A counter per label set.
    Counters(Labelled<u64>),
    /// A gauge per label set.
    Gauges(Labelled<f64>),
    /// One counter or gauge without labels.
    Single(MetricType, f64),
}

/// A row of a metrics table: the family's name, its help and its values.
type Family = (&'static str, &'static str, Values);

/// A counter without labels.
fn counter(name: &'static str, help: &'static str, v: u64) -> Family {
    (name, help, Values::Single(MetricType::Counter, v as f64))
}

/// A gauge without labels.
fn gauge(name: &'static str, help: &'static str, v: f64) -> Family {
    (name, help, Values::Single(MetricType::Gauge, v))
}

/// Writes a table of families, in its order: the one emitter of every section below.
fn table(
    encoder: &mut DescriptorEncoder<'_>,
    families: impl IntoIterator<Item = Family>,
) -> Result<(), std::fmt::Error> {
    for (name, help, values) in families {
        match values {
            Values::Counters(values) => {
                let mut family =
                    encoder.encode_descriptor(name, help, None, MetricType::Counter)?;
                for (labels, v) in values {
                    ConstCounter::new(v).encode(family.encode_family(&labels)?)?;
                }
            }
            Values::Gauges(values) => {
                let mut family = encoder.encode_descriptor(name, help, None, MetricType::Gauge)?;
                for (labels, v) in values {
                    ConstGauge::new(v).encode(family.encode_family(&labels)?)?;
                }
            }
            Values::Single(kind, v) => {
                let family = encoder.encode_descriptor(name, help, None, kind)?;
                match kind {
                    MetricType::Counter => ConstCounter::new(v as u64).encode(family)?,
                    _ => ConstGauge::new(v).encode(family)?,
                }
            }
        }
    }
    Ok(())
}

impl Collector for DaemonCollector {
    fn encode(&self, mut encoder: DescriptorEncoder) -> Result<(), std::fmt::Error> {
        let status = cmd::status::snapshot(&self.shared, Instant::now());
        let mut info =
            encoder.encode_descriptor("dockd_build", "dockd's version.", None, MetricType::Info)?;
        info.encode_info(&[("version", status.version.clone())])?;
        table(
            &mut encoder,
            [gauge(
                "dockd_uptime_seconds",
                "Seconds since dockd started.",
                status.uptime_s,
            )],
        )?;
        table(&mut encoder, scanner_metrics(&status))?;
        table(&mut encoder, clock_metrics(&status))?;
        super::health_metrics::encode(&mut encoder, &status)?;
        self.latency(&mut encoder)?;
        table(&mut encoder, self.stations())?;
        table(&mut encoder, api_metrics(&status))?;
        table(&mut encoder, odometry_metrics(&status))?;
        table(&mut encoder, mqtt_metrics(&status))
    }
}

/// Per scanner, from `status`.
fn scanner_metrics(status: &Status) -> Vec<Family> {
    let by = |f: &dyn Fn(&dock_api::method::status::ScannerStatus) -> u64| {
        Values::Counters(
            status
                .scanners
                .iter()
                .map(|s| ([("scanner", s.name.clone())], f(s)))
                .collect(),
        )
    };
    let gauges = |f: &dyn Fn(&dock_api::method::status::ScannerStatus) -> f64| {
        Values::Gauges(
            status
                .scanners
                .iter()
                .map(|s| ([("scanner", s.name.clone())], f(s)))
                .collect(),
        )
    };
    vec![
        (
            "dockd_datagrams",
            "UDP datagrams received (from any source).",
            by(&|s| s.datagrams),
        ),
        (
            "dockd_scans",
            "Scans reassembled completely.",
            by(&|s| s.scans),
        ),
        (
            "dockd_rejected_source_datagrams",
            "Datagrams from an address other than the configured source.",
            by(&|s| s.rejected_source),
        ),
        (
            "dockd_malformed_datagrams",
            "Datagrams that could not be parsed.",
            by(&|s| s.malformed),
        ),
        (
            "dockd_rejected_datagrams",
            "Datagrams the reassembler refused (inconsistent, over a limit).",
            by(&|s| s.rejected),
        ),
        (
            "dockd_duplicate_datagrams",
            "Fragments received twice.",
            by(&|s| s.duplicates),
        ),
        (
            "dockd_incomplete_scans",
            "Scans dropped incomplete (a fragment never came).",
            by(&|s| s.incomplete),
        ),
        (
            "dockd_dropped_scans",
            "Complete scans dropped because the pipeline was behind.",
            by(&|s| s.dropped),
        ),
        (
            "dockd_pipeline_errors",
            "Complete scans the pipeline could not use.",
            by(&|s| s.pipeline_errors),
        ),
        (
            "dockd_scanner_detections",
            "Scans of this scanner in which a station was found.",
            by(&|s| s.detections),
        ),
        (
            "dockd_scanner_up",
            "1 while the scanner streams, 0 when waiting or silent.",
            gauges(&|s| f64::from(u8::from(s.state == "streaming"))),
        ),
        (
            "dockd_scan_rate_hertz",
            "Complete scans per second over the last second.",
            gauges(&|s| s.scan_rate_hz),
        ),
    ]
}

/// Per scanner, its clock filter from `status.clock` (scanners that have sent a scan).
fn clock_metrics(status: &Status) -> Vec<Family> {
    let clocks = || {
        status
            .scanners
            .iter()
            .filter_map(|s| Some(([("scanner", s.name.clone())], s.clock.as_ref()?)))
    };
    vec![
        (
            "dockd_clock_locked",
            "1 while the scanner's clock filter is locked (detect lines carry host_time).",
            Values::Gauges(
                clocks()
                    .map(|(l, c)| (l, f64::from(u8::from(c.locked))))
                    .collect(),
            ),
        ),
        (
            "dockd_clock_error_bound_seconds",
            "The error bound of host_time at the latest scan (locked scanners only).",
            Values::Gauges(
                clocks()
                    .filter(|(_, c)| c.locked)
                    .filter_map(|(l, c)| Some((l, c.error_bound_us? * 1e-6)))
                    .collect(),
            ),
        ),
        (
            "dockd_clock_drift_ppm",
            "How much faster the scanner's clock runs than the host's (ppm).",
            Values::Gauges(clocks().map(|(l, c)| (l, c.drift_ppm)).collect()),
        ),
        (
            "dockd_clock_relocks",
            "Re-locks of the clock filter after a jump of the scanner's clock.",
            Values::Counters(clocks().map(|(l, c)| (l, c.relocks)).collect()),
        ),
        (
            "dockd_clock_outliers",
            "Scans off the scanner's clock filter that were not a jump (late after a stall of the host), not mapped.",
            Values::Counters(clocks().map(|(l, c)| (l, c.outliers)).collect()),
        ),
    ]
}

/// The API and HTTP servers, from `status`.
fn api_metrics(status: &Status) -> Vec<Family> {
    let a = &status.api;
    let mut list = vec![
        gauge(
            "dockd_api_clients",
            "API clients connected now.",
            a.clients as f64,
        ),
        counter(
            "dockd_api_connections",
            "API clients accepted since start.",
            a.accepted,
        ),
        counter(
            "dockd_api_refused_connections",
            "API connections refused at api.max_clients.",
            a.refused,
        ),
        counter("dockd_api_requests", "API requests answered.", a.requests),
        counter(
            "dockd_api_errors",
            "API requests answered with an error.",
            a.errors,
        ),
        counter(
            "dockd_api_lost_notifications",
            "Notifications slow API subscribers lost.",
            a.lost_notifications,
        ),
        counter(
            "dockd_reloads",
            "Configuration reloads that succeeded.",
            a.reloads,
        ),
        counter(
            "dockd_reload_failures",
            "Configuration reloads rejected.",
            a.reload_failures,
        ),
    ];
    if let Some(h) = &status.http {
        list.extend([
            gauge(
                "dockd_http_clients",
                "HTTP connections open now.",
                h.clients as f64,
            ),
            gauge(
                "dockd_http_live_clients",
                "Commissioning-page live streams open now.",
                h.live_clients as f64,
            ),
            counter("dockd_http_requests", "HTTP requests answered.", h.requests),
            counter(
                "dockd_http_errors",
                "HTTP requests answered with an error status.",
                h.errors,
            ),
            counter(
                "dockd_http_stalled_connections",
                "HTTP connections closed because the client stopped reading.",
                h.stalled,
            ),
            counter(
                "dockd_http_refused_connections",
                "HTTP connections refused at http.max_clients.",
                h.refused,
            ),
        ]);
    }
    list
}

/// Pushed odometry, from `status.odometry`.
fn odometry_metrics(status: &Status) -> Vec<Family> {
    let o = &status.odometry;
    let r = &o.rejected_by;
    let reasons: Labelled<u64> = [
        ("not_finite", r.not_finite),
        ("too_fast", r.too_fast),
        ("stale", r.stale),
        ("future", r.future),
        ("out_of_order", r.out_of_order),
        ("unauthenticated", r.unauthenticated),
    ]
    .into_iter()
    .map(|(reason, v)| ([("reason", reason.to_string())], v))
    .collect();
    let mut list = vec![
        counter(
            "dockd_odometry_accepted_samples",
            "Odometry samples (the `odometry` method) accepted.",
            o.accepted,
        ),
        (
            "dockd_odometry_rejected_samples",
            "Odometry samples refused, by reason.",
            Values::Counters(reasons),
        ),
    ];
    if let Some(age) = o.last_age_s {
        list.push(gauge(
            "dockd_odometry_last_age_seconds",
            "Age of the newest accepted odometry sample's time.",
            age,
        ));
    }
    list
}

/// The MQTT bridge, from `status.mqtt` (only with `[mqtt]`).
fn mqtt_metrics(status: &Status) -> Vec<Family> {
    let Some(m) = &status.mqtt else {
        return Vec::new();
    };
    vec![
        gauge(
            "dockd_mqtt_connected",
            "1 while the MQTT broker has accepted the bridge's connection.",
            f64::from(u8::from(m.connected)),
        ),
        counter(
            "dockd_mqtt_published_messages",
            "Messages the MQTT bridge handed to the broker connection.",
            m.published,
        ),
        counter(
            "dockd_mqtt_dropped_messages",
            "Messages the MQTT bridge dropped (queue full or broker not connected).",
            m.dropped,
        ),
        counter(
            "dockd_mqtt_reconnects",
            "MQTT connections accepted after the first.",
            m.reconnects,
        ),
    ]
}

impl DaemonCollector {
    /// The pipeline latency histogram per scanner.
    fn latency(&self, e: &mut DescriptorEncoder<'_>) -> Result<(), std::fmt::Error> {
        let mut family = e.encode_descriptor(
            "dockd_pipeline_latency_seconds",
            "Last datagram of a scan in to its scan notification queued for every subscriber.",
            None,
            MetricType::Histogram,
        )?;
        for s in &self.shared.scanners {
            let (sum, count, buckets) = s.latency_histogram.snapshot();
            family
                .encode_family(&[("scanner", s.name.clone())])?
                .encode_histogram::<prometheus_client::encoding::NoLabelSet>(
                sum, count, &buckets, None,
            )?;
        }
        Ok(())
    }

    /// Per station, from the latest records (what `stations` returns).
    fn stations(&self) -> Vec<Family> {
        let now = Instant::now();
        let rows: Vec<_> = lock(&self.shared.latest)
            .stations
            .values()
            .filter_map(|r| {
                let s = r.station()?;
                let age = now.saturating_duration_since(r.record.at).as_secs_f64();
                Some((s.station.clone(), r.detections, age, s.clone()))
            })
            .collect();
        let label = |n: &String| [("station", n.clone())];
        let gauges = |f: &dyn Fn(&dock_api::json::StationJson) -> f64| {
            Values::Gauges(rows.iter().map(|r| (label(&r.0), f(&r.3))).collect())
        };
        vec![
            (
                "dockd_detections",
                "Scans in which the station was found.",
                Values::Counters(rows.iter().map(|r| (label(&r.0), r.1)).collect()),
            ),
            (
                "dockd_station_age_seconds",
                "Seconds since the scan of the station's latest detection came in.",
                Values::Gauges(rows.iter().map(|r| (label(&r.0), r.2)).collect()),
            ),
            (
                "dockd_correction_dx_meters",
                "Correction along the docking pose's x axis.",
                gauges(&|s| s.correction.dx),
            ),
            (
                "dockd_correction_dy_meters",
                "Correction along the docking pose's y axis.",
                gauges(&|s| s.correction.dy),
            ),
            (
                "dockd_correction_dyaw_radians",
                "Rotation the vehicle must still make.",
                gauges(&|s| s.correction.dyaw),
            ),
            (
                "dockd_station_rms_meters",
                "RMS point-to-face distance of the latest fit.",
                gauges(&|s| s.rms),
            ),
            (
                "dockd_station_points",
                "Beams the latest fit used.",
                gauges(&|s| s.points as f64),
            ),
            (
                "dockd_station_markers",
                "Markers the latest fit used.",
                gauges(&|s| s.markers.len() as f64),
            ),
            (
                "dockd_station_held",
                "1 while the filter holds the latest pose back as a possible outlier.",
                gauges(&|s| f64::from(u8::from(s.held))),
            ),
        ]
    }
}
