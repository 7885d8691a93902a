//! The `beams` notification's DTOs as a client reads them: every beam of a scan, its arrays
//! still base64 (RFC 4648, with padding). dockd writes it (`dock_api::beams`, which also
//! describes the format field by field); dockd-ros2 decodes it into a `LaserScan`.

use std::fmt;

use serde::{Deserialize, Serialize};

/// The notification's method name (and its topic's, in `subscribe`).
pub const METHOD: &str = "beams";

/// The most beams a notification may hold: a measurement block holds at most 16 382 (65 535
/// bytes: a 4-byte count, then 4 bytes a beam), so a client refuses a larger count.
pub const MAX_BEAMS: usize = 16_382;

/// The scanner's mounting in a `beams` notification.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MountJson {
    /// The scanner frame's origin in base_link (m).
    pub x: f64,
    /// The scanner frame's origin in base_link (m).
    pub y: f64,
    /// The scanner frame's x axis in base_link (rad).
    pub yaw: f64,
    /// Mounted head-down: the scanner's y axis and beam angles are mirrored.
    pub upside_down: bool,
}

/// A `beams` notification's params as a client reads them (the arrays still encoded; see
/// dockd-ros2's decoder).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BeamsNote {
    /// Configured scanner name.
    pub scanner: String,
    /// The device's scan number.
    pub scan_number: u32,
    /// The device's per-channel sequence number.
    pub sequence: u32,
    /// Device time of the scan (its first beam), RFC 3339 UTC with milliseconds.
    pub timestamp: String,
    /// The first beam on the host's clock (RFC 3339 UTC, µs); absent for a scan the clock
    /// filter held back.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_time: Option<String>,
    /// Beams in the scan.
    pub beams: usize,
    /// Raw distance × factor = mm.
    pub multiplication_factor: u16,
    /// Angle of beam 0 in the scanner frame (rad, counter-clockwise, 0 = front).
    pub angle_min: f64,
    /// Angle between beams (rad).
    pub angle_increment: f64,
    /// Time between beams (s).
    pub time_increment: f64,
    /// Scan cycle (s).
    pub scan_time: f64,
    /// The scanner frame in base_link.
    pub mount: MountJson,
    /// Base64 of the ranges (f32 LE, m).
    pub ranges: String,
    /// Base64 of the reflectivity bytes.
    pub reflectivity: String,
    /// Base64 of the status bytes.
    pub status: String,
}

/// A scan's beams, decoded.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Beams {
    /// Distance × factor (m), per beam.
    pub ranges: Vec<f32>,
    /// Reflectivity, per beam.
    pub reflectivity: Vec<u8>,
    /// Status bits, per beam (bit 0 valid, 1 infinite, 2 glare, 3 reflector, 4 contamination, 5 contamination warning).
    pub status: Vec<u8>,
}

/// Why a `beams` notification's arrays could not be read.
#[derive(Debug, PartialEq)]
pub enum BeamsError {
    /// More beams than a measurement block can hold.
    TooMany {
        /// The count announced.
        beams: usize,
    },
    /// A field is not base64.
    Base64 {
        /// The field.
        field: &'static str,
        /// The decoder's complaint.
        cause: String,
    },
    /// A field decodes to the wrong number of bytes for `beams`.
    Length {
        /// The field.
        field: &'static str,
        /// Bytes decoded.
        got: usize,
        /// Bytes `beams` asks for.
        want: usize,
    },
}

impl fmt::Display for BeamsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BeamsError::TooMany { beams } => {
                write!(
                    f,
                    "beams: {beams} beams, more than a scan holds ({MAX_BEAMS})"
                )
            }
            BeamsError::Base64 { field, cause } => {
                write!(f, "beams: `{field}` is not base64: {cause}")
            }
            BeamsError::Length { field, got, want } => write!(
                f,
                "beams: `{field}` holds {got} bytes, {want} expected for the beams count"
            ),
        }
    }
}

impl std::error::Error for BeamsError {}
