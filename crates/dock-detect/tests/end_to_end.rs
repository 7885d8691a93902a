//! The detector end to end on synthetic scans with known truth.

mod support;

use dock_detect::{Detector, DetectorParams, DockFilter, Mount, correction, wrap_angle};
use support::*;

fn detector() -> Detector {
    Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap()
}

#[test]
fn clean_scan_both_legs_gives_the_station() {
    let det = detector();
    let model = paper_station();
    let truth = station_at(nalgebra::Point2::origin(), 1.5, 0.1, 0.2);
    let mut edges = station_edges(&model, &truth, &[0, 1], 3);
    edges.extend(room(8.0));
    let sensor = Sensor::microscan3(Mount::default());
    let scan = render(&edges, &sensor, &Noise::default(), &mut rng(1));
    let f = det.scan_features(&sensor.mount, &scan);
    eprintln!("counts {:?}", f.counts);
    for c in &f.faces {
        eprintln!(
            "face {} {:?} {:?} {} {:?}",
            c.code, c.from, c.to, c.points, c.assignment
        );
    }
    assert_eq!(f.markers.len(), 2, "{:?}", f.counts);
    let fits = det.fit(&[&f]);
    assert_eq!(fits.len(), 1);
    let fit = &fits[0];
    eprintln!("fit {:?} rms {} pts {}", fit.pose, fit.rms, fit.points);
    let e = truth.inverse() * fit.pose;
    let sx = fit.covariance[(0, 0)].sqrt();
    let syaw = fit.covariance[(2, 2)].sqrt();
    eprintln!("err {:?} sigma {sx} {syaw}", e);
    assert!((fit.pose.translation.vector - truth.translation.vector).norm() < 0.005);
    assert!(wrap_angle(e.rotation.angle()).abs() < 0.2f64.to_radians());
    let mut filt = DockFilter::new(model.filter_window);
    let d = filt.push(fit.dock);
    let c = correction(&d);
    eprintln!("corr {c:?}");
}
