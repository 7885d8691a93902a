//! The scanner's health as its data output reports it (the general system state block, the
//! beams' status bits, the intrusion block), tracked over scans with how long each condition has
//! held; and the DTOs `status` shows it with.
//!
//! [`ScanHealth::from_instance`] reads one scan; [`HealthTracker::update`] keeps the latest and
//! the instant each condition took its value, and says which conditions changed. Both are pure
//! (`now` is an argument), copy fixed-size values only and allocate nothing: the daemon runs them
//! on every scan. The DTOs ([`HealthJson`]) are built only when `status` is asked for.

use std::time::Duration;

use serde::{Deserialize, Serialize};
use sick_proto::Instance;
use sick_proto::wire::intrusion::MAX_PATHS;

/// The beam status bit "contamination" (sick-protocol.md §4).
const BEAM_CONTAMINATION: u8 = 0x10;
/// The beam status bit "contamination warning".
const BEAM_CONTAMINATION_WARNING: u8 = 0x20;

/// The general system state's boolean conditions, in the order of [`Condition::ALL`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Condition {
    /// Byte 0 bit 0: the safety function runs.
    RunMode,
    /// Byte 0 bit 1: standby (sleep) mode.
    Standby,
    /// Byte 0 bit 2: the optics cover is contaminated (warning).
    ContaminationWarning,
    /// Byte 0 bit 3: the optics cover is contaminated (error: the device switches off).
    ContaminationError,
    /// Byte 0 bit 4: reference contour status.
    ReferenceContour,
    /// Byte 0 bit 5: manipulation detected.
    Manipulation,
    /// Byte 15 bit 0: application error.
    ApplicationError,
    /// Byte 15 bit 1: device error.
    DeviceError,
}

/// How many [`Condition`]s there are.
pub const CONDITIONS: usize = 8;

impl Condition {
    /// Every condition, in the order of their bits in [`ScanHealth::conditions`].
    pub const ALL: [Condition; CONDITIONS] = [
        Condition::RunMode,
        Condition::Standby,
        Condition::ContaminationWarning,
        Condition::ContaminationError,
        Condition::ReferenceContour,
        Condition::Manipulation,
        Condition::ApplicationError,
        Condition::DeviceError,
    ];

    /// The name in `status`, `/metrics` and the log (snake case).
    pub fn name(self) -> &'static str {
        match self {
            Condition::RunMode => "run_mode",
            Condition::Standby => "standby",
            Condition::ContaminationWarning => "contamination_warning",
            Condition::ContaminationError => "contamination_error",
            Condition::ReferenceContour => "reference_contour",
            Condition::Manipulation => "manipulation",
            Condition::ApplicationError => "application_error",
            Condition::DeviceError => "device_error",
        }
    }

    /// Whether the condition being set is a fault to act on (everything but `run_mode`, whose
    /// fault is being cleared; see docs/commissioning.md).
    pub fn is_fault_when(self, set: bool) -> bool {
        match self {
            Condition::RunMode => !set,
            _ => set,
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// What one scan says of the scanner's health: fixed-size, `Copy`, read without allocation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ScanHealth {
    /// The scan's number (data-output header), to tell which scan the health is from.
    pub scan_number: u32,
    /// Whether the scan carried a general system state block (all the fields below but the
    /// beam counts and `fields_interrupted` are zero without it).
    pub general_system_state: bool,
    /// The conditions, bit `c as u8` for each [`Condition`] `c`.
    pub conditions: u8,
    /// Safe cut-off paths (bit 0 = path 1), bytes 1–3 of the block.
    pub safe_cut_off_paths: u32,
    /// Non-safe cut-off paths, bytes 4–6.
    pub non_safe_cut_off_paths: u32,
    /// Cut-off paths that require a reset, bytes 7–9.
    pub reset_required_cut_off_paths: u32,
    /// The current monitoring case of tables 1–4.
    pub monitoring_case: [u8; 4],
    /// Beams with the contamination warning status bit; `None` without a measurement block.
    pub beams_contamination_warning: Option<u32>,
    /// Beams with the contamination (error) status bit; `None` without a measurement block.
    pub beams_contamination: Option<u32>,
    /// Cut-off paths (bit 0 = path 1) whose field holds at least one beam; `None` when the
    /// scan carried no intrusion block (or its records do not parse).
    pub fields_interrupted: Option<u32>,
}

impl ScanHealth {
    /// Reads the health of one scan.
    pub fn from_instance(instance: &Instance<'_>) -> ScanHealth {
        let mut h = ScanHealth {
            scan_number: instance.header().scan_number,
            ..ScanHealth::default()
        };
        if let Some(s) = instance.system_state() {
            h.general_system_state = true;
            h.conditions = (s.state_flags & 0x3F) | ((s.error_flags & 0x03) << 6);
            h.safe_cut_off_paths = s.safe_cut_off_paths.0;
            h.non_safe_cut_off_paths = s.non_safe_cut_off_paths.0;
            h.reset_required_cut_off_paths = s.reset_required_cut_off_paths.0;
            h.monitoring_case = s.monitoring_cases;
        }
        if let Some(m) = instance.measurement() {
            // The status byte is the fourth of each 4-byte record.
            let (mut warning, mut error) = (0u32, 0u32);
            for r in m.as_bytes().as_chunks::<4>().0 {
                warning += u32::from(r[3] & BEAM_CONTAMINATION_WARNING != 0);
                error += u32::from(r[3] & BEAM_CONTAMINATION != 0);
            }
            h.beams_contamination_warning = Some(warning);
            h.beams_contamination = Some(error);
        }
        h.fields_interrupted = instance.intrusion().and_then(|i| {
            let mut paths = 0u32;
            for p in i.paths() {
                let p = p.ok()?;
                if p.index < MAX_PATHS && p.flags.iter().any(|&b| b != 0) {
                    paths |= 1 << p.index;
                }
            }
            Some(paths)
        });
        h
    }

    /// Whether condition `c` is set (false without a general system state block).
    pub fn condition(&self, c: Condition) -> bool {
        self.conditions & c.bit() != 0
    }
}

/// A change of one condition between two scans, for the log and the notification.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConditionChange {
    /// Which.
    pub condition: Condition,
    /// Its new value.
    pub set: bool,
    /// How long it held its old value (from the first scan that showed it, or from the first
    /// scan of the tracker).
    pub held: Duration,
}

