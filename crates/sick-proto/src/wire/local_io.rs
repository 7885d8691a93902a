//! The local inputs/outputs block (table slot at header offset 52): 64 bytes on a nanoScan3,
//! decoded by no driver, so we expose it raw.

/// Zero-copy view over a present local I/O block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalIo<'a> {
    raw: &'a [u8],
}

impl<'a> LocalIo<'a> {
    /// Wraps the bytes of the block (already bounds-checked against the instance).
    pub(crate) fn new(raw: &'a [u8]) -> Self {
        LocalIo { raw }
    }
    /// The raw block.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.raw
    }
}
