//! Checks of station models and parameters: the detector does not trust its input, even
//! though `dock-config` validates the file too.

use thiserror::Error;

use crate::geometry::{PARALLEL_EPS, direction};
use crate::model::{MarkerModel, StationModel};
use crate::params::DetectorParams;

/// Most bits per face: at 16 bits a 0.21 m face has 13 mm sub-faces, 1.5 beams each at 2 m
/// and 0.1°; more cannot be read by any SICK safety scanner.
pub const MAX_BITS: u32 = 16;

/// Shortest face (m): a face must be several beam spacings long (0.1° at 1 m is 1.7 mm) to be
/// segmented at all; 2 cm is far below any readable face and well above rounding.
pub const MIN_FACE_LENGTH_M: f64 = 0.02;

/// Most stations per detector: a cap on configuration size; pairing cost grows with it.
pub const MAX_STATIONS: usize = 64;

/// Most markers per station: real stations have two to four legs.
pub const MAX_MARKERS_PER_STATION: usize = 16;

/// Most faces per marker: a leg box has four sides.
pub const MAX_FACES_PER_MARKER: usize = 8;

/// Largest tape range correction (m): reported tape biases are a few millimetres; 5 cm is
/// surely a typo and would move every tape point off its face.
pub const MAX_TAPE_CORRECTION_M: f64 = 0.05;

/// Most detections the marker health's window may span: each face of every marker keeps one
/// number per detection of it (1024 is half a minute of a docking approach at 30 ms).
pub const MAX_MARKER_HEALTH_WINDOW: usize = 1024;

/// Two faces meet at a corner when their ends are closer than this (m) in the model.
pub const CORNER_EPS_M: f64 = 1e-3;

/// What is wrong with a station model or the parameters.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// `bits` outside 1..=MAX_BITS.
    #[error("bits = {bits} is outside 1..={max}")]
    Bits {
        /// Given.
        bits: u32,
        /// [`MAX_BITS`].
        max: u32,
    },
    /// Too many stations, markers or faces.
    #[error("{what}: {found} given, at most {max} allowed")]
    TooMany {
        /// What was counted.
        what: String,
        /// Given.
        found: usize,
        /// Limit.
        max: usize,
    },
    /// A name is empty or used twice.
    #[error("{what} name {name:?} is empty or used twice")]
    Name {
        /// "station" or "marker in station X".
        what: String,
        /// The name.
        name: String,
    },
    /// A station without markers.
    #[error("station {station:?} has no markers")]
    NoMarkers {
        /// Station name.
        station: String,
    },
    /// `filter_window` is zero.
    #[error("station {station:?}: filter_window must be at least 1")]
    FilterWindow {
        /// Station name.
        station: String,
    },
    /// A number is NaN or infinite.
    #[error("station {station:?}: {what} is not a finite number")]
    NotFinite {
        /// Station name.
        station: String,
        /// Which value.
        what: String,
    },
    /// A marker with fewer than two faces or only parallel faces cannot give a full pose.
    #[error(
        "station {station:?} marker {marker:?}: needs at least two non-parallel faces for a full pose ({faces} faces given)"
    )]
    Degenerate {
        /// Station name.
        station: String,
        /// Marker name.
        marker: String,
        /// Number of faces.
        faces: usize,
    },
    /// A face shorter than [`MIN_FACE_LENGTH_M`].
    #[error(
        "station {station:?} marker {marker:?} face {face}: length {length} m is below {min} m"
    )]
    FaceLength {
        /// Station name.
        station: String,
        /// Marker name.
        marker: String,
        /// Face index in the marker.
        face: usize,
        /// Its length.
        length: f64,
        /// [`MIN_FACE_LENGTH_M`].
        min: f64,
    },
    /// A code that does not fit `bits`.
    #[error(
        "station {station:?} marker {marker:?} face {face}: code {code} does not fit in {bits} bits"
    )]
    CodeTooWide {
        /// Station name.
        station: String,
        /// Marker name.
        marker: String,
        /// Face index.
        face: usize,
        /// The code.
        code: u32,
        /// Bits per face.
        bits: u32,
    },
    /// Two markers the detector could not tell apart.
    #[error(
        "markers {first:?} and {second:?} carry the same codes ({codes:?}) in the same arrangement; the detector could not tell them apart"
    )]
    DuplicateArrangement {
        /// "station/marker".
        first: String,
        /// "station/marker".
        second: String,
        /// The codes of the ambiguous face pair (as read from `from`).
        codes: (u32, u32),
    },
    /// A parameter out of its range.
    #[error("parameter {name} = {value} is invalid: {why}")]
    Param {
        /// Field name of [`DetectorParams`].
        name: &'static str,
        /// Given value.
        value: f64,
        /// What it must be.
        why: &'static str,
    },
}