/// The latest scan's health and when each condition took its value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HealthTracker {
    latest: Option<ScanHealth>,
    /// Per condition, the `now` of the first scan that showed its current value.
    since: [Duration; CONDITIONS],
    /// When the general system state block appeared or went away.
    block_since: Duration,
}

/// What [`HealthTracker::update`] found changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct HealthChanges {
    /// The conditions that changed (bit as in [`ScanHealth::conditions`]).
    pub conditions: u8,
    /// Their values now (same bits).
    pub values: u8,
    /// Per condition that changed, how long it had held its old value.
    pub held: [Duration; CONDITIONS],
    /// Whether the general system state block appeared or went away.
    pub block: bool,
    /// Whether the open cut-off paths, the monitoring case or the interrupted fields changed.
    pub paths: bool,
}

impl HealthChanges {
    /// Whether anything `status` subscribers should hear of changed.
    pub fn any(&self) -> bool {
        self.conditions != 0 || self.block || self.paths
    }

    /// One record per condition that changed, in [`Condition::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = ConditionChange> + '_ {
        Condition::ALL
            .into_iter()
            .filter(|c| self.conditions & c.bit() != 0)
            .map(|c| ConditionChange {
                condition: c,
                set: self.values & c.bit() != 0,
                held: self.held[c as usize],
            })
    }
}

impl HealthTracker {
    /// Takes in `scan` at `now` (the scan's arrival on the caller's clock) and returns what
    /// changed since the scan before. The first scan changes nothing (there is nothing to log).
    pub fn update(&mut self, scan: ScanHealth, now: Duration) -> HealthChanges {
        let Some(old) = self.latest.replace(scan) else {
            self.since = [now; CONDITIONS];
            self.block_since = now;
            return HealthChanges::default();
        };
        let mut ch = HealthChanges {
            conditions: old.conditions ^ scan.conditions,
            values: scan.conditions,
            held: [Duration::ZERO; CONDITIONS],
            block: old.general_system_state != scan.general_system_state,
            paths: (
                old.safe_cut_off_paths,
                old.non_safe_cut_off_paths,
                old.reset_required_cut_off_paths,
                old.monitoring_case,
                old.fields_interrupted,
            ) != (
                scan.safe_cut_off_paths,
                scan.non_safe_cut_off_paths,
                scan.reset_required_cut_off_paths,
                scan.monitoring_case,
                scan.fields_interrupted,
            ),
        };
        if ch.block {
            self.block_since = now;
            // Without the block the conditions are unknown, not cleared: no change is logged.
            ch.conditions = 0;
            self.since = [now; CONDITIONS];
        }
        for c in Condition::ALL {
            if ch.conditions & c.bit() != 0 {
                let i = c as usize;
                ch.held[i] = now.saturating_sub(self.since[i]);
                self.since[i] = now;
            }
        }
        ch
    }

