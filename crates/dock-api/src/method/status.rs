//! `status`: version, uptime, per-scanner state and counters, CoLa2 state, API counters; also
//! what `status` notifications carry.

use std::net::SocketAddr;

use serde::{Deserialize, Serialize};

/// `status` takes no parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {}

/// The `status` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Status {
    /// dockd's version.
    pub version: String,
    /// Seconds since start.
    pub uptime_s: f64,
    /// Configured stations.
    pub stations: Vec<String>,
    /// Per scanner, in configuration order.
    pub scanners: Vec<ScannerStatus>,
    /// The API server.
    pub api: ApiStatus,
    /// The HTTP server (commissioning page, `/metrics`); absent when `[http]` is not configured.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub http: Option<HttpStatus>,
    /// The MQTT bridge, when `[mqtt]` is configured (absent otherwise).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<MqttStatus>,
    /// Odometry pushed with the `odometry` method: accepted, refused per reason, the newest.
    #[serde(default)]
    pub odometry: super::odometry::OdometryStatus,
    /// Per station detected since start, the health of its markers' tape (as in its latest
    /// station object's `marker_health`), by station name.
    #[serde(default)]
    pub marker_health: std::collections::BTreeMap<String, crate::health::MarkerHealthJson>,
}

/// The HTTP server in `status`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HttpStatus {
    /// The bound address.
    pub listen: SocketAddr,
    /// Connections open now.
    pub clients: usize,
    /// Connections accepted since start.
    pub accepted: u64,
    /// Connections refused at `http.max_clients`.
    pub refused: u64,
    /// Requests answered.
    pub requests: u64,
    /// Requests answered with an HTTP error status.
    pub errors: u64,
    /// Connections that ended in a protocol error (e.g. an oversized head) or a timeout.
    pub connection_errors: u64,
    /// Of those, connections closed because the client stopped reading for
    /// `http.request_timeout_ms` (absent from an older daemon's answer: 0).
    #[serde(default)]
    pub stalled: u64,
    /// Live streams open now.
    pub live_clients: usize,
    /// Live frames built since start (one per period while a stream is open, shared by all).
    pub frames: u64,
    /// Frames slow streams skipped.
    pub skipped_frames: u64,
}

/// The MQTT bridge in `status` (see `docs/fleet.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MqttStatus {
    /// `mqtt.broker` as configured, `HOST:PORT`.
    pub broker: String,
    /// `mqtt.vehicle`: the topic segment and client id.
    pub vehicle: String,
    /// Whether the broker has accepted the connection (CONNACK) and it has not failed since.
    pub connected: bool,
    /// The last failure (cannot reach the broker, refused credentials, TLS), as a sentence;
    /// kept after a reconnect so that a flapping link is visible.
    pub last_error: Option<String>,
    /// Messages handed to the broker connection (every topic).
    pub published: u64,
    /// Messages not sent: the bridge's queue was full or the broker was not connected.
    pub dropped: u64,
    /// Connections accepted after the first (each one republishes the retained topics).
    pub reconnects: u64,
}

/// One scanner in `status`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ScannerStatus {
    /// Configured name.
    pub name: String,
    /// The bound UDP address (the real port when the configuration said 0).
    pub listen: SocketAddr,
    /// "waiting" (nothing yet), "streaming", or "silent" (no scan for the silence timeout).
    pub state: String,
    /// Milliseconds since the last complete scan, null before the first.
    pub last_scan_age_ms: Option<u64>,
    /// Complete scans per second over the last 33 scans (dockd's `limits::RATE_WINDOW`, about a
    /// second at the scanner's 30 ms), counting only those at most 2 s older than the latest;
    /// 0 when the scanner is silent.
    pub scan_rate_hz: f64,
    /// Datagrams received (from any source).
    pub datagrams: u64,
    /// Complete scans.
    pub scans: u64,
    /// Scans dropped incomplete.
    pub incomplete: u64,
    /// Datagrams that could not be parsed.
    pub malformed: u64,
    /// Datagrams refused by the reassembler (inconsistent with their scan, over a limit).
    pub rejected: u64,
    /// Datagrams from an address other than `source` or the sender locked onto, and complete
    /// scans with another device's serial number.
    pub rejected_source: u64,
    /// Complete scans refused as replays (scan number or time far behind the newest).
    pub replayed: u64,
    /// Partial scans dropped to make room for a new identification (stray first fragments).
    pub evicted: u64,
    /// The sender the intake is locked onto; null until a scan completes (and again after the
    /// sender was silent for `source_release_ms`).
    pub source: Option<SourceStatus>,
    /// Duplicate fragments.
    pub duplicates: u64,
    /// Complete scans dropped because the pipeline was behind.
    pub dropped: u64,
    /// Complete scans the pipeline could not use.
    pub pipeline_errors: u64,
    /// Scans in which a station was found.
    pub detections: u64,
    /// Last datagram in → `scan` notification queued for every subscriber, over the last
    /// scans (µs): p50, p99, max. Null before the first scan.
    pub latency_us: Option<Latency>,
    /// CoLa2 start-up, when configured.
    pub cola2: Option<Cola2Report>,
    /// The tape range bias the station fit removes, and where it comes from. Null before the
    /// first scan.
    #[serde(default)]
    pub tape: Option<TapeStatusJson>,
    /// The scanner's clock on the host's (`dock_api::clock`), what the detect lines'
    /// `host_time` comes from. Null before the first scan. An addition to the contract.
    #[serde(default)]
    pub clock: Option<ClockStatus>,
    /// The scanner's health from its latest scan (`dock_api::health`); null before the first
    /// scan. `health.general_system_state` is false when the scans carry no general system
    /// state block (then the conditions are null).
    #[serde(default)]
    pub health: Option<crate::health::HealthJson>,
    /// What the device said about itself over CoLa2 on the current connection (the same as
    /// `cola2.device`); null without `[scanner.cola2]` or before it was read.
    #[serde(default)]
    pub identity: Option<DeviceInfo>,
}

