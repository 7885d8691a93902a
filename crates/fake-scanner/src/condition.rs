//! Scene keys that make the device report health conditions at chosen scans, flag beams, leave
//! out the general system state block, and wear a marker's tape over the scene.
//!
//! ```toml
//! general_system_state = true          # false: the scans carry no such block
//!
//! [[condition]]
//! name = "contamination_warning"       # a general system state condition (below)
//! from_scan = 10                       # first scan (0-based, per scanner) that reports it
//! to_scan = 40                         # first scan that no longer does (absent: never cleared)
//! scanner = "front"                    # absent: every scanner
//! beams = [400, 520]                   # contamination conditions: flag these beams too [from, to)
//!
//! [[wear]]
//! station = "AS1"
//! marker = "left"
//! from_scan = 0                        # the tape reflects fully up to here
//! to_scan = 300                        # ... and `loss` less from here on, linearly between
//! loss = 0.6                           # fraction of the tape's return lost (0..1)
//! ```
//!
//! Condition names: `run_mode` (set by default: a condition entry with `value = false` clears
//! it), `standby`, `contamination_warning`, `contamination_error`, `reference_contour`,
//! `manipulation`, `application_error`, `device_error`.

use serde::Deserialize;

use crate::scene::PlacedStation;

/// Most `[[condition]]` and `[[wear]]` entries a scene may hold (each is checked per scan).
pub const MAX_ENTRIES: usize = 64;

/// The general system state byte-0 / byte-15 bits by name: (byte, mask).
const CONDITIONS: [(&str, bool, u8); 8] = [
    ("run_mode", false, 0x01),
    ("standby", false, 0x02),
    ("contamination_warning", false, 0x04),
    ("contamination_error", false, 0x08),
    ("reference_contour", false, 0x10),
    ("manipulation", false, 0x20),
    ("application_error", true, 0x01),
    ("device_error", true, 0x02),
];

/// The beam status bit "contamination warning" (sick-protocol.md §4).
const BEAM_CONTAMINATION_WARNING: u8 = 0x20;
/// The beam status bit "contamination".
const BEAM_CONTAMINATION: u8 = 0x10;

/// A `[[condition]]` table as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct ConditionFile {
    name: String,
    from_scan: usize,
    to_scan: Option<usize>,
    #[serde(default = "yes")]
    value: bool,
    scanner: Option<String>,
    beams: Option<[usize; 2]>,
}

fn yes() -> bool {
    true
}

/// A `[[wear]]` table as written.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct WearFile {
    station: String,
    marker: String,
    from_scan: usize,
    to_scan: usize,
    loss: f64,
}

/// One condition reported over a range of scans.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Condition {
    /// Its name (one of the eight).
    pub name: String,
    /// Byte 15 (errors) rather than byte 0.
    error_byte: bool,
    mask: u8,
    /// Scans `from..to` (per scanner) report it.
    pub scans: std::ops::Range<usize>,
    /// The value reported in that range.
    pub value: bool,
    /// Only this scanner (index), or all.
    pub scanner: Option<usize>,
    /// Beams `from..to` carry the condition's beam flag (contamination conditions).
    pub beams: Option<std::ops::Range<usize>>,
}

/// One marker's tape wearing over a range of scans.
#[derive(Clone, Debug, PartialEq)]
pub struct Wear {
    /// Station index in the scene.
    pub station: usize,
    /// Marker index in the station model.
    pub marker: usize,
    /// Wear starts at this scan ...
    pub from_scan: usize,
    /// ... and is complete at this one.
    pub to_scan: usize,
    /// Fraction of the tape's return lost when complete.
    pub loss: f64,
}

/// What the scene makes the device report about itself, and its markers' wear.
#[derive(Clone, Debug, PartialEq)]
pub struct DeviceHealth {
    /// Whether the scans carry the general system state block.
    pub general_system_state: bool,
    /// The conditions.
    pub conditions: Vec<Condition>,
    /// The wear.
    pub wear: Vec<Wear>,
}

impl Default for DeviceHealth {
    fn default() -> Self {
        DeviceHealth {
            general_system_state: true,
            conditions: Vec::new(),
            wear: Vec::new(),
        }
    }
}

impl DeviceHealth {
    /// Checks and resolves the tables: a message naming the entry on error.
    pub(crate) fn parse(
        general_system_state: Option<bool>,
        conditions: &[ConditionFile],
        wear: &[WearFile],
        scanners: &[String],
        stations: &[PlacedStation],
    ) -> Result<DeviceHealth, (String, String)> {
        if conditions.len() > MAX_ENTRIES || wear.len() > MAX_ENTRIES {
            return Err((
                "condition".into(),
                format!("at most {MAX_ENTRIES} [[condition]] and [[wear]] entries"),
            ));
        }
        let mut out = DeviceHealth {
            general_system_state: general_system_state.unwrap_or(true),
            ..DeviceHealth::default()
        };
        for (i, c) in conditions.iter().enumerate() {
            out.conditions.push(condition(i, c, scanners)?);
        }
        for (i, w) in wear.iter().enumerate() {
            out.wear.push(wear_entry(i, w, stations)?);
        }
        Ok(out)
    }

