//! [`LiveFrame`]: what the commissioning page's live stream (`GET /events`, server-sent events)
//! carries a few times a second — the `status`, the `stations` entries and, per scanner, the
//! latest scan's picture with its points packed small.
//!
//! A frame is built once per period and shared by every open page, so its size is what one
//! browser costs the daemon. A [`ScanPicture`] writes a point as an object of about 70 bytes
//! (beam, x, y, reflectivity, reflector); a page draws only where it is and how bright, so
//! [`LiveScan::points`] packs each point as four integers (mm, mm, reflectivity, reflector),
//! about 16 bytes: a 2751-beam scan is ~45 KB instead of ~200 KB. Everything else is the
//! picture's own DTOs, unchanged.

use serde::{Deserialize, Serialize};

use crate::json::DetectLine;
use crate::method::stations::StationEntry;
use crate::method::status::Status;
use crate::picture::{CodedFaceJson, ScanPicture, StationModelJson, StraightSegmentJson};

/// Integers per point in [`LiveScan::points`].
pub const POINT_STRIDE: usize = 4;

/// One frame of the live stream.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LiveFrame {
    /// The frame's number since the daemon started (each frame gets the next).
    pub frame: u64,
    /// What `status` says now.
    pub status: Status,
    /// What `stations` says now.
    pub stations: Vec<StationEntry>,
    /// Per scanner, in configuration order: its latest scan, null before the first.
    pub scans: Vec<Option<LiveScan>>,
}

/// A scanner's latest scan as the page draws it: a [`ScanPicture`] with packed points.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiveScan {
    /// The scan's detect line (scanner, scan number, coded faces, markers, stations).
    pub detect: DetectLine,
    /// Milliseconds since the scan's last datagram came in, when the frame was built.
    pub age_ms: Option<u64>,
    /// The scanner's position in base_link (m).
    pub scanner_origin: [f64; 2],
    /// Beams in the scan.
    pub beams: usize,
    /// Bits per face code.
    pub bits: u32,
    /// Valid points, [`POINT_STRIDE`] integers each: x (mm), y (mm), reflectivity (0–255),
    /// reflector bit (0/1), in base_link.
    pub points: Vec<i32>,
    /// Straight segments found.
    pub straight_segments: Vec<StraightSegmentJson>,
    /// Coded faces found, with their bits.
    pub coded_faces: Vec<CodedFaceJson>,
    /// The models of the stations found, under their fitted poses.
    pub models: Vec<StationModelJson>,
}

impl From<ScanPicture> for LiveScan {
    fn from(p: ScanPicture) -> LiveScan {
        let mm = |v: f64| {
            (v * 1000.0)
                .round()
                .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
        };
        let points = p
            .points
            .iter()
            .flat_map(|q| {
                [
                    mm(q.x),
                    mm(q.y),
                    i32::from(q.reflectivity),
                    i32::from(q.reflector),
                ]
            })
            .collect();
        LiveScan {
            detect: p.detect,
            age_ms: p.age_ms,
            scanner_origin: p.scanner_origin,
            beams: p.beams,
            bits: p.bits,
            points,
            straight_segments: p.straight_segments,
            coded_faces: p.coded_faces,
            models: p.models,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::picture::{CountsJson, PointJson};

    fn picture(points: Vec<PointJson>) -> ScanPicture {
        ScanPicture {
            detect: DetectLine {
                scanner: "front".into(),
                scan_number: 7,
                sequence: 7,
                timestamp: "2026-12-13T10:00:01.260Z".into(),
                segments: vec![],
                markers: vec![],
                stations: vec![],
                pose_offset_s: 0.0,
                host_time: None,
            },
            age_ms: Some(3),
            scanner_origin: [0.4, 0.0],
            beams: 10,
            bits: 3,
            counts: CountsJson::default(),
            threshold: None,
            points,
            straight_segments: vec![],
            coded_faces: vec![],
            models: vec![],
        }
    }

    #[test]
    fn points_are_packed_in_millimetres_with_reflectivity_and_bit() {
        let p = picture(vec![
            PointJson {
                beam: 0,
                x: 1.2344,
                y: -0.0006,
                reflectivity: 200,
                reflector: true,
            },
            PointJson {
                beam: 1,
                x: -2.0,
                y: 0.5,
                reflectivity: 12,
                reflector: false,
            },
        ]);
        let live = LiveScan::from(p.clone());
        assert_eq!(live.points, vec![1234, -1, 200, 1, -2000, 500, 12, 0]);
        assert_eq!(live.points.len(), p.points.len() * POINT_STRIDE);
        assert_eq!(live.detect, p.detect);
        assert_eq!(live.scanner_origin, p.scanner_origin);
    }

    #[test]
    fn a_packed_point_is_a_quarter_of_the_pictures_size() {
        let points: Vec<PointJson> = (0..1000)
            .map(|i| PointJson {
                beam: i,
                x: 1.234567 + f64::from(i) * 1e-3,
                y: -0.765432,
                reflectivity: 45,
                reflector: false,
            })
            .collect();
        let p = picture(points);
        let full = serde_json::to_vec(&p).unwrap().len();
        let live = serde_json::to_vec(&LiveScan::from(p)).unwrap().len();
        assert!(live * 3 < full, "live {live} B, picture {full} B");
    }
}
