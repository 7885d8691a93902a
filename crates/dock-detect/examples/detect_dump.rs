//! The detect bench's scene (`benches/detect.rs`, as `detect_profile` runs it) detected once at
//! rest and once moving (0.3 m/s ahead, 0.05 m/s sideways, 0.2 rad/s, beams 10 µs apart), with
//! the features and the fit report printed in full (`{:?}` prints every `f64` so that it reads
//! back to the same bits). Two builds give the same bits when their outputs are the same file:
//!
//! ```text
//! cargo run --release -p dock-detect --example detect_dump > a.txt
//! ```

#[path = "../tests/support/mod.rs"]
mod support;

use dock_detect::{ScanFeatures, SweepTiming, Twist, Workspace};
use support::*;

fn main() {
    let (det, sensor, scan, _) = bench_scene();
    let (mut ws, mut f) = (Workspace::default(), ScanFeatures::default());
    let moving = Twist {
        vx: 0.3,
        vy: 0.05,
        wz: 0.2,
    };
    for (twist, timing) in [
        (Twist::ZERO, SweepTiming::last_beam(0, 0.0)),
        (moving, SweepTiming::last_beam(scan.beams.len(), 1e-5)),
    ] {
        det.scan_features_with(&sensor.mount, &scan, &twist, &timing, &mut ws, &mut f);
        println!("{f:?}");
        println!("{:?}", det.fit_report_with(&[&f], &mut ws));
    }
}
