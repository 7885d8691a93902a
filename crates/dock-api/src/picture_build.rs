//! [`ScanPicture`] from what the detector found: the builders of the contract's picture DTOs
//! ([`dock_contract::picture`]), which need the detector and the protocol crate.

use dock_contract::json::{DetectLine, StationJson, bit_string, length, point, rms, round_to};
use dock_contract::picture::{
    CodedFaceJson, CountsJson, FaceModelJson, FaceRefJson, MarkerModelJson, PointJson, ScanPicture,
    StationModelJson, StraightSegmentJson, ThresholdJson,
};

/// Builds a [`ScanPicture`] from what the detector found: the `scan` method's reply and
/// `dockctl plot`'s picture (`use dock_api::prelude::*` for `ScanPicture::new` and
/// `ScanPicture::rebuild`).
pub trait ScanPictureExt: Sized {
    /// The picture of one scan: `line` is the scan's detect line, `features` what `detector`
    /// found in it (the same detector and mount the pipeline used), `beams` the scan's beam
    /// count.
    fn new(
        detector: &dock_detect::Detector,
        line: DetectLine,
        features: &dock_detect::ScanFeatures,
        beams: usize,
    ) -> Self;

    /// The picture of a scan the pipeline processed: decodes `bytes` again and reruns the
    /// `detector` that processed it with the scanner's `mount`; `line` is its detect line.
    fn rebuild(
        bytes: &[u8],
        line: DetectLine,
        detector: &dock_detect::Detector,
        mount: &dock_detect::Mount,
    ) -> Result<Self, PictureError>;
}

impl ScanPictureExt for ScanPicture {
    fn new(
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
            counts: counts(&features.counts),
            threshold: features
                .threshold
                .map(|t| threshold(t, detector.params().statistic)),
            points: features.points.iter().map(point_json).collect(),
            straight_segments: features.segments.iter().map(straight_segment).collect(),
            coded_faces: features
                .faces
                .iter()
                .map(|f| coded_face(f, bits, detector.stations()))
                .collect(),
            models,
        }
    }

    fn rebuild(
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

fn point_json(q: &dock_detect::ScanPoint) -> PointJson {
    PointJson {
        beam: q.beam,
        x: length(q.position.x),
        y: length(q.position.y),
        reflectivity: q.reflectivity,
        reflector: q.reflector,
    }
}

fn straight_segment(s: &dock_detect::Segment) -> StraightSegmentJson {
    StraightSegmentJson {
        from: point(s.from.x, s.from.y),
        to: point(s.to.x, s.to.y),
        length: length(s.length),
        rms: rms(s.rms),
        points: s.points.len(),
    }
}

/// A coded face with its sub-face boundaries and the model face it was paired with.
fn coded_face(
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

/// The threshold that decided the bits, with the statistic it was compared with.
fn threshold(
    t: dock_detect::Threshold,
    statistic: dock_detect::ReflectivityStatistic,
) -> ThresholdJson {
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

fn counts(c: &dock_detect::DropCounts) -> CountsJson {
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

/// The model of the station a detect line's station object names, under its fitted pose.
fn station_model(
    stations: &[dock_detect::StationModel],
    s: &StationJson,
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

#[cfg(test)]
mod tests {
    use serde_json::{Value, json};

    use dock_contract::json::DetectLine;
    use dock_contract::method::scan::MAX_REPLY_BYTES;
    use dock_contract::picture::{
        CodedFaceJson, CountsJson, FaceRefJson, PointJson, ScanPicture, StraightSegmentJson,
    };

    #[test]
    fn the_largest_possible_reply_fits_the_cap() {
        // Every field at its widest: 16 382 points, half as many segments, the most faces.
        const BEAMS: usize = 16_382;
        let wide = -1_234.567_891;
        let face = CodedFaceJson {
            code: 7,
            bits: "111".into(),
            from: [wide, wide],
            to: [wide, wide],
            subfaces: vec![[wide, wide]; 4],
            points: BEAMS,
            length: wide,
            model_length: wide,
            margin: wide,
            assignment: Some(FaceRefJson {
                station: "a-long-station-name".into(),
                marker: "a-long-marker-name".into(),
                face: 1,
            }),
        };
        let line: DetectLine = serde_json::from_value(json!({
            "scanner": "front", "scan_number": u32::MAX, "sequence": u32::MAX,
            "timestamp": "2026-12-13T10:00:01.260Z", "segments": [], "markers": [],
            "stations": []
        }))
        .unwrap();
        let pic = ScanPicture {
            detect: line,
            age_ms: Some(u64::MAX),
            scanner_origin: [wide, wide],
            beams: BEAMS,
            bits: 3,
            counts: CountsJson::default(),
            threshold: None,
            points: vec![
                PointJson {
                    beam: BEAMS as u32,
                    x: wide,
                    y: wide,
                    reflectivity: 255,
                    reflector: false,
                };
                BEAMS
            ],
            straight_segments: vec![
                StraightSegmentJson {
                    from: [wide, wide],
                    to: [wide, wide],
                    length: wide,
                    rms: wide,
                    points: BEAMS,
                };
                BEAMS / 2
            ],
            coded_faces: vec![face; dock_detect::code::MAX_CANDIDATE_FACES],
            models: Vec::new(),
        };
        let v: Value = serde_json::to_value(&pic).unwrap();
        let bytes = crate::rpc::response(&json!(u64::MAX), &v).len();
        assert!(bytes < MAX_REPLY_BYTES, "{bytes} bytes");
    }
}
