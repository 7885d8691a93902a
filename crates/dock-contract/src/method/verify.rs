//! `verify`: the paper's verification phase: its params (shared with `teach`) and its result.
//! The measurement itself is `dock_api::method::verify`.

use serde::{Deserialize, Serialize};

use crate::json::{ANGLE_QUANTUM_RAD, CorrectionJson, LENGTH_QUANTUM_M, round_to};

/// Default number of detections to wait for.
pub const DEFAULT_SCANS: u32 = 10;
/// Default time to wait for them, in milliseconds (10 scans at 33 Hz take 0.3 s).
pub const DEFAULT_TIMEOUT_MS: u64 = 2000;

/// The defaults of a measurement's parameters: `verify` and `teach` take the same parameters
/// ([`MeasureParams`]) with their own defaults.
pub trait MeasureDefaults {
    /// Detections to average when `scans` is not given.
    const SCANS: u32;
    /// Time to wait for them (ms) when `timeout_ms` is not given.
    const TIMEOUT_MS: u64;
}

/// `verify`'s defaults ([`DEFAULT_SCANS`], [`DEFAULT_TIMEOUT_MS`]).
#[derive(Debug)]
pub struct VerifyDefaults;

impl MeasureDefaults for VerifyDefaults {
    const SCANS: u32 = DEFAULT_SCANS;
    const TIMEOUT_MS: u64 = DEFAULT_TIMEOUT_MS;
}

/// The parameters of a measurement over fresh detections of one station (`verify`, `teach`),
/// with the defaults of `D`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, bound = "")]
pub struct MeasureParams<D: MeasureDefaults> {
    /// The station.
    pub station: String,
    /// How many fresh detections to average (1 ..= `api.max_verify_scans`, default
    /// `D::SCANS`).
    #[serde(default = "default_scans::<D>")]
    pub scans: u32,
    /// How long to wait for them, in ms (1 ..= `api.max_verify_timeout`, default
    /// `D::TIMEOUT_MS`).
    #[serde(default = "default_timeout::<D>")]
    pub timeout_ms: u64,
    #[serde(skip)]
    defaults: std::marker::PhantomData<D>,
}

/// `verify` parameters.
pub type Params = MeasureParams<VerifyDefaults>;

fn default_scans<D: MeasureDefaults>() -> u32 {
    D::SCANS
}
fn default_timeout<D: MeasureDefaults>() -> u64 {
    D::TIMEOUT_MS
}

impl CorrectionJson {
    /// Rounded like the detect lines (micrometres and microradians), without wrapping: for
    /// means and spreads, which are already in range.
    pub fn rounded(dx: f64, dy: f64, dyaw: f64) -> Self {
        CorrectionJson {
            dx: round_to(dx, LENGTH_QUANTUM_M),
            dy: round_to(dy, LENGTH_QUANTUM_M),
            dyaw: round_to(dyaw, ANGLE_QUANTUM_RAD),
        }
    }
}

/// The `verify` result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verify {
    /// The station.
    pub station: String,
    /// Detections averaged (= the `scans` asked for).
    pub count: u32,
    /// Mean correction.
    pub mean: CorrectionJson,
    /// Sample standard deviation of the per-scan corrections.
    pub std: CorrectionJson,
    /// Markers seen in any of the detections.
    pub markers: Vec<String>,
    /// Scanners whose scans contributed.
    pub scanners: Vec<String>,
    /// How long the measurement took.
    pub elapsed_ms: u64,
}
