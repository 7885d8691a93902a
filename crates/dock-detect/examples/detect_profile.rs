//! The detect bench's scene (`benches/detect.rs`: a 2751-beam microScan3 scan, the paper's
//! station at 1.5 m in an 8 m room with clutter) detected N times, for a profiler:
//! `valgrind --tool=callgrind target/release/examples/detect_profile 200` counts instructions
//! (the same on a loaded machine as on an idle one); `perf record` works as well.

#[path = "../tests/support/mod.rs"]
mod support;

use std::hint::black_box;

use dock_detect::{Detector, DetectorParams, Mount};
use nalgebra::Point2;
use support::*;

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1000);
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
    let mut found = 0;
    for _ in 0..n {
        let f = det.scan_features(black_box(&sensor.mount), black_box(&scan));
        found += det.fit(&[&f]).len();
    }
    println!("{n} detections, {found} stations found");
}
