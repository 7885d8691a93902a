//! [`ScanPicture`]: one scan with its points, segments and coded faces, which the `scan` method
//! returns and `dockctl plot` draws (fields in `docs/api.md`).

use serde::{Deserialize, Serialize};

use crate::json::{DetectLine, bit_string, length, point, rms, round_to};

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

impl ScanPicture {
    /// The picture of one scan: `line` is the scan's detect line, `features` what `detector`
    /// found in it (the same detector and mount the pipeline used), `beams` the scan's beam
    /// count.
    pub fn new(
        detector: &dock_detect::Detector,
        line: DetectLine,
        features: &dock_detect::ScanFeatures,
        beams: usize,
    ) -> ScanPicture {
        let bits = detector.bits();
        let models = line
            .stations
            .iter()
            .filter_map(|s| station_model(detector.stations(), s))
            .collect();
        ScanPicture {
            detect: line,
            age_ms: None,
            scanner_origin: point(features.scanner.x, features.scanner.y),
            beams,
            bits,
            counts: CountsJson::from(&features.counts),
            threshold: features
                .threshold
                .map(|t| ThresholdJson::new(t, detector.params().statistic)),
            points: features.points.iter().map(PointJson::from).collect(),
            straight_segments: features
                .segments
                .iter()
                .map(StraightSegmentJson::from)
                .collect(),
            coded_faces: features
                .faces
                .iter()
                .map(|f| CodedFaceJson::new(f, bits, detector.stations()))
                .collect(),
            models,
        }
    }
}

/// Why a stored scan could not be pictured again (the pipeline accepted it once, so this is a
/// bug, not bad input).
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    /// The stored bytes no longer parse.
    #[error("stored scan of {scanner:?} no longer parses: {source}")]
    Instance {
        /// Scanner name.
        scanner: String,
        /// The parser's error.
        source: sick_proto::InstanceError,
    },
    /// The pipeline no longer accepts the scan.
    #[error(transparent)]
    Pipeline(#[from] crate::PipelineError),
}

impl ScanPicture {
    /// The picture of a scan the pipeline processed: decodes `bytes` again and reruns the
    /// `detector` that processed it with the scanner's `mount`; `line` is its detect line.
    pub fn rebuild(
        bytes: &[u8],
        line: DetectLine,
        detector: &dock_detect::Detector,
        mount: &dock_detect::Mount,
    ) -> Result<ScanPicture, PictureError> {
        let instance =
            sick_proto::Instance::parse(bytes).map_err(|source| PictureError::Instance {
                scanner: line.scanner.clone(),
                source,
            })?;
        let scan = crate::to_scan(&line.scanner, &instance)?;
        let features = detector.scan_features(mount, &scan);
        Ok(ScanPicture::new(
            detector,
            line,
            &features,
            scan.beams.len(),
        ))
    }
}

impl From<&dock_detect::ScanPoint> for PointJson {
    fn from(q: &dock_detect::ScanPoint) -> PointJson {
        PointJson {
            beam: q.beam,
            x: length(q.position.x),
            y: length(q.position.y),
            reflectivity: q.reflectivity,
            reflector: q.reflector,
        }
    }
}

impl From<&dock_detect::Segment> for StraightSegmentJson {
    fn from(s: &dock_detect::Segment) -> StraightSegmentJson {
        StraightSegmentJson {
            from: point(s.from.x, s.from.y),
            to: point(s.to.x, s.to.y),
            length: length(s.length),
            rms: rms(s.rms),
            points: s.points.len(),
        }
    }
}

impl CodedFaceJson {
    /// A coded face with its sub-face boundaries and the model face it was paired with.
    fn new(
        f: &dock_detect::CodedFace,
        bits: u32,
        stations: &[dock_detect::StationModel],
    ) -> CodedFaceJson {
        let (cx, cy) = (0.5 * (f.from.x + f.to.x), 0.5 * (f.from.y + f.to.y));
        let (dx, dy) = (f.line.direction.x, f.line.direction.y);
        let w = f.model_length / f64::from(bits.max(1));
        let subfaces = (0..=bits)
            .map(|k| {
                let t = f64::from(k) * w - 0.5 * f.model_length;
                point(cx + dx * t, cy + dy * t)
            })
            .collect();
        let assignment = f.assignment.and_then(|a| {
            let s = stations.get(a.station)?;
            Some(FaceRefJson {
                station: s.name.clone(),
                marker: s.markers.get(a.marker)?.name.clone(),
                face: a.face,
            })
        });
        CodedFaceJson {
            code: f.code,
            bits: bit_string(f.code, bits),
            from: point(f.from.x, f.from.y),
            to: point(f.to.x, f.to.y),
            subfaces,
            points: f.points,
            length: length(f.length),
            model_length: length(f.model_length),
            margin: round_to(f.margin, 1e-3),
            assignment,
        }
    }
}

impl ThresholdJson {
    /// The threshold that decided the bits, with the statistic it was compared with.
    fn new(t: dock_detect::Threshold, statistic: dock_detect::ReflectivityStatistic) -> Self {
        let statistic = match statistic {
            dock_detect::ReflectivityStatistic::Median => "median",
            dock_detect::ReflectivityStatistic::ModeMean => "mode_mean",
        };
        match t {
            dock_detect::Threshold::Value {
                value,
                separability,
                contrast,
            } => ThresholdJson {
                kind: if separability.is_some() {
                    "adaptive"
                } else {
                    "fixed"
                }
                .into(),
                statistic: statistic.into(),
                value: Some(round_to(value, 1e-3)),
                separability: separability.map(|s| round_to(s, 1e-4)),
                contrast: contrast.map(|c| round_to(c, 1e-3)),
            },
            dock_detect::Threshold::ReflectorBit => ThresholdJson {
                kind: "reflector_bit".into(),
                statistic: "reflector_fraction".into(),
                value: None,
                separability: None,
                contrast: None,
            },
        }
    }
}

impl From<&dock_detect::DropCounts> for CountsJson {
    fn from(c: &dock_detect::DropCounts) -> CountsJson {
        CountsJson {
            beams_status: c.beams_status,
            beams_range: c.beams_range,
            segments: c.segments,
            short_runs: c.short_runs,
            length_mismatch: c.length_mismatch,
            undecodable: c.undecodable,
            unknown_code: c.unknown_code,
            low_margin: c.low_margin,
            low_contrast: c.low_contrast,
            over_limit: c.over_limit,
            unpaired: c.unpaired,
            markers: c.markers,
        }
    }
}

/// The model of the station a detect line's station object names, under its fitted pose.
fn station_model(
    stations: &[dock_detect::StationModel],
    s: &crate::json::StationJson,
) -> Option<StationModelJson> {
    let model = stations.iter().find(|m| m.name == s.station)?;
    // The station frame in base_link, as the detect line gives it.
    let (sin, cos) = s.pose.yaw.sin_cos();
    let at = |x: f64, y: f64| point(s.pose.x + cos * x - sin * y, s.pose.y + sin * x + cos * y);
    Some(StationModelJson {
        station: model.name.clone(),
        markers: model
            .markers
            .iter()
            .map(|m| MarkerModelJson {
                marker: m.name.clone(),
                centre: at(m.centre.x, m.centre.y),
                faces: m
                    .faces
                    .iter()
                    .map(|f| FaceModelJson {
                        code: f.code,
                        from: at(f.from.x, f.from.y),
                        to: at(f.to.x, f.to.y),
                    })
                    .collect(),
            })
            .collect(),
    })
}
