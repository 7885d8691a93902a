//! The detect bench's scene (`benches/detect.rs`: a 2751-beam microScan3 scan, the paper's
//! station at 1.5 m in an 8 m room with clutter) detected N times, for a profiler:
//! `valgrind --tool=callgrind target/release/examples/detect_profile 200` counts instructions
//! (the same on a loaded machine as on an idle one); `perf record` works as well.
//!
//! Each detection runs as the pipeline runs it: `Detector::scan_features_with` and
//! `Detector::fit_report_with` with one reused `Workspace` and `ScanFeatures`. With a second
//! argument `allocating` it calls `scan_features` and `fit` instead, which allocate their
//! buffers and results anew each time (`valgrind --tool=dhat` counts the blocks).

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;

use dock_detect::{ScanFeatures, SweepTiming, Twist, Workspace};
use support::*;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
    let (det, sensor, scan, _) = bench_scene();
    let allocating = std::env::args().nth(2).is_some_and(|a| a == "allocating");
    let mut found = 0;
    let (mut ws, mut f) = (Workspace::default(), ScanFeatures::default());
    let timing = SweepTiming::last_beam(0, 0.0);
    for _ in 0..n {
        if allocating {
            let f = det.scan_features(black_box(&sensor.mount), black_box(&scan));
            found += det.fit(&[&f]).len();
        } else {
            let (mount, scan) = (black_box(&sensor.mount), black_box(&scan));
            det.scan_features_with(mount, scan, &Twist::ZERO, &timing, &mut ws, &mut f);
            found += det.fit_report_with(&[&f], &mut ws).fits.len();
        }
    }
    println!("{n} detections, {found} stations found");
}
