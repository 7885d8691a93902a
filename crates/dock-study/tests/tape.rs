//! Tape self-calibration on the fake scanner's static scenes, with no correction configured.
//!
//! Tolerances from the noise. The estimate reports its own standard error σ_b (the face
//! samples' predicted errors, scaled up by their scatter; on these scenes it matches the
//! scatter of the estimate over seeds: 0.17 mm at 2.05 m after 60 scans, 0.3–0.5 mm at 3.5 m),
//! so it must lie within 3 σ_b of the truth. The pose follows an error of the estimate by about
//! 0.94 × (the front faces, all tape, are seen at ≤ 25°), and over the measured scans 20–60
//! the estimate in use has on average 1.3 × the error of the last one (√(60 / 35)); the mean
//! of n per-scan pose errors of spread σ_x adds σ_x / √n. Three of those σ bound the pose
//! bias. The ≤ 0.3 mm tape-bias target is tighter than this at 2 m and beyond: see
//! `docs/accuracy.md` ("Tape range bias, self-calibrated") for what the faces can give.

use dock_study::tape::{TapeCase, TapeResult, run_case};

const SCANS: usize = 60;
const WARMUP: usize = 20;

fn case(tape_bias: f64, vehicle: (f64, f64, f64), mixed: f64) -> TapeCase {
    TapeCase {
        tape_bias,
        grazing: 0.0,
        vehicle,
        mixed,
        self_calibration: true,
    }
}

const AT_2M: (f64, f64, f64) = (0.05, -2.05, 92.0);

/// The pose-bias bound for a run, from its reported error and its per-scan spread.
fn pose_tolerance(r: &TapeResult) -> f64 {
    let est = r.reported_std.unwrap_or(f64::INFINITY);
    3.0 * (0.94 * 1.3 * est + r.spread_x / (r.scans.max(1) as f64).sqrt())
}

fn check_found_and_removed(c: &TapeCase, seed: u64, min_scans: usize) {
    let r = run_case(c, SCANS, WARMUP, seed).unwrap();
    assert!(r.scans >= min_scans, "{c:?} seed {seed}: {r:?}");
    let std = r.reported_std.expect("an estimate with its error");
    assert!(
        (r.reported - c.tape_bias).abs() <= 3.0 * std,
        "{c:?} seed {seed}: reported {r:?}"
    );
    let tol = pose_tolerance(&r);
    assert!(
        r.bias_x.abs() <= tol && r.bias_y.abs() <= tol,
        "{c:?} seed {seed}: pose bias beyond {tol}: {r:?}"
    );
}

#[test]
fn tape_reading_4_or_8_mm_long_is_found_and_removed_at_2_m() {
    for (bias, mixed) in [(0.004, 0.5), (0.008, 0.5), (0.008, 1.0)] {
        for seed in [3, 7] {
            let c = case(bias, AT_2M, mixed);
            check_found_and_removed(&c, seed, 35);
            // The ≤ 0.3 mm bound on the reported value holds here with room (σ_b ≈ 0.17 mm).
            let r = run_case(&c, SCANS, WARMUP, seed).unwrap();
            assert!((r.reported - bias).abs() <= 0.0005, "{c:?}: {r:?}");
        }
    }
}

#[test]
fn at_3_5_m_and_obliquely_the_bias_is_found_and_removed() {
    // 3.5 m: only the left leg's side face (77°) shows the bias, 2–3 beams per sub-face;
    // 2.5 and 3.5 m at 25° off axis: its face at 53° and 60°.
    for vehicle in [(0.3, -3.5, 85.0), (1.2, -2.2, 115.0), (1.48, -3.17, 115.0)] {
        check_found_and_removed(&case(0.008, vehicle, 0.5), 3, 25);
    }
}

#[test]
fn tape_without_bias_is_left_alone() {
    // Without the self-calibration, then with it. The estimate is applied only when 3 σ_b and
    // 0.5 mm from zero, but it is tested on every scan while it settles, so a run may apply a
    // noisy early estimate for a few scans (seed 7 at 2.05 m does). The pose bias must stay
    // within the mean's noise (3 σ_x / √n, about 0.13 mm) of the uncalibrated run's, and the
    // spread within the estimate's noise after 20 scans (0.94 · 0.3 mm added in quadrature).
    for (vehicle, seed) in [(AT_2M, 3), (AT_2M, 7), ((-0.05, -1.3, 90.0), 3)] {
        let on = case(0.0, vehicle, 0.5);
        let off = TapeCase {
            self_calibration: false,
            ..on
        };
        let base = run_case(&off, SCANS, WARMUP, seed).unwrap();
        let r = run_case(&on, SCANS, WARMUP, seed).unwrap();
        let mean_tol = 3.0 * base.spread_x / (base.scans.max(1) as f64).sqrt();
        assert!(
            (r.bias_x - base.bias_x).abs() <= mean_tol,
            "{base:?} → {r:?}"
        );
        assert!(
            (r.bias_y - base.bias_y).abs() <= mean_tol,
            "{base:?} → {r:?}"
        );
        assert!(
            r.spread_x <= base.spread_x.hypot(0.94 * 0.0003),
            "{base:?} → {r:?}"
        );
        assert_eq!(r.reported, 0.0, "{r:?}");
    }
}

#[test]
fn without_self_calibration_the_bias_shows() {
    // The same 8 mm tape with the self-calibration off: the station reads several millimetres
    // long, so the tests above cannot pass by accident.
    let off = TapeCase {
        self_calibration: false,
        ..case(0.008, AT_2M, 0.5)
    };
    let r = run_case(&off, 25, 5, 7).unwrap();
    assert!(r.bias_x > 0.005, "{r:?}");
    assert_eq!(r.reported, 0.0, "{r:?}");
}
