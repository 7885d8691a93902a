//! The detector end to end on synthetic scans with known truth.
//!
//! Tolerances come from the noise model: each fit reports the Cramér-Rao covariance for its
//! geometry (σ = 2.5 mm + 0.5 mm/m along the beam); single results must lie within
//! `K_SINGLE` σ of the truth, Monte-Carlo means within `K_BIAS` standard errors and spreads
//! within a factor `K_SPREAD` of the predicted σ.

mod support;

use dock_detect::{
    Detector, DetectorParams, DockFilter, Mount, Pose, ScanFeatures, StationFit, correction,
    wrap_angle,
};
use nalgebra::Point2;
use support::*;

/// A single fit may be off by this many predicted σ (4σ: one failure in ~16 000 per axis).
const K_SINGLE: f64 = 4.0;
/// Monte-Carlo mean error within this many standard errors of the mean (σ̂/√N).
const K_BIAS: f64 = 4.0;
/// Monte-Carlo sample σ within [σ̂ / K, σ̂ · K]; with N = 40 the sample σ has a relative
/// standard deviation of 1/√(2N) = 0.11, so 1.6 is more than 5 of them.
const K_SPREAD: f64 = 1.6;
/// Scans per Monte-Carlo cell (kept modest for CI on two cores).
const N_MC: usize = 40;

fn detector() -> Detector {
    Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap()
}

/// Predicted σ of (x, y, yaw) of the station pose.
fn sigmas(fit: &StationFit) -> [f64; 3] {
    [0, 1, 2].map(|k| fit.covariance[(k, k)].sqrt())
}

fn errors(truth: &Pose, est: &Pose) -> [f64; 3] {
    [
        est.translation.x - truth.translation.x,
        est.translation.y - truth.translation.y,
        wrap_angle(est.rotation.angle() - truth.rotation.angle()),
    ]
}

fn assert_within(fit: &StationFit, truth: &Pose, k: f64) {
    let e = errors(truth, &fit.pose);
    let s = sigmas(fit);
    for i in 0..3 {
        assert!(
            e[i].abs() <= k * s[i],
            "axis {i}: error {} > {k}·σ̂ = {} (fit {:?})",
            e[i],
            k * s[i],
            fit.pose
        );
    }
}

fn scene(truth: &Pose, legs: &[usize]) -> Vec<Edge> {
    let mut edges = station_edges(&paper_station(), truth, legs, 3);
    edges.extend(room(8.0));
    edges
}

fn features(
    det: &Detector,
    edges: &[Edge],
    sensor: &Sensor,
    noise: &Noise,
    seed: u64,
) -> ScanFeatures {
    let scan = render(edges, sensor, noise, &mut rng(seed));
    det.scan_features(&sensor.mount, &scan)
}

#[test]
fn documented_example_pose_gives_the_documented_dock_and_correction() {
    // docs/concepts.md's example: station at (1.0, 0, −90°) in base_link → dock (0.45, 0, 0).
    let det = detector();
    let truth = pose(1.0, 0.0, -std::f64::consts::FRAC_PI_2);
    let sensor = Sensor::microscan3(Mount::default());
    let f = features(&det, &scene(&truth, &[0, 1]), &sensor, &Noise::default(), 1);
    let mut markers: Vec<_> = f.markers.iter().map(|m| m.marker).collect();
    markers.sort();
    assert_eq!(markers, vec![0, 1], "{:?}", f.counts);
    // The left marker's front face reads 7 from (1.0, 0.75) to (1.0, 0.54).
    let left_front = f
        .faces
        .iter()
        .find(|c| c.assignment.is_some_and(|a| a.marker == 0 && a.face == 0))
        .expect("left front face");
    assert_eq!(left_front.code, 7);
    assert!((left_front.from - Point2::new(1.0, 0.75)).norm() < 0.01);
    assert!((left_front.to - Point2::new(1.0, 0.54)).norm() < 0.01);
    // Marker centres in base_link: left (1.06, 0.60).
    let left = f.markers.iter().find(|m| m.marker == 0).unwrap();
    assert!((left.centre - Point2::new(1.06, 0.60)).norm() < 0.01);
    assert!((left.yaw + std::f64::consts::FRAC_PI_2).abs() < 1f64.to_radians());

    let fits = det.fit(&[&f]);
    assert_eq!(fits.len(), 1);
    let fit = &fits[0];
    assert_eq!(fit.markers, vec![0, 1]);
    assert_eq!(fit.faces.len(), 4, "{:?}", fit.faces);
    for &(k, fi, m, mf) in &fit.faces {
        assert_eq!(k, 0);
        let a = f.faces[fi].assignment.unwrap();
        assert_eq!((a.marker, a.face), (m, mf));
    }
    assert_within(fit, &truth, K_SINGLE);
    assert!(fit.rms < 0.005, "rms {}", fit.rms);
    let c = correction(&fit.dock);
    // The dock sits 0.55 m in front of the station origin: yaw error lever 0.55 m.
    let s = sigmas(fit);
    let pos_tol = K_SINGLE * (s[0].hypot(s[1]) + 0.55 * s[2]);
    assert!((c.dx - 0.45).abs() < pos_tol, "{c:?}");
    assert!(c.dy.abs() < pos_tol, "{c:?}");
    assert!(c.dyaw.abs() < K_SINGLE * s[2], "{c:?}");
}

