//! Prints the accuracy tables of `docs/accuracy.md` from the synthetic generator:
//! `cargo run --release -p dock-detect --example accuracy [-- SCANS_PER_CELL]`.

#[path = "../tests/support/mod.rs"]
mod support;

use dock_detect::geometry::point_jacobian;
use dock_detect::{
    Detector, DetectorParams, DockFilter, Mount, Pose, ReflectivityStatistic, ThresholdMode,
    wrap_angle,
};
use nalgebra::Point2;
use support::*;

/// Mean and standard deviation.
fn stats(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = v.iter().sum::<f64>() / n;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        f64::NAN
    };
    (m, s)
}

struct Cell {
    rate: f64,
    single: [(f64, f64); 3],
    filtered: [(f64, f64); 3],
    predicted: [f64; 3],
}

fn errors(truth: &Pose, est: &Pose) -> [f64; 3] {
    [
        (est.translation.x - truth.translation.x) * 1e3,
        (est.translation.y - truth.translation.y) * 1e3,
        wrap_angle(est.rotation.angle() - truth.rotation.angle()).to_degrees(),
    ]
}

fn run_cell(
    det: &Detector,
    range: f64,
    incidence_deg: f64,
    legs: &[usize],
    noise: &Noise,
    n: usize,
    seed: u64,
) -> Cell {
    let model = paper_station();
    let truth = if legs.len() == 1 {
        marker_at(&model, legs[0], range, incidence_deg.to_radians())
    } else {
        station_at(Point2::origin(), range, 0.0, incidence_deg.to_radians())
    };
    let mut edges = station_edges(&model, &truth, legs, 3);
    edges.extend(room(8.0));
    let sensor = Sensor::microscan3(Mount::default());
    let mut r = rng(seed);
    let mut filter = DockFilter::new(model.filter_window);
    let (mut single, mut filtered): (Vec<[f64; 3]>, Vec<[f64; 3]>) = (Vec::new(), Vec::new());
    let mut pred = [0.0; 3];
    for k in 0..n {
        // One detection per microScan3 cycle, as the daemon's filter sees them.
        let now = std::time::Duration::from_millis(30 * k as u64);
        let scan = render(&edges, &sensor, noise, &mut r);
        let f = det.scan_features(&sensor.mount, &scan);
        let fits = det.fit(&[&f]);
        let Some(fit) = fits.first() else { continue };
        // One leg: the leg's own pose (the paper's Table 4 quantity); both: the station's.
        let at = |t: &Pose| match legs {
            [m] => Pose::new((t * model.markers[*m].centre).coords, t.rotation.angle()),
            _ => *t,
        };
        single.push(errors(&at(&truth), &at(&fit.pose)));
        // Predicted σ at the reported point: J Σ Jᵀ with J = d(R c + t)/d(t, θ).
        let c = match legs {
            [m] => model.markers[*m].centre,
            _ => Point2::origin(),
        };
        let mut j = nalgebra::Matrix3::identity();
        j.fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&point_jacobian(fit.pose.rotation.angle(), &c));
        let cov = j * fit.covariance * j.transpose();
        for (k, p) in pred.iter_mut().enumerate() {
            *p += cov[(k, k)].sqrt();
        }
        let d = filter.push(fit.dock, now);
        if filter.len() == model.filter_window {
            filtered.push(errors(&at(&truth), &at(&(d * model.dock.inverse()))));
        }
    }
    let col = |v: &[[f64; 3]], k: usize| stats(&v.iter().map(|e| e[k]).collect::<Vec<_>>());
    let m = single.len().max(1) as f64;
    Cell {
        rate: single.len() as f64 / n as f64,
        single: [col(&single, 0), col(&single, 1), col(&single, 2)],
        filtered: [col(&filtered, 0), col(&filtered, 1), col(&filtered, 2)],
        predicted: [
            pred[0] / m * 1e3,
            pred[1] / m * 1e3,
            pred[2] / m * 180.0 / std::f64::consts::PI,
        ],
    }
}