/// Reverses the low `bits` bits of `code` (the code read from the other end).
pub fn reverse_bits(code: u32, bits: u32) -> u32 {
    if bits == 0 {
        return 0;
    }
    code.reverse_bits() >> (32 - bits)
}

/// The orientation-free form of a code: the smaller of its two readings.
fn canonical(code: u32, bits: u32) -> u32 {
    code.min(reverse_bits(code, bits))
}

/// Checks the parameters for values that would make the detector meaningless.
pub fn validate_params(p: &DetectorParams) -> Result<(), ModelError> {
    validate_signs(p)?;
    if !(p.tape_range_correction_m.is_finite()
        && p.tape_range_correction_m.abs() <= MAX_TAPE_CORRECTION_M)
    {
        return Err(ModelError::Param {
            name: "tape_range_correction_m",
            value: p.tape_range_correction_m,
            why: "must be a finite number within ±0.05 m",
        });
    }
    if p.min_range_m >= p.max_range_m {
        return Err(ModelError::Param {
            name: "min_range_m",
            value: p.min_range_m,
            why: "must be below max_range_m",
        });
    }
    if p.break_lambda_deg >= 90.0 {
        return Err(ModelError::Param {
            name: "break_lambda_deg",
            value: p.break_lambda_deg,
            why: "must be below 90",
        });
    }
    if !(0.0..0.5).contains(&p.subface_guard) {
        return Err(ModelError::Param {
            name: "subface_guard",
            value: p.subface_guard,
            why: "must be in [0, 0.5)",
        });
    }
    if !(0.0..=1.0).contains(&p.min_code_margin) {
        return Err(ModelError::Param {
            name: "min_code_margin",
            value: p.min_code_margin,
            why: "must be in [0, 1]",
        });
    }
    if !(0.0..=1.0).contains(&p.min_bit_contrast) {
        return Err(ModelError::Param {
            name: "min_bit_contrast",
            value: p.min_bit_contrast,
            why: "must be in [0, 1]",
        });
    }
    validate_marker_health(p)?;
    if !(0.0..=1.0).contains(&p.min_separability) {
        return Err(ModelError::Param {
            name: "min_separability",
            value: p.min_separability,
            why: "must be in [0, 1]",
        });
    }
    validate_counts(p)
}

/// The keys that must be finite and above 0, and those that must be finite and 0 or more.
fn validate_signs(p: &DetectorParams) -> Result<(), ModelError> {
    let positive = [
        ("max_range_m", p.max_range_m),
        ("noise_sigma_m", p.noise_sigma_m),
        ("break_lambda_deg", p.break_lambda_deg),
        ("split_min_m", p.split_min_m),
        ("length_tol_m", p.length_tol_m),
        ("angle_tol_deg", p.angle_tol_deg),
        ("corner_tol_m", p.corner_tol_m),
        ("marker_spacing_tol_m", p.marker_spacing_tol_m),
        ("marker_yaw_tol_deg", p.marker_yaw_tol_deg),
        ("outlier_sigma_k", p.outlier_sigma_k),
        ("max_rms_m", p.max_rms_m),
    ];
    for (name, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            return Err(ModelError::Param {
                name,
                value,
                why: "must be a finite number above 0",
            });
        }
    }
    let non_negative = [
        ("min_range_m", p.min_range_m),
        ("noise_sigma_per_m", p.noise_sigma_per_m),
        ("tape_bias_m", p.tape_bias_m),
        ("break_sigma_k", p.break_sigma_k),
        ("split_sigma_k", p.split_sigma_k),
        ("min_contrast", p.min_contrast),
        ("reflectivity_threshold", p.reflectivity_threshold),
    ];
    for (name, value) in non_negative {
        if !(value.is_finite() && value >= 0.0) {
            return Err(ModelError::Param {
                name,
                value,
                why: "must be a finite number, 0 or more",
            });
        }
    }
    Ok(())
}

