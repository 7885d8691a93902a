//! dockd's pure core above the detector, shared by the daemon, `dockctl` and the studies.
//!
//! - [`pipeline`]: a reassembled data-output instance → the detector → a [`json::DetectLine`]
//!   (with [`pipeline::to_scan`], the beams as the detector sees them). `now` is an argument.
//! - [`beams`]: the `beams` notification (every beam of a scan, for the bridges' scans).
//! - [`health`]: the scanner's health from its scans (conditions, beams flagged, cut-off paths)
//!   and the markers' health DTO.
//! - [`clock`]: the scanner clock on the host clock (a software PLL, pure).
//! - [`json`]: the detect line's DTOs and the rounding of every number written.
//! - [`picture`]: [`picture::ScanPicture`], the `scan` method's reply and `dockctl plot`'s input.
//! - [`method`]: every API method's parameters and typed result; [`method::Method`] parses a
//!   request, [`method::Reply`] is what is written back.
//! - [`rpc`]: the JSON-RPC 2.0 envelope (requests, responses, notifications, error codes).
//! - [`stats`]: the means and spreads of `verify` and `teach`.
//!
//! Like quinn-proto beside quinn, this crate has no networking code, no runtime and no clock: it
//! depends on neither tokio nor the daemon, so `dockctl` and `dock-study` run the daemon's very
//! pipeline and read its very types without linking either.

#![forbid(unsafe_code)]

pub mod beams;
pub mod clock;
pub mod health;
pub mod json;
pub mod live;
pub mod marker_health;
pub mod method;
pub mod picture;
pub mod pipeline;
pub mod rpc;
pub mod source_lock;
pub mod stats;

pub use json::DetectLine;
pub use picture::ScanPicture;
pub use pipeline::{Pipeline, PipelineError, to_scan};
