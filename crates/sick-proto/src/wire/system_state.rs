//! The general system state block, 16 bytes (sick-protocol.md §5.1).
//!
//! Bytes 1–3 and 4–6 are two cut-off path sets whose meaning (safe vs non-safe) the sources
//! disagree on; we follow SICK's driver and Wireshark (1–3 safe, 4–6 non-safe) but name the
//! fields by position too, so a caller can tell what was on the wire.

use nom::Parser;
use nom::bytes::complete::take;
use nom::number::complete::{le_u24, u8 as byte};

use super::NomResult;

/// Size of the block.
pub const LEN: usize = 16;

/// A bitset of cut-off paths 1–20 (bit 0 = path 1); bits 20–23 are reserved but kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct CutOffPaths(pub u32);

impl CutOffPaths {
    /// Whether path `n` (1-based, 1–24) is set.
    pub fn path(self, n: u8) -> bool {
        (1..=24).contains(&n) && self.0 & (1 << (n - 1)) != 0
    }
}

/// The general system state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct GeneralSystemState {
    /// Byte 0: bit0 run mode, bit1 standby, bit2 contamination warning, bit3 contamination
    /// error, bit4 reference contour, bit5 manipulation.
    pub state_flags: u8,
    /// Bytes 1–3: safe cut-off paths (SICK driver, Wireshark; the Rust port says non-safe).
    pub safe_cut_off_paths: CutOffPaths,
    /// Bytes 4–6: non-safe cut-off paths (SICK driver, Wireshark; the Rust port says safe).
    pub non_safe_cut_off_paths: CutOffPaths,
    /// Bytes 7–9: cut-off paths that require a reset.
    pub reset_required_cut_off_paths: CutOffPaths,
    /// Bytes 10–13: current monitoring case number of tables 1–4.
    pub monitoring_cases: [u8; 4],
    /// Byte 15: bit0 application error, bit1 device error.
    pub error_flags: u8,
}

impl GeneralSystemState {
    /// Byte 0 bit 0: the safety function runs.
    pub fn run_mode_active(&self) -> bool {
        self.state_flags & 0x01 != 0
    }
    /// Byte 0 bit 1.
    pub fn standby(&self) -> bool {
        self.state_flags & 0x02 != 0
    }
    /// Byte 0 bit 2.
    pub fn contamination_warning(&self) -> bool {
        self.state_flags & 0x04 != 0
    }
    /// Byte 0 bit 3.
    pub fn contamination_error(&self) -> bool {
        self.state_flags & 0x08 != 0
    }
    /// Byte 0 bit 4.
    pub fn reference_contour_status(&self) -> bool {
        self.state_flags & 0x10 != 0
    }
    /// Byte 0 bit 5.
    pub fn manipulation_status(&self) -> bool {
        self.state_flags & 0x20 != 0
    }
    /// Byte 15 bit 0.
    pub fn application_error(&self) -> bool {
        self.error_flags & 0x01 != 0
    }
    /// Byte 15 bit 1.
    pub fn device_error(&self) -> bool {
        self.error_flags & 0x02 != 0
    }

    /// Appends the 16-byte block (reserved byte 14 zero) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.push(self.state_flags);
        for set in [
            self.safe_cut_off_paths,
            self.non_safe_cut_off_paths,
            self.reset_required_cut_off_paths,
        ] {
            out.extend_from_slice(&set.0.to_le_bytes()[..3]);
        }
        out.extend_from_slice(&self.monitoring_cases);
        out.push(0);
        out.push(self.error_flags);
    }
}

/// Parses the block; the caller has checked that `i` holds at least [`LEN`] bytes.
pub(crate) fn parse_system_state(i: &[u8]) -> NomResult<'_, GeneralSystemState> {
    let (i, (state_flags, safe, non_safe, reset, cases, _, error_flags)) = (
        byte,
        le_u24,
        le_u24,
        le_u24,
        take(4usize),
        take(1usize),
        byte,
    )
        .parse(i)?;
    let mut monitoring_cases = [0; 4];
    monitoring_cases.copy_from_slice(cases);
    Ok((
        i,
        GeneralSystemState {
            state_flags,
            safe_cut_off_paths: CutOffPaths(safe),
            non_safe_cut_off_paths: CutOffPaths(non_safe),
            reset_required_cut_off_paths: CutOffPaths(reset),
            monitoring_cases,
            error_flags,
        },
    ))
}
