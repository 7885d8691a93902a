//! The `beams` notification: every beam of a scan, for clients that republish the scan itself
//! (the ROS 2 bridge's `LaserScan`). Only a client that subscribes to the `beams` topic gets
//! it; the daemon writes it once per scan for all of them, and not at all when nobody asked.
//!
//! # Format
//!
//! One JSON-RPC notification per complete scan:
//!
//! ```json
//! {"jsonrpc":"2.0","method":"beams","params":{"scanner":"front","scan_number":42,
//!  "sequence":42,"timestamp":"2026-12-13T10:00:01.260Z","host_time":"2026-12-13T10:00:01.262113Z",
//!  "beams":2751,"multiplication_factor":1,"angle_min":-2.399827721492203,
//!  "angle_increment":0.0017453292519943296,"time_increment":1.0e-5,"scan_time":0.03,
//!  "mount":{"x":0.3,"y":0.0,"yaw":0.0,"upside_down":false},
//!  "ranges":"AAAA…","reflectivity":"…","status":"…"}}
//! ```
//! (wrapped here; one line on the wire).
//!
//! - `scanner`, `scan_number`, `sequence`, `timestamp`: as in the scan's detect line.
//! - `host_time`: the scan's **first** beam (`timestamp`) on the host's clock, RFC 3339 UTC with
//!   microseconds, through the scanner's clock filter (the same mapping as the detect line's
//!   `host_time`, which is the scan's last beam, [`crate::clock`]); absent when the filter held
//!   the scan back (the detect line then has none either).
//! - `beams`: N, the beams in the scan's measurement block.
//! - `multiplication_factor`: the derived values' factor (raw distance × factor = mm).
//! - `angle_min`, `angle_increment` (rad): beam i lies at `angle_min + i × angle_increment` in
//!   the scanner frame (x out of the scanner's front, counter-clockwise: the ROS convention,
//!   SICK's device angle − 90°); from the derived values' start angle and resolution.
//! - `time_increment` (s): the interbeam period; `scan_time` (s): the scan cycle.
//! - `mount`: the scanner frame in base_link as dockd's configuration has it (m, rad), and
//!   whether the scanner is mounted head-down (its y axis and beam angles mirrored).
//! - `ranges`: base64 (RFC 4648, with padding) of N IEEE 754 single-precision floats, little
//!   endian: distance × factor in metres, for every beam as the scanner sent it (also for beams
//!   it flags invalid or infinite).
//! - `reflectivity`: base64 of N bytes, each beam's reflectivity (RSSI).
//! - `status`: base64 of N bytes, each beam's status bits as the scanner sent them: bit 0 valid,
//!   1 infinite (no echo), 2 glare, 3 reflector, 4 contamination, 5 contamination warning.
//!
//! A 2751-beam scan makes a line of about 22 kB. The writer ([`BeamsWriter`]) reuses its
//! scratch buffers, so a scan allocates only the notification's own buffer.

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD;
use bytes::Bytes;
use serde::Serialize;
use sick_proto::Instance;

pub use dock_contract::beams::{Beams, BeamsError, BeamsNote, MAX_BEAMS, METHOD, MountJson};

use crate::json::DetectLine;
use crate::prelude::PoseJsonExt;

/// A scanner's mount as the notification writes it: the detector's mount, rounded as every
/// length and angle written.
pub fn mount_json(m: &dock_detect::Mount) -> MountJson {
    let p = crate::json::PoseJson::from_pose(&m.pose);
    MountJson {
        x: p.x,
        y: p.y,
        yaw: p.yaw,
        upside_down: m.upside_down,
    }
}

/// Everything of the notification but the three arrays, in the order written.
#[derive(Serialize)]
struct Head<'a> {
    scanner: &'a str,
    scan_number: u32,
    sequence: u32,
    timestamp: &'a str,
    #[serde(skip_serializing_if = "Option::is_none")]
    host_time: Option<&'a str>,
    beams: usize,
    multiplication_factor: u16,
    angle_min: f64,
    angle_increment: f64,
    time_increment: f64,
    scan_time: f64,
    mount: MountJson,
}

/// The notification's prefix, before its params.
const PREFIX: &[u8] = b"{\"jsonrpc\":\"2.0\",\"method\":\"beams\",\"params\":";

/// Writes `beams` notifications, reusing its scratch buffers from scan to scan.
#[derive(Debug, Default)]
pub struct BeamsWriter {
    /// The ranges as little-endian f32 before encoding (4 bytes a beam).
    ranges: Vec<u8>,
    /// Reflectivity and status bytes before encoding.
    bytes: Vec<u8>,
    /// The first beam's host time, formatted.
    host_time: String,
    /// The last notification's length, so that the next is written into one allocation.
    last_len: usize,
}

