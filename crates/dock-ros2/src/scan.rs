//! `beams` notifications to `sensor_msgs/LaserScan`: pure, no I/O.
//!
//! The conventions (docs/ros2.md, "LaserScan"): the frame is `<scanner>_laser`, the scanner
//! frame (x out of its front, counter-clockwise; a head-down scanner's frame is rolled by π in
//! `tf_static`, so its angles stay as the device sends them); the stamp is the first beam on
//! the host's clock; a beam becomes, as REP 117 asks:
//!
//! | the scanner says | `ranges[i]` |
//! | --- | --- |
//! | infinite (no echo) | +inf |
//! | not valid (and not infinite) | NaN |
//! | valid, farther than `range_max` | +inf |
//! | valid, nearer than `range_min` | −inf |
//! | valid, within | distance × factor (m) |
//!
//! and `intensities[i]` is its reflectivity, whatever its status.

use dock_contract::beams::{Beams, BeamsNote};
use sick_proto::wire::measurement::BeamStatus;

use crate::beams::DecodeBeams as _;
use crate::convert::{StampError, host_stamp};
use crate::msg::{Header, LaserScan};

/// The ranges a scan is published with (`--range-min`, `--range-max`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ranges {
    /// Nearer valid beams are −inf (m).
    pub min: f32,
    /// Farther valid beams are +inf (m).
    pub max: f32,
}

/// The frame of a scanner's scans and of its `tf_static` transform.
pub fn laser_frame(scanner: &str) -> String {
    format!("{scanner}_laser")
}

/// One beam's range as REP 117 wants it, from its distance × factor (`m`) and status bits.
pub fn range(m: f32, status: u8, ranges: Ranges) -> f32 {
    let s = BeamStatus(status);
    if s.infinite() {
        f32::INFINITY
    } else if !s.valid() {
        f32::NAN
    } else if m > ranges.max {
        f32::INFINITY
    } else if m < ranges.min {
        f32::NEG_INFINITY
    } else {
        m
    }
}

/// Why a `beams` notification gave no LaserScan.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScanError {
    /// No usable stamp.
    #[error(transparent)]
    Stamp(#[from] StampError),
    /// The arrays do not decode.
    #[error("scanner {scanner}, scan {scan_number}: {cause}")]
    Beams {
        /// The scanner.
        scanner: String,
        /// The scan.
        scan_number: u32,
        /// What was wrong.
        cause: dock_contract::beams::BeamsError,
    },
    /// A scan without beams says nothing a LaserScan could carry.
    #[error("scanner {scanner}, scan {scan_number}: no beams")]
    Empty {
        /// The scanner.
        scanner: String,
        /// The scan.
        scan_number: u32,
    },
}

