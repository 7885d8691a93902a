//! `scan`: the latest scan of one scanner as a [`crate::picture::ScanPicture`].

use serde::Deserialize;

/// Largest `scan` reply in bytes, and the line length `dockctl` accepts. The reply is bounded
/// by the protocol: a measurement block holds at most 16 382 beams (65 535 bytes: a 4-byte count,
/// then 4 bytes a beam), so at most that many points (~85 bytes each) and half as many straight
/// segments (~110 bytes each), plus at most `dock_detect::code::MAX_CANDIDATE_FACES` coded faces:
/// 2.5 MB at most. The test `the_largest_possible_reply_fits_the_cap` (in `dock-api`) checks it.
pub const MAX_REPLY_BYTES: usize = 4 << 20;

/// `scan` parameters.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The scanner; may be left out when only one is configured.
    #[serde(default)]
    pub scanner: Option<String>,
}
