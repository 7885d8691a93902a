//! `teach`: its params (`verify`'s, with more scans by default) and its result, the measured
//! `dock` entry. The measurement itself is `dock_api::method::teach`.

use serde::{Deserialize, Serialize};

use super::verify::{MeasureDefaults, MeasureParams};

/// Default number of detections to average: more than `verify`, since the result is kept.
pub const DEFAULT_SCANS: u32 = 30;
/// Default time to wait for them, in milliseconds.
pub const DEFAULT_TIMEOUT_MS: u64 = 5000;

/// `teach`'s defaults ([`DEFAULT_SCANS`], [`DEFAULT_TIMEOUT_MS`]).
#[derive(Debug)]
pub struct TeachDefaults;

impl MeasureDefaults for TeachDefaults {
    const SCANS: u32 = DEFAULT_SCANS;
    const TIMEOUT_MS: u64 = DEFAULT_TIMEOUT_MS;
}

/// `teach` parameters: `verify`'s, with more scans and a longer timeout by default.
pub type Params = MeasureParams<TeachDefaults>;

/// A pose as the configuration writes it (degrees).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DockEntry {
    /// Metres, station frame.
    pub x: f64,
    /// Metres, station frame.
    pub y: f64,
    /// Degrees, counter-clockwise.
    pub yaw_deg: f64,
}

/// The `teach` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Teach {
    /// The station.
    pub station: String,
    /// Detections averaged.
    pub count: u32,
    /// The measured `dock` entry.
    pub dock: DockEntry,
    /// Sample standard deviation of each field.
    pub std: DockEntry,
    /// The line to paste into the station's `[[station]]` table.
    pub toml: String,
    /// Markers seen in any of the detections.
    pub markers: Vec<String>,
    /// How long the measurement took.
    pub elapsed_ms: u64,
}