/// The LaserScan of one `beams` notification (`beams` and `scratch`: buffers reused from scan
/// to scan).
pub fn laser_scan(
    note: &BeamsNote,
    ranges: Ranges,
    beams: &mut Beams,
    scratch: &mut Vec<u8>,
) -> Result<LaserScan, ScanError> {
    let stamp = host_stamp(note.host_time.as_deref(), note.scan_number)?;
    note.decode_into(beams, scratch)
        .map_err(|cause| ScanError::Beams {
            scanner: note.scanner.clone(),
            scan_number: note.scan_number,
            cause,
        })?;
    let n = beams.ranges.len();
    if n == 0 {
        return Err(ScanError::Empty {
            scanner: note.scanner.clone(),
            scan_number: note.scan_number,
        });
    }
    let last = note.angle_min + (n - 1) as f64 * note.angle_increment;
    Ok(LaserScan {
        header: Header {
            stamp,
            frame_id: laser_frame(&note.scanner),
        },
        angle_min: note.angle_min as f32,
        angle_max: last as f32,
        angle_increment: note.angle_increment as f32,
        time_increment: note.time_increment as f32,
        scan_time: note.scan_time as f32,
        range_min: ranges.min,
        range_max: ranges.max,
        ranges: beams
            .ranges
            .iter()
            .zip(&beams.status)
            .map(|(m, s)| range(*m, *s, ranges))
            .collect(),
        intensities: beams.reflectivity.iter().map(|r| f32::from(*r)).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_contract::beams::MountJson;

    const R: Ranges = Ranges {
        min: 0.1,
        max: 40.0,
    };

    #[test]
    fn each_beam_follows_rep_117() {
        const VALID: u8 = 0x01;
        const INFINITE: u8 = 0x02;
        assert_eq!(range(1.5, VALID, R), 1.5);
        assert_eq!(range(1.5, VALID | 0x08 | 0x20, R), 1.5, "other bits kept");
        assert_eq!(range(40.0, VALID, R), 40.0);
        assert_eq!(range(40.001, VALID, R), f32::INFINITY);
        assert_eq!(range(0.05, VALID, R), f32::NEG_INFINITY);
        assert_eq!(range(65.0, INFINITE, R), f32::INFINITY);
        assert_eq!(range(0.0, INFINITE | VALID, R), f32::INFINITY);
        assert!(range(1.5, 0, R).is_nan());
        assert!(range(1.5, 0x04, R).is_nan(), "glare without valid");
    }

    fn note(beams: &[(f32, u8, u8)], host_time: Option<&str>) -> BeamsNote {
        use base64::Engine as _;
        let b64 = |v: Vec<u8>| base64::engine::general_purpose::STANDARD.encode(v);
        BeamsNote {
            scanner: "front".into(),
            scan_number: 7,
            sequence: 7,
            timestamp: "2026-12-13T10:00:00.562Z".into(),
            host_time: host_time.map(str::to_owned),
            beams: beams.len(),
            multiplication_factor: 1,
            angle_min: -2.399_827_721_492_203,
            angle_increment: 0.001_745_329_251_994_329_6,
            time_increment: 11e-6,
            scan_time: 0.03,
            mount: MountJson::default(),
            ranges: b64(beams.iter().flat_map(|b| b.0.to_le_bytes()).collect()),
            reflectivity: b64(beams.iter().map(|b| b.1).collect()),
            status: b64(beams.iter().map(|b| b.2).collect()),
        }
    }

    #[test]
    fn a_scan_is_the_notes_beams_in_the_scanners_frame_at_its_first_beam() {
        let n = note(
            &[(1.25, 200, 0x01), (0.0, 0, 0x02), (3.0, 9, 0x00)],
            Some("2026-12-13T10:00:00.562877Z"),
        );
        let s = laser_scan(&n, R, &mut Beams::default(), &mut Vec::new()).unwrap();
        assert_eq!(s.header.frame_id, "front_laser");
        assert_eq!(
            (s.header.stamp.sec, s.header.stamp.nanosec),
            (1_797_156_000, 562_877_000)
        );
        assert_eq!(s.angle_min, -2.399_827_721_492_203_f64 as f32);
        let last = -2.399_827_721_492_203 + 2.0 * 0.001_745_329_251_994_329_6;
        assert_eq!(s.angle_max, last as f32);
        assert_eq!((s.time_increment, s.scan_time), (11e-6, 0.03));
        assert_eq!((s.range_min, s.range_max), (0.1, 40.0));
        assert_eq!(s.ranges[..2], [1.25, f32::INFINITY]);
        assert!(s.ranges[2].is_nan());
        assert_eq!(s.intensities, [200.0, 0.0, 9.0]);
    }

    #[test]
    fn a_note_without_stamp_or_beams_or_with_bad_arrays_gives_none() {
        let mut b = Beams::default();
        let e = laser_scan(&note(&[(1.0, 1, 1)], None), R, &mut b, &mut Vec::new());
        assert!(matches!(
            e,
            Err(ScanError::Stamp(StampError::Missing { .. }))
        ));
        let at = Some("2026-12-13T10:00:00.5Z");
        let e = laser_scan(&note(&[], at), R, &mut b, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("no beams"), "{e}");
        let mut bad = note(&[(1.0, 1, 1)], at);
        bad.beams = 2;
        let e = laser_scan(&bad, R, &mut b, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("scanner front, scan 7"), "{e}");
    }
}
