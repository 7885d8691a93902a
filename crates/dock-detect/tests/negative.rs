//! Scenes that must give no station — and must not panic.

mod support;

use dock_detect::{
    Beam, Detector, DetectorParams, FitRejection, Mount, Scan, ScanFeatures, Segment,
};
use nalgebra::{Point2, Rotation2, Vector2};
use support::*;

fn detector() -> Detector {
    Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap()
}

fn run(edges: Vec<Edge>, seed: u64) -> (Detector, ScanFeatures) {
    let det = detector();
    let mut all = edges;
    all.extend(room(8.0));
    let sensor = Sensor::microscan3(Mount::default());
    let scan = render(&all, &sensor, &Noise::default(), &mut rng(seed));
    let f = det.scan_features(&sensor.mount, &scan);
    (det, f)
}

fn coded(a: Point2<f64>, b: Point2<f64>, code: u32) -> Edge {
    Edge {
        a,
        b,
        pattern: Pattern::Coded { code, bits: 3 },
    }
}

fn plain(a: Point2<f64>, b: Point2<f64>) -> Edge {
    Edge {
        a,
        b,
        pattern: Pattern::Plain(Material::Paper),
    }
}

/// A solid wedge: face A from `corner − la·u` to `corner`, face B from `corner` to
/// `corner + lb·v` (v = u turned by `angle`), closed by a plain edge.
fn wedge(
    corner: Point2<f64>,
    u_angle: f64,
    angle: f64,
    la: f64,
    lb: f64,
    ca: u32,
    cb: u32,
) -> Vec<Edge> {
    let u = Vector2::new(u_angle.cos(), u_angle.sin());
    let v = Rotation2::new(angle) * u;
    let a0 = corner - u * la;
    let b1 = corner + v * lb;
    vec![coded(a0, corner, ca), coded(corner, b1, cb), plain(b1, a0)]
}

/// The left leg's L at 1.2 m, face A seen at 45° (as `marker_at` places it), with its
/// corner angle, lengths and codes replaced.
fn l_variant(angle_deg: f64, len: f64, ca: u32, cb: u32) -> Vec<Edge> {
    // Station yaw for the left marker at 45° incidence: −135°; face A runs along station +x.
    let yaw = (-135f64).to_radians();
    wedge(
        Point2::new(1.2, 0.0),
        yaw,
        angle_deg.to_radians(),
        len,
        len,
        ca,
        cb,
    )
}

fn assert_no_station(det: &Detector, f: &ScanFeatures) {
    assert!(
        det.fit(&[f]).is_empty(),
        "unexpected station; {:?}",
        f.counts
    );
}

#[test]
fn the_reference_l_is_found_so_the_variants_below_test_something() {
    // Same builder, right angle, right codes and length: a marker.
    let (det, f) = run(l_variant(90.0, 0.21, 7, 5), 1);
    assert_eq!(f.markers.len(), 1, "{:?}", f.counts);
    assert_eq!(det.fit(&[&f]).len(), 1);
}

#[test]
fn lone_coded_strips_make_no_marker() {
    let mut edges = Vec::new();
    for (i, code) in [7u32, 5, 2, 7].iter().enumerate() {
        let a = Point2::new(1.0 + 0.4 * i as f64, -1.0 + 0.6 * i as f64);
        edges.push(coded(a, a + Vector2::new(0.15, 0.15), *code));
    }
    let (det, f) = run(edges, 2);
    assert!(
        f.faces.len() >= 3,
        "strips should read as coded faces: {:?}",
        f.counts
    );
    assert!(f.markers.is_empty());
    assert_eq!(f.counts.unpaired, f.faces.len());
    assert_no_station(&det, &f);
}

#[test]
fn an_l_with_a_wrong_code_is_dropped_and_counted() {
    // 3 = 011 (and 110 backwards) is no model code.
    let (det, f) = run(l_variant(90.0, 0.21, 7, 3), 3);
    assert!(f.markers.is_empty());
    assert!(f.counts.unknown_code >= 1, "{:?}", f.counts);
    assert_no_station(&det, &f);
}

#[test]
fn an_l_at_120_degrees_is_no_marker() {
    let (det, f) = run(l_variant(120.0, 0.21, 7, 5), 4);
    assert!(f.markers.is_empty(), "{:?}", f.markers);
    assert_no_station(&det, &f);
}

#[test]
fn an_l_with_a_wrong_face_length_is_no_marker() {
    let (det, f) = run(l_variant(90.0, 0.30, 7, 5), 5);
    assert!(f.faces.is_empty());
    assert!(f.counts.length_mismatch >= 2, "{:?}", f.counts);
    assert_no_station(&det, &f);
}

#[test]
fn a_corner_with_a_gap_is_no_marker() {
    // Two thin plates on the L's lines, each 0.21 m, ending 5 cm short of the corner.
    let yaw = (-135f64).to_radians();
    let u = Vector2::new(yaw.cos(), yaw.sin());
    let v = Rotation2::new(std::f64::consts::FRAC_PI_2) * u;
    let c = Point2::new(1.2, 0.0);
    let gap = 0.05;
    let edges = vec![
        coded(c - u * (gap + 0.21), c - u * gap, 7),
        coded(c + v * gap, c + v * (gap + 0.21), 5),
    ];
    let (det, f) = run(edges, 6);
    assert_eq!(f.faces.len(), 2, "both plates read: {:?}", f.counts);
    assert!(f.markers.is_empty());
    assert_no_station(&det, &f);
}

