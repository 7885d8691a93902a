//! The file as written: serde structs that mirror the TOML one to one.
//!
//! Every table denies unknown keys. Values whose meaning is checked later keep their span
//! (`Spanned`) so that the check can name the line. Optional keys are `Option` here; defaults
//! are applied during validation, where they are documented.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};

use serde::Deserialize;
use toml::Spanned;

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawConfig {
    pub api: Option<RawApi>,
    pub daemon: Option<RawDaemon>,
    #[serde(default)]
    pub scanner: Vec<Spanned<RawScanner>>,
    pub codes: Option<Spanned<RawCodes>>,
    #[serde(default)]
    pub station: Vec<Spanned<RawStation>>,
}

/// Only the station part of a file; other top-level tables are ignored (for scene files that
/// reuse a dockd configuration's stations).
#[derive(Debug, Deserialize)]
pub(crate) struct RawStationsOnly {
    pub codes: Option<Spanned<RawCodes>>,
    #[serde(default)]
    pub station: Vec<Spanned<RawStation>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawApi {
    pub listen: Option<SocketAddr>,
    pub max_clients: Option<Spanned<u64>>,
    pub max_line_bytes: Option<Spanned<u64>>,
    pub subscriber_queue: Option<Spanned<u64>>,
    pub max_verify_scans: Option<Spanned<u64>>,
    pub max_verify_timeout_ms: Option<Spanned<u64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDaemon {
    pub fusion_window_ms: Option<Spanned<u64>>,
    pub reassembly_timeout_ms: Option<Spanned<u64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawScanner {
    pub name: Spanned<String>,
    pub listen: Spanned<SocketAddr>,
    pub source: Option<IpAddr>,
    pub mount: Spanned<RawPose>,
    #[serde(default)]
    pub upside_down: bool,
    pub cola2: Option<Spanned<RawCola2>>,
}

/// A pose as people type it: metres and degrees.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPose {
    pub x: Spanned<f64>,
    pub y: Spanned<f64>,
    pub yaw_deg: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCola2 {
    pub address: SocketAddr,
    pub host: Ipv4Addr,
    pub channel: Option<Spanned<u64>>,
    pub every_nth: Option<Spanned<u64>>,
    pub start_angle_deg: Option<Spanned<f64>>,
    pub end_angle_deg: Option<Spanned<f64>>,
    pub silence_timeout_ms: Option<Spanned<u64>>,
    pub request_timeout_ms: Option<Spanned<u64>>,
    pub backoff_initial_ms: Option<Spanned<u64>>,
    pub backoff_max_ms: Option<Spanned<u64>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawCodes {
    pub bits: Spanned<u64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawStation {
    pub name: Spanned<String>,
    pub dock: Spanned<RawPose>,
    pub filter_window: Option<Spanned<u64>>,
    #[serde(default)]
    pub marker: Vec<Spanned<RawMarker>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMarker {
    pub name: Spanned<String>,
    pub centre: Spanned<[Spanned<f64>; 2]>,
    pub faces: Spanned<Vec<Spanned<RawFace>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawFace {
    pub code: Spanned<u64>,
    pub from: Spanned<[Spanned<f64>; 2]>,
    pub to: Spanned<[Spanned<f64>; 2]>,
}
