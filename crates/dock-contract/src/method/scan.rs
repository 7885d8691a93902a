//! `scan`: the latest scan of one scanner as a [`crate::picture::ScanPicture`].

use serde::Deserialize;

/// Largest `scan` reply in bytes, and the line length `dockctl` accepts. The reply is bounded
/// by the protocol: a measurement block holds at most 16 382 beams (65 535 bytes: a 4-byte count,
/// then 4 bytes a beam), so at most that many points (~85 bytes each) and half as many straight
/// segments (~110 bytes each), plus at most `dock_detect::code::MAX_CANDIDATE_FACES` coded faces:
/// 2.5 MB at most. The test `the_largest_possible_reply_fits_the_cap` checks it.
pub const MAX_REPLY_BYTES: usize = 4 << 20;

/// `scan` parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The scanner; may be left out when only one is configured.
    #[serde(default)]
    pub scanner: Option<String>,
}

#[cfg(test)]
mod tests {
    use serde_json::{Value, json};

    use super::*;
    use crate::json::DetectLine;
    use crate::picture::{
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
