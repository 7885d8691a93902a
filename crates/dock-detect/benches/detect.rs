//! A full microScan3 scan (2751 beams of 0.1°, −137.5°…137.5°) with a station in view:
//! `cargo bench -p dock-detect --bench detect`. Target: ≤ 100 µs per scan.

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dock_detect::{Detector, DetectorParams, Mount};
use nalgebra::Point2;
use support::*;

fn bench(c: &mut Criterion) {
    let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).expect("model");
    let truth = station_at(Point2::origin(), 1.5, 0.1, 0.3);
    let mut edges = station_edges(&paper_station(), &truth, &[0, 1], 3);
    let mut r = rng(1);
    edges.extend(room(8.0));
    edges.extend(clutter(
        &mut r,
        10,
        6.0,
        &[(Point2::from(truth.translation.vector), 1.4)],
    ));
    let sensor = Sensor::microscan3(Mount::default());
    let scan = render(&edges, &sensor, &Noise::default(), &mut r);
    assert_eq!(scan.beams.len(), 2751);
    // The benchmark is only meaningful if the station is found.
    let f = det.scan_features(&sensor.mount, &scan);
    assert_eq!(det.fit(&[&f]).len(), 1, "station not found: {:?}", f.counts);

    c.bench_function("scan_features + fit, 2751 beams, station in view", |b| {
        b.iter(|| {
            let f = det.scan_features(black_box(&sensor.mount), black_box(&scan));
            black_box(det.fit(&[&f]))
        })
    });
    c.bench_function("scan_features only", |b| {
        b.iter(|| black_box(det.scan_features(black_box(&sensor.mount), black_box(&scan))))
    });
    let empty_room = render(&room(8.0), &sensor, &Noise::default(), &mut r);
    c.bench_function("scan_features + fit, 2751 beams, no station", |b| {
        b.iter(|| {
            let f = det.scan_features(black_box(&sensor.mount), black_box(&empty_room));
            black_box(det.fit(&[&f]))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
