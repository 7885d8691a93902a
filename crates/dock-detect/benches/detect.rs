//! A full microScan3 scan (2751 beams of 0.1°, −137.5°…137.5°) with a station in view:
//! `cargo bench -p dock-detect --bench detect`. Target: ≤ 100 µs per scan.
//!
//! Two clocks: `wall/…` is criterion's usual wall time; `cpu/…` is this thread's CPU time,
//! because on the shared two-core machine wall time mostly measures the other processes.
//!
//! Each detection runs as the pipeline runs it, into one reused `Workspace` and
//! `ScanFeatures` (no allocation in steady state); `…, allocating` calls `scan_features` and
//! `fit`, which allocate theirs anew.

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use dock_detect::{Detector, Mount, Scan, ScanFeatures, SweepTiming, Twist, Workspace};
use support::*;

/// CPU time of this thread in nanoseconds (Linux `/proc/thread-self/schedstat`; 0 where it
/// does not exist). The kernel updates it every 1–4 ms, so the CPU group samples flat with
/// many iterations per sample (≥ 100 ms each).
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// The buffers one detection reuses from the last, as the pipeline keeps them.
#[derive(Default)]
struct Reused {
    ws: Workspace,
    features: ScanFeatures,
}

/// One detection as the pipeline runs it: features of one scan and the station fit, into the
/// reused workspace and features.
fn detect(det: &Detector, mount: &Mount, scan: &Scan, r: &mut Reused) -> usize {
    let timing = SweepTiming::last_beam(0, 0.0);
    let (mount, scan) = (black_box(mount), black_box(scan));
    det.scan_features_with(
        mount,
        scan,
        &Twist::ZERO,
        &timing,
        &mut r.ws,
        &mut r.features,
    );
    det.fit_report_with(&[&r.features], &mut r.ws).fits.len()
}

fn bench(c: &mut Criterion) {
    let (det, sensor, scan, mut r) = bench_scene();
    assert_eq!(scan.beams.len(), 2751);
    // The benchmark is only meaningful if the station is found.
    let mut reused = Reused::default();
    assert_eq!(
        detect(&det, &sensor.mount, &scan, &mut reused),
        1,
        "station not found"
    );
    let empty_room = render(&room(8.0), &sensor, &Noise::default(), &mut r);

    c.bench_function(
        "wall/scan_features + fit, 2751 beams, station in view",
        |b| b.iter(|| detect(&det, &sensor.mount, &scan, &mut reused)),
    );
    c.bench_function("wall/scan_features only", |b| {
        let timing = SweepTiming::last_beam(0, 0.0);
        let Reused { ws, features } = &mut reused;
        b.iter(|| {
            let (mount, scan) = (black_box(&sensor.mount), black_box(&scan));
            det.scan_features_with(mount, scan, &Twist::ZERO, &timing, ws, features);
            black_box(features.markers.len())
        })
    });
    c.bench_function("wall/scan_features + fit, 2751 beams, no station", |b| {
        b.iter(|| detect(&det, &sensor.mount, &empty_room, &mut reused))
    });
    c.bench_function(
        "wall/scan_features + fit, 2751 beams, station in view, allocating",
        |b| {
            b.iter(|| {
                let f = det.scan_features(black_box(&sensor.mount), black_box(&scan));
                det.fit(&[&f]).len()
            })
        },
    );

    let mut g = c.benchmark_group("cpu");
    g.sampling_mode(SamplingMode::Flat).sample_size(20);
    for (name, s) in [("station in view", &scan), ("no station", &empty_room)] {
        g.bench_function(format!("scan_features + fit, 2751 beams, {name}"), |b| {
            b.iter_custom(|iters| {
                let t0 = thread_cpu_ns();
                for _ in 0..iters {
                    black_box(detect(&det, &sensor.mount, s, &mut reused));
                }
                Duration::from_nanos(thread_cpu_ns().saturating_sub(t0))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
