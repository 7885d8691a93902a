//! The data-output header at the start of every reassembled instance, with its block table
//! (sick-protocol.md §2).
//!
//! Blocks are located only through this table: real nanoScan3 instances leave gaps between
//! blocks, so nothing here assumes contiguity.

use nom::Parser;
use nom::bytes::complete::take;
use nom::number::complete::{le_u16, le_u32, u8 as byte};

use super::NomResult;

/// Length of the header including the six block-table entries (offsets 0–55).
pub const DATA_HEADER_LEN: usize = 56;

/// The device's date epoch, 1972-01-01T00:00:00Z, in days since the Unix epoch:
/// [`DataHeader::date_days`] counts days from here.
pub const DATE_EPOCH_UNIX_DAYS: u64 = 730;
/// The device's date epoch, 1972-01-01T00:00:00Z, in seconds since the Unix epoch.
pub const DATE_EPOCH_UNIX_SECS: u64 = DATE_EPOCH_UNIX_DAYS * 86_400;
/// Milliseconds in one day: the range of [`DataHeader::time_ms`] on a synchronised device.
pub const MS_PER_DAY: u64 = 86_400_000;

/// A header's (`date_days`, `time_ms`) as milliseconds since the Unix epoch (a `time_ms` of a
/// day or more runs on into the following days). Every pair of a u16 and a u32 fits.
pub fn stamp_to_unix_ms(date_days: u16, time_ms: u32) -> u64 {
    (DATE_EPOCH_UNIX_DAYS + u64::from(date_days)) * MS_PER_DAY + u64::from(time_ms)
}

/// Milliseconds since the Unix epoch as a header's (`date_days`, `time_ms`): times before
/// 1972 give (0, 0), dates past 2151 wrap the u16 day counter, as they would on the device.
pub fn unix_ms_to_stamp(unix_ms: u64) -> (u16, u32) {
    let since = unix_ms.saturating_sub(DATE_EPOCH_UNIX_SECS * 1000);
    ((since / MS_PER_DAY) as u16, (since % MS_PER_DAY) as u32)
}

/// Byte offsets of the header fields.
pub mod field {
    /// Version indicator, ASCII `'V'` or `'R'`.
    pub const VERSION_INDICATOR: usize = 0;
    /// Device serial number, u32 LE.
    pub const SERIAL_NUMBER: usize = 4;
    /// System plug serial number, u32 LE.
    pub const SYSTEM_PLUG_SERIAL: usize = 8;
    /// Output channel, u8.
    pub const CHANNEL: usize = 12;
    /// Sequence number, u32 LE.
    pub const SEQUENCE: usize = 16;
    /// Scan number, u32 LE.
    pub const SCAN_NUMBER: usize = 20;
    /// Days since 1972-01-01, u16 LE.
    pub const DATE_DAYS: usize = 24;
    /// Milliseconds since midnight, u32 LE.
    pub const TIME_MS: usize = 28;
    /// First block-table entry (general system state); six entries of u16 offset + u16 size.
    pub const BLOCK_TABLE: usize = 32;
}

/// Which block of an instance, used in errors and when iterating the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BlockKind {
    /// General system state (16 bytes).
    GeneralSystemState,
    /// Derived values (24 bytes).
    DerivedValues,
    /// Measurement data (4 + 4 × beams).
    MeasurementData,
    /// Intrusion (field interruption) data.
    IntrusionData,
    /// Application data (inputs and outputs).
    ApplicationData,
    /// Local inputs/outputs, not decoded.
    LocalIo,
}

impl BlockKind {
    /// All kinds in block-table order.
    pub const ALL: [BlockKind; 6] = [
        BlockKind::GeneralSystemState,
        BlockKind::DerivedValues,
        BlockKind::MeasurementData,
        BlockKind::IntrusionData,
        BlockKind::ApplicationData,
        BlockKind::LocalIo,
    ];

