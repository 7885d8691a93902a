//! Reassemble + parse one scan: push its datagrams (2751 beams → 8, 1651 beams → 5) into a
//! reassembler, parse the completed instance and walk every beam. Target: ≤ 3 µs per scan.
//!
//! `cargo bench -p sick-proto --bench reassemble -- --warm-up-time 1 --measurement-time 3`

mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sick_proto::encode::Layout;
use sick_proto::reassembly::Reassembler;

/// `walk`: also visit every beam (count the valid ones), as a consumer would.
fn bench_scan(c: &mut Criterion, name: &str, beams: u16, layout: Layout, walk: bool) {
    let scans = common::scans(beams, layout);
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
                let n = common::one_scan(&mut r, datagrams, walk);
                assert_eq!(n, usize::from(beams));
                n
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
