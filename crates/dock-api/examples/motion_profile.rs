//! The motion bench's scan (`benches/motion.rs`: one scan of `fixtures/scenes/moving-turn.toml`,
//! 2751 beams, 0.25 m/s turning 5°/s) run N times through one stage, for an instruction count
//! that load does not change:
//!
//! ```text
//! cargo build --release -p dock-api --example motion_profile
//! valgrind --tool=callgrind target/release/examples/motion_profile STAGE N
//! ```
//!
//! STAGE is `compensate` (moving the 2751 points to the last beam, with a copy of them),
//! `exact` (the same with the exact motion of every beam, `Twist::integrate` per point: what
//! `compensate` computed before it stepped the motion beam by beam), `copy` (the copy alone),
//! `detect` (features and fit of the scan with a zero twist, with one reused `Workspace` and
//! `ScanFeatures` as the pipeline runs them: the detector without compensation) or `none` (the
//! setup only). Instructions per scan of a stage: (its total − `none`'s) / N.

#[path = "../benches/moving_scan/mod.rs"]
mod moving_scan;

use std::hint::black_box;

use dock_detect::{ScanFeatures, SweepTiming, Twist, Workspace, motion};

fn main() {
    let mut args = std::env::args().skip(1);
    let stage = args.next().unwrap_or_else(|| "none".into());
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100);
    let moving_scan::MovingScan {
        scan,
        timing,
        det,
        mount,
        twist,
        points: pts,
    } = moving_scan::moving_turn();
    let mut work = pts.clone();
    let mut found = 0;
    let (mut ws, mut f) = (Workspace::default(), ScanFeatures::default());
    let still = SweepTiming::last_beam(0, 0.0);
    for _ in 0..n {
        match stage.as_str() {
            "compensate" => {
                work.copy_from_slice(&pts);
                motion::compensate(black_box(&mut work), black_box(&twist), &timing);
            }
            "exact" => {
                work.copy_from_slice(&pts);
                for p in black_box(&mut work).iter_mut() {
                    p.position = twist.integrate(timing.beam_offset(p.beam)) * p.position;
                }
            }
            "copy" => work.copy_from_slice(black_box(&pts)),
            "detect" => {
                let (mount, scan) = (black_box(&mount), black_box(&scan));
                det.scan_features_with(mount, scan, &Twist::ZERO, &still, &mut ws, &mut f);
                found += det.fit_report_with(&[&f], &mut ws).fits.len();
            }
            _ => {}
        }
        black_box(&work);
    }
    println!(
        "{stage} × {n}: {} points, {found} stations found",
        pts.len()
    );
}
