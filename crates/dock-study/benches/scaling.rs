//! Detector time against beam count (nanoScan3 1651, microScan3 2751) and scanner count (1, 2):
//! `cargo bench -p dock-study --bench scaling -- --warm-up-time 1 --measurement-time 3`.
//!
//! Each scan is synthesized once by the fake scanner (both legs of AS1 at 1.5 m), decoded like
//! `dockctl detect` does, and then only the detector is timed: per-scan features of every
//! scanner plus one fused station fit, as the pipeline runs per scan cycle. "2 scanners" feeds
//! the same station scan as a second scanner's (the fit then holds twice the points), which is
//! what fusing a front and a rear view of the station costs.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use dock_detect::Scan;
use dock_study::Setup;
use dock_study::accuracy::{Cell, Effects, Legs, run_scene};
use fake_scanner::device::Device;
use fake_scanner::synth::render;
use sick_proto::Instance;

/// One decoded scan of `device` looking at both legs from 1.5 m, 30° off axis.
fn scan_of(setup: &Setup, device: Device) -> Scan {
    let cell = Cell {
        range: 1.5,
        incidence_deg: 30.0,
        legs: Legs::Both,
        effects: Effects::Real,
    };
    let mut run = run_scene(setup, &cell, 0, 0).expect("scene builds");
    run.scene.scanners[0].device = device;
    let frame = render(&run.scene, 7, 1).next().expect("one frame");
    let inst = Instance::parse(&frame.instance).expect("fake scanner output parses");
    dock_api::pipeline::to_scan("front", &inst).expect("pipeline accepts it")
}

fn bench(c: &mut Criterion) {
    let setup = Setup::both_legs().expect("the both-legs scene loads");
    let mount = setup.mount("front").expect("front scanner configured");
    let det = &setup.detector;
    for (name, device) in [
        ("nanoScan3 1651 beams", Device::nanoscan3()),
        ("microScan3 2751 beams", Device::microscan3()),
    ] {
        let scan = scan_of(&setup, device);
        assert_eq!(
            det.fit(&[&det.scan_features(&mount, &scan)]).len(),
            1,
            "{name}: the station must be found, or the bench measures a miss"
        );
        for scanners in [1usize, 2] {
            c.bench_function(&format!("detect {name}, {scanners} scanner(s)"), |b| {
                b.iter(|| {
                    let feats: Vec<_> = (0..scanners)
                        .map(|_| det.scan_features(&mount, black_box(&scan)))
                        .collect();
                    let refs: Vec<_> = feats.iter().collect();
                    black_box(det.fit(&refs))
                })
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
