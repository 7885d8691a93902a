//! Mean and spread of repeated measurements, for `verify` and `teach`. Angles use the circular
//! mean so that samples either side of ±pi average correctly.

use dock_detect::wrap_angle as wrap;

/// Mean and sample standard deviation (n − 1; 0 for a single sample).
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    if xs.len() < 2 {
        return (mean, 0.0);
    }
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// Circular mean of angles (radians, wrapped to (-pi, pi]) and the sample standard deviation
/// of the wrapped deviations from it.
pub fn circular_mean_std(angles: &[f64]) -> (f64, f64) {
    if angles.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let (s, c) = angles
        .iter()
        .fold((0.0, 0.0), |(s, c), a| (s + a.sin(), c + a.cos()));
    let mean = wrap(s.atan2(c));
    let devs: Vec<f64> = angles.iter().map(|a| wrap(a - mean)).collect();
    let (_, std) = mean_std(&devs);
    (mean, std)
}

#[cfg(test)]
mod tests {
    use super::*;
    // The rounding `verify` and `teach` write with.
    use crate::json::round_to;
    use std::f64::consts::PI;

    #[test]
    fn mean_and_sample_std() {
        let (m, s) = mean_std(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-12);
        assert!((s - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(mean_std(&[7.0]), (7.0, 0.0));
    }

    #[test]
    fn circular_mean_across_pi() {
        let (m, s) = circular_mean_std(&[PI - 0.01, -PI + 0.01]);
        assert!((m.abs() - PI).abs() < 1e-9, "{m}");
        assert!((s - 0.02f64 / 2f64.sqrt()).abs() < 1e-9, "{s}");
    }

    #[test]
    fn rounded_values_print_short() {
        assert_eq!(round_to(1.502_735_999_9, 1e-6).to_string(), "1.502736");
        assert_eq!(round_to(91.993_800_000_01, 1e-4).to_string(), "91.9938");
        assert_eq!(round_to(-0.000_000_1, 1e-6).to_string(), "0");
    }

    #[test]
    fn wrap_is_half_open() {
        assert!((wrap(-PI) - PI).abs() < 1e-12);
        assert!((wrap(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
    }
}
