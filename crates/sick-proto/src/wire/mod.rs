//! One module per record of the UDP data output, each with named byte offsets, a
//! length-checked nom parser and an encoder.
//!
//! Every parser checks the length it needs before it reads, so once a parser has returned `Ok`
//! no accessor of the record it produced can panic. All multi-byte fields are little-endian
//! except the ASCII marker and protocol tag of the datagram header.

pub mod application;
pub mod data_header;
pub mod datagram;
pub mod derived;
pub mod intrusion;
pub mod local_io;
pub mod measurement;
pub mod system_state;

/// The nom result type used by the record parsers: plain nom errors, because every parser
/// checks lengths first and maps a short input to the module's own typed error.
pub(crate) type NomResult<'a, T> = nom::IResult<&'a [u8], T, nom::error::Error<&'a [u8]>>;

/// Reads a little-endian u16 at `at` from a slice whose length the caller has checked.
pub(crate) fn le16(b: &[u8], at: usize) -> u16 {
    match b.get(at..at + 2) {
        Some(s) => u16::from_le_bytes([s[0], s[1]]),
        None => 0,
    }
}

/// Reads a little-endian u32 at `at` from a slice whose length the caller has checked.
pub(crate) fn le32(b: &[u8], at: usize) -> u32 {
    match b.get(at..at + 4) {
        Some(s) => u32::from_le_bytes([s[0], s[1], s[2], s[3]]),
        None => 0,
    }
}