impl BeamsWriter {
    /// The `beams` notification of one scan (`instance`, whose detect line is `line`, seen
    /// through `mount`; `first_beam_host_ns` its first beam on the host's clock, ns since the
    /// Unix epoch, `None` when the clock filter held the scan back); `None` when the scan has
    /// no derived values or no measurement block.
    pub fn note(
        &mut self,
        line: &DetectLine,
        instance: &Instance<'_>,
        mount: &dock_detect::Mount,
        first_beam_host_ns: Option<i64>,
    ) -> Option<Bytes> {
        let derived = instance.derived()?;
        let measurement = instance.measurement()?;
        let host_time = first_beam_host_ns.map(|ns| {
            crate::clock::host_time_ns_into(&mut self.host_time, ns);
            self.host_time.as_str()
        });
        let head = Head {
            scanner: &line.scanner,
            scan_number: line.scan_number,
            sequence: line.sequence,
            timestamp: &line.timestamp,
            host_time,
            beams: measurement.len(),
            multiplication_factor: derived.multiplication_factor,
            angle_min: sick_proto::angle::sick_to_rad(derived.start_angle),
            angle_increment: (f64::from(derived.angular_resolution)
                / sick_proto::angle::UNITS_PER_DEGREE)
                .to_radians(),
            time_increment: f64::from(derived.interbeam_period_us) * 1e-6,
            scan_time: f64::from(derived.scan_time_ms) * 1e-3,
            mount: mount_json(mount),
        };
        let mut out = Vec::with_capacity(self.last_len + 256);
        out.extend_from_slice(PREFIX);
        // Plain fields of a derived struct: serializing into a Vec cannot fail.
        serde_json::to_writer(&mut out, &head).ok()?;
        out.pop(); // the head's closing brace: the arrays follow inside the same object
        let factor = f64::from(derived.multiplication_factor);
        self.ranges.clear();
        for b in measurement.iter() {
            let m = f64::from(b.distance) * factor * 1e-3;
            self.ranges.extend_from_slice(&(m as f32).to_le_bytes());
        }
        push_field(&mut out, "ranges", &self.ranges);
        self.bytes.clear();
        self.bytes
            .extend(measurement.iter().map(|b| b.reflectivity));
        push_field(&mut out, "reflectivity", &self.bytes);
        self.bytes.clear();
        self.bytes.extend(measurement.iter().map(|b| b.status.0));
        push_field(&mut out, "status", &self.bytes);
        out.extend_from_slice(b"}}\n");
        self.last_len = out.len();
        Some(Bytes::from(out))
    }
}

/// The first beam of a scan on the host's clock (ns since the Unix epoch): the device instant
/// of its data header (`timestamp`, the first beam) through the scanner's clock filter `sync`,
/// as [`crate::clock::stamp_line`] maps the last beam for the detect line's `host_time`;
/// `None` when the filter held the scan back (`line` has no `host_time`). Call it after
/// `stamp_line` fed the scan to the filter.
pub fn first_beam_host_ns(
    sync: &crate::clock::ClockSync,
    line: &DetectLine,
    header: &sick_proto::DataHeader,
) -> Option<i64> {
    line.host_time.as_ref()?;
    let device_ns = crate::clock::line_device_ns(header.date_days, header.time_ms, 0.0);
    sync.estimate(device_ns).map(|m| m.host_ns)
}