    /// Human-readable block name for messages.
    pub fn name(self) -> &'static str {
        match self {
            BlockKind::GeneralSystemState => "general system state",
            BlockKind::DerivedValues => "derived values",
            BlockKind::MeasurementData => "measurement data",
            BlockKind::IntrusionData => "intrusion data",
            BlockKind::ApplicationData => "application data",
            BlockKind::LocalIo => "local I/O",
        }
    }
}

impl core::fmt::Display for BlockKind {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// One block-table entry; offset 0 and size 0 mean the block is absent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BlockRef {
    /// Offset from byte 0 of the instance.
    pub offset: u16,
    /// Size in bytes.
    pub size: u16,
}

impl BlockRef {
    /// The entry for an absent block.
    pub const ABSENT: BlockRef = BlockRef { offset: 0, size: 0 };

    /// A block with size 0 carries nothing, whatever its offset, so we treat it as absent.
    pub fn is_present(self) -> bool {
        self.size != 0
    }

    /// One past the last byte of the block.
    pub fn end(self) -> usize {
        usize::from(self.offset) + usize::from(self.size)
    }
}

/// The six block-table entries, in wire order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct BlockTable {
    /// General system state.
    pub general_system_state: BlockRef,
    /// Derived values.
    pub derived_values: BlockRef,
    /// Measurement data.
    pub measurement_data: BlockRef,
    /// Intrusion data.
    pub intrusion_data: BlockRef,
    /// Application data.
    pub application_data: BlockRef,
    /// Local inputs/outputs.
    pub local_io: BlockRef,
}

impl BlockTable {
    /// The entry for one block kind.
    pub fn get(&self, kind: BlockKind) -> BlockRef {
        match kind {
            BlockKind::GeneralSystemState => self.general_system_state,
            BlockKind::DerivedValues => self.derived_values,
            BlockKind::MeasurementData => self.measurement_data,
            BlockKind::IntrusionData => self.intrusion_data,
            BlockKind::ApplicationData => self.application_data,
            BlockKind::LocalIo => self.local_io,
        }
    }

    /// Mutable entry for one block kind (used by the encoder).
    pub fn get_mut(&mut self, kind: BlockKind) -> &mut BlockRef {
        match kind {
            BlockKind::GeneralSystemState => &mut self.general_system_state,
            BlockKind::DerivedValues => &mut self.derived_values,
            BlockKind::MeasurementData => &mut self.measurement_data,
            BlockKind::IntrusionData => &mut self.intrusion_data,
            BlockKind::ApplicationData => &mut self.application_data,
            BlockKind::LocalIo => &mut self.local_io,
        }
    }
}

/// The data-output header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct DataHeader {
    /// `b'V'` or `b'R'` (release); other values are kept as data.
    pub version_indicator: u8,
    /// Version major.
    pub version_major: u8,
    /// Version minor.
    pub version_minor: u8,
    /// Version release.
    pub version_release: u8,
    /// Device serial number.
    pub serial_number: u32,
    /// System plug serial number.
    pub system_plug_serial: u32,
    /// Data-output channel (0–3).
    pub channel: u8,
    /// Increments per instance produced by this channel.
    pub sequence: u32,
    /// Scan number.
    pub scan_number: u32,
    /// Days since 1972-01-01 ([`DATE_EPOCH_UNIX_DAYS`]; or since power-on without time sync);
    /// [`stamp_to_unix_ms`] converts it with `time_ms` to Unix time.
    pub date_days: u16,
    /// Milliseconds since midnight.
    pub time_ms: u32,
    /// Where the blocks are.
    pub blocks: BlockTable,
}

fn block_ref(i: &[u8]) -> NomResult<'_, BlockRef> {
    let (i, (offset, size)) = (le_u16, le_u16).parse(i)?;
    Ok((i, BlockRef { offset, size }))
}

