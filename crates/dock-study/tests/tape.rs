//! Tape self-calibration on the fake scanner's static scenes, with no correction configured.
//!
//! Tolerances from the noise: at 2 m the station pose's per-scan σ is about 0.25–0.35 mm in x,
//! so the mean of 40 scans after a 20-scan warm-up has a standard error of about 0.05 mm. The
//! estimate itself has a standard error of about 0.2 mm after 20–60 scans here (it reports
//! it; the mixed-code faces are the side faces, seen at 65–80°), and the pose follows an error
//! of the estimate by about 0.9 × (the front faces are all tape). 2.5 of those σ is 0.5 mm, the
//! bound on both the estimate and the pose bias; across seeds 3, 7 and 11 the estimate was off
//! by −0.04 to +0.34 mm and the pose by −0.46 to +0.19 mm.

use dock_study::tape::{TapeCase, run_case};

const SCANS: usize = 60;
const WARMUP: usize = 20;

fn case(tape_bias: f64, grazing: f64, mixed: f64) -> TapeCase {
    TapeCase {
        tape_bias,
        grazing,
        vehicle: (0.05, -2.05, 92.0),
        mixed,
        self_calibration: true,
    }
}

#[test]
fn tape_reading_4_or_8_mm_long_is_found_and_removed() {
    for (bias, mixed) in [(0.004, 0.5), (0.008, 0.5), (0.008, 1.0)] {
        let r = run_case(&case(bias, 0.0, mixed), SCANS, WARMUP, 3).unwrap();
        assert!(r.scans >= 35, "{r:?}");
        let tol = 0.0005;
        assert!(
            r.bias_x.abs() <= tol && r.bias_y.abs() <= tol,
            "tape {bias} m, mixed {mixed}: {r:?}"
        );
        assert!((r.reported - bias).abs() <= 0.0005, "tape {bias} m: {r:?}");
        assert!(r.reported_std.is_some_and(|s| s < 0.0005), "{r:?}");
    }
}

#[test]
fn tape_without_bias_is_left_alone() {
    // Without the self-calibration, then with it: the pose must not move by more than the
    // estimate's noise, and the estimate must not claim a bias.
    let off = TapeCase {
        self_calibration: false,
        ..case(0.0, 0.0, 0.5)
    };
    let base = run_case(&off, SCANS, WARMUP, 3).unwrap();
    let r = run_case(&case(0.0, 0.0, 0.5), SCANS, WARMUP, 3).unwrap();
    assert!((r.bias_x - base.bias_x).abs() <= 0.0002, "{base:?} → {r:?}");
    assert!(r.spread_x <= base.spread_x + 0.0001, "{base:?} → {r:?}");
    assert!(r.reported.abs() <= 0.0005, "{r:?}");
}

#[test]
fn without_self_calibration_the_bias_shows() {
    // The same 8 mm tape with the self-calibration off: the station reads several millimetres
    // long, so the test above cannot pass by accident.
    let off = TapeCase {
        self_calibration: false,
        ..case(0.008, 0.0, 0.5)
    };
    let r = run_case(&off, 25, 5, 7).unwrap();
    assert!(r.bias_x > 0.005, "{r:?}");
    assert_eq!(r.reported, 0.0, "{r:?}");
}
