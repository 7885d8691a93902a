//! The daemon's per-scan work off the socket: `Pipeline::on_instance` on a 2751-beam
//! microScan3 instance of the example station (decode + features + fit + filter + detect-line
//! DTO), the same on a scan without the station once the tape self-calibration has learnt
//! from 300 scans of it, and serializing that line; and what one `scan` request costs
//! (re-decode, rerun the detector, build and serialize the picture).
//! `cargo bench -p dock-api --bench pipeline`.

#[path = "../tests/synth/mod.rs"]
mod synth;

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use dock_api::prelude::ScanPictureExt;
use dock_api::{DetectLine, Pipeline, ScanPicture};
use dock_detect::geometry::pose;
use sick_proto::Instance;

fn bench(c: &mut Criterion) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/dockd.toml");
    let cfg = dock_config::load(path).expect("the shipped example loads");
    let truth = pose(1.5, 0.05, -std::f64::consts::FRAC_PI_2 + 0.035);
    let bytes = synth::instance(
        &cfg.stations[0],
        cfg.bits,
        &truth,
        &cfg.scanners[0].mount,
        1,
    );
    let mut p = Pipeline::new(&cfg).expect("the example builds a pipeline");
    let mut now = Duration::ZERO;
    let line = p
        .on_instance(0, &Instance::parse(&bytes).expect("parses"), now)
        .expect("accepted");
    assert_eq!(
        line.stations.len(),
        1,
        "the bench scan must show the station"
    );

    let mut g = c.benchmark_group("pipeline");
    g.bench_function("parse_and_on_instance_2751_beams", |b| {
        b.iter(|| black_box(next_scan(&mut p, &bytes, &mut now)))
    });
    // Away from the station, after a docking: the tape windows hold the samples of 300 scans
    // of it, and this scan adds none to them. It sees a plain wall 2 m ahead, 10 m wide (the
    // synthetic station's wall, turned to stand in front of the station and hide it).
    let away = synth::instance(
        &cfg.stations[0],
        cfg.bits,
        &pose(3.0, 0.0, std::f64::consts::FRAC_PI_2),
        &cfg.scanners[0].mount,
        2,
    );
    let mut q = Pipeline::new(&cfg).expect("the example builds a pipeline");
    let mut t = Duration::ZERO;
    for _ in 0..300 {
        next_scan(&mut q, &bytes, &mut t);
    }
    let away_line = next_scan(&mut q, &away, &mut t);
    assert!(
        away_line.stations.is_empty(),
        "the away scan must not show the station"
    );
    let away_points = q
        .detector()
        .scan_features(
            &cfg.scanners[0].mount,
            &dock_api::pipeline::to_scan("front", &Instance::parse(&away).expect("parses"))
                .expect("a scan"),
        )
        .points
        .len();
    assert!(
        away_points > 1000,
        "the away scan shows the wall: {away_points} points"
    );
    eprintln!("away scan: {away_points} points in range");
    g.bench_function(
        "parse_and_on_instance_2751_beams_station_away_tape_learnt",
        |b| b.iter(|| black_box(next_scan(&mut q, &away, &mut t))),
    );
    g.bench_function("serialize_detect_line", |b| {
        b.iter(|| serde_json::to_string(black_box(&line)).expect("serializes"))
    });
    let detector = p.detector().clone();
    let mount = &cfg.scanners[0].mount;
    let reply =
        ScanPicture::rebuild(&bytes, line.clone(), &detector, mount).expect("the picture builds");
    eprintln!(
        "scan reply: {} bytes, {} points",
        serde_json::to_string(&reply).expect("serializes").len(),
        reply.points.len()
    );
    g.bench_function("scan_reply_build_and_serialize", |b| {
        b.iter(|| {
            let pic = ScanPicture::rebuild(black_box(&bytes), line.clone(), &detector, mount)
                .expect("builds");
            serde_json::to_string(&pic).expect("serializes")
        })
    });
    g.finish();
}

/// The scan `bytes` 30 ms after the last one (`now`) through `p`, parsed as the daemon
/// parses each: what one scan off the socket costs.
fn next_scan(p: &mut Pipeline, bytes: &[u8], now: &mut Duration) -> DetectLine {
    *now += Duration::from_millis(30);
    let inst = Instance::parse(black_box(bytes)).expect("parses");
    p.on_instance(0, &inst, *now).expect("accepted")
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
