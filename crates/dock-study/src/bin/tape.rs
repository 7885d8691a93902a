//! The tape self-calibration table of `docs/accuracy.md`: static views of the example station
//! with tape reading long by 0, 4 or 8 mm (and one with more at grazing incidence), no
//! correction configured, 60 scans each, measured after 20, each case over 8 seeds.
//! `cargo run --release -p dock-study --bin tape` prints the Markdown rows; `-- N` runs each
//! case over seeds 1..=N instead (the run-to-run scatter to ±1/√(2N)).

use dock_study::tape::{TapeCase, run_seeds};

/// Independent runs per case.
const SEEDS: [u64; 8] = [1, 2, 3, 4, 5, 6, 7, 8];

fn main() -> anyhow::Result<()> {
    let views = [
        ("1.3 m head-on", (-0.05, -1.3, 90.0)),
        ("2.05 m, turned 2°", (0.05, -2.05, 92.0)),
        ("2.5 m, 25° off axis", (1.2, -2.2, 115.0)),
        ("3.5 m, 5° off axis", (0.3, -3.5, 85.0)),
        ("3.5 m, 25° off axis", (1.48, -3.17, 115.0)),
    ];
    let seeds: Vec<u64> = match std::env::args().nth(1) {
        Some(n) => (1..=n.parse::<u64>()?).collect(),
        None => SEEDS.to_vec(),
    };
    let threads = dock_study::par::threads();
    println!(
        "| view | tape bias mm | grazing mm | self-cal | reported mm | worst reported error mm | pose x bias mm (mean ± sd over runs) | worst x | pose y bias mm | worst y | x σ mm |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, vehicle) in views {
        for (bias, grazing) in [(0.0, 0.0), (0.004, 0.0), (0.008, 0.0), (0.004, 0.006)] {
            for self_calibration in [false, true] {
                let case = TapeCase {
                    tape_bias: bias,
                    grazing,
                    vehicle,
                    mixed: 0.5,
                    self_calibration,
                };
                let r = run_seeds(&case, 60, 20, &seeds, threads)?;
                let reported = r
                    .reported_std
                    .map_or(format!("{:.2}", r.reported * 1e3), |s| {
                        format!("{:.2} ± {:.2}", r.reported * 1e3, s * 1e3)
                    });
                println!(
                    "| {name} | {:.0} | {:.0} | {} | {reported} | {:.2} | {:+.2} ± {:.2} | {:.2} | {:+.2} | {:.2} | {:.2} |",
                    bias * 1e3,
                    grazing * 1e3,
                    if self_calibration { "on" } else { "off" },
                    r.reported_worst * 1e3,
                    r.bias_x * 1e3,
                    r.bias_x_sd * 1e3,
                    r.worst_x * 1e3,
                    r.bias_y * 1e3,
                    r.worst_y * 1e3,
                    r.spread_x * 1e3
                );
            }
        }
    }
    Ok(())
}
