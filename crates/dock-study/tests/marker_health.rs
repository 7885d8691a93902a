//! Marker health against rendered scans: a marker whose tape wears until the detector can no
//! longer read it is reported `degraded` before the first scan that fails to read it, and the
//! clean markers of the false-positive study's scenes are never reported `degraded`.
//!
//! The false-positive run here is the study's quick size; the full 100 000 scans run with
//! `cargo test --release -p dock-study --test marker_health -- --ignored`.

use std::path::Path;

use dock_api::health::MarkerHealthState;
use dock_api::marker_health::{MarkerHealthParams, MarkerHealthTracker};
use dock_study::Setup;
use dock_study::false_positives::{FpSize, SEED, bait_scene};
use fake_scanner::scene::Scene;
use fake_scanner::synth::render;

/// Scans of the wear scene: the tape loses `LOSS` of its return linearly over them.
const WEAR_SCANS: usize = 200;
/// Fraction of the worn marker's tape return lost by the last scan (the detector loses the
/// code at about 46 %).
const LOSS: f64 = 0.8;

/// What the wear run saw: the first scan reported degraded, the first that missed the marker.
#[derive(Debug)]
struct Wear {
    degraded: Option<usize>,
    lost: Option<usize>,
}

fn wear_run(marker: &str) -> Wear {
    let setup = Setup::both_legs().expect("scene loads");
    let dir = setup.scene.config_path.parent().unwrap().to_path_buf();
    let text = std::fs::read_to_string(dir.join("both-legs.toml")).unwrap();
    let text = format!(
        "{text}\n[[wear]]\nstation = \"AS1\"\nmarker = \"{marker}\"\nfrom_scan = 0\n\
         to_scan = {WEAR_SCANS}\nloss = {LOSS}\n"
    );
    let scene = Scene::parse(&text, "both-legs+wear", Path::new(&dir)).expect("wear scene");
    let detector = &setup.detector;
    let mount = setup.mount("front").unwrap();
    let station = 0;
    let model = &detector.stations()[station];
    let worn = model.markers.iter().position(|m| m.name == marker).unwrap();
    let params = MarkerHealthParams::of(detector.params());
    let mut tracker = MarkerHealthTracker::new(detector.stations(), params);
    let mut out = Wear {
        degraded: None,
        lost: None,
    };
    for (k, frame) in render(&scene, scene.seed, WEAR_SCANS).enumerate() {
        let features = dock_study::frame_features(detector, &mount, &frame, k).unwrap();
        let read = features
            .markers
            .iter()
            .any(|m| m.station == station && m.marker == worn);
        if !read && out.lost.is_none() {
            out.lost = Some(k);
        }
        for fit in detector.fit(&[&features]) {
            if fit.station != station {
                continue;
            }
            let h = tracker.detected(station, &features, |m| fit.markers.contains(&m));
            if k < 10 {
                assert_ne!(h.state, MarkerHealthState::Degraded, "scan {k}: {h:?}");
            }
            if h.state == MarkerHealthState::Degraded && out.degraded.is_none() {
                assert_eq!(h.marker, Some(worn), "scan {k}: {h:?}");
                out.degraded = Some(k);
            }
        }
    }
    out
}

#[test]
fn a_wearing_marker_is_degraded_before_its_code_fails() {
    for marker in ["left", "right"] {
        let w = wear_run(marker);
        let lost = w.lost.expect("the wear makes the code unreadable");
        let degraded = w.degraded.expect("reported degraded");
        let loss_at = |k: usize| LOSS * k as f64 / WEAR_SCANS as f64;
        eprintln!(
            "{marker}: degraded from scan {degraded} ({:.0} % less return), lost at scan {lost} ({:.0} %)",
            100.0 * loss_at(degraded),
            100.0 * loss_at(lost)
        );
        assert!(degraded < lost, "{marker}: {w:?}");
    }
}

/// Runs `size` of the false-positive study's scenes through a marker tracker per scene (fed
/// every fit of the real station); returns (scans, fits of the real station, degraded reports).
fn false_positive_scenes(size: &FpSize) -> (usize, usize, usize) {
    let setup = Setup::both_legs().expect("scene loads");
    let detector = &setup.detector;
    let mount = setup.mount("front").unwrap();
    let params = MarkerHealthParams::of(detector.params());
    let per_scene = dock_study::par::map(size.scenes, dock_study::par::threads(), |i| {
        let index = size.first + i;
        let bs = bait_scene(&setup, index).expect("scene");
        let mut tracker = MarkerHealthTracker::new(detector.stations(), params);
        let seed = dock_study::mix_seed(SEED ^ 0x5eed, index as u64);
        let (mut scans, mut fits, mut degraded) = (0, 0, 0);
        for (k, frame) in render(&bs.scene, seed, size.scans_per_scene).enumerate() {
            scans += 1;
            let features = dock_study::frame_features(detector, &mount, &frame, k).unwrap();
            for fit in detector.fit(&[&features]) {
                let h = tracker.detected(fit.station, &features, |m| fit.markers.contains(&m));
                if bs.truth.is_some() {
                    fits += 1;
                    if h.state == MarkerHealthState::Degraded {
                        degraded += 1;
                        eprintln!("scene {index} scan {k}: {h:?}");
                    }
                }
            }
        }
        (scans, fits, degraded)
    });
    per_scene
        .into_iter()
        .fold((0, 0, 0), |a, b| (a.0 + b.0, a.1 + b.1, a.2 + b.2))
}

#[test]
fn clean_markers_are_not_degraded_in_the_quick_false_positive_scenes() {
    let (scans, fits, degraded) = false_positive_scenes(&FpSize::quick());
    eprintln!("{scans} scans, {fits} fits of the real station, {degraded} degraded");
    assert!(fits > 0);
    assert_eq!(degraded, 0);
}

#[test]
#[ignore = "100 000 scans: run in release"]
fn clean_markers_are_never_degraded_in_the_false_positive_study() {
    let size = FpSize::full();
    let (scans, fits, degraded) = false_positive_scenes(&size);
    eprintln!("{scans} scans, {fits} fits of the real station, {degraded} degraded");
    assert_eq!(scans, size.scenes * size.scans_per_scene);
    assert_eq!(degraded, 0);
}
