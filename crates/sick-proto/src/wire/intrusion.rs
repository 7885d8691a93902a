//! The intrusion ("field interruption") block (sick-protocol.md §5.2).
//!
//! SICK's driver and the Rust port agree on the layout: consecutive records, one per cut-off
//! path, each a u32 LE byte count followed by that many bytes of per-beam flags (LSB first).
//! Wireshark reads it differently, so the block is kept raw and the records are decoded lazily
//! by [`Intrusion::paths`], which reports a record that runs past the block instead of panicking.

use super::le32;

/// Cut-off path records SICK's driver reads (only 20 are used by the devices).
pub const MAX_PATHS: usize = 24;

/// Zero-copy view over a present intrusion block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Intrusion<'a> {
    raw: &'a [u8],
}

/// The per-beam flags of one cut-off path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IntrusionPath<'a> {
    /// 0-based record index (cut-off path `index + 1`).
    pub index: usize,
    /// Flag bytes; bit j of byte k is beam 8k + j.
    pub flags: &'a [u8],
}

impl IntrusionPath<'_> {
    /// Whether beam `beam` lies inside this path's field (false past the flags).
    pub fn beam(&self, beam: usize) -> bool {
        self.flags
            .get(beam / 8)
            .is_some_and(|b| b & (1 << (beam % 8)) != 0)
    }
}

/// A record whose byte count runs past the end of the block.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "intrusion record {index} at block offset {offset} needs {needed} bytes, block has {block_len}"
)]
pub struct IntrusionRecordError {
    /// 0-based record index.
    pub index: usize,
    /// Offset of the record inside the block.
    pub offset: usize,
    /// Bytes the record needs from `offset`.
    pub needed: usize,
    /// Size of the block.
    pub block_len: usize,
}

impl<'a> Intrusion<'a> {
    /// Wraps the bytes of the block (already bounds-checked against the instance).
    pub(crate) fn new(raw: &'a [u8]) -> Self {
        Intrusion { raw }
    }
    /// The raw block.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.raw
    }
    /// Decodes up to [`MAX_PATHS`] records; stops at the end of the block.
    pub fn paths(
        &self,
    ) -> impl Iterator<Item = Result<IntrusionPath<'a>, IntrusionRecordError>> + 'a {
        let raw = self.raw;
        let mut offset = 0usize;
        let mut index = 0usize;
        let mut failed = false;
        core::iter::from_fn(move || {
            if failed || index >= MAX_PATHS || offset >= raw.len() {
                return None;
            }
            let rec_index = index;
            index += 1;
            let fail = |needed| {
                Some(Err(IntrusionRecordError {
                    index: rec_index,
                    offset,
                    needed,
                    block_len: raw.len(),
                }))
            };
            if raw.len() - offset < 4 {
                failed = true;
                return fail(4);
            }
            let count = le32(raw, offset) as usize;
            let start = offset + 4;
            match raw.get(start..start.saturating_add(count)) {
                Some(flags) => {
                    offset = start + count;
                    Some(Ok(IntrusionPath {
                        index: rec_index,
                        flags,
                    }))
                }
                None => {
                    failed = true;
                    fail(4usize.saturating_add(count))
                }
            }
        })
    }
}

/// Appends an intrusion block with one record per entry of `paths` to `out`.
pub fn encode_intrusion(paths: &[&[u8]], out: &mut Vec<u8>) {
    for p in paths {
        out.extend_from_slice(&(p.len() as u32).to_le_bytes());
        out.extend_from_slice(p);
    }
}
