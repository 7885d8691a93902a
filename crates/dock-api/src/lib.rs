//! dockd's pure core above the detector, shared by the daemon, `dockctl` and the studies.
//!
//! - [`pipeline`]: a reassembled data-output instance → the detector → a [`json::DetectLine`]
//!   (with [`pipeline::to_scan`], the beams as the detector sees them). `now` is an argument.
//! - [`beams`]: the `beams` notification (every beam of a scan, for the bridges' scans).
//! - [`health`]: the scanner's health from its scans (conditions, beams flagged, cut-off paths)
//!   and the markers' health DTO.
//! - [`clock`]: the scanner clock on the host clock (a software PLL, pure).
//! - [`json`], [`picture`], [`live`], [`method`], [`rpc`]: the API contract
//!   (`dock-contract`), re-exported under these paths, with what makes its values from the
//!   detector's types beside it ([`prelude`] brings those extension traits into scope).
//! - [`method`]'s `odometry`, `verify` and `teach` modules hold the checks and measurements
//!   behind those methods; [`stats`] the means and spreads of `verify` and `teach`.
//!
//! Like quinn-proto beside quinn, this crate has no networking code, no runtime and no clock: it
//! depends on neither tokio nor the daemon, so `dockctl` and `dock-study` run the daemon's very
//! pipeline and read its very types without linking either.

#![forbid(unsafe_code)]

pub mod beams;
pub mod clock;
pub mod health;
mod json_ext;
pub mod marker_health;
pub mod method;
mod picture_build;
pub mod pipeline;
mod rpc_lines;
pub mod source_lock;
pub mod stats;
mod status_build;

/// The detect line's DTOs ([`dock_contract::json`]), the detector's types made into them, and
/// the timestamps.
pub mod json {
    pub use crate::json_ext::*;
    pub use dock_contract::json::*;
}

/// The `scan` method's picture ([`dock_contract::picture`]) and its builder.
pub mod picture {
    pub use crate::picture_build::{PictureError, ScanPictureExt};
    pub use dock_contract::picture::*;
}

/// The commissioning page's live frames ([`dock_contract::live`]).
pub mod live {
    pub use dock_contract::live::*;
}

/// The JSON-RPC envelope ([`dock_contract::rpc`]) and the lines the daemon writes.
pub mod rpc {
    pub use crate::rpc_lines::*;
    pub use dock_contract::rpc::*;
}

/// The extension traits that make the contract's values from the detector's and the
/// pipeline's types: `use dock_api::prelude::*` and `PoseJson::from_pose(..)`,
/// `ScanPicture::rebuild(..)`, `Verify::from_samples(..)` read as before.
pub mod prelude {
    pub use crate::json_ext::{PoseJsonExt, TwistJsonExt};
    pub use crate::method::teach::TeachExt;
    pub use crate::method::verify::VerifyExt;
    pub use crate::picture_build::ScanPictureExt;
    pub use crate::status_build::{ClockStatusExt, TapeStatusJsonExt};
}

pub use json::DetectLine;
pub use picture::ScanPicture;
pub use pipeline::{Pipeline, PipelineError, to_scan};