#[test]
fn clutter_alone_gives_no_station() {
    for seed in 0..10 {
        let mut r = rng(100 + seed);
        let edges = clutter(&mut r, 40, 6.0, &[]);
        let (det, f) = run(edges, 100 + seed);
        assert_no_station(&det, &f);
    }
}

/// Regression (dock-study false positives): a leg-sized box covered in tape (7 on every side)
/// seen obliquely read 7/5 or 7/2 from bits decided at the threshold and made a marker.
#[test]
fn an_all_tape_box_is_no_marker() {
    let det = detector();
    let sensor = Sensor::microscan3(Mount::default());
    let mut found = 0;
    for seed in 0..40u64 {
        let mut r = rng(300 + seed);
        let range = 0.8 + 0.1 * (seed % 25) as f64;
        let bearing = -1.0 + 0.05 * seed as f64;
        let yaw = 0.4 * seed as f64;
        let c = Point2::new(range * bearing.cos(), range * bearing.sin());
        let mut edges = plain_box(c, 0.21, 0.21, yaw, Material::Tape);
        edges.extend(room(8.0));
        let scan = render(&edges, &sensor, &Noise::default(), &mut r);
        let f = det.scan_features(&sensor.mount, &scan);
        found += f.markers.len() + det.fit(&[&f]).len();
    }
    assert_eq!(found, 0);
}

#[test]
fn legs_at_the_wrong_spacing_are_rejected_as_inconsistent() {
    let model = paper_station();
    let truth = station_at(Point2::origin(), 1.5, 0.0, 0.0);
    let mut edges = station_edges(&model, &truth, &[0], 3);
    // The right leg 0.25 m further out than the model says.
    let moved = truth * pose(0.25, 0.0, 0.0);
    edges.extend(station_edges(&model, &moved, &[1], 3));
    let (det, f) = run(edges, 7);
    assert_eq!(f.markers.len(), 2, "{:?}", f.counts);
    let report = det.fit_report(&[&f]);
    assert!(report.fits.is_empty());
    assert!(matches!(
        report.rejected[0].1,
        FitRejection::Inconsistent { .. }
    ));
}

fn beam(range: f64, valid: bool) -> Beam {
    Beam {
        range,
        reflectivity: 100,
        valid,
        infinite: false,
        glare: false,
        reflector: false,
    }
}

#[test]
fn a_marker_seen_with_one_face_only_is_rejected_as_degenerate() {
    // One straight face leaves the position along it free: the fit must refuse, not guess.
    let model = paper_station();
    let truth = marker_at(&model, 0, 1.0, 45f64.to_radians());
    let (det, mut f) = run(station_edges(&model, &truth, &[0], 3), 9);
    assert_eq!(f.markers.len(), 1);
    assert_eq!(det.fit(&[&f]).len(), 1, "the unmodified scan fits");
    // Keep the marker but only its first face (as if the other had given no points).
    f.markers[0].faces.truncate(1);
    let report = det.fit_report(&[&f]);
    assert!(report.fits.is_empty());
    assert!(
        matches!(report.rejected[0].1, FitRejection::Degenerate { .. }),
        "{:?}",
        report.rejected
    );
}

#[test]
fn empty_and_all_invalid_scans_give_nothing() {
    let det = detector();
    let empty = Scan {
        start_angle: 0.0,
        resolution: 0.001,
        beams: vec![],
    };
    let f = det.scan_features(&Mount::default(), &empty);
    assert!(f.points.is_empty() && f.segments.is_empty() && f.markers.is_empty());
    assert!(det.fit(&[&f]).is_empty());
    assert!(det.fit(&[]).is_empty());
    let invalid = Scan {
        start_angle: (-137.5f64).to_radians(),
        resolution: 0.1f64.to_radians(),
        beams: vec![beam(1.0, false); 2751],
    };
    let f = det.scan_features(&Mount::default(), &invalid);
    assert_eq!(f.counts.beams_status, 2751);
    assert!(f.points.is_empty());
    assert!(det.fit(&[&f]).is_empty());
    // Non-finite geometry: NaN resolution.
    let nan = Scan {
        start_angle: f64::NAN,
        resolution: f64::NAN,
        beams: vec![beam(1.0, true); 100],
    };
    let f = det.scan_features(&Mount::default(), &nan);
    assert!(f.points.is_empty());
}

#[test]
fn one_point_and_collinear_scans_give_no_station() {
    let det = detector();
    let mut beams = vec![beam(0.0, false); 2751];
    beams[1375] = beam(1.0, true);
    let scan = Scan {
        start_angle: (-137.5f64).to_radians(),
        resolution: 0.1f64.to_radians(),
        beams,
    };
    let f = det.scan_features(&Mount::default(), &scan);
    assert_eq!(f.points.len(), 1);
    assert!(f.segments.is_empty());
    // The walls of the room only: long straight segments, nothing of a face length.
    let (det2, f2) = run(vec![], 8);
    assert!(f2.segments.iter().any(|s: &Segment| s.length > 5.0));
    assert!(f2.faces.is_empty());
    assert!(det2.fit(&[&f2]).is_empty());
    let _ = det;
}
