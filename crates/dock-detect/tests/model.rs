//! The detector refuses station models it could not work with, naming what is wrong, and
//! never panics on any scan.

mod support;

use dock_detect::{Beam, Detector, DetectorParams, ModelError, Mount, Scan, StationModel};
use nalgebra::Point2;
use proptest::prelude::*;
use support::*;

fn new(stations: Vec<StationModel>) -> Result<Detector, ModelError> {
    Detector::new(DetectorParams::default(), 3, stations)
}

#[test]
fn the_paper_station_is_valid() {
    let d = new(vec![paper_station()]).unwrap();
    assert_eq!(d.bits(), 3);
    assert_eq!(d.stations().len(), 1);
}

#[test]
fn zero_length_face_is_refused() {
    let mut s = paper_station();
    s.markers[0].faces[1].to = s.markers[0].faces[1].from;
    assert!(matches!(
        new(vec![s]),
        Err(ModelError::FaceLength { face: 1, .. })
    ));
}

#[test]
fn code_wider_than_bits_is_refused() {
    let mut s = paper_station();
    s.markers[1].faces[1].code = 8;
    let e = new(vec![s]).unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::CodeTooWide {
                code: 8,
                bits: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("right"));
}

#[test]
fn bits_out_of_range_are_refused() {
    assert!(matches!(
        Detector::new(DetectorParams::default(), 0, vec![paper_station()]),
        Err(ModelError::Bits { bits: 0, .. })
    ));
    assert!(matches!(
        Detector::new(DetectorParams::default(), 17, vec![paper_station()]),
        Err(ModelError::Bits { bits: 17, .. })
    ));
}

#[test]
fn duplicate_code_arrangement_is_refused() {
    // Right leg carrying 7/5 like the left: the detector could not tell the legs apart.
    let mut s = paper_station();
    s.markers[1].faces[1].code = 5;
    assert!(matches!(
        new(vec![s]),
        Err(ModelError::DuplicateArrangement { .. })
    ));
    // The same with a code that is the other's reading backwards (1 = 001, 4 = 100).
    let mut s = paper_station();
    s.markers[0].faces[1].code = 1;
    s.markers[1].faces[1].code = 4;
    assert!(matches!(
        new(vec![s]),
        Err(ModelError::DuplicateArrangement { .. })
    ));
    // Two stations with the same markers are just as ambiguous.
    let mut t = paper_station();
    t.name = "AS2".into();
    assert!(matches!(
        new(vec![paper_station(), t]),
        Err(ModelError::DuplicateArrangement { .. })
    ));
}

#[test]
fn names_must_be_unique_and_present() {
    let mut s = paper_station();
    s.markers[1].name = "left".into();
    assert!(matches!(new(vec![s]), Err(ModelError::Name { .. })));
    let mut s = paper_station();
    s.name.clear();
    assert!(matches!(new(vec![s]), Err(ModelError::Name { .. })));
}

#[test]
fn parallel_or_single_faces_give_no_full_pose_and_are_refused() {
    let mut s = paper_station();
    s.markers[0].faces[1].from = Point2::new(-0.75, 0.1);
    s.markers[0].faces[1].to = Point2::new(-0.54, 0.1);
    assert!(matches!(new(vec![s]), Err(ModelError::Degenerate { .. })));
    let mut s = paper_station();
    s.markers[0].faces.truncate(1);
    assert!(matches!(
        new(vec![s]),
        Err(ModelError::Degenerate { faces: 1, .. })
    ));
}

#[test]
fn non_finite_numbers_and_empty_stations_are_refused() {
    let mut s = paper_station();
    s.markers[0].centre.x = f64::NAN;
    assert!(matches!(new(vec![s]), Err(ModelError::NotFinite { .. })));
    let mut s = paper_station();
    s.markers.clear();
    assert!(matches!(new(vec![s]), Err(ModelError::NoMarkers { .. })));
    let mut s = paper_station();
    s.filter_window = 0;
    assert!(matches!(new(vec![s]), Err(ModelError::FilterWindow { .. })));
}

