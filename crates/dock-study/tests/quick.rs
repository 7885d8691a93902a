//! The studies at their `--quick` size, so they cannot rot: the detector must stay near the
//! Cramér-Rao bound and detect in easy cells, and clutter must yield no station.

use dock_study::Setup;
use dock_study::accuracy::{self, Effects, Size};

/// σ may exceed √CRB by this factor at most. With 30 scans per cell the sample σ itself
/// scatters by about ±13 % (1σ), and a detector that ignores the incidence weighting or the
/// extra faces lands at 1.5–5×; 3 separates the two with a wide margin.
const MAX_SIGMA_OVER_CRB: f64 = 3.0;

/// Smallest detection rate in the quick cells (all within 2 m and 30–45° incidence, where
/// both faces of a leg show at least 25 beams; the full study detects ≥ 0.99 there).
const MIN_DETECTION_RATE: f64 = 0.9;

#[test]
fn quick_accuracy_study_is_near_the_bound_and_detects_easy_cells() {
    let setup = Setup::both_legs().expect("the both-legs scene loads");
    let size = Size::quick();
    let results = accuracy::run(&setup, &size, dock_study::par::threads()).expect("study runs");
    assert_eq!(results.len(), size.cells().len());
    for r in &results {
        let c = &r.cell;
        assert_eq!(r.scans, size.blocks * size.scans);
        assert!(
            r.detection_rate() >= MIN_DETECTION_RATE,
            "{c:?}: detection rate {}",
            r.detection_rate()
        );
        assert_eq!(r.identity_errors, 0, "{c:?}: identity errors");
        assert_eq!(r.gross, 0, "{c:?}: gross errors");
        if c.effects == Effects::Clean {
            for (axis, ratio) in ["x", "y", "yaw"].iter().zip(r.ratio()) {
                let ratio = ratio.unwrap_or_else(|| panic!("{c:?}: no σ/CRB for {axis}"));
                assert!(
                    ratio < MAX_SIGMA_OVER_CRB && ratio > 1.0 / MAX_SIGMA_OVER_CRB,
                    "{c:?}: σ/√CRB of {axis} = {ratio:.2}"
                );
            }
            // Without tape bias the estimate is unbiased within a few σ of the mean.
            let n = (r.detected - r.gross) as f64;
            for a in 0..3 {
                let (bias, sigma) = (r.bias[a].unwrap(), r.sigma[a].unwrap());
                assert!(
                    bias.abs() < 5.0 * sigma / n.sqrt() + 0.5 * sigma,
                    "{c:?}: axis {a} bias {bias:e} against σ {sigma:e}"
                );
            }
        }
    }
    let md = accuracy::markdown(&results, &size);
    assert!(md.contains("| both | clean | 1 | 30 |"));
}

#[test]
fn quick_false_positive_study_finds_no_false_marker_or_station() {
    use dock_study::false_positives::{self, Bait, FpSize};
    let setup = Setup::both_legs().expect("the both-legs scene loads");
    let size = FpSize::quick();
    let r = false_positives::run(&setup, &size, dock_study::par::threads()).expect("study runs");
    assert_eq!(
        r.scans,
        (size.scenes + size.moving_scenes) * size.scans_per_scene
    );
    assert_eq!(r.moving_scans, size.moving_scenes * size.scans_per_scene);
    // The bait is really there and really read: coded faces are found in the scans.
    for (k, b) in Bait::ALL.iter().enumerate() {
        assert!(r.placed[k] > 0, "no {b:?} placed");
    }
    assert!(
        r.coded_faces > r.scans,
        "bait shows too few coded faces: {}",
        r.coded_faces
    );
    assert_eq!(r.false_markers, 0, "{:#?}", r.offences);
    assert_eq!(r.false_stations, 0, "{:#?}", r.offences);
    assert_eq!(r.false_filtered, 0, "{:#?}", r.offences);
    // The tape self-calibration runs as in the daemon and never takes bait for tape to measure.
    assert_eq!(r.tape_faces_clutter, 0, "{:#?}", r.offences);
    assert_eq!(r.tape_applied_clutter, 0, "{:#?}", r.offences);
    // Half the scenes hold the station where the accuracy study detects it; bait placed at
    // random often hides a leg (the full study finds it in about 60 % of such scans), so this
    // only checks that bait does not hide it wholesale.
    assert!(r.station_scans > 0);
    assert!(
        r.station_found * 10 >= r.station_scans * 4,
        "station found in {} of {} scans",
        r.station_found,
        r.station_scans
    );
}

/// Scenes of the full false-positive study (seed `SEED`) whose scans once gave false markers:
/// 1444–3865 a tape-covered leg-sized box read 7/5 or 7/2 from an oblique face whose bits
/// straddled the threshold, 4004 an L with a 5 cm corner gap whose oblique face read
/// 170/32/105. `min_bit_contrast` removes them; with it off they must come back, or this test
/// no longer tests anything.
const ONCE_FALSE: [usize; 10] = [1444, 1726, 2001, 2577, 3148, 3267, 3355, 3675, 3865, 4004];

#[test]
fn the_scenes_that_once_made_false_markers_make_none() {
    use dock_study::false_positives::{FpSize, run_scene};
    let size = FpSize::full();
    let count = |setup: &Setup| {
        let mut found = (0, 0, 0, 0);
        for &i in &ONCE_FALSE {
            let r = run_scene(setup, i, &size, false).expect("scene runs");
            found.0 += r.false_markers;
            found.1 += r.false_stations;
            found.2 += r.true_markers;
            found.3 += r.false_filtered;
        }
        found
    };
    let shipped = Setup::both_legs().expect("the both-legs scene loads");
    let (markers, stations, true_markers, filtered) = count(&shipped);
    assert_eq!((markers, stations, filtered), (0, 0, 0));
    let mut off = Setup::both_legs().expect("the both-legs scene loads");
    let params = dock_detect::DetectorParams {
        min_bit_contrast: 0.0,
        ..off.detector.params().clone()
    };
    off.detector = dock_detect::Detector::new(
        params,
        off.detector.bits(),
        off.detector.stations().to_vec(),
    )
    .expect("valid");
    // The pipeline builds its detector from the configuration.
    off.config.detector.min_bit_contrast = 0.0;
    let (markers_off, stations_off, true_off, filtered_off) = count(&off);
    assert!(
        markers_off >= ONCE_FALSE.len() && stations_off > 0,
        "without the contrast check: {markers_off} false markers, {stations_off} stations"
    );
    // Those false stations are single scans: the daemon's filter holds every one back.
    assert_eq!(
        filtered_off, 0,
        "false dock_filtered without the contrast check"
    );
    // The check costs the real station (in the even scenes) next to nothing.
    assert!(
        true_markers * 100 >= true_off * 99,
        "{true_markers} against {true_off}"
    );
}