/// "bias ± σ" with `d` decimals.
fn pm(s: (f64, f64), d: usize) -> String {
    format!("{:+.*} ± {:.*}", d, s.0, d, s.1)
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(500);
    let det = Detector::new(DetectorParams::default(), 3, vec![paper_station()]).expect("model");
    let noise = Noise::default();
    println!(
        "Scans per cell: {n}. Errors of the station pose in base_link: x, y in mm, yaw in degrees; bias ± σ."
    );
    println!(
        "Both legs: range to the station origin, incidence = the station's turn from facing the scanner."
    );
    println!(
        "One leg: range to the leg centre, incidence = the front face's incidence (the side face sees 90° − it)."
    );
    println!("σ̂ is the Cramér-Rao σ the fit predicts from the noise model (mean over scans).\n");
    for (title, legs) in [
        ("Both legs", &[0usize, 1][..]),
        ("One leg (left)", &[0usize][..]),
    ] {
        println!("### {title}\n");
        println!(
            "| range m | incidence ° | detected | x mm | y mm | yaw ° | σ̂ x, y mm, yaw ° | filtered x mm | filtered y mm | filtered yaw ° |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for &range in &[0.5, 0.6, 1.0, 1.5, 2.0, 3.0, 4.0] {
            let incidences: &[f64] = if legs.len() == 1 {
                &[15.0, 30.0, 45.0, 60.0]
            } else {
                &[0.0, 30.0, 45.0, 60.0]
            };
            for &inc in incidences {
                let c = run_cell(
                    &det,
                    range,
                    inc,
                    legs,
                    &noise,
                    n,
                    (range * 1000.0) as u64 + inc as u64,
                );
                println!(
                    "| {range:.1} | {inc:.0} | {:.0} % | {} | {} | {} | {:.2}, {:.2}, {:.3} | {} | {} | {} |",
                    c.rate * 100.0,
                    pm(c.single[0], 2),
                    pm(c.single[1], 2),
                    pm(c.single[2], 3),
                    c.predicted[0],
                    c.predicted[1],
                    c.predicted[2],
                    pm(c.filtered[0], 2),
                    pm(c.filtered[1], 2),
                    pm(c.filtered[2], 3),
                );
            }
        }
        println!();
    }

    // Tape range bias: a systematic error the fit cannot see.
    println!("### Tape range bias (sick_safetyscanners #67)\n");
    println!("Both legs at 1.5 m, 30°; tape reads long by the given amount; {n} scans.\n");
    println!("| tape bias mm | tape_range_correction_m | detected | x mm | y mm | yaw ° |");
    println!("|---|---|---|---|---|---|");
    for (bias, corr) in [(0.0, 0.0), (3.0, 0.0), (6.0, 0.0), (6.0, 0.006)] {
        let noise = Noise {
            tape_bias: bias * 1e-3,
            ..Noise::default()
        };
        let det = Detector::new(
            DetectorParams {
                tape_range_correction_m: corr,
                ..DetectorParams::default()
            },
            3,
            vec![paper_station()],
        )
        .expect("model");
        let c = run_cell(&det, 1.5, 30.0, &[0, 1], &noise, n, 150 + bias as u64);
        println!(
            "| {bias:.0} | {corr} | {:.0} % | {} | {} | {} |",
            c.rate * 100.0,
            pm(c.single[0], 2),
            pm(c.single[1], 2),
            pm(c.single[2], 3)
        );
    }
    println!();

    // Reading the codes: statistic × threshold mode, under device changes and speckle.
    println!("### Code reading: detection rate by statistic and threshold\n");
    println!(
        "Both legs, 2 m and 4 m at 45°, {n} scans each; speckle = share of beams with a random reflectivity.\n"
    );
    println!("| device | statistic | threshold | 2 m | 4 m | 4 m, 5 % speckle |");
    println!("|---|---|---|---|---|---|");
    let devices = [
        ("nominal", 1.0, 0.0, true),
        ("scale ×0.5", 0.5, 0.0, true),
        ("scale ×2", 2.0, 0.0, true),
        ("offset +40", 1.0, 40.0, true),
        ("offset +40, no reflector bit", 1.0, 40.0, false),
    ];
    for (name, scale, offset, bit) in devices {
        for stat in [
            ReflectivityStatistic::ModeMean,
            ReflectivityStatistic::Median,
        ] {
            for mode in [
                ThresholdMode::Fixed,
                ThresholdMode::ReflectorBit,
                ThresholdMode::Adaptive,
            ] {
                let params = DetectorParams {
                    statistic: stat,
                    threshold_mode: mode,
                    ..DetectorParams::default()
                };
                let det = Detector::new(params, 3, vec![paper_station()]).expect("model");
                let mut noise = Noise {
                    refl_scale: scale,
                    refl_offset: offset,
                    reflector_bit: bit,
                    ..Noise::default()
                };
                let a = run_cell(&det, 2.0, 45.0, &[0, 1], &noise, n, 7).rate;
                let b = run_cell(&det, 4.0, 45.0, &[0, 1], &noise, n, 8).rate;
                noise.speckle = 0.05;
                let c = run_cell(&det, 4.0, 45.0, &[0, 1], &noise, n, 9).rate;
                println!(
                    "| {name} | {stat:?} | {mode:?} | {:.0} % | {:.0} % | {:.0} % |",
                    a * 100.0,
                    b * 100.0,
                    c * 100.0
                );
            }
        }
    }
}
