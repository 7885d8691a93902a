//! Decoding a `beams` notification's arrays (base64, RFC 4648 with padding) into a scan's
//! beams, each checked against the announced count.

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD;
use dock_contract::beams::{Beams, BeamsError, BeamsNote, MAX_BEAMS};

/// Decodes a note's three arrays.
pub trait DecodeBeams {
    /// Decodes the three arrays into `out` (its buffers reused), checking each against
    /// `beams`.
    fn decode_into(&self, out: &mut Beams, scratch: &mut Vec<u8>) -> Result<(), BeamsError>;
}

impl DecodeBeams for BeamsNote {
    fn decode_into(&self, out: &mut Beams, scratch: &mut Vec<u8>) -> Result<(), BeamsError> {
        let n = self.beams;
        if n > MAX_BEAMS {
            return Err(BeamsError::TooMany { beams: n });
        }
        decode("ranges", &self.ranges, 4 * n, scratch)?;
        out.ranges.clear();
        out.ranges.extend(
            scratch
                .as_chunks::<4>()
                .0
                .iter()
                .map(|c| f32::from_le_bytes(*c)),
        );
        decode("reflectivity", &self.reflectivity, n, &mut out.reflectivity)?;
        decode("status", &self.status, n, &mut out.status)
    }
}

fn decode(
    field: &'static str,
    text: &str,
    want: usize,
    out: &mut Vec<u8>,
) -> Result<(), BeamsError> {
    out.clear();
    STANDARD
        .decode_vec(text, out)
        .map_err(|e| BeamsError::Base64 {
            field,
            cause: e.to_string(),
        })?;
    if out.len() != want {
        return Err(BeamsError::Length {
            field,
            got: out.len(),
            want,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_contract::beams::MountJson;

    /// A note of `n` beams, each with its own range, reflectivity and status.
    fn note(n: usize) -> (BeamsNote, Beams) {
        let beams = Beams {
            ranges: (0..n).map(|i| 0.1 + 0.037 * i as f32).collect(),
            reflectivity: (0..n).map(|i| (i % 251) as u8).collect(),
            status: (0..n).map(|i| (i % 64) as u8).collect(),
        };
        let ranges: Vec<u8> = beams.ranges.iter().flat_map(|r| r.to_le_bytes()).collect();
        let note = BeamsNote {
            scanner: "front".into(),
            scan_number: 42,
            sequence: 43,
            timestamp: "2026-12-13T10:00:01.260Z".into(),
            host_time: None,
            beams: n,
            multiplication_factor: 1,
            angle_min: -2.4,
            angle_increment: 0.0017,
            time_increment: 11e-6,
            scan_time: 0.03,
            mount: MountJson::default(),
            ranges: STANDARD.encode(&ranges),
            reflectivity: STANDARD.encode(&beams.reflectivity),
            status: STANDARD.encode(&beams.status),
        };
        (note, beams)
    }

    #[test]
    fn a_note_decodes_beam_for_beam() {
        let (n, want) = note(2751);
        let mut out = Beams::default();
        n.decode_into(&mut out, &mut Vec::new()).unwrap();
        assert_eq!(out, want);
    }

    /// The notification dockd writes decodes here: the writer and this reader agree.
    #[test]
    fn a_note_written_by_dockd_decodes() {
        use sick_proto::encode::{Layout, OwnedInstance};
        use sick_proto::wire::derived::DerivedValues;
        use sick_proto::wire::measurement::{BeamRecord, BeamStatus};
        let records: Vec<BeamRecord> = (0..10)
            .map(|i| BeamRecord {
                distance: (100 + 37 * i) as u16,
                reflectivity: i as u8,
                status: BeamStatus(i as u8),
            })
            .collect();
        let bytes = OwnedInstance {
            derived: Some(DerivedValues {
                multiplication_factor: 2,
                num_beams: 10,
                scan_time_ms: 30,
                start_angle: -199_229_440,
                angular_resolution: 419_430,
                interbeam_period_us: 11,
            }),
            beams: Some(records.clone()),
            layout: Layout::default(),
            ..OwnedInstance::default()
        }
        .encode();
        let instance = sick_proto::Instance::parse(&bytes).unwrap();
        let line = dock_api::json::DetectLine {
            scanner: "front".into(),
            ..Default::default()
        };
        let wire = dock_api::beams::BeamsWriter::default()
            .note(&line, &instance, &dock_detect::Mount::default(), None)
            .unwrap();
        let v: serde_json::Value = serde_json::from_slice(&wire).unwrap();
        let n: BeamsNote = serde_json::from_value(v["params"].clone()).unwrap();
        let mut out = Beams::default();
        n.decode_into(&mut out, &mut Vec::new()).unwrap();
        for (i, b) in records.iter().enumerate() {
            assert_eq!(out.ranges[i], (f64::from(b.distance) * 2e-3) as f32);
            assert_eq!((out.reflectivity[i], out.status[i]), (i as u8, i as u8));
        }
    }

    #[test]
    fn bad_arrays_are_refused() {
        let (good, _) = note(10);
        let mut out = Beams::default();
        let mut n = good.clone();
        n.beams = 11;
        let e = n.decode_into(&mut out, &mut Vec::new()).unwrap_err();
        assert_eq!(
            e,
            BeamsError::Length {
                field: "ranges",
                got: 40,
                want: 44
            }
        );
        let mut n = good.clone();
        n.status = "not base64!".into();
        let e = n.decode_into(&mut out, &mut Vec::new()).unwrap_err();
        assert!(
            matches!(
                e,
                BeamsError::Base64 {
                    field: "status",
                    ..
                }
            ),
            "{e}"
        );
        let mut n = good;
        n.beams = MAX_BEAMS + 1;
        let e = n.decode_into(&mut out, &mut Vec::new()).unwrap_err();
        assert!(e.to_string().contains("more than a scan holds"), "{e}");
    }
}
