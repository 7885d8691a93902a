//! The tape-bias samples of single faces, against the truth: per view and face code the mean
//! error of a face's sample, its scatter against its predicted error, and the points it used.
//! Looks for systematic errors of `dock_detect::tape::face_sample` (docs/accuracy.md, "Tape
//! range bias, self-calibrated").
//!
//! ```sh
//! cargo run --release -p dock-study --example tape_faces
//! ```

use dock_detect::tape::face_sample;
use dock_study::{Setup, frame_features};
use fake_scanner::scene::Vehicle;
use fake_scanner::synth::render;

/// Scans per seed.
const SCANS: usize = 60;

fn main() -> anyhow::Result<()> {
    let views = [
        ("1.3 m head-on", (-0.05, -1.3, 90.0)),
        ("2.05 m, turned 2°", (0.05, -2.05, 92.0)),
        ("3.5 m, 5° off axis", (0.3, -3.5, 85.0)),
        ("2.05 m, 4 mm to the side", (0.054, -2.05, 92.0)),
        ("2.05 m, 0.03° more", (0.05, -2.05, 92.03)),
    ];
    // Seeds per case (more: a smaller error of the mean).
    let seeds: u64 = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(8);
    // Mixed-pixel probability at depth edges (the scene's default: 0.5).
    let mixed: Option<f64> = std::env::args().nth(2).map(|a| a.parse()).transpose()?;
    println!("| view | tape mm | code | faces/scan | error mm | sd mm | predicted mm | points |");
    println!("|---|---|---|---|---|---|---|---|");
    for (name, (x, y, yaw)) in views {
        for bias in [0.0, 0.004] {
            let mut setup = Setup::both_legs()?;
            setup.scene.noise.tape_bias = bias;
            if let Some(m) = mixed {
                setup.scene.noise.mixed_pixel_probability = m;
            }
            setup.scene.vehicle =
                Vehicle::Static(dock_detect::geometry::pose(x, y, f64::to_radians(yaw)));
            let mount = setup.mount("front")?;
            let det = &setup.detector;
            let bits = setup.config.bits;
            let mut per_code: std::collections::BTreeMap<u32, Vec<(f64, f64, usize)>> =
                Default::default();
            let mut scans = 0;
            for seed in 1..=seeds {
                for (k, frame) in render(&setup.scene, seed, SCANS).enumerate() {
                    scans += 1;
                    let feat = frame_features(det, &mount, &frame, k)?;
                    for f in feat.faces.iter().filter(|f| f.assignment.is_some()) {
                        if let Some(s) = face_sample(&feat, f, bits, &|r| det.params().sigma_at(r))
                        {
                            per_code.entry(f.code).or_default().push((
                                s.bias - bias,
                                s.std,
                                s.points,
                            ));
                        }
                    }
                }
            }
            for (code, v) in per_code {
                let n = v.len() as f64;
                let m = v.iter().map(|s| s.0).sum::<f64>() / n;
                let sd = (v.iter().map(|s| (s.0 - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
                let pred = (v.iter().map(|s| s.1 * s.1).sum::<f64>() / n).sqrt();
                let pts = v.iter().map(|s| s.2).sum::<usize>() as f64 / n;
                println!(
                    "| {name} | {:.0} | {code} | {:.2} | {:+.3} ± {:.3} | {:.2} | {:.2} | {pts:.1} |",
                    bias * 1e3,
                    n / f64::from(scans),
                    m * 1e3,
                    sd / n.sqrt() * 1e3,
                    sd * 1e3,
                    pred * 1e3
                );
            }
        }
    }
    Ok(())
}
