//! What motion compensation costs per scan against the detector it feeds (target: ≤ 10 % of
//! it): one scan of `fixtures/scenes/moving-turn.toml` (microScan3, 2751 beams, the vehicle at
//! 0.25 m/s turning 5°/s, each beam cast from its own pose), decoded as the pipeline does
//! (`dock_api::pipeline::to_scan_timed`), then
//! - `compensate`: moving the 2751 points to the last beam with the scene's twist
//!   (`dock_detect::motion::compensate`) alone;
//! - `compensate exactly per beam`: the same with `Twist::integrate` of every beam's offset,
//!   what `compensate` computed before it stepped the motion from beam to beam (the reference
//!   its test holds it to);
//! - `features + fit, compensated`: `Detector::scan_features_with` with that twist, then the
//!   station fit (`Detector::fit_report_with`), with one reused `Workspace` and `ScanFeatures`:
//!   what the pipeline runs on a moving scan;
//! - `features + fit, not compensated`: the same scan with a zero twist (which skips the
//!   compensation), then the fit.
//!
//! `cargo bench -p dock-api --bench motion`. Like `dock-detect`'s bench, `cpu/…` is this
//! thread's CPU time (the shared two-core machine's wall time mostly measures the others).

mod moving_scan;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, SamplingMode, criterion_group, criterion_main};
use dock_detect::{ScanFeatures, Twist, Workspace, motion};

/// CPU time of this thread in nanoseconds (Linux `/proc/thread-self/schedstat`; 0 where it
/// does not exist), as in `dock-detect`'s bench.
fn thread_cpu_ns() -> u64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next().and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

/// Runs `f` `iters` times and returns the CPU time it took.
fn cpu(iters: u64, f: &mut impl FnMut()) -> Duration {
    let t0 = thread_cpu_ns();
    for _ in 0..iters {
        f();
    }
    Duration::from_nanos(thread_cpu_ns().saturating_sub(t0))
}

fn bench(c: &mut Criterion) {
    let moving_scan::MovingScan {
        scan,
        timing,
        det,
        mount,
        twist,
        points: pts,
    } = moving_scan::moving_turn();
    assert_eq!(scan.beams.len(), 2751);
    // As the pipeline runs it: one workspace and one features buffer for every scan.
    let (mut ws, mut f) = (Workspace::default(), ScanFeatures::default());
    let mut detect = |t: &Twist| {
        let (mount, scan) = (black_box(&mount), black_box(&scan));
        det.scan_features_with(mount, scan, t, &timing, &mut ws, &mut f);
        det.fit_report_with(&[&f], &mut ws).fits.len()
    };
    assert_eq!(
        detect(&twist),
        1,
        "the station is found in the compensated scan"
    );

    let mut g = c.benchmark_group("cpu/motion");
    g.sampling_mode(SamplingMode::Flat).sample_size(20);
    g.bench_function("compensate, 2751 points", |b| {
        let mut work = pts.clone();
        b.iter_custom(|iters| {
            cpu(iters, &mut || {
                work.copy_from_slice(&pts);
                motion::compensate(black_box(&mut work), black_box(&twist), &timing);
            })
        })
    });
    g.bench_function(
        "compensate exactly per beam (before the stepping), 2751 points",
        |b| {
            let mut work = pts.clone();
            b.iter_custom(|iters| {
                cpu(iters, &mut || {
                    work.copy_from_slice(&pts);
                    for p in black_box(&mut work).iter_mut() {
                        p.position = twist.integrate(timing.beam_offset(p.beam)) * p.position;
                    }
                })
            })
        },
    );
    g.bench_function(
        "copy 2751 points (the compensate bench's own overhead)",
        |b| {
            let mut work = pts.clone();
            b.iter_custom(|iters| {
                cpu(iters, &mut || {
                    work.copy_from_slice(black_box(&pts));
                    black_box(&work);
                })
            })
        },
    );
    g.bench_function("features + fit, compensated", |b| {
        b.iter_custom(|iters| {
            cpu(iters, &mut || {
                black_box(detect(&twist));
            })
        })
    });
    g.bench_function("features + fit, not compensated", |b| {
        b.iter_custom(|iters| {
            cpu(iters, &mut || {
                black_box(detect(&Twist::ZERO));
            })
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
