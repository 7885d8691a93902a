//! dockd's API contract: what goes over the wire, and nothing that computes it.
//!
//! - [`endpoint`]: where a client finds the daemon (socket path or address, token file).
//! - [`json`]: the detect line's DTOs and the rounding of every number written.
//! - [`picture`]: [`picture::ScanPicture`], the `scan` method's reply and `dockctl plot`'s input.
//! - [`live`]: the commissioning page's live frames.
//! - [`method`]: every API method's parameters and typed result; [`method::Method`] parses a
//!   request, [`method::Reply`] is what is written back.
//! - [`rpc`]: the JSON-RPC 2.0 envelope (requests, errors, error codes) and
//!   [`rpc::request_line`], the typed request encoder every client uses.
//!
//! A leaf crate: it depends on serde and serde_json only. What makes these values from the
//! detector's types (poses, features, the pipeline's state) is `dock-api`, which re-exports
//! these modules under its own paths (`dock_api::json`, `dock_api::method`, `dock_api::rpc`).

#![forbid(unsafe_code)]

pub mod beams;
pub mod endpoint;
pub mod health;
pub mod json;
pub mod live;
pub mod method;
pub mod picture;
pub mod rpc;

pub use json::DetectLine;
pub use picture::ScanPicture;
