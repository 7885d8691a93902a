//! The derived values block, a.k.a. "configuration of the data output" (sick-protocol.md §3).

use nom::Parser;
use nom::bytes::complete::take;
use nom::number::complete::{le_i32, le_u16, le_u32};

use super::NomResult;
use crate::angle;

/// Bytes we read: SICK's driver reads 20, the block on the wire is [`LEN`] (4 reserved at the end).
pub const MIN_LEN: usize = 20;
/// Size of the block as the scanners send it.
pub const LEN: usize = 24;

/// Byte offsets inside the block.
pub mod field {
    /// Multiplication factor, u16 LE.
    pub const MULTIPLICATION_FACTOR: usize = 0;
    /// Number of beams, u16 LE.
    pub const NUM_BEAMS: usize = 2;
    /// Scan cycle time in ms, u16 LE.
    pub const SCAN_TIME: usize = 4;
    /// Start angle, i32 LE, 2^-22 degree in device coordinates.
    pub const START_ANGLE: usize = 8;
    /// Angular resolution, i32 LE, 2^-22 degree.
    pub const ANGULAR_RESOLUTION: usize = 12;
    /// Interbeam period in µs, u32 LE.
    pub const INTERBEAM_PERIOD: usize = 16;
}

/// The derived values: how to turn beam indices and raw distances into geometry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct DerivedValues {
    /// Raw distance × factor = millimetres.
    pub multiplication_factor: u16,
    /// Number of beams the device outputs.
    pub num_beams: u16,
    /// Scan cycle time in milliseconds.
    pub scan_time_ms: u16,
    /// Angle of beam 0, raw SICK units (2^-22 degree, 90° = front).
    pub start_angle: i32,
    /// Angle between beams, raw SICK units.
    pub angular_resolution: i32,
    /// Time between beams in microseconds.
    pub interbeam_period_us: u32,
}

/// Parses the block; the caller has checked that `i` holds at least [`MIN_LEN`] bytes.
pub(crate) fn parse_derived(i: &[u8]) -> NomResult<'_, DerivedValues> {
    let (i, (multiplication_factor, num_beams, scan_time_ms, _, start_angle, angular_resolution)) =
        (le_u16, le_u16, le_u16, take(2usize), le_i32, le_i32).parse(i)?;
    let (i, interbeam_period_us) = le_u32(i)?;
    Ok((
        i,
        DerivedValues {
            multiplication_factor,
            num_beams,
            scan_time_ms,
            start_angle,
            angular_resolution,
            interbeam_period_us,
        },
    ))
}

impl DerivedValues {
    /// Appends the 24-byte block (reserved bytes zero) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.multiplication_factor.to_le_bytes());
        out.extend_from_slice(&self.num_beams.to_le_bytes());
        out.extend_from_slice(&self.scan_time_ms.to_le_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.start_angle.to_le_bytes());
        out.extend_from_slice(&self.angular_resolution.to_le_bytes());
        out.extend_from_slice(&self.interbeam_period_us.to_le_bytes());
        out.extend_from_slice(&[0; 4]);
    }

    /// Angle of beam `index` in radians, scanner frame (0 = front, counter-clockwise).
    pub fn beam_angle_rad(&self, index: usize) -> f64 {
        angle::beam_angle_rad(self.start_angle, self.angular_resolution, index)
    }
}
