//! The 24-byte header that starts every UDP datagram of the data output (sick-protocol.md §1).
//!
//! Unlike SICK's drivers we check the `"MS3 "` marker and the `"MD"` protocol tag, and a
//! fragment that does not fit inside its own announced total length is malformed.

use nom::Parser;
use nom::bytes::complete::take;
use nom::number::complete::{le_u32, u8 as byte};
use thiserror::Error;

use super::NomResult;

/// Length of the datagram header.
pub const HEADER_LEN: usize = 24;
/// Largest fragment payload the scanners send: 1460-byte UDP payloads fit a 1500-byte MTU.
pub const MAX_FRAGMENT_PAYLOAD: usize = 1436;
/// The datagram marker at offset 0.
pub const MARKER: [u8; 4] = *b"MS3 ";
/// The protocol tag at offset 4.
pub const PROTOCOL: [u8; 2] = *b"MD";
/// Protocol major version the scanners send (observed on a nanoScan3).
pub const VERSION_MAJOR: u8 = 1;
/// Protocol minor version the scanners send (observed on a nanoScan3).
pub const VERSION_MINOR: u8 = 0;

/// Byte ranges of the header fields.
pub mod field {
    use core::ops::Range;
    /// ASCII `"MS3 "`.
    pub const MARKER: Range<usize> = 0..4;
    /// ASCII `"MD"`.
    pub const PROTOCOL: Range<usize> = 4..6;
    /// Protocol major version.
    pub const MAJOR: usize = 6;
    /// Protocol minor version.
    pub const MINOR: usize = 7;
    /// Total length of the reassembled instance, u32 LE.
    pub const TOTAL_LENGTH: Range<usize> = 8..12;
    /// Identification shared by all fragments of one instance, u32 LE.
    pub const IDENTIFICATION: Range<usize> = 12..16;
    /// Offset of this payload inside the instance, u32 LE.
    pub const FRAGMENT_OFFSET: Range<usize> = 16..20;
    /// Reserved, sent as zero.
    pub const RESERVED: Range<usize> = 20..24;
}

/// The fields of a datagram header (marker and tag are validated, not stored).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct DatagramHeader {
    /// Protocol major version.
    pub major: u8,
    /// Protocol minor version.
    pub minor: u8,
    /// Length of the complete instance, excluding all datagram headers.
    pub total_length: u32,
    /// Same in every fragment of one instance.
    pub identification: u32,
    /// Where this datagram's payload goes inside the instance.
    pub fragment_offset: u32,
}

/// Why a datagram was not accepted.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum DatagramError {
    /// Shorter than the 24-byte header.
    #[error("datagram truncated: {found} bytes, the header needs {needed}")]
    Truncated {
        /// Bytes needed.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first four bytes are not `"MS3 "`.
    #[error(
        "bad datagram marker: expected 4D 53 33 20 (\"MS3 \"), found {}",
        hex(found)
    )]
    BadMarker {
        /// The bytes found at offset 0.
        found: [u8; 4],
    },
    /// Bytes 4–5 are not `"MD"`.
    #[error("bad protocol tag: expected 4D 44 (\"MD\"), found {}", hex(found))]
    BadProtocol {
        /// The bytes found at offset 4.
        found: [u8; 2],
    },
    /// A header with no payload cannot contribute to any instance.
    #[error("datagram has no payload (identification {identification})")]
    EmptyPayload {
        /// Identification of the datagram.
        identification: u32,
    },
    /// The payload reaches past the total length the header itself announces.
    #[error(
        "fragment at offset {offset} with {payload_len} bytes ends past the total length {total_length}"
    )]
    FragmentOutOfBounds {
        /// Fragment offset from the header.
        offset: u32,
        /// Payload bytes present.
        payload_len: usize,
        /// Total length from the header.
        total_length: u32,
    },
}

/// Formats bytes as space-separated upper-case hex for error messages.
pub(crate) fn hex(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The raw header fields: marker, protocol tag, major, minor, total, identification, offset.
type RawHeader<'a> = (&'a [u8], &'a [u8], u8, u8, u32, u32, u32);

fn header_fields(i: &[u8]) -> NomResult<'_, RawHeader<'_>> {
    let (i, (marker, proto, major, minor, total, id, off, _reserved)) = (
        take(4usize),
        take(2usize),
        byte,
        byte,
        le_u32,
        le_u32,
        le_u32,
        take(4usize),
    )
        .parse(i)?;
    Ok((i, (marker, proto, major, minor, total, id, off)))
}

/// Parses one datagram into its header and fragment payload (borrowed from `datagram`).
pub fn parse_datagram(datagram: &[u8]) -> Result<(DatagramHeader, &[u8]), DatagramError> {
    let truncated = DatagramError::Truncated {
        needed: HEADER_LEN,
        found: datagram.len(),
    };
    if datagram.len() < HEADER_LEN {
        return Err(truncated);
    }
    let (payload, (marker, proto, major, minor, total_length, identification, fragment_offset)) =
        header_fields(datagram).map_err(|_| truncated)?;
    if marker != MARKER {
        let mut found = [0; 4];
        found.copy_from_slice(marker);
        return Err(DatagramError::BadMarker { found });
    }
    if proto != PROTOCOL {
        return Err(DatagramError::BadProtocol {
            found: [proto[0], proto[1]],
        });
    }
    if payload.is_empty() {
        return Err(DatagramError::EmptyPayload { identification });
    }
    let end = u64::from(fragment_offset) + payload.len() as u64;
    if end > u64::from(total_length) {
        return Err(DatagramError::FragmentOutOfBounds {
            offset: fragment_offset,
            payload_len: payload.len(),
            total_length,
        });
    }
    let header = DatagramHeader {
        major,
        minor,
        total_length,
        identification,
        fragment_offset,
    };
    Ok((header, payload))
}

impl DatagramHeader {
    /// Appends the 24 header bytes (marker, tag, fields, zero reserved bytes) to `out`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&MARKER);
        out.extend_from_slice(&PROTOCOL);
        out.push(self.major);
        out.push(self.minor);
        out.extend_from_slice(&self.total_length.to_le_bytes());
        out.extend_from_slice(&self.identification.to_le_bytes());
        out.extend_from_slice(&self.fragment_offset.to_le_bytes());
        out.extend_from_slice(&[0; 4]);
    }
}