/// A scanner's clock filter in `status` (see `docs/api.md`, `host_time`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClockStatus {
    /// Locked and fed in the last 2 s (`dock_api::clock::STALE_NS`): the detect lines carry
    /// `host_time`.
    pub locked: bool,
    /// Host minus scanner time at the latest scan (s; an unsynchronised scanner counts from
    /// power-on, so this may be decades).
    pub offset_s: f64,
    /// How much faster the scanner's clock runs than the host's (ppm).
    pub drift_ppm: f64,
    /// The error bound of `host_time` at the latest scan (µs); null while not locked.
    pub error_bound_us: Option<f64>,
    /// Scans the filter took in.
    pub samples: u64,
    /// Re-locks after a jump of the scanner's clock.
    pub relocks: u64,
    /// Scans held back as off the clocks and then found not to be a jump (late after a stall
    /// of the host, or a stray stamp): not mapped, nothing changed.
    #[serde(default)]
    pub outliers: u64,
}

impl From<crate::clock::ClockState> for ClockStatus {
    fn from(c: crate::clock::ClockState) -> ClockStatus {
        ClockStatus {
            locked: c.locked,
            offset_s: crate::json::round_to(c.offset_s, 1e-6),
            drift_ppm: crate::json::round_to(c.drift_ppm, 1e-3),
            error_bound_us: c.bound_s.map(|b| crate::json::round_to(b * 1e6, 0.1)),
            samples: c.samples,
            relocks: c.relocks,
            outliers: c.outliers,
        }
    }
}

/// A scanner's tape bias in `status`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TapeStatusJson {
    /// "self" (measured from the mixed-code faces) or "configured"
    /// (`[detector] tape_range_correction_m`, or self-calibration switched off).
    pub source: String,
    /// The estimate (self) or the configured value (m).
    pub bias_m: f64,
    /// Standard error of the estimate (m); null when configured or too few faces.
    pub std_m: Option<f64>,
    /// Faces that fed the estimate (0 when configured).
    pub faces: usize,
    /// Whether the fit subtracts it now (self: once it is told apart from zero).
    pub applied: bool,
    /// Whether the estimate is precise (standard error ≤ 0.3 mm from enough faces).
    pub converged: bool,
    /// Per incidence bin (self only).
    pub bins: Vec<TapeBinJson>,
}

/// One incidence bin of the tape estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TapeBinJson {
    /// Incidence range, degrees from the face normal: [from, to).
    pub incidence_deg: [f64; 2],
    /// The bin's estimate (m).
    pub bias_m: f64,
    /// Its standard error (m); null with fewer than two faces.
    pub std_m: Option<f64>,
    /// Faces in the bin.
    pub faces: usize,
}

impl From<crate::pipeline::TapeStatus> for TapeStatusJson {
    fn from(t: crate::pipeline::TapeStatus) -> TapeStatusJson {
        use crate::json::length;
        use dock_detect::tape::INCIDENCE_BINS_DEG;
        let std = |e: &dock_detect::TapeEstimate| e.std.is_finite().then(|| length(e.std));
        match t {
            crate::pipeline::TapeStatus::Configured(v) => TapeStatusJson {
                source: "configured".into(),
                bias_m: length(v),
                std_m: None,
                faces: 0,
                applied: v != 0.0,
                converged: false,
                bins: Vec::new(),
            },
            crate::pipeline::TapeStatus::SelfCalibrated(r) => TapeStatusJson {
                source: "self".into(),
                bias_m: length(r.overall.bias),
                std_m: std(&r.overall),
                faces: r.overall.faces,
                applied: r.overall.significant(),
                converged: r.overall.converged(),
                bins: r
                    .bins
                    .iter()
                    .enumerate()
                    .map(|(i, e)| TapeBinJson {
                        incidence_deg: [INCIDENCE_BINS_DEG[i], INCIDENCE_BINS_DEG[i + 1]],
                        bias_m: length(e.bias),
                        std_m: std(e),
                        faces: e.faces,
                    })
                    .collect(),
            },
        }
    }
}

