//! Heap allocations of the per-scan path above the detector, per scan, with their call sites:
//! the scan streams of `tests/stream` (both-legs standing, moving-turn, two-scanners fused),
//! each run through its pipeline into one reused line (`Pipeline::on_instance_into`, as
//! dockd's worker runs it; `fresh` as the first argument: `Pipeline::on_instance`, a new line
//! per scan) and a clock filter
//! (`clock::stamp_line`, as dockd's worker stamps `host_time`), then once more, later by the
//! capture's length: the first pass warms the buffers up; the second is counted by dhat's
//! allocator and written as a heap profile:
//!
//! ```text
//! cargo run --release -p dock-api --example alloc_profile [-- reused|fresh [PROFILE.json]]
//! ```
//!
//! It prints the heap blocks per scan of each stream; the profile (default `dhat-heap.json`)
//! holds the call site of every block, for `dh_view.html` or a script. The allocation test
//! (`tests/allocations.rs`) holds the count.

#[path = "../tests/stream/mod.rs"]
mod stream;

use std::hint::black_box;

use dock_api::clock::{self, ClockSync};
use dock_api::{DetectLine, Pipeline};
use sick_proto::Instance;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

/// Runs `scans` through `pipeline` and `clocks` (into `reused`, or a fresh line per scan
/// without it); the number of station objects.
fn pass(
    pipeline: &mut Pipeline,
    clocks: &mut [ClockSync],
    scans: &[stream::Scan],
    mut reused: Option<&mut DetectLine>,
) -> usize {
    let mut stations = 0;
    let mut fresh;
    for scan in scans {
        let now = scan.at;
        let inst = Instance::parse(black_box(&scan.bytes)).expect("parses");
        let line = match reused.as_deref_mut() {
            Some(line) => line,
            None => {
                fresh = DetectLine::default();
                &mut fresh
            }
        };
        if pipeline
            .on_instance_into(scan.scanner, &inst, now, line)
            .is_err()
        {
            continue;
        }
        let receipt = i64::try_from(now.as_nanos()).unwrap_or(i64::MAX);
        let len = inst.as_bytes().len();
        clock::stamp_line(&mut clocks[scan.scanner], line, inst.header(), len, receipt);
        stations += line.stations.len();
        black_box(&*line);
    }
    stations
}

fn main() {
    let mut args = std::env::args().skip(1);
    let reuse = args.next().is_none_or(|a| a != "fresh");
    let file = args.next().unwrap_or_else(|| "dhat-heap.json".into());
    let mut streams = stream::all();
    let mut lines: Vec<DetectLine> = streams.iter().map(|_| DetectLine::default()).collect();
    let mut clocks: Vec<Vec<ClockSync>> = streams
        .iter()
        .map(|s| vec![ClockSync::new(); s.pipeline.scanner_names().len()])
        .collect();
    // The capture, then its repetition, counted.
    let second: Vec<Vec<stream::Scan>> = streams.iter().map(|s| s.repetition(1)).collect();
    for ((s, c), line) in streams.iter_mut().zip(&mut clocks).zip(&mut lines) {
        pass(&mut s.pipeline, c, &s.scans, reuse.then_some(line));
    }
    let profiler = dhat::Profiler::builder().file_name(&file).build();
    let mut total = (0, 0);
    let counted = streams.iter_mut().zip(&mut clocks).zip(&second);
    for (((s, c), scans), line) in counted.zip(&mut lines) {
        let before = dhat::HeapStats::get();
        let stations = pass(&mut s.pipeline, c, scans, reuse.then_some(line));
        let after = dhat::HeapStats::get();
        let (blocks, bytes) = (
            after.total_blocks - before.total_blocks,
            after.total_bytes - before.total_bytes,
        );
        let n = s.scans.len();
        println!(
            "{:<13} {n:>3} scans, {stations:>3} station objects: {:>6.1} heap blocks, {:>8.0} bytes per scan",
            s.name,
            blocks as f64 / n as f64,
            bytes as f64 / n as f64
        );
        total = (total.0 + blocks, total.1 + n as u64);
    }
    println!(
        "all           {:>3} scans: {:.1} heap blocks per scan; profile in {file}",
        total.1,
        total.0 as f64 / total.1 as f64
    );
    drop(profiler);
}