    /// When the general system state block last appeared or went away (or the first scan).
    pub fn block_since(&self) -> Duration {
        self.block_since
    }

    /// The latest scan's health, `None` before the first.
    pub fn latest(&self) -> Option<&ScanHealth> {
        self.latest.as_ref()
    }

    /// Per condition, the `now` of the first scan that showed its current value.
    pub fn since(&self) -> &[Duration; CONDITIONS] {
        &self.since
    }

    /// The DTO at `now` (same clock as `update`'s).
    pub fn to_json(&self, now: Duration) -> Option<HealthJson> {
        self.latest.map(|h| HealthJson::new(&h, &self.since, now))
    }
}

/// The path numbers (1-based) set in a cut-off path bitset.
pub fn path_numbers(bits: u32) -> Vec<u8> {
    (0..24u8)
        .filter(|i| bits & (1 << i) != 0)
        .map(|i| i + 1)
        .collect()
}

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
    /// The DTO of `h`, whose conditions took their values at `since`, at `now`.
    pub fn new(h: &ScanHealth, since: &[Duration; CONDITIONS], now: Duration) -> HealthJson {
        let gss = h.general_system_state;
        let c = |c: Condition| gss.then(|| h.condition(c));
        let ms = |c: Condition| crate::method::millis(now.saturating_sub(since[c as usize]));
        HealthJson {
            scan_number: h.scan_number,
            general_system_state: gss,
            run_mode: c(Condition::RunMode),
            standby: c(Condition::Standby),
            contamination_warning: c(Condition::ContaminationWarning),
            contamination_error: c(Condition::ContaminationError),
            reference_contour: c(Condition::ReferenceContour),
            manipulation: c(Condition::Manipulation),
            application_error: c(Condition::ApplicationError),
            device_error: c(Condition::DeviceError),
            beams_contamination_warning: h.beams_contamination_warning,
            beams_contamination: h.beams_contamination,
            cut_off_paths: gss.then(|| CutOffPathsJson {
                safe: path_numbers(h.safe_cut_off_paths),
                non_safe: path_numbers(h.non_safe_cut_off_paths),
                reset_required: path_numbers(h.reset_required_cut_off_paths),
            }),
            monitoring_case: gss.then_some(h.monitoring_case),
            fields_interrupted: h.fields_interrupted.map(path_numbers),
            since_ms: ConditionsSince {
                run_mode: ms(Condition::RunMode),
                standby: ms(Condition::Standby),
                contamination_warning: ms(Condition::ContaminationWarning),
                contamination_error: ms(Condition::ContaminationError),
                reference_contour: ms(Condition::ReferenceContour),
                manipulation: ms(Condition::Manipulation),
                application_error: ms(Condition::ApplicationError),
                device_error: ms(Condition::DeviceError),
            },
        }
    }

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
    /// `ok`, `degraded` (a face's bit reads with less margin than
    /// `[marker_health] degraded_margin`), `unreadable` (a marker the station showed before
    /// was not read in the last `[marker_health] unreadable_after` detections of the station),
    /// or `unknown` (too few detections yet).
    pub state: MarkerHealthState,
    /// The weakest marker (degraded or unreadable); null when `ok`.
    #[serde(default)]
    pub marker: Option<String>,
    /// Its weakest face (0-based, in the marker's model order); null when `ok` or unreadable.
    #[serde(default)]
    pub face: Option<usize>,
    /// The bit of that face read with the least margin (0 = most significant, at the face's
    /// `from`); null when `ok` or unreadable.
    #[serde(default)]
    pub bit: Option<u32>,
    /// The weakest face's margin over the last detections: the bit's reflectivity statistic's
    /// distance from the scan's threshold, as a fraction of half the tape/paper contrast (1 ≈
    /// as clear as the classes' means; the detector refuses a face below its
    /// `min_code_margin`). Null before a face was read.
    #[serde(default)]
    pub margin: Option<f64>,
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
