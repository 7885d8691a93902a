//! Reassemble + parse one scan: push its datagrams (2751 beams → 8, 1651 beams → 5) into a
//! reassembler, parse the completed instance and walk every beam. Target: ≤ 3 µs per scan.
//!
//! `cargo bench -p sick-proto --bench reassemble -- --warm-up-time 1 --measurement-time 3`

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sick_proto::encode::{Layout, OwnedInstance, fragment};
use sick_proto::reassembly::{Outcome, Reassembler};
use sick_proto::{BeamRecord, BeamStatus, DerivedValues, GeneralSystemState, Instance};

/// Distinct identifications cycled through, more than the reassembler remembers as completed,
/// so that no push is taken for a late duplicate.
const IDS: u32 = 128;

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

/// `walk`: also visit every beam (count the valid ones), as a consumer would.
fn bench_scan(c: &mut Criterion, name: &str, beams: u16, layout: Layout, walk: bool) {
    let bytes = instance(beams, layout);
    let scans: Vec<Vec<Vec<u8>>> = (0..IDS).map(|id| fragment(&bytes, id, 1436)).collect();
    let mut group = c.benchmark_group(if walk {
        "reassemble_parse_walk"
    } else {
        "reassemble_parse"
    });
    group.throughput(Throughput::Elements(1));
    group.bench_function(
        format!("{name} ({beams} beams, {} datagrams)", scans[0].len()),
        |b| {
            let mut r: Reassembler<u8> = Reassembler::default();
            let mut k = 0usize;
            b.iter(|| {
                let datagrams = &scans[k % scans.len()];
                k += 1;
                let mut valid = 0usize;
                for d in datagrams {
                    if let Outcome::Complete(s) = r.push(0, black_box(d), Duration::ZERO) {
                        let inst = Instance::parse(&s.bytes).expect("valid instance");
                        let m = inst.measurement().expect("beams");
                        valid = m.iter().filter(|b| b.status.valid()).count();
                    }
                }
                assert_eq!(valid, usize::from(beams));
                valid
            });
        },
    );
    group.finish();
}

fn benches(c: &mut Criterion) {
    for walk in [false, true] {
        bench_scan(c, "microscan3", 2751, Layout::Contiguous, walk);
        bench_scan(c, "nanoscan3", 1651, Layout::NanoScan3, walk);
    }
}

criterion_group!(reassemble, benches);
criterion_main!(reassemble);
