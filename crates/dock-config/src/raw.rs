//! The file as written: serde structs that mirror the TOML one to one.
//!
//! Every table denies unknown keys. Values whose meaning is checked later keep their span
//! (`Spanned`) so that the check can name the line. Optional keys are `Option` here; defaults
//! are applied during validation, where they are documented.

use std::net::{Ipv4Addr, SocketAddr};
use std::ops::Range;

use dock_detect::{DetectorParams, ReflectivityStatistic, ThresholdMode};
use serde::Deserialize;
use toml::Spanned;

/// The whole file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawConfig {
    pub api: Option<RawApi>,
    pub http: Option<RawHttp>,
    pub daemon: Option<RawDaemon>,
    #[serde(default)]
    pub scanner: Vec<Spanned<RawScanner>>,
    pub codes: Option<Spanned<RawCodes>>,
    #[serde(default)]
    pub station: Vec<Spanned<RawStation>>,
    pub detector: Option<RawDetector>,
    pub mqtt: Option<Spanned<RawMqtt>>,
}

/// `[mqtt]`: the fleet bridge.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMqtt {
    pub broker: Spanned<String>,
    pub vehicle: Spanned<String>,
    pub ca_file: Option<Spanned<String>>,
    pub username: Option<Spanned<String>>,
    pub password_file: Option<Spanned<String>>,
    pub rate_hz: Option<Spanned<u64>>,
    pub keep_alive_s: Option<Spanned<u64>>,
}

/// Only the station part of a file; other top-level tables are ignored (for scene files that
/// reuse a dockd configuration's stations).
#[derive(Debug, Deserialize)]
pub(crate) struct RawStationsOnly {
    pub codes: Option<Spanned<RawCodes>>,
    #[serde(default)]
    pub station: Vec<Spanned<RawStation>>,
    pub detector: Option<RawDetector>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawApi {
    pub listen: Option<SocketAddr>,
    pub max_clients: Option<Spanned<u64>>,
    pub max_line_bytes: Option<Spanned<u64>>,
    pub subscriber_queue: Option<Spanned<u64>>,
    pub max_verify_scans: Option<Spanned<u64>>,
    pub max_verify_timeout_ms: Option<Spanned<u64>>,
    pub idle_timeout_ms: Option<Spanned<u64>>,
    pub token_file: Option<Spanned<String>>,
    pub socket: Option<Spanned<String>>,
    pub socket_group: Option<Spanned<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawHttp {
    pub listen: SocketAddr,
    pub max_clients: Option<Spanned<u64>>,
    pub max_header_bytes: Option<Spanned<u64>>,
    pub request_timeout_ms: Option<Spanned<u64>>,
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
    pub source: Option<Spanned<String>>,
    pub source_release_ms: Option<Spanned<u64>>,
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

/// `statistic` in `[detector]`.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum RawStatistic {
    ModeMean,
    Median,
}

impl From<RawStatistic> for ReflectivityStatistic {
    fn from(r: RawStatistic) -> Self {
        match r {
            RawStatistic::ModeMean => ReflectivityStatistic::ModeMean,
            RawStatistic::Median => ReflectivityStatistic::Median,
        }
    }
}

/// `threshold_mode` in `[detector]`.
#[derive(Clone, Copy, Debug, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum RawThresholdMode {
    Fixed,
    ReflectorBit,
    Adaptive,
}

impl From<RawThresholdMode> for ThresholdMode {
    fn from(r: RawThresholdMode) -> Self {
        match r {
            RawThresholdMode::Fixed => ThresholdMode::Fixed,
            RawThresholdMode::ReflectorBit => ThresholdMode::ReflectorBit,
            RawThresholdMode::Adaptive => ThresholdMode::Adaptive,
        }
    }
}

/// Declares `[detector]`: one optional key per field of `DetectorParams`, same name and unit.
macro_rules! detector_table {
    ($($field:ident: $ty:ty),* $(,)?) => {
        /// `[detector]`: every key optional, defaulting to `DetectorParams::default()`.
        #[derive(Debug, Default, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub(crate) struct RawDetector {
            $(pub $field: Option<Spanned<$ty>>,)*
        }

        impl RawDetector {
            /// The defaults with every given key applied, and the span of each given key.
            pub(crate) fn apply(&self) -> (DetectorParams, Vec<(&'static str, Range<usize>)>) {
                let mut p = DetectorParams::default();
                let mut given = Vec::new();
                $(
                    if let Some(v) = &self.$field {
                        p.$field = (*v.get_ref()).into();
                        given.push((stringify!($field), v.span()));
                    }
                )*
                (p, given)
            }
        }

        /// The keys of `[detector]`, in declaration order.
        #[cfg(test)]
        pub(crate) const DETECTOR_KEYS: &[&str] = &[$(stringify!($field)),*];
    };
}

detector_table! {
    min_range_m: f64,
    max_range_m: f64,
    noise_sigma_m: f64,
    noise_sigma_per_m: f64,
    tape_bias_m: f64,
    tape_range_correction_m: f64,
    tape_self_calibration: bool,
    break_lambda_deg: f64,
    break_sigma_k: f64,
    max_gap_beams: usize,
    split_min_m: f64,
    split_sigma_k: f64,
    min_segment_points: usize,
    length_tol_m: f64,
    subface_guard: f64,
    min_subface_points: usize,
    statistic: RawStatistic,
    threshold_mode: RawThresholdMode,
    reflectivity_threshold: f64,
    min_separability: f64,
    min_contrast: f64,
    min_code_margin: f64,
    min_bit_contrast: f64,
    angle_tol_deg: f64,
    corner_tol_m: f64,
    marker_spacing_tol_m: f64,
    marker_yaw_tol_deg: f64,
    max_iterations: usize,
    outlier_sigma_k: f64,
    max_rms_m: f64,
    min_fit_points: usize,
    motion_track: bool,
    marker_degraded_margin: f64,
    marker_health_window: usize,
    marker_unreadable_after: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every field of `DetectorParams` is a `[detector]` key: a field added to the detector
    /// without a key here fails this test (the field names are read from its `Debug` output).
    #[test]
    fn detector_table_covers_every_detector_param() {
        let debug = format!("{:?}", DetectorParams::default());
        let inner = debug
            .trim_start_matches("DetectorParams {")
            .trim_end_matches('}');
        let fields: Vec<&str> = inner
            .split(", ")
            .filter_map(|kv| kv.split(':').next())
            .map(str::trim)
            .filter(|k| !k.is_empty())
            .collect();
        assert_eq!(fields, DETECTOR_KEYS);
    }
}
