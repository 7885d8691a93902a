//! Best-of-batches timing of reassemble + parse, for a shared machine where criterion's mean is
//! inflated by other processes preempting the benchmark. The criterion bench
//! (`benches/reassemble.rs`) stays the reference; this reports the least time per scan over 2000
//! batches of 50 scans, i.e. what one scan costs when it is not preempted.
//!
//! `cargo run --release -p sick-proto --example reassemble_best_of`

use std::hint::black_box;
use std::time::{Duration, Instant};

use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::reassembly::{Outcome, Reassembler};
use sick_proto::{BeamRecord, BeamStatus, DerivedValues, GeneralSystemState, Instance};

/// Distinct identifications cycled through (more than the reassembler remembers as completed).
const IDS: u32 = 128;
const BATCHES: usize = 2000;
const PER_BATCH: usize = 50;

fn instance(beams: u16, layout: Layout) -> Vec<u8> {
    OwnedInstance {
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
    .encode()
}

fn main() {
    for (beams, layout) in [(2751u16, Layout::Contiguous), (1651, Layout::NanoScan3)] {
        let bytes = instance(beams, layout);
        let scans: Vec<Vec<Vec<u8>>> = (0..IDS).map(|id| fragment(&bytes, id, 1436)).collect();
        for walk in [false, true] {
            let mut r: Reassembler<u8> = Reassembler::default();
            let mut k = 0usize;
            let mut best = f64::MAX;
            for _ in 0..BATCHES {
                let t = Instant::now();
                for _ in 0..PER_BATCH {
                    let datagrams = &scans[k % scans.len()];
                    k += 1;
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
                    assert_eq!(n, usize::from(beams));
                }
                best = best.min(t.elapsed().as_secs_f64() / PER_BATCH as f64);
            }
            println!(
                "{beams} beams, {} datagrams, {}: {:.2} µs per scan",
                scans[0].len(),
                if walk {
                    "reassemble + parse + walk beams"
                } else {
                    "reassemble + parse"
                },
                best * 1e6
            );
        }
    }
}
