//! Steady-state detection allocates nothing: the detect bench's scene (a 2751-beam microScan3
//! scan, the paper's station at 1.5 m in a room with clutter) and the same room without the
//! station, detected alternately with one [`Workspace`] and one [`ScanFeatures`] reused, as
//! the pipeline does. Heap blocks are counted by dhat's allocator (this file is its own test
//! binary with a single test: dhat allows one profiler per process).
//!
//! `cargo test -p dock-detect --test allocations -- --nocapture` prints the counts, also
//! those of the allocating API (`scan_features` + `fit`) for comparison.

mod support;

use std::hint::black_box;

use dock_detect::{Scan, ScanFeatures, Workspace};
use support::*;

#[global_allocator]
static ALLOC: dhat::Alloc = dhat::Alloc;

/// Heap blocks a steady-state detection (features + fit, workspace reused) may allocate.
const MAX_STEADY_ALLOCATIONS: u64 = 0;

/// Detections before counting: the buffers grow to the largest scan and fit seen.
const WARM_UP: usize = 4;

/// Detections counted.
const COUNTED: usize = 20;

fn blocks() -> u64 {
    dhat::HeapStats::get().total_blocks
}

#[test]
fn steady_state_detection_allocates_nothing() {
    let _profiler = dhat::Profiler::builder().testing().build();
    let (det, sensor, station, mut r) = bench_scene();
    let scans: [Scan; 2] = [
        station,
        render(&room(8.0), &sensor, &Noise::default(), &mut r),
    ];
    let mount = &sensor.mount;

    let mut ws = Workspace::default();
    let mut features = ScanFeatures::default();
    let mut found = 0;
    let mut detect = |scan: &Scan, ws: &mut Workspace, features: &mut ScanFeatures| {
        det.scan_features_with(
            mount,
            black_box(scan),
            &dock_detect::Twist::ZERO,
            &dock_detect::SweepTiming::last_beam(0, 0.0),
            ws,
            features,
        );
        found += det.fit_report_with(&[features], ws).fits.len();
    };
    for i in 0..WARM_UP {
        detect(&scans[i % 2], &mut ws, &mut features);
    }
    let before = blocks();
    for i in 0..COUNTED {
        detect(&scans[i % 2], &mut ws, &mut features);
    }
    let steady = blocks() - before;
    // Half the scans show the station: the fit ran and found it.
    assert_eq!(found, (WARM_UP + COUNTED) / 2);

    let before = blocks();
    for i in 0..COUNTED {
        let f = det.scan_features(mount, black_box(&scans[i % 2]));
        black_box(det.fit(&[&f]));
    }
    let allocating = blocks() - before;
    println!(
        "heap blocks per detection: {:.1} with a reused workspace, {:.1} with scan_features + fit",
        steady as f64 / COUNTED as f64,
        allocating as f64 / COUNTED as f64
    );
    assert!(
        steady <= MAX_STEADY_ALLOCATIONS * COUNTED as u64,
        "{steady} heap blocks in {COUNTED} steady-state detections (at most \
         {MAX_STEADY_ALLOCATIONS} each)"
    );
}