/// The counts and their minimums.
fn validate_counts(p: &DetectorParams) -> Result<(), ModelError> {
    let counts = [
        ("min_segment_points", p.min_segment_points, 3usize),
        ("min_subface_points", p.min_subface_points, 1),
        ("max_iterations", p.max_iterations, 1),
        ("marker_unreadable_after", p.marker_unreadable_after, 1),
        ("min_fit_points", p.min_fit_points, 3),
    ];
    for (name, value, min) in counts {
        if value < min {
            return Err(ModelError::Param {
                name,
                value: value as f64,
                why: "is below its minimum (3 for point counts, 1 otherwise)",
            });
        }
    }
    Ok(())
}

/// The marker health keys of `[detector]` (read by the pipeline's caller, not the detector).
fn validate_marker_health(p: &DetectorParams) -> Result<(), ModelError> {
    if !(p.marker_degraded_loss > 0.0 && p.marker_degraded_loss < 1.0) {
        return Err(ModelError::Param {
            name: "marker_degraded_loss",
            value: p.marker_degraded_loss,
            why: "must be in (0, 1) (a fraction of the tape's best return)",
        });
    }
    if !(1..=MAX_MARKER_HEALTH_WINDOW).contains(&p.marker_health_window) {
        return Err(ModelError::Param {
            name: "marker_health_window",
            value: p.marker_health_window as f64,
            why: "must be in [1, 1024] detections",
        });
    }
    Ok(())
}

/// Checks bits and every station; see [`ModelError`] for what is refused.
pub fn validate_stations(
    bits: u32,
    stations: &[StationModel],
    angle_tol_deg: f64,
    length_tol_m: f64,
) -> Result<(), ModelError> {
    if bits == 0 || bits > MAX_BITS {
        return Err(ModelError::Bits {
            bits,
            max: MAX_BITS,
        });
    }
    if stations.len() > MAX_STATIONS {
        return Err(ModelError::TooMany {
            what: "stations".into(),
            found: stations.len(),
            max: MAX_STATIONS,
        });
    }
    for (i, s) in stations.iter().enumerate() {
        if s.name.is_empty() || stations[..i].iter().any(|o| o.name == s.name) {
            return Err(ModelError::Name {
                what: "station".into(),
                name: s.name.clone(),
            });
        }
        let finite = |what: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(ModelError::NotFinite {
                    station: s.name.clone(),
                    what: what.to_string(),
                })
            }
        };
        finite("dock.x", s.dock.translation.x)?;
        finite("dock.y", s.dock.translation.y)?;
        finite("dock.yaw", s.dock.rotation.angle())?;
        if s.filter_window == 0 {
            return Err(ModelError::FilterWindow {
                station: s.name.clone(),
            });
        }
        if s.markers.is_empty() {
            return Err(ModelError::NoMarkers {
                station: s.name.clone(),
            });
        }
        if s.markers.len() > MAX_MARKERS_PER_STATION {
            return Err(ModelError::TooMany {
                what: format!("markers in station {:?}", s.name),
                found: s.markers.len(),
                max: MAX_MARKERS_PER_STATION,
            });
        }
        for (j, m) in s.markers.iter().enumerate() {
            if m.name.is_empty() || s.markers[..j].iter().any(|o| o.name == m.name) {
                return Err(ModelError::Name {
                    what: format!("marker in station {:?}", s.name),
                    name: m.name.clone(),
                });
            }
            finite(&format!("marker {:?} centre", m.name), m.centre.x)?;
            finite(&format!("marker {:?} centre", m.name), m.centre.y)?;
            if m.faces.len() > MAX_FACES_PER_MARKER {
                return Err(ModelError::TooMany {
                    what: format!("faces in marker {:?} of station {:?}", m.name, s.name),
                    found: m.faces.len(),
                    max: MAX_FACES_PER_MARKER,
                });
            }
            validate_faces(bits, &s.name, m)?;
        }
    }
    check_arrangements(bits, stations, angle_tol_deg, length_tol_m)
}

/// A finite value, or the error naming `what` of `station`.
fn check_finite(station: &str, what: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ModelError::NotFinite {
            station: station.to_string(),
            what: what.to_string(),
        })
    }
}

