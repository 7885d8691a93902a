//! Device models: beam layout and timing of the scanners the fake can pretend to be.

use std::time::Duration;

/// One unit of the wire's angle fields: 2^-22 degree.
pub const ANGLE_UNITS_PER_DEG: f64 = 4_194_304.0;

/// Beam layout and timing of one scanner model.
#[derive(Clone, Debug, PartialEq)]
pub struct Device {
    /// Model name as written in scene files.
    pub name: &'static str,
    /// Number of beams per scan.
    pub beams: u16,
    /// Angle of beam 0, SICK coordinates (90 deg = front), 2^-22 deg.
    pub start_angle: i32,
    /// Angle between beams, 2^-22 deg.
    pub resolution: i32,
    /// Time between two beams, microseconds.
    pub interbeam_us: u32,
    /// Scan cycle, milliseconds.
    pub scan_time_ms: u16,
    /// Longest range that gives an echo, metres.
    pub range_max: f64,
    /// Distance the device reports for a beam without echo, raw units (mm).
    pub no_echo_distance: u16,
    /// Use the real nanoScan3 block layout (padding between blocks) when encoding.
    pub nanoscan_layout: bool,
}

impl Device {
    /// Names accepted in scene files.
    pub const NAMES: [&'static str; 2] = ["microScan3", "nanoScan3"];

    /// microScan3: 2751 beams over −47.5°…227.5° at 0.1°, 30 ms.
    pub fn microscan3() -> Device {
        Device {
            name: "microScan3",
            beams: 2751,
            start_angle: (-47.5 * ANGLE_UNITS_PER_DEG) as i32,
            resolution: (0.1 * ANGLE_UNITS_PER_DEG).round() as i32,
            // 275/360 of a 30 ms turn spread over 2751 beams.
            interbeam_us: 8,
            scan_time_ms: 30,
            range_max: 40.0,
            // Reported like the nanoScan3 (amrslam saw 40 000 mm on no-echo beams).
            no_echo_distance: 40_000,
            nanoscan_layout: false,
        }
    }

    /// nanoScan3: 1651 beams over −47.5°…227.5° at 1/6°, 30 ms, 14 µs between beams.
    pub fn nanoscan3() -> Device {
        Device {
            name: "nanoScan3",
            beams: 1651,
            start_angle: (-47.5 * ANGLE_UNITS_PER_DEG) as i32,
            // amrslam read 699 050 on a real device (1/6 deg truncated).
            resolution: 699_050,
            interbeam_us: 14,
            scan_time_ms: 30,
            range_max: 40.0,
            no_echo_distance: 40_000,
            nanoscan_layout: true,
        }
    }

    /// Looks a model up by its scene-file name (case-insensitive).
    pub fn by_name(name: &str) -> Option<Device> {
        match name.to_ascii_lowercase().as_str() {
            "microscan3" => Some(Device::microscan3()),
            "nanoscan3" => Some(Device::nanoscan3()),
            _ => None,
        }
    }

    /// Angle of beam `i` in the scanner frame (0 = front, counter-clockwise), radians.
    pub fn beam_angle(&self, i: usize) -> f64 {
        let sick = self.start_angle as f64 + i as f64 * self.resolution as f64;
        (sick / ANGLE_UNITS_PER_DEG - 90.0).to_radians()
    }

    /// Angle between beams, radians.
    pub fn resolution_rad(&self) -> f64 {
        (self.resolution as f64 / ANGLE_UNITS_PER_DEG).to_radians()
    }

    /// Scan cycle.
    pub fn cycle(&self) -> Duration {
        Duration::from_millis(u64::from(self.scan_time_ms))
    }

    /// Time the mirror takes to sweep all beams.
    pub fn sweep(&self) -> Duration {
        Duration::from_micros(u64::from(self.interbeam_us) * u64::from(self.beams))
    }
}