/// Appends `,"name":"<base64 of data>"` (base64 needs no JSON escaping).
fn push_field(out: &mut Vec<u8>, name: &str, data: &[u8]) {
    out.extend_from_slice(b",\"");
    out.extend_from_slice(name.as_bytes());
    out.extend_from_slice(b"\":\"");
    let at = out.len();
    out.resize(at + base64::encoded_len(data.len(), true).unwrap_or(0), 0);
    // The buffer was sized for exactly the encoding.
    let n = STANDARD.encode_slice(data, &mut out[at..]).unwrap_or(0);
    out.truncate(at + n);
    out.push(b'"');
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::engine::general_purpose::STANDARD;
    use sick_proto::encode::{Layout, OwnedInstance};
    use sick_proto::wire::derived::DerivedValues;
    use sick_proto::wire::measurement::{BeamRecord, BeamStatus};

    /// A scan of `n` beams, each with its own distance, reflectivity and status.
    fn scan(n: usize, factor: u16) -> Vec<u8> {
        let beams = (0..n)
            .map(|i| BeamRecord {
                distance: (100 + 37 * i) as u16,
                reflectivity: (i % 251) as u8,
                status: BeamStatus((i % 64) as u8),
            })
            .collect();
        OwnedInstance {
            derived: Some(DerivedValues {
                multiplication_factor: factor,
                num_beams: n as u16,
                scan_time_ms: 30,
                start_angle: -199_229_440,
                angular_resolution: 419_430,
                interbeam_period_us: 11,
            }),
            beams: Some(beams),
            layout: Layout::default(),
            ..OwnedInstance::default()
        }
        .encode()
    }

    fn line() -> DetectLine {
        DetectLine {
            scanner: "front".into(),
            scan_number: 42,
            sequence: 43,
            timestamp: "2026-12-13T10:00:01.260Z".into(),
            ..DetectLine::default()
        }
    }

    #[test]
    fn a_note_reads_back_beam_for_beam() {
        let bytes = scan(2751, 2);
        let instance = Instance::parse(&bytes).unwrap();
        let mount = dock_detect::Mount {
            pose: dock_detect::Pose::translation(0.3, -0.1) * dock_detect::Pose::rotation(0.5),
            upside_down: true,
        };
        let mut w = BeamsWriter::default();
        let host_ns = 1_797_156_001_262_113_000;
        let note = w.note(&line(), &instance, &mount, Some(host_ns)).unwrap();
        assert!(note.ends_with(b"}}\n") && note.starts_with(PREFIX));
        let v: serde_json::Value = serde_json::from_slice(&note).unwrap();
        assert_eq!(v["method"], METHOD);
        let n: BeamsNote = serde_json::from_value(v["params"].clone()).unwrap();
        assert_eq!(
            (n.scanner.as_str(), n.scan_number, n.sequence),
            ("front", 42, 43)
        );
        assert_eq!(n.host_time.as_deref(), Some("2026-12-13T10:00:01.262113Z"));
        assert_eq!((n.beams, n.multiplication_factor), (2751, 2));
        let d = instance.derived().unwrap();
        for i in [0, 1, 1375, 2750] {
            let a = n.angle_min + i as f64 * n.angle_increment;
            assert!((a - d.beam_angle_rad(i)).abs() < 1e-12, "beam {i}");
        }
        assert!((n.angle_min.to_degrees() + 137.5).abs() < 1e-12);
        assert_eq!((n.time_increment, n.scan_time), (11e-6, 0.03));
        assert_eq!(
            n.mount,
            MountJson {
                x: 0.3,
                y: -0.1,
                yaw: 0.5,
                upside_down: true
            }
        );
        let ranges = STANDARD.decode(&n.ranges).unwrap();
        let beams = Beams {
            ranges: ranges
                .as_chunks::<4>()
                .0
                .iter()
                .map(|c| f32::from_le_bytes(*c))
                .collect(),
            reflectivity: STANDARD.decode(&n.reflectivity).unwrap(),
            status: STANDARD.decode(&n.status).unwrap(),
        };
        let m = instance.measurement().unwrap();
        assert_eq!(beams.ranges.len(), 2751);
        for (i, b) in m.iter().enumerate() {
            let want = f64::from(b.distance) * 2.0 * 1e-3;
            // The f32 nearest to the metres: within 4 µm at 65 m.
            assert_eq!(beams.ranges[i], want as f32, "beam {i}");
            assert_eq!(beams.reflectivity[i], b.reflectivity);
            assert_eq!(beams.status[i], b.status.0);
        }
        // Held back by the clock filter: no host_time, the rest the same.
        let held = w.note(&line(), &instance, &mount, None).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&held).unwrap();
        assert!(v["params"].get("host_time").is_none());
        assert_eq!(v["params"]["ranges"], serde_json::json!(n.ranges));
    }

    /// The first beam maps through the same filter as the detect line's last beam: earlier by
    /// `pose_offset_s` on the host's clock, within the drift over a scan.
    #[test]
    fn the_first_beam_is_the_scans_start_on_the_host_clock() {
        use crate::clock::{ClockSync, host_time_ns};
        let bytes = scan(2751, 1);
        let instance = Instance::parse(&bytes).unwrap();
        let header = *instance.header();
        let mut l = line();
        l.pose_offset_s = 2750.0 * 11e-6;
        let mut sync = ClockSync::new();
        let last_device =
            crate::clock::line_device_ns(header.date_days, header.time_ms, l.pose_offset_s);
        let host_ns = 1_797_156_001_262_113_000;
        sync.push(crate::clock::Sample {
            device_ns: last_device,
            host_ns,
        });
        assert_eq!(
            first_beam_host_ns(&sync, &l, &header),
            None,
            "no host_time: held back"
        );
        l.host_time = Some(host_time_ns(host_ns));
        let first = first_beam_host_ns(&sync, &l, &header).unwrap();
        assert_eq!(host_ns - first, 30_250_000);
    }

    #[test]
    fn a_scan_without_beams_gives_no_note() {
        let bytes = OwnedInstance::default().encode();
        let instance = Instance::parse(&bytes).unwrap();
        let mount = dock_detect::Mount::default();
        assert!(
            BeamsWriter::default()
                .note(&line(), &instance, &mount, None)
                .is_none()
        );
    }
}