#[test]
fn bad_parameters_are_refused_by_name() {
    let p = DetectorParams {
        max_rms_m: f64::NAN,
        ..DetectorParams::default()
    };
    assert!(matches!(
        Detector::new(p, 3, vec![paper_station()]),
        Err(ModelError::Param {
            name: "max_rms_m",
            ..
        })
    ));
}

fn arb_beam() -> impl Strategy<Value = Beam> {
    (
        prop_oneof![
            4 => 0.0f64..10.0,
            1 => Just(f64::NAN),
            1 => Just(f64::INFINITY),
            1 => -5.0f64..0.0,
            1 => Just(1e300),
        ],
        any::<u8>(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(
            |(range, reflectivity, valid, infinite, glare, reflector)| Beam {
                range,
                reflectivity,
                valid: valid || range > 1.0,
                infinite: infinite && range < 0.5,
                glare: glare && range < 0.2,
                reflector,
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// Arbitrary scans never panic, whatever their geometry.
    #[test]
    fn arbitrary_scans_never_panic(
        beams in prop::collection::vec(arb_beam(), 0..3000),
        start in prop_oneof![-4.0f64..4.0, Just(f64::NAN)],
        res in prop_oneof![-0.01f64..0.01, Just(0.0), Just(f64::INFINITY)],
        yaw in -4.0f64..4.0,
        upside_down in any::<bool>(),
    ) {
        let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap();
        let mount = Mount { pose: pose(0.3, -0.2, yaw), upside_down };
        let scan = Scan { start_angle: start, resolution: res, beams };
        let f = det.scan_features(&mount, &scan);
        prop_assert_eq!(f.counts.beams, scan.beams.len());
        let _ = det.fit(&[&f, &f]);
    }

    /// Arbitrary station models are accepted or refused, never a panic.
    #[test]
    fn arbitrary_models_never_panic(
        bits in 0u32..20,
        faces in prop::collection::vec(
            (0u32..70_000, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0),
            0..5,
        ),
        window in 0usize..8,
    ) {
        let mut s = paper_station();
        s.filter_window = window;
        s.markers[0].faces = faces
            .iter()
            .map(|&(code, a, b, c, d)| dock_detect::FaceModel {
                code,
                from: Point2::new(a, b),
                to: Point2::new(c, d),
            })
            .collect();
        if let Ok(det) = Detector::new(DetectorParams::default(), bits, vec![s]) {
            let sensor = Sensor::microscan3(Mount::default());
            let truth = station_at(Point2::origin(), 1.5, 0.0, 0.3);
            let mut edges = station_edges(&paper_station(), &truth, &[0, 1], 3);
            edges.extend(room(8.0));
            let scan = render(&edges, &sensor, &Noise::default(), &mut rng(1));
            let _ = det.fit(&[&det.scan_features(&sensor.mount, &scan)]);
        }
    }

    /// Random noise around a real station still never panics, and any station found is
    /// near the truth (a wrong pose would be worse than none).
    #[test]
    fn corrupted_station_scans_never_panic_or_mislead(
        seed in any::<u64>(),
        flips in prop::collection::vec((0usize..2751, 0.0f64..8.0, any::<u8>()), 0..300),
    ) {
        let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).unwrap();
        let truth = station_at(Point2::origin(), 1.5, 0.0, 0.3);
        let mut edges = station_edges(&paper_station(), &truth, &[0, 1], 3);
        edges.extend(room(8.0));
        let sensor = Sensor::microscan3(Mount::default());
        let mut scan = render(&edges, &sensor, &Noise::default(), &mut rng(seed));
        for (i, r, refl) in flips {
            scan.beams[i].range = r;
            scan.beams[i].reflectivity = refl;
        }
        let f = det.scan_features(&sensor.mount, &scan);
        for fit in det.fit(&[&f]) {
            prop_assert!((fit.pose.translation.vector - truth.translation.vector).norm() < 0.05);
        }
    }
}
