//! The scan streams of `tests/stream` (both-legs standing, moving-turn, two-scanners fused)
//! run through their pipelines and clock filters N times (the capture, then its repetitions
//! later by its length), for an instruction count per scan that load does not change (the
//! allocation profile's loop, `alloc_profile.rs`, with the system allocator):
//!
//! ```text
//! cargo build --release -p dock-api --example pipeline_profile
//! valgrind --tool=callgrind target/release/examples/pipeline_profile 10 setup
//! valgrind --tool=callgrind target/release/examples/pipeline_profile 10 run
//! ```
//!
//! `setup` loads and repeats the captures only. Instructions per scan: (`run`'s count −
//! `setup`'s) / the number of scans it prints.

#[path = "../tests/stream/mod.rs"]
mod stream;

use std::hint::black_box;

use dock_api::DetectLine;
use dock_api::clock::{self, ClockSync};
use sick_proto::Instance;

fn main() {
    let mut args = std::env::args().skip(1);
    let passes: u32 = args.next().and_then(|a| a.parse().ok()).unwrap_or(10);
    let run = args.next().is_none_or(|m| m == "run");
    let mut streams = stream::all();
    let reps: Vec<Vec<Vec<stream::Scan>>> = streams
        .iter()
        .map(|s| (0..passes).map(|k| s.repetition(k)).collect())
        .collect();
    let (mut scans, mut stations) = (0, 0);
    for (s, reps) in streams.iter_mut().zip(&reps) {
        let mut clocks = vec![ClockSync::new(); s.pipeline.scanner_names().len()];
        // One line reused, as dockd's worker does.
        let mut line = DetectLine::default();
        for scan in reps.iter().flatten().filter(|_| run) {
            let inst = Instance::parse(black_box(&scan.bytes)).expect("parses");
            scans += 1;
            if s.pipeline
                .on_instance_into(scan.scanner, &inst, scan.at, &mut line)
                .is_err()
            {
                continue;
            }
            let receipt = i64::try_from(scan.at.as_nanos()).unwrap_or(i64::MAX);
            let len = inst.as_bytes().len();
            let c = &mut clocks[scan.scanner];
            clock::stamp_line(c, &mut line, inst.header(), len, receipt);
            stations += line.stations.len();
            black_box(&line);
        }
    }
    println!("{passes} passes: {scans} scans, {stations} station objects");
}
