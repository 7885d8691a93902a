//! What health tracking adds to a scan: reading the health of a 2751-beam microScan3 instance of
//! the example station (general system state, every beam's status byte) and updating the
//! scanner's tracker, and the marker health of its station from the scan's features, as dockd's
//! worker runs them beside `Pipeline::on_instance_into` (compare with the `pipeline` bench's
//! `parse_and_on_instance_2751_beams`). `cargo bench -p dock-api --bench health`.

#[path = "../tests/synth/mod.rs"]
mod synth;

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use dock_api::Pipeline;
use dock_api::health::{HealthTracker, ScanHealth};
use dock_api::marker_health::{MarkerHealthParams, MarkerHealthTracker};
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
    let inst = Instance::parse(&bytes).expect("parses");
    let mut p = Pipeline::new(&cfg).expect("the example builds a pipeline");
    let mut line = p.on_instance(0, &inst, Duration::ZERO).expect("accepted");
    assert_eq!(
        line.stations.len(),
        1,
        "the bench scan must show the station"
    );
    let features = p.features(0).expect("features kept");
    let d = p.detector();
    let model = &d.stations()[0];

    let mut g = c.benchmark_group("health");
    let mut tracker = HealthTracker::default();
    let mut now = Duration::ZERO;
    g.bench_function("scanner_health_2751_beams", |b| {
        b.iter(|| {
            now += Duration::from_millis(30);
            black_box(tracker.update(ScanHealth::from_instance(black_box(&inst)), now))
        })
    });
    let mut markers = MarkerHealthTracker::new(d.stations(), MarkerHealthParams::of(d.params()));
    let st = &mut line.stations[0];
    g.bench_function("marker_health_one_station", |b| {
        b.iter(|| {
            let used = |m: usize| {
                model
                    .markers
                    .get(m)
                    .is_some_and(|mm| st.markers.contains(&mm.name))
            };
            let h = markers.detected(0, black_box(features), used);
            MarkerHealthTracker::write(&h, model, &mut st.marker_health);
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