/// The sender a scanner's intake is locked onto.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SourceStatus {
    /// Its address and port.
    pub addr: SocketAddr,
    /// The device serial number in its scans' data header.
    pub serial: u32,
    /// Milliseconds since the lock was taken.
    pub locked_ms: u64,
    /// Milliseconds since its last datagram.
    pub last_seen_ms: u64,
}

/// Percentiles of the in-daemon latency (µs).
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
pub struct Latency {
    /// Median.
    pub p50: u32,
    /// 99th percentile.
    pub p99: u32,
    /// Largest.
    pub max: u32,
}

/// The CoLa2 part of a scanner's status.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Cola2Report {
    /// The scanner's CoLa2 address.
    pub address: SocketAddr,
    /// Current state.
    pub state: Cola2State,
    /// Milliseconds in this state.
    pub since_ms: u64,
    /// Start-up attempts so far.
    pub attempts: u64,
    /// Re-arms after silence.
    pub rearms: u64,
    /// The last failure.
    pub last_error: Option<String>,
    /// What the device said about itself.
    pub device: Option<DeviceInfo>,
}

/// The API server in `status`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ApiStatus {
    /// Clients connected now.
    pub clients: usize,
    /// Clients accepted since start.
    pub accepted: u64,
    /// Connections refused at the client cap.
    pub refused: u64,
    /// Requests answered.
    pub requests: u64,
    /// Requests answered with an error.
    pub errors: u64,
    /// Notifications slow subscribers lost.
    pub lost_notifications: u64,
    /// Successful reloads (SIGHUP).
    pub reloads: u64,
    /// Rejected reloads (old configuration kept).
    pub reload_failures: u64,
    /// Connections closed after `api.idle_timeout_ms` with nothing subscribed or in flight.
    #[serde(default)]
    pub idle_closed: u64,
    /// Idle connections closed at `api.max_clients` to make room for a new client.
    #[serde(default)]
    pub evicted: u64,
    /// `auth` requests with a wrong token.
    #[serde(default)]
    pub auth_failures: u64,
    /// Control requests refused because the connection had not passed `auth`.
    #[serde(default)]
    pub unauthenticated: u64,
}

/// The CoLa2 start-up's state for one scanner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cola2State {
    /// An attempt starts (every CoLa2 request opens its own TCP connection and session, so
    /// this state is left at once for `identifying`).
    Connecting,
    /// Reading type code, serial number, firmware version (the first read also shows whether
    /// the scanner can be reached).
    Identifying,
    /// Sending ChangeCommSettings.
    Configuring,
    /// Configured; data is expected.
    Armed,
    /// Configured, data flows.
    Streaming,
    /// Configured but no data for the silence timeout; about to re-arm.
    Silent,
    /// The last attempt failed; waiting before the next.
    BackingOff,
}

impl std::fmt::Display for Cola2State {
    /// The same word as in `status` (snake case).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Cola2State::Connecting => "connecting",
            Cola2State::Identifying => "identifying",
            Cola2State::Configuring => "configuring",
            Cola2State::Armed => "armed",
            Cola2State::Streaming => "streaming",
            Cola2State::Silent => "silent",
            Cola2State::BackingOff => "backing_off",
        })
    }
}

/// What the scanner told us about itself over CoLa2.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DeviceInfo {
    /// Type code (variable 13), e.g. "NANS3-AAAZ30AN1".
    pub type_code: Option<String>,
    /// Serial number (variable 3).
    pub serial: Option<String>,
    /// Firmware version (variable 4).
    pub firmware: Option<String>,
    /// Order (part) number (variable 14).
    #[serde(default)]
    pub part_number: Option<String>,
    /// Device name (variable 17), as set in Safety Designer.
    #[serde(default)]
    pub device_name: Option<String>,
    /// Project name (variable 18).
    #[serde(default)]
    pub project_name: Option<String>,
    /// The configuration's overall checksum (variable 28, bytes 52–55, little-endian), as 8
    /// hexadecimal digits: changes whenever the safety configuration does.
    #[serde(default)]
    pub config_checksum: Option<String>,
    /// The configuration's application checksum (variable 28, bytes 36–39), 8 hex digits.
    #[serde(default)]
    pub application_checksum: Option<String>,
    /// When the configuration was last transferred to the device (variable 28: days since
    /// 1972-01-01 and milliseconds of the day), RFC 3339 UTC.
    #[serde(default)]
    pub config_transferred: Option<String>,
}
