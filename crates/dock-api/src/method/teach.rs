//! `teach`: measure the station over N scans and return the `dock` entry that makes the
//! vehicle's current pose the docking pose, as numbers and as a TOML line to paste.
//!
//! The station pose P (station frame in base_link) is measured each scan; base_link in station
//! coordinates is P⁻¹, which is exactly what `dock` holds. The samples of P⁻¹ are averaged
//! (circular mean for the yaw).

use std::time::Duration;

use dock_contract::json::{LENGTH_QUANTUM_M, round_to};
use dock_contract::method::millis;
pub use dock_contract::method::teach::*;

use super::verify::{StationSample, markers_of};
use crate::stats::{circular_mean_std, mean_std};

/// Degrees are written to this (a microradian is 0.00006 degrees).
const DEGREE_QUANTUM: f64 = 1e-4;

/// [`Teach`] from the samples of a measurement (`use dock_api::prelude::*`).
pub trait TeachExt {
    /// The result of a measurement of `station` from its samples, which took `elapsed`.
    fn from_samples(station: String, samples: &[StationSample], elapsed: Duration) -> Teach;
}

impl TeachExt for Teach {
    fn from_samples(station: String, samples: &[StationSample], elapsed: Duration) -> Teach {
        let inv: Vec<(f64, f64, f64)> = samples
            .iter()
            .map(|s| {
                let p = dock_detect::geometry::pose(s.pose.x, s.pose.y, s.pose.yaw).inverse();
                (p.translation.x, p.translation.y, p.rotation.angle())
            })
            .collect();
        let (x, sx) = mean_std(&inv.iter().map(|v| v.0).collect::<Vec<_>>());
        let (y, sy) = mean_std(&inv.iter().map(|v| v.1).collect::<Vec<_>>());
        let (yaw, syaw) = circular_mean_std(&inv.iter().map(|v| v.2).collect::<Vec<_>>());
        let dock = DockEntry {
            x: round_to(x, LENGTH_QUANTUM_M),
            y: round_to(y, LENGTH_QUANTUM_M),
            yaw_deg: round_to(yaw.to_degrees(), DEGREE_QUANTUM),
        };
        Teach {
            toml: toml_line(&dock),
            station,
            count: u32::try_from(samples.len()).unwrap_or(u32::MAX),
            dock,
            std: DockEntry {
                x: round_to(sx, LENGTH_QUANTUM_M),
                y: round_to(sy, LENGTH_QUANTUM_M),
                yaw_deg: round_to(syaw.to_degrees(), DEGREE_QUANTUM),
            },
            markers: markers_of(samples),
            elapsed_ms: millis(elapsed),
        }
    }
}

/// `dock = { x = …, y = …, yaw_deg = … }` with millimetre / centidegree precision (well below
/// the measurement's spread).
pub fn toml_line(d: &DockEntry) -> String {
    // Avoid printing "-0.000".
    let z = |v: f64, p: i32| {
        let s = 10f64.powi(p);
        let r = (v * s).round() / s;
        if r == 0.0 { 0.0 } else { r }
    };
    format!(
        "dock = {{ x = {:.3}, y = {:.3}, yaw_deg = {:.2} }}",
        z(d.x, 3),
        z(d.y, 3),
        z(d.yaw_deg, 2)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_line_is_pasteable() {
        let line = toml_line(&DockEntry {
            x: -0.0001,
            y: -0.55049,
            yaw_deg: 90.004,
        });
        assert_eq!(line, "dock = { x = 0.000, y = -0.550, yaw_deg = 90.00 }");
        let parsed: toml::Table = toml::from_str(&line).unwrap();
        assert_eq!(parsed["dock"]["yaw_deg"].as_float(), Some(90.0));
    }
}
