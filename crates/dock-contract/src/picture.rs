//! [`ScanPicture`]: one scan with its points, segments and coded faces, which the `scan` method
//! returns and `dockctl plot` draws (fields in `docs/api.md`).

use serde::{Deserialize, Serialize};

use crate::json::DetectLine;

/// One scan with everything `dockctl plot` draws: the `scan` method's reply, and what the
/// offline `dockctl plot` builds from a capture, so that both pictures come from one DTO and one
/// drawing routine. All positions are in base_link (m), rounded like a detect line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScanPicture {
    /// The detect line of this scan, exactly as the `scans` topic sent it.
    pub detect: DetectLine,
    /// Milliseconds since the scan came in (only in the daemon's reply).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub age_ms: Option<u64>,
    /// The scanner's origin.
    pub scanner_origin: [f64; 2],
    /// Beams in the scan, valid or not.
    pub beams: usize,
    /// Bits per coded face (`[codes] bits`).
    pub bits: u32,
    /// What the detector dropped at each stage, and why.
    pub counts: CountsJson,
    /// The threshold that decided the bits; null when no segment had a model face's length.
    pub threshold: Option<ThresholdJson>,
    /// The valid beams as points, in beam order.
    pub points: Vec<PointJson>,
    /// Every straight segment found (coded or not).
    pub straight_segments: Vec<StraightSegmentJson>,
    /// The segments of a model face's length with a model code.
    pub coded_faces: Vec<CodedFaceJson>,
    /// Per station of `detect.stations`: its model's markers and faces under the fitted pose.
    pub models: Vec<StationModelJson>,
}

/// A valid beam as a point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PointJson {
    /// Index of the beam in the scan.
    pub beam: u32,
    /// Position (m).
    pub x: f64,
    /// Position (m).
    pub y: f64,
    /// Raw reflectivity (0–255).
    pub reflectivity: u8,
    /// The device's reflector status bit.
    pub reflector: bool,
}

/// A straight segment (IEPF split and merge, total least squares).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StraightSegmentJson {
    /// First end, in scan order (m).
    pub from: [f64; 2],
    /// Other end (m).
    pub to: [f64; 2],
    /// Length (m).
    pub length: f64,
    /// RMS distance of its points from the line (m).
    pub rms: f64,
    /// Points on it.
    pub points: usize,
}

/// A coded face and how its bits were read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodedFaceJson {
    /// The code, most significant bit at `from`.
    pub code: u32,
    /// The bits as read from `from` to `to`, e.g. "101".
    pub bits: String,
    /// The end the code is read from (m).
    pub from: [f64; 2],
    /// The other end (m).
    pub to: [f64; 2],
    /// The sub-face boundaries, `bits + 1` points from the `from` side: sub-face k (bit
    /// `bits-1-k`) lies between boundaries k and k+1. The detector lays the model face's length
    /// centred on the observed extent, so they may reach a little past `from` and `to`.
    pub subfaces: Vec<[f64; 2]>,
    /// Points on the face.
    pub points: usize,
    /// Observed length (m).
    pub length: f64,
    /// The model face length it matched (m).
    pub model_length: f64,
    /// Smallest |statistic − threshold| over the sub-faces (raw units; for the reflector bit,
    /// |fraction − 0.5| × 255): how clearly the code was read.
    pub margin: f64,
    /// The model face it was paired with, or null when it fits no marker.
    pub assignment: Option<FaceRefJson>,
}

/// A face of a station model, by name and index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceRefJson {
    /// Station name.
    pub station: String,
    /// Marker name.
    pub marker: String,
    /// Index of the face in the marker's `faces` (0-based, as in the configuration).
    pub face: usize,
}

/// The threshold of one scan.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ThresholdJson {
    /// "adaptive" (Otsu's cut of this scan), "fixed" (`reflectivity_threshold`) or
    /// "reflector_bit" (the device's reflector bit decided, `value` is null).
    pub kind: String,
    /// The per-sub-face statistic compared: "median" or "mode_mean" (the reflector bit
    /// compares the fraction of reflector beams with one half).
    pub statistic: String,
    /// The threshold (raw reflectivity; a statistic above it reads 1).
    pub value: Option<f64>,
    /// Otsu's separability η (adaptive only).
    pub separability: Option<f64>,
    /// Difference of the bright and dark class means, raw units (adaptive only).
    pub contrast: Option<f64>,
}

/// `dock_detect::DropCounts`: what was dropped at each stage of the scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CountsJson {
    /// Beams skipped for their status bits (not valid, infinite, glare).
    pub beams_status: usize,
    /// Beams skipped for their range (not finite, outside the configured range).
    pub beams_range: usize,
    /// Straight segments.
    pub segments: usize,
    /// Point runs too short to be a segment.
    pub short_runs: usize,
    /// Segments of no model face's length.
    pub length_mismatch: usize,
    /// Faces whose bits could not be read (too few points on a sub-face).
    pub undecodable: usize,
    /// Faces whose code is no model code.
    pub unknown_code: usize,
    /// Faces read too close to the threshold (`min_code_margin`).
    pub low_margin: usize,
    /// Faces whose 1 and 0 sub-faces differ too little (`min_bit_contrast`).
    #[serde(default)]
    pub low_contrast: usize,
    /// Candidate faces beyond the detector's per-scan cap.
    pub over_limit: usize,
    /// Coded faces that fit no marker.
    pub unpaired: usize,
    /// Markers found.
    pub markers: usize,
}

/// A station model under its fitted pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StationModelJson {
    /// Station name.
    pub station: String,
    /// Its markers (all of them, seen or not).
    pub markers: Vec<MarkerModelJson>,
}

/// A marker of a station model under the station's fitted pose.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MarkerModelJson {
    /// Marker name.
    pub marker: String,
    /// Its `centre` (m).
    pub centre: [f64; 2],
    /// Its faces.
    pub faces: Vec<FaceModelJson>,
}

/// A model face under the station's fitted pose.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaceModelJson {
    /// The face's code.
    pub code: u32,
    /// Its `from` end (m).
    pub from: [f64; 2],
    /// Its `to` end (m).
    pub to: [f64; 2],
}