    /// Byte 0 and byte 15 of scanner `scanner`'s scan `k` (run mode set unless a condition
    /// clears it).
    pub fn flags(&self, scanner: usize, k: usize) -> (u8, u8) {
        let (mut state, mut errors) = (0x01u8, 0u8);
        for c in self.active(scanner, k) {
            let byte = if c.error_byte {
                &mut errors
            } else {
                &mut state
            };
            if c.value {
                *byte |= c.mask;
            } else {
                *byte &= !c.mask;
            }
        }
        (state, errors)
    }

    /// The beam status bits the conditions add to beam `beam` of scanner `scanner`'s scan `k`.
    pub fn beam_flags(&self, scanner: usize, k: usize, beam: usize) -> u8 {
        let mut flags = 0;
        for c in self.active(scanner, k) {
            if c.value && c.beams.as_ref().is_some_and(|b| b.contains(&beam)) {
                flags |= match c.name.as_str() {
                    "contamination_warning" => BEAM_CONTAMINATION_WARNING,
                    "contamination_error" => BEAM_CONTAMINATION,
                    _ => 0,
                };
            }
        }
        flags
    }

    /// Whether any condition flags beams.
    pub fn flags_beams(&self) -> bool {
        self.conditions.iter().any(|c| c.beams.is_some())
    }

    /// The factor on the tape's return of marker `marker` of station `station` at scan `k`.
    pub fn tape_factor(&self, station: usize, marker: usize, k: usize) -> f64 {
        let mut f = 1.0;
        for w in &self.wear {
            if w.station != station || w.marker != marker || k < w.from_scan {
                continue;
            }
            let span = w.to_scan.saturating_sub(w.from_scan).max(1) as f64;
            let t = ((k - w.from_scan) as f64 / span).min(1.0);
            f *= 1.0 - w.loss * t;
        }
        f
    }

    fn active(&self, scanner: usize, k: usize) -> impl Iterator<Item = &Condition> {
        self.conditions
            .iter()
            .filter(move |c| c.scans.contains(&k) && c.scanner.is_none_or(|s| s == scanner))
    }
}

fn condition(
    i: usize,
    c: &ConditionFile,
    scanners: &[String],
) -> Result<Condition, (String, String)> {
    let key = format!("condition[{i}]");
    let Some(&(_, error_byte, mask)) = CONDITIONS.iter().find(|(n, ..)| *n == c.name) else {
        let names: Vec<&str> = CONDITIONS.iter().map(|(n, ..)| *n).collect();
        return Err((
            key,
            format!(
                "unknown condition {:?}; one of {}",
                c.name,
                names.join(", ")
            ),
        ));
    };
    let to = c.to_scan.unwrap_or(usize::MAX);
    if to <= c.from_scan {
        return Err((
            key,
            format!("to_scan {to} must follow from_scan {}", c.from_scan),
        ));
    }
    let scanner = match &c.scanner {
        None => None,
        Some(name) => Some(
            scanners
                .iter()
                .position(|s| s == name)
                .ok_or_else(|| (key.clone(), format!("no scanner {name:?} in the scene")))?,
        ),
    };
    let beams = match c.beams {
        None => None,
        Some([a, b]) if a < b => Some(a..b),
        Some([a, b]) => return Err((key, format!("beams [{a}, {b}] is empty"))),
    };
    Ok(Condition {
        name: c.name.clone(),
        error_byte,
        mask,
        scans: c.from_scan..to,
        value: c.value,
        scanner,
        beams,
    })
}

fn wear_entry(
    i: usize,
    w: &WearFile,
    stations: &[PlacedStation],
) -> Result<Wear, (String, String)> {
    let key = format!("wear[{i}]");
    let (si, st) = stations
        .iter()
        .enumerate()
        .find(|(_, s)| s.model.name == w.station)
        .ok_or_else(|| {
            (
                key.clone(),
                format!("no station {:?} in the scene", w.station),
            )
        })?;
    let marker = st
        .model
        .markers
        .iter()
        .position(|m| m.name == w.marker)
        .ok_or_else(|| {
            (
                key.clone(),
                format!("station {} has no marker {:?}", w.station, w.marker),
            )
        })?;
    if !(0.0..=1.0).contains(&w.loss) {
        return Err((key, format!("loss {} must be in [0, 1]", w.loss)));
    }
    if w.to_scan < w.from_scan {
        return Err((
            key,
            format!("to_scan {} before from_scan {}", w.to_scan, w.from_scan),
        ));
    }
    Ok(Wear {
        station: si,
        marker,
        from_scan: w.from_scan,
        to_scan: w.to_scan,
        loss: w.loss,
    })
}
