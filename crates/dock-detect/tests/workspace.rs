//! A reused [`Workspace`] gives, scan after scan, exactly what a fresh one gives: every
//! feature and every fit to the bit (compared through `{:?}`, which prints each `f64` as the
//! shortest string that reads back to the same bits), whatever the scans before it were.

mod support;

use dock_detect::{
    Detector, DetectorParams, Mount, ScanFeatures, SweepTiming, TapeCorrection, Twist, Workspace,
};
use nalgebra::Point2;
use support::*;

fn rear() -> Sensor {
    Sensor::microscan3(Mount {
        pose: pose(-0.4, 0.0, std::f64::consts::PI),
        upside_down: false,
    })
}

/// A scene: the paper's station at `range` and `bearing` (or none), a room and clutter.
fn scene(range: Option<(f64, f64)>, seed: u64) -> Vec<Edge> {
    let mut edges = room(8.0);
    let mut r = rng(seed);
    let mut keep_out = Vec::new();
    if let Some((range, bearing)) = range {
        let truth = station_at(Point2::origin(), range, bearing, 0.3);
        edges.extend(station_edges(&paper_station(), &truth, &[0, 1], 3));
        keep_out.push((Point2::from(truth.translation.vector), 1.4));
    }
    edges.extend(clutter(&mut r, 8, 6.0, &keep_out));
    edges
}

#[test]
fn a_reused_workspace_gives_what_a_fresh_one_gives() {
    let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).expect("model");
    let (front, back) = (Sensor::microscan3(Mount::default()), rear());
    let twist = Twist {
        vx: 0.3,
        vy: 0.0,
        wz: 0.1,
    };
    let timing = SweepTiming::last_beam(2751, 10e-6);
    // Station near and far, beside the vehicle (both scanners), none, near again.
    let scenes = [
        Some((1.1, 0.1)),
        Some((2.5, -0.3)),
        Some((1.6, std::f64::consts::FRAC_PI_2)),
        None,
        Some((1.1, 0.2)),
    ];
    let mut ws = Workspace::default();
    let (mut out_front, mut out_back) = (ScanFeatures::default(), ScanFeatures::default());
    let mut stations = 0;
    for (i, s) in scenes.iter().enumerate() {
        let edges = scene(*s, i as u64);
        let mut r = rng(100 + i as u64);
        let scan_f = render(&edges, &front, &Noise::default(), &mut r);
        let scan_b = render(&edges, &back, &Noise::default(), &mut r);
        // Standing still, then moving; the rear scan every other time (fusion of two).
        let tw = if i % 2 == 0 { Twist::ZERO } else { twist };
        let fresh_f = det.scan_features_moving(&front.mount, &scan_f, &tw, &timing);
        det.scan_features_with(&front.mount, &scan_f, &tw, &timing, &mut ws, &mut out_front);
        assert_eq!(
            format!("{out_front:?}"),
            format!("{fresh_f:?}"),
            "scene {i}"
        );
        let fresh_b = det.scan_features_moving(&back.mount, &scan_b, &tw, &timing);
        det.scan_features_with(&back.mount, &scan_b, &tw, &timing, &mut ws, &mut out_back);
        assert_eq!(format!("{out_back:?}"), format!("{fresh_b:?}"), "scene {i}");
        // A self-calibrated tape correction on the rear features.
        if i == 2 {
            out_back.tape = TapeCorrection::Bins {
                overall: 0.004,
                bins: [Some(0.003); dock_detect::tape::BINS],
            };
        }
        let refs: &[&ScanFeatures] = if i % 2 == 0 {
            &[&out_front, &out_back]
        } else {
            &[&out_front]
        };
        let fresh = det.fit_report(refs);
        let reused = det.fit_report_with(refs, &mut ws);
        assert_eq!(format!("{reused:?}"), format!("{fresh:?}"), "scene {i}");
        stations += reused.fits.len();
    }
    // The scenes do exercise the fit (the station is found in most of them).
    assert!(stations >= 3, "{stations} fits");
}
