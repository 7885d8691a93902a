//! Best-of-batches timing of reassemble + parse, for a shared machine where criterion's mean is
//! inflated by other processes preempting the benchmark. The criterion bench
//! (`benches/reassemble.rs`) stays the reference; this reports the least time per scan over 2000
//! batches of 50 scans, i.e. what one scan costs when it is not preempted.
//!
//! `cargo run --release -p sick-proto --example reassemble_best_of`

#[path = "../benches/common/mod.rs"]
mod common;

use std::time::Instant;

use sick_proto::encode::Layout;
use sick_proto::reassembly::Reassembler;

const BATCHES: usize = 2000;
const PER_BATCH: usize = 50;

fn main() {
    for (beams, layout) in [(2751u16, Layout::Contiguous), (1651, Layout::NanoScan3)] {
        let scans = common::scans(beams, layout);
        for walk in [false, true] {
            let mut r: Reassembler<u8> = Reassembler::default();
            let mut k = 0usize;
            let mut best = f64::MAX;
            for _ in 0..BATCHES {
                let t = Instant::now();
                for _ in 0..PER_BATCH {
                    let datagrams = &scans[k % scans.len()];
                    k += 1;
                    let n = common::one_scan(&mut r, datagrams, walk);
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
