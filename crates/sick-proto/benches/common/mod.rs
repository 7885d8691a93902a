//! The scans the reassemble + parse bench and its best-of example both time: a synthetic
//! instance of `beams` beams in `layout`, fragmented as a device sends it, under [`IDS`]
//! identifications; and one scan's work.

use std::hint::black_box;
use std::time::Duration;

use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::reassembly::{Outcome, Reassembler};
use sick_proto::{BeamRecord, BeamStatus, DerivedValues, GeneralSystemState, Instance};

/// Distinct identifications cycled through, more than the reassembler remembers as completed,
/// so that no push is taken for a late duplicate.
pub const IDS: u32 = 128;

/// The datagrams of one scan under each of [`IDS`] identifications.
pub fn scans(beams: u16, layout: Layout) -> Vec<Vec<Vec<u8>>> {
    let bytes = OwnedInstance {
        system_state: Some(GeneralSystemState::default()),
        derived: Some(DerivedValues {
            multiplication_factor: 1,
            num_beams: beams,
            ..Default::default()
        }),
        beams: Some(
            (0..beams)
                .map(|i| BeamRecord {
                    distance: 1000 + i,
                    reflectivity: (i % 256) as u8,
                    status: BeamStatus(if i % 5 == 0 { 0x09 } else { 0x01 }),
                })
                .collect(),
        ),
        layout,
        ..Default::default()
    }
    .encode();
    (0..IDS).map(|id| fragment(&bytes, id, 1436)).collect()
}

/// Pushes one scan's datagrams, parses the completed instance and returns its beam count
/// (`walk`: visits every beam and counts the valid ones, as a consumer would).
pub fn one_scan(r: &mut Reassembler<u8>, datagrams: &[Vec<u8>], walk: bool) -> usize {
    let mut n = 0;
    for d in datagrams {
        if let Outcome::Complete(s) = r.push(0, black_box(d), Duration::ZERO) {
            let inst = Instance::parse(&s.bytes).expect("valid instance");
            let m = inst.measurement().expect("beams");
            n = if walk {
                m.iter().filter(|b| b.status.valid()).count()
            } else {
                m.len()
            };
        }
    }
    n
}