/// A marker's faces (of `station`): finite, long enough, codes within `bits`, and two of them
/// not parallel.
fn validate_faces(bits: u32, station: &str, m: &MarkerModel) -> Result<(), ModelError> {
    for (k, f) in m.faces.iter().enumerate() {
        for v in [f.from.x, f.from.y, f.to.x, f.to.y] {
            check_finite(station, &format!("marker {:?} face {k}", m.name), v)?;
        }
        let length = f.length();
        if length < MIN_FACE_LENGTH_M {
            return Err(ModelError::FaceLength {
                station: station.to_string(),
                marker: m.name.clone(),
                face: k,
                length,
                min: MIN_FACE_LENGTH_M,
            });
        }
        if bits < 32 && f.code >> bits != 0 {
            return Err(ModelError::CodeTooWide {
                station: station.to_string(),
                marker: m.name.clone(),
                face: k,
                code: f.code,
                bits,
            });
        }
    }
    // A full pose needs two faces that are not parallel.
    let dirs: Vec<_> = m
        .faces
        .iter()
        .filter_map(|f| direction(f.to - f.from))
        .collect();
    let non_parallel = dirs.iter().enumerate().any(|(a, da)| {
        dirs[a + 1..]
            .iter()
            .any(|db| da.perp(db).abs() > PARALLEL_EPS)
    });
    if !non_parallel {
        return Err(ModelError::Degenerate {
            station: station.to_string(),
            marker: m.name.clone(),
            faces: m.faces.len(),
        });
    }
    Ok(())
}

/// Refuses two markers (in any stations) holding a face pair with the same codes (either
/// reading), the same corner angle and the same lengths: pairing could not tell them apart.
fn check_arrangements(
    bits: u32,
    stations: &[StationModel],
    angle_tol_deg: f64,
    length_tol_m: f64,
) -> Result<(), ModelError> {
    struct PairSig {
        owner: usize,
        name: String,
        codes: (u32, u32),
        canon: (u32, u32),
        angle: f64,
        lengths: (f64, f64),
    }
    let mut sigs = Vec::new();
    let mut owner = 0usize;
    for s in stations {
        for m in &s.markers {
            for (i, a) in m.faces.iter().enumerate() {
                for b in &m.faces[i + 1..] {
                    let (Some(da), Some(db)) = (direction(a.to - a.from), direction(b.to - b.from))
                    else {
                        continue;
                    };
                    // The unsigned angle between the lines: orientation-free like the codes.
                    let angle = da.dot(&db).abs().clamp(0.0, 1.0).acos();
                    let (ca, cb) = (canonical(a.code, bits), canonical(b.code, bits));
                    let (canon, lengths) = if ca <= cb {
                        ((ca, cb), (a.length(), b.length()))
                    } else {
                        ((cb, ca), (b.length(), a.length()))
                    };
                    sigs.push(PairSig {
                        owner,
                        name: format!("{}/{}", s.name, m.name),
                        codes: (a.code, b.code),
                        canon,
                        angle,
                        lengths,
                    });
                }
            }
            owner += 1;
        }
    }
    let tol = angle_tol_deg.to_radians();
    for (i, x) in sigs.iter().enumerate() {
        for y in &sigs[i + 1..] {
            if x.owner != y.owner
                && x.canon == y.canon
                && (x.angle - y.angle).abs() <= tol
                && (x.lengths.0 - y.lengths.0).abs() <= length_tol_m
                && (x.lengths.1 - y.lengths.1).abs() <= length_tol_m
            {
                return Err(ModelError::DuplicateArrangement {
                    first: x.name.clone(),
                    second: y.name.clone(),
                    codes: x.codes,
                });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reverse_bits_reads_from_the_other_end() {
        assert_eq!(reverse_bits(0b001, 3), 0b100);
        assert_eq!(reverse_bits(0b101, 3), 0b101);
        assert_eq!(reverse_bits(0b110, 3), 0b011);
        assert_eq!(reverse_bits(1, 16), 1 << 15);
        assert_eq!(reverse_bits(1, 1), 1);
    }

    #[test]
    fn default_params_are_valid() {
        validate_params(&DetectorParams::default()).unwrap();
    }

    #[test]
    fn negative_tolerance_is_refused_by_name() {
        let p = DetectorParams {
            length_tol_m: -1.0,
            ..DetectorParams::default()
        };
        match validate_params(&p) {
            Err(ModelError::Param { name, .. }) => assert_eq!(name, "length_tol_m"),
            other => panic!("unexpected {other:?}"),
        }
    }
}