/// Parses the header; the caller has checked that `i` holds at least [`DATA_HEADER_LEN`] bytes.
pub(crate) fn parse_data_header(i: &[u8]) -> NomResult<'_, DataHeader> {
    let (i, (version_indicator, version_major, version_minor, version_release)) =
        (byte, byte, byte, byte).parse(i)?;
    let (i, (serial_number, system_plug_serial, channel, _, sequence, scan_number)) =
        (le_u32, le_u32, byte, take(3usize), le_u32, le_u32).parse(i)?;
    let (i, (date_days, _, time_ms)) = (le_u16, take(2usize), le_u32).parse(i)?;
    let (i, (gss, derived, meas, intr, app, lio)) = (
        block_ref, block_ref, block_ref, block_ref, block_ref, block_ref,
    )
        .parse(i)?;
    Ok((
        i,
        DataHeader {
            version_indicator,
            version_major,
            version_minor,
            version_release,
            serial_number,
            system_plug_serial,
            channel,
            sequence,
            scan_number,
            date_days,
            time_ms,
            blocks: BlockTable {
                general_system_state: gss,
                derived_values: derived,
                measurement_data: meas,
                intrusion_data: intr,
                application_data: app,
                local_io: lio,
            },
        },
    ))
}

impl DataHeader {
    /// Appends the 56 header bytes (reserved bytes zero) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[
            self.version_indicator,
            self.version_major,
            self.version_minor,
            self.version_release,
        ]);
        out.extend_from_slice(&self.serial_number.to_le_bytes());
        out.extend_from_slice(&self.system_plug_serial.to_le_bytes());
        out.extend_from_slice(&[self.channel, 0, 0, 0]);
        out.extend_from_slice(&self.sequence.to_le_bytes());
        out.extend_from_slice(&self.scan_number.to_le_bytes());
        out.extend_from_slice(&self.date_days.to_le_bytes());
        out.extend_from_slice(&[0, 0]);
        out.extend_from_slice(&self.time_ms.to_le_bytes());
        for kind in BlockKind::ALL {
            let b = self.blocks.get(kind);
            out.extend_from_slice(&b.offset.to_le_bytes());
            out.extend_from_slice(&b.size.to_le_bytes());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_date_epoch_is_1972_01_01() {
        // 1970 and 1971 have 365 days each.
        assert_eq!(DATE_EPOCH_UNIX_DAYS, 2 * 365);
        assert_eq!(DATE_EPOCH_UNIX_SECS, 63_072_000);
        assert_eq!(stamp_to_unix_ms(0, 0), 63_072_000_000);
        assert_eq!(unix_ms_to_stamp(63_072_000_000), (0, 0));
        assert_eq!(unix_ms_to_stamp(0), (0, 0));
    }

    #[test]
    fn stamps_match_the_documented_example() {
        // sick-protocol.md §2: date 18071 / time 81588594 ↔ 2021-06-23 22:39:48.594 UTC.
        assert_eq!(stamp_to_unix_ms(18_071, 81_588_594), 1_624_487_988_594);
        assert_eq!(unix_ms_to_stamp(1_624_487_988_594), (18_071, 81_588_594));
    }

    #[test]
    fn stamps_round_trip_and_overflowing_time_runs_into_the_next_day() {
        for (d, t) in [(0, 1), (1, 0), (20_070, 36_001_260), (u16::MAX, 86_399_999)] {
            assert_eq!(unix_ms_to_stamp(stamp_to_unix_ms(d, t)), (d, t));
        }
        assert_eq!(stamp_to_unix_ms(0, 86_400_001), stamp_to_unix_ms(1, 1));
        assert!(stamp_to_unix_ms(u16::MAX, u32::MAX) < u64::MAX);
        // One day past the last u16 day wraps to day 0.
        assert_eq!(
            unix_ms_to_stamp(stamp_to_unix_ms(u16::MAX, 0) + MS_PER_DAY),
            (0, 0)
        );
    }
}
