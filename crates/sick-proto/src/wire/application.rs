//! The application data block: inputs, then outputs (sick-protocol.md §5.3).
//!
//! The sources disagree on several output offsets and on velocity signedness, so the block is
//! kept raw; accessors exist only for the fields SICK's driver, Wireshark and the Rust port agree
//! on, and return `None` when the block is too short to hold them.

use super::{le16, le32};

/// Byte offsets of the fields the sources agree on.
pub mod field {
    /// Unsafe input sources, u32.
    pub const UNSAFE_INPUT_SOURCES: usize = 0;
    /// Unsafe input flags, u32.
    pub const UNSAFE_INPUT_FLAGS: usize = 4;
    /// 20 × u16 monitoring case numbers (inputs).
    pub const INPUT_MONITORING_CASES: usize = 12;
    /// Monitoring case flags (inputs), u32.
    pub const INPUT_MONITORING_CASE_FLAGS: usize = 52;
    /// Evaluation path outputs, u32.
    pub const EVAL_OUT: usize = 140;
    /// Eval-out is-safe bits, u32.
    pub const EVAL_OUT_IS_SAFE: usize = 144;
    /// Eval-out valid bits, u32.
    pub const EVAL_OUT_VALID: usize = 148;
    /// 20 × u16 monitoring case numbers (outputs).
    pub const OUTPUT_MONITORING_CASES: usize = 152;
}

/// Number of monitoring case numbers in each list.
pub const MONITORING_CASES: usize = 20;

/// Zero-copy view over a present application block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Application<'a> {
    raw: &'a [u8],
}

impl<'a> Application<'a> {
    /// Wraps the bytes of the block (already bounds-checked against the instance).
    pub(crate) fn new(raw: &'a [u8]) -> Self {
        Application { raw }
    }
    /// The raw block.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.raw
    }
    fn u32_at(&self, at: usize) -> Option<u32> {
        (self.raw.len() >= at + 4).then(|| le32(self.raw, at))
    }
    fn cases_at(&self, at: usize) -> Option<[u16; MONITORING_CASES]> {
        if self.raw.len() < at + 2 * MONITORING_CASES {
            return None;
        }
        let mut out = [0u16; MONITORING_CASES];
        for (k, slot) in out.iter_mut().enumerate() {
            *slot = le16(self.raw, at + 2 * k);
        }
        Some(out)
    }
    /// Unsafe input sources (32 bits).
    pub fn unsafe_input_sources(&self) -> Option<u32> {
        self.u32_at(field::UNSAFE_INPUT_SOURCES)
    }
    /// Unsafe input flags.
    pub fn unsafe_input_flags(&self) -> Option<u32> {
        self.u32_at(field::UNSAFE_INPUT_FLAGS)
    }
    /// Monitoring case numbers of the inputs.
    pub fn input_monitoring_cases(&self) -> Option<[u16; MONITORING_CASES]> {
        self.cases_at(field::INPUT_MONITORING_CASES)
    }
    /// Monitoring case flags of the inputs (bit per case).
    pub fn input_monitoring_case_flags(&self) -> Option<u32> {
        self.u32_at(field::INPUT_MONITORING_CASE_FLAGS)
    }
    /// Evaluation path outputs (20 bits).
    pub fn eval_out(&self) -> Option<u32> {
        self.u32_at(field::EVAL_OUT)
    }
    /// Which eval-out bits are safe.
    pub fn eval_out_is_safe(&self) -> Option<u32> {
        self.u32_at(field::EVAL_OUT_IS_SAFE)
    }
    /// Which eval-out bits are valid.
    pub fn eval_out_valid(&self) -> Option<u32> {
        self.u32_at(field::EVAL_OUT_VALID)
    }
    /// Monitoring case numbers of the outputs.
    pub fn output_monitoring_cases(&self) -> Option<[u16; MONITORING_CASES]> {
        self.cases_at(field::OUTPUT_MONITORING_CASES)
    }
}
