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
    /// Complete scans per second over the last ~second.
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
    /// Datagrams from an address other than `source`.
    pub rejected_source: u64,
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
}

/// The CoLa2 start-up's state for one scanner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Cola2State {
    /// Opening the TCP connection and the session.
    Connecting,
    /// Reading type code, serial number, firmware version.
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
}
