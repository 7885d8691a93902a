//! SICK device angles (2^-22 degree, 90° = straight ahead) and radians in the scanner frame
//! (0 = straight ahead, counter-clockwise positive), as the ROS drivers convert them.

/// Raw units per degree.
pub const UNITS_PER_DEGREE: f64 = 4_194_304.0;
/// The device's front, in degrees of its own coordinates.
pub const FRONT_DEG: f64 = 90.0;

/// Device angle (raw) → radians in the scanner frame.
pub fn sick_to_rad(raw: i32) -> f64 {
    (f64::from(raw) / UNITS_PER_DEGREE - FRONT_DEG).to_radians()
}

/// Radians in the scanner frame → device angle (raw), rounded to the nearest unit and
/// saturated to the i32 range (about ±512°); NaN gives 0.
pub fn rad_to_sick(rad: f64) -> i32 {
    let raw = ((rad.to_degrees() + FRONT_DEG) * UNITS_PER_DEGREE).round();
    // `as` saturates out-of-range floats and maps NaN to 0, which is what we document.
    raw as i32
}

/// Angle of beam `index` in the scanner frame, from the derived values' raw start angle and
/// resolution (computed in f64 so that 2751 × resolution cannot overflow).
pub fn beam_angle_rad(start_angle: i32, angular_resolution: i32, index: usize) -> f64 {
    let raw = f64::from(start_angle) + f64::from(angular_resolution) * index as f64;
    (raw / UNITS_PER_DEGREE - FRONT_DEG).to_radians()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ninety_degrees_is_the_front() {
        assert_eq!(sick_to_rad(90 * 4_194_304), 0.0);
        assert_eq!(rad_to_sick(0.0), 90 * 4_194_304);
    }

    #[test]
    fn nanoscan3_start_angle_is_minus_137_5_degrees() {
        // −47.5° in device coordinates, as read from a real nanoScan3.
        let rad = sick_to_rad(-199_229_440);
        assert!((rad.to_degrees() + 137.5).abs() < 1e-12);
        assert_eq!(rad_to_sick(rad), -199_229_440);
    }

    #[test]
    fn round_trip_is_exact_for_every_raw_step_sampled() {
        for raw in (-300_000_000..=1_000_000_000).step_by(7_777_777) {
            assert_eq!(rad_to_sick(sick_to_rad(raw)), raw);
        }
    }

    #[test]
    fn last_beam_of_a_2751_beam_scan_is_plus_137_5_degrees() {
        let a = beam_angle_rad(-199_229_440, 419_430, 2750);
        // 0.1° is 419 430.4 raw units, so the last beam is 1.1e-3 raw units × 2750 short.
        assert!((a.to_degrees() - 137.5).abs() < 1e-3, "{}", a.to_degrees());
        assert!(rad_to_sick(f64::NAN) == 0 && rad_to_sick(1e30) == i32::MAX);
    }
}