/// Runs N_MC scans and checks bias and spread against the predicted σ, and that at least
/// `min_rate` of the scans found the station.
fn monte_carlo(truth: &Pose, legs: &[usize], sensors: &[Sensor], seed: u64) {
    monte_carlo_rate(truth, legs, sensors, seed, 1.0)
}

fn monte_carlo_rate(truth: &Pose, legs: &[usize], sensors: &[Sensor], seed: u64, min_rate: f64) {
    let det = detector();
    let edges = scene(truth, legs);
    let mut r = rng(seed);
    let mut errs: Vec<[f64; 3]> = Vec::new();
    let mut pred = [0.0; 3];
    for _ in 0..N_MC {
        let feats: Vec<ScanFeatures> = sensors
            .iter()
            .map(|s| det.scan_features(&s.mount, &render(&edges, s, &Noise::default(), &mut r)))
            .collect();
        let refs: Vec<&ScanFeatures> = feats.iter().collect();
        let fits = det.fit(&refs);
        assert!(fits.len() <= 1);
        if min_rate >= 1.0 {
            assert_eq!(
                fits.len(),
                1,
                "no station: {:?}",
                feats.iter().map(|f| f.counts).collect::<Vec<_>>()
            );
        }
        let Some(fit) = fits.first() else { continue };
        errs.push(errors(truth, &fit.pose));
        let s = sigmas(fit);
        for k in 0..3 {
            pred[k] += s[k];
        }
    }
    let n = errs.len() as f64;
    assert!(n >= min_rate * N_MC as f64, "detected {n} of {N_MC}");
    for p in pred.iter_mut() {
        *p /= n;
    }
    for k in 0..3 {
        let mean = errs.iter().map(|e| e[k]).sum::<f64>() / n;
        let sd = (errs.iter().map(|e| (e[k] - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(
            mean.abs() <= K_BIAS * pred[k] / n.sqrt(),
            "axis {k}: bias {mean} beyond {K_BIAS} standard errors of σ̂ {}",
            pred[k]
        );
        assert!(
            sd <= K_SPREAD * pred[k] && sd >= pred[k] / K_SPREAD,
            "axis {k}: spread {sd} vs predicted {}",
            pred[k]
        );
    }
}

#[test]
fn both_legs_at_one_metre_30_degrees_is_unbiased_with_predicted_spread() {
    let truth = station_at(Point2::origin(), 1.0, 0.2, 30f64.to_radians());
    monte_carlo(&truth, &[0, 1], &[Sensor::microscan3(Mount::default())], 11);
}

#[test]
fn both_legs_at_two_metres_45_degrees_is_unbiased_with_predicted_spread() {
    let truth = station_at(Point2::origin(), 2.0, -0.3, 45f64.to_radians());
    monte_carlo(&truth, &[0, 1], &[Sensor::microscan3(Mount::default())], 12);
}

/// Regression: at long range with one L and the far leg's front face only, corner points
/// once flipped between a face and the unseen back of a leg, and the fit oscillated 13 mm.
#[test]
fn far_station_turned_60_degrees_fit_does_not_oscillate() {
    let truth = station_at(Point2::origin(), 4.0, 0.0, 60f64.to_radians());
    // The side faces are near their reading limit there: allow some missed scans.
    monte_carlo_rate(
        &truth,
        &[0, 1],
        &[Sensor::microscan3(Mount::default())],
        4060,
        0.85,
    );
}

#[test]
fn one_leg_at_one_metre_45_degrees_is_unbiased_with_predicted_spread() {
    let model = paper_station();
    let truth = marker_at(&model, 0, 1.0, 45f64.to_radians());
    monte_carlo(&truth, &[0], &[Sensor::microscan3(Mount::default())], 13);
}

fn front() -> Sensor {
    Sensor::microscan3(Mount {
        pose: pose(0.4, 0.0, 0.0),
        upside_down: false,
    })
}

fn rear() -> Sensor {
    Sensor::microscan3(Mount {
        pose: pose(-0.4, 0.0, std::f64::consts::PI),
        upside_down: false,
    })
}

#[test]
fn front_and_rear_scanners_fuse_into_one_fit() {
    // The station beside the vehicle: both scanners see it.
    let truth = station_at(Point2::new(0.0, 0.0), 1.6, std::f64::consts::FRAC_PI_2, 0.1);
    let det = detector();
    let edges = scene(&truth, &[0, 1]);
    let noise = Noise::default();
    let ff = features(&det, &edges, &front(), &noise, 21);
    let fr = features(&det, &edges, &rear(), &noise, 22);
    assert!(!ff.markers.is_empty() && !fr.markers.is_empty());
    let both = det.fit(&[&ff, &fr]);
    assert_eq!(both.len(), 1);
    assert_eq!(both[0].scans, vec![0, 1]);
    assert_within(&both[0], &truth, K_SINGLE);
    let alone = det.fit(&[&ff]);
    assert_eq!(alone.len(), 1);
    assert!(both[0].points > alone[0].points);
    // Fusing can only tighten the predicted yaw σ.
    assert!(sigmas(&both[0])[2] < sigmas(&alone[0])[2]);
    monte_carlo(&truth, &[0, 1], &[front(), rear()], 23);
}

#[test]
fn rear_scanner_alone_finds_a_station_behind() {
    let truth = station_at(Point2::new(-0.4, 0.0), 1.2, std::f64::consts::PI, -0.2);
    let det = detector();
    let f = features(
        &det,
        &scene(&truth, &[0, 1]),
        &rear(),
        &Noise::default(),
        31,
    );
    let fits = det.fit(&[&f]);
    assert_eq!(fits.len(), 1, "{:?}", f.counts);
    assert_within(&fits[0], &truth, K_SINGLE);
}

#[test]
fn upside_down_scanner_finds_the_station() {
    let sensor = Sensor::microscan3(Mount {
        pose: pose(0.3, 0.1, 0.5),
        upside_down: true,
    });
    let truth = station_at(Point2::new(0.3, 0.1), 1.4, 0.9, 0.3);
    let det = detector();
    let f = features(
        &det,
        &scene(&truth, &[0, 1]),
        &sensor,
        &Noise::default(),
        41,
    );
    let fits = det.fit(&[&f]);
    assert_eq!(fits.len(), 1, "{:?}", f.counts);
    assert_within(&fits[0], &truth, K_SINGLE);
    // The same scan read as if the scanner were upright gives a mirrored, wrong world:
    // the codes read backwards in a mirrored L do not match the model's corner.
    let upright = Mount {
        upside_down: false,
        ..sensor.mount.clone()
    };
    let scan = render(
        &scene(&truth, &[0, 1]),
        &sensor,
        &Noise::default(),
        &mut rng(41),
    );
    let wrong = det.fit(&[&det.scan_features(&upright, &scan)]);
    assert!(
        wrong
            .iter()
            .all(|w| (w.pose.translation.vector - truth.translation.vector).norm() > 0.1)
    );
}

#[test]
fn reflectivity_scale_and_offset_do_not_change_the_codes() {
    let det = detector();
    let truth = station_at(Point2::origin(), 1.8, 0.1, 40f64.to_radians());
    let edges = scene(&truth, &[0, 1]);
    let sensor = Sensor::microscan3(Mount::default());
    for (scale, offset) in [(1.0, 0.0), (0.5, 0.0), (2.0, 0.0), (1.0, 40.0), (0.5, 40.0)] {
        for bit in [true, false] {
            let noise = Noise {
                refl_scale: scale,
                refl_offset: offset,
                reflector_bit: bit,
                ..Noise::default()
            };
            for seed in 0..3 {
                let f = features(&det, &edges, &sensor, &noise, 50 + seed);
                let fits = det.fit(&[&f]);
                assert_eq!(
                    fits.len(),
                    1,
                    "scale {scale} offset {offset} bit {bit}: {:?}",
                    f.counts
                );
                // Every face that made a marker carries its model face's code.
                let model = paper_station();
                for c in f.faces.iter().filter_map(|c| c.assignment.map(|a| (c, a))) {
                    assert_eq!(c.0.code, model.markers[c.1.marker].faces[c.1.face].code);
                }
                assert!(fits[0].markers.len() + fits[0].extra_faces >= 2);
                assert_within(&fits[0], &truth, K_SINGLE);
            }
        }
    }
}

#[test]
fn tape_range_bias_does_not_split_a_coded_face() {
    // Tape reads 6 mm long (sick_safetyscanners #67): faces 101 and 010 have two tape/paper
    // edges each, and must still come out as one segment and decode.
    let det = detector();
    let sensor = Sensor::microscan3(Mount::default());
    let noise = Noise {
        tape_bias: 0.006,
        ..Noise::default()
    };
    for (i, (range, inc)) in [(0.6, 20.0), (1.0, 45.0), (2.0, 30.0), (3.0, 50.0)]
        .iter()
        .enumerate()
    {
        let truth = station_at(Point2::origin(), *range, 0.0, f64::to_radians(*inc));
        let model = paper_station();
        // One leg at a time, seen so that both of its faces show.
        for m in 0..2 {
            let truth_m = if m == 0 {
                marker_at(&model, 0, *range, f64::to_radians(*inc))
            } else {
                marker_at(&model, 1, *range, f64::to_radians(*inc))
            };
            let f = features(&det, &scene(&truth_m, &[m]), &sensor, &noise, 60 + i as u64);
            let side = model.markers[m].faces[1].code;
            assert!(
                f.faces
                    .iter()
                    .any(|c| c.code == side && c.assignment.is_some()),
                "range {range} inc {inc} marker {m}: side face {side} not read; {:?}",
                f.counts
            );
        }
        let f = features(
            &det,
            &scene(&truth, &[0, 1]),
            &sensor,
            &noise,
            70 + i as u64,
        );
        assert_eq!(det.fit(&[&f]).len(), 1, "range {range}: {:?}", f.counts);
    }
}

#[test]
fn tape_range_correction_removes_the_tape_bias() {
    // Tape reads 6 mm long: uncorrected the station moves by millimetres; with the measured
    // correction it is back within the noise.
    let truth = station_at(Point2::origin(), 1.5, 0.0, 30f64.to_radians());
    let edges = scene(&truth, &[0, 1]);
    let sensor = Sensor::microscan3(Mount::default());
    let noise = Noise {
        tape_bias: 0.006,
        ..Noise::default()
    };
    let params = DetectorParams {
        tape_range_correction_m: 0.006,
        ..DetectorParams::default()
    };
    let corrected = Detector::new(params, 3, vec![paper_station()]).unwrap();
    let plain = detector();
    let (mut e_plain, mut e_corr) = (0.0, 0.0);
    for seed in 0..10 {
        let scan = render(&edges, &sensor, &noise, &mut rng(200 + seed));
        let fc = corrected.fit(&[&corrected.scan_features(&sensor.mount, &scan)]);
        let fp = plain.fit(&[&plain.scan_features(&sensor.mount, &scan)]);
        assert_within(&fc[0], &truth, K_SINGLE);
        e_corr += (fc[0].pose.translation.vector - truth.translation.vector).norm() / 10.0;
        e_plain += (fp[0].pose.translation.vector - truth.translation.vector).norm() / 10.0;
    }
    assert!(
        e_plain > 0.003,
        "the bias should show uncorrected: {e_plain}"
    );
    assert!(e_corr < e_plain / 4.0, "corrected {e_corr} vs {e_plain}");
}

#[test]
fn docked_vehicle_reads_zero_correction_through_the_filter() {
    let det = detector();
    let model = paper_station();
    // Docked: base_link is at the station's dock pose, so the station is at dock⁻¹.
    let truth = model.dock.inverse();
    let sensor = Sensor::microscan3(Mount::default());
    let edges = scene(&truth, &[0, 1]);
    let mut filter = DockFilter::new(model.filter_window);
    let mut last = None;
    let mut r = rng(80);
    for k in 0..8u64 {
        let scan = render(&edges, &sensor, &Noise::default(), &mut r);
        let f = det.scan_features(&sensor.mount, &scan);
        let fits = det.fit(&[&f]);
        assert_eq!(fits.len(), 1);
        let now = std::time::Duration::from_millis(30 * k);
        last = Some((filter.push(fits[0].dock, now), sigmas(&fits[0])));
    }
    assert_eq!(filter.len(), model.filter_window);
    let (d, s) = last.unwrap();
    let c = correction(&d);
    // The dock is 0.55 m from the station origin; single-scan σ bounds the filtered one.
    let pos = K_SINGLE * (s[0].hypot(s[1]) + 0.55 * s[2]);
    assert!(c.dx.abs() < pos && c.dy.abs() < pos, "{c:?}");
    assert!(c.dyaw.abs() < K_SINGLE * s[2], "{c:?}");
}

#[test]
fn clutter_around_the_station_changes_nothing() {
    let det = detector();
    let truth = station_at(Point2::origin(), 1.5, 0.0, 0.4);
    let sensor = Sensor::microscan3(Mount::default());
    for seed in 0..5 {
        let mut r = rng(90 + seed);
        let mut edges = scene(&truth, &[0, 1]);
        let keep = [(Point2::from(truth.translation.vector), 1.4)];
        edges.extend(clutter(&mut r, 25, 5.0, &keep));
        let scan = render(&edges, &sensor, &Noise::default(), &mut r);
        let f = det.scan_features(&sensor.mount, &scan);
        let fits = det.fit(&[&f]);
        assert_eq!(fits.len(), 1, "seed {seed}: {:?}", f.counts);
        assert_within(&fits[0], &truth, K_SINGLE);
    }
}
