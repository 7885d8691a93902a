//! A scanner's health and a station's marker health as `status` and the station objects show
//! them. The daemon builds them from its trackers (`dock_api::health`,
//! `dock_api::marker_health`).

use serde::{Deserialize, Serialize};

/// How many boolean conditions the general system state reports (the length of
/// [`HealthJson::conditions`]).
pub const CONDITIONS: usize = 8;

/// A scanner's health in `status` (`ScannerStatus::health`), from its latest scan.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HealthJson {
    /// The device's scan number of the scan this health is from (the latest).
    pub scan_number: u32,
    /// Whether the latest scan carried the general system state block. Without it (the data
    /// output's feature mask leaves it out) the conditions, cut-off paths and monitoring cases
    /// are unknown and null.
    pub general_system_state: bool,
    /// The safety function runs.
    pub run_mode: Option<bool>,
    /// Standby (sleep) mode.
    pub standby: Option<bool>,
    /// The optics cover is contaminated: warning.
    pub contamination_warning: Option<bool>,
    /// The optics cover is contaminated: error.
    pub contamination_error: Option<bool>,
    /// The reference contour status bit.
    pub reference_contour: Option<bool>,
    /// The manipulation status bit.
    pub manipulation: Option<bool>,
    /// Application error.
    pub application_error: Option<bool>,
    /// Device error.
    pub device_error: Option<bool>,
    /// Beams of the latest scan with the contamination warning status bit (null without a
    /// measurement block).
    pub beams_contamination_warning: Option<u32>,
    /// Beams of the latest scan with the contamination status bit.
    pub beams_contamination: Option<u32>,
    /// The open cut-off paths, by path number (1–20); null without the block.
    pub cut_off_paths: Option<CutOffPathsJson>,
    /// The current monitoring case of tables 1–4; null without the block.
    pub monitoring_case: Option<[u8; 4]>,
    /// Cut-off paths (numbers) whose field holds at least one beam, from the intrusion block;
    /// null when the scanner does not send it.
    pub fields_interrupted: Option<Vec<u8>>,
    /// Per condition, milliseconds since the first scan that showed its current value (or
    /// since the block appeared, or since the first scan).
    pub since_ms: ConditionsSince,
}

/// Open cut-off paths by kind (path numbers, 1-based).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CutOffPathsJson {
    /// Safe cut-off paths (bytes 1–3 of the block).
    pub safe: Vec<u8>,
    /// Non-safe cut-off paths (bytes 4–6).
    pub non_safe: Vec<u8>,
    /// Cut-off paths that require a reset (bytes 7–9).
    pub reset_required: Vec<u8>,
}

/// Milliseconds each condition has held its current value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConditionsSince {
    /// `run_mode`.
    pub run_mode: u64,
    /// `standby`.
    pub standby: u64,
    /// `contamination_warning`.
    pub contamination_warning: u64,
    /// `contamination_error`.
    pub contamination_error: u64,
    /// `reference_contour`.
    pub reference_contour: u64,
    /// `manipulation`.
    pub manipulation: u64,
    /// `application_error`.
    pub application_error: u64,
    /// `device_error`.
    pub device_error: u64,
}

impl HealthJson {
    /// The conditions as the scanner reports them, by name (`None`: no block).
    pub fn conditions(&self) -> [(&'static str, Option<bool>); CONDITIONS] {
        [
            ("run_mode", self.run_mode),
            ("standby", self.standby),
            ("contamination_warning", self.contamination_warning),
            ("contamination_error", self.contamination_error),
            ("reference_contour", self.reference_contour),
            ("manipulation", self.manipulation),
            ("application_error", self.application_error),
            ("device_error", self.device_error),
        ]
    }

    /// The worst of the conditions for a one-word summary: "error" (contamination error,
    /// application or device error, manipulation), "warning" (contamination warning, standby,
    /// reference contour, safety function not running), "ok", or "unknown" without the block.
    pub fn level(&self) -> &'static str {
        if !self.general_system_state {
            return "unknown";
        }
        let on = |v: Option<bool>| v == Some(true);
        if on(self.contamination_error)
            || on(self.application_error)
            || on(self.device_error)
            || on(self.manipulation)
        {
            "error"
        } else if on(self.contamination_warning)
            || on(self.standby)
            || on(self.reference_contour)
            || self.run_mode == Some(false)
        {
            "warning"
        } else {
            "ok"
        }
    }
}

/// A station's marker health (`marker_health` of a station object and of `status`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerHealthJson {
    /// `ok`, `degraded` (a face's tape returns more than `[detector] marker_degraded_loss`
    /// less than the best it has shown), `unreadable` (a marker the station showed before was
    /// not read in the last `[detector] marker_unreadable_after` detections of the station),
    /// or `unknown` (too few detections yet).
    pub state: MarkerHealthState,
    /// The weakest marker (degraded or unreadable); null when `ok`.
    #[serde(default)]
    pub marker: Option<String>,
    /// Its weakest face (0-based, in the marker's model order); null when `ok` or unreadable.
    #[serde(default)]
    pub face: Option<usize>,
    /// The dimmest tape bit of that face (0 = most significant, at the face's `from`); null
    /// when `ok` or unreadable.
    #[serde(default)]
    pub bit: Option<u32>,
    /// The weakest face's tape return over its last `marker_health_window` detections as a
    /// fraction of the best it has shown (1: as bright as ever). Null until a face's window
    /// filled, and when unreadable.
    #[serde(default)]
    pub level: Option<f64>,
}

/// The word of [`MarkerHealthJson::state`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MarkerHealthState {
    /// Too few detections to tell.
    #[default]
    Unknown,
    /// Every face reads with margin.
    Ok,
    /// A face's bit reads near the threshold: clean or replace the tape.
    Degraded,
    /// A marker is no longer read.
    Unreadable,
}

impl MarkerHealthState {
    /// The word (as in `status`).
    pub fn name(self) -> &'static str {
        match self {
            MarkerHealthState::Unknown => "unknown",
            MarkerHealthState::Ok => "ok",
            MarkerHealthState::Degraded => "degraded",
            MarkerHealthState::Unreadable => "unreadable",
        }
    }
}
