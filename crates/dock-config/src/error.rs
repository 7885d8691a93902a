//! The configuration error: where (file, line, column, dotted key) and what.

use std::fmt;
use std::path::PathBuf;

/// A configuration file that cannot be used, with the place and the reason.
///
/// Displays as `config/dockd.toml:23:7: station[0].marker[1].faces[0].code: code 9 does not fit
/// in 3 bits (max 7)`: the origin, the line and column where TOML gives one, the dotted key
/// (array indices counted from 0), then what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{origin}{location}{key}{kind}", location = DisplayLocation(*location), key = DisplayKey(key))]
pub struct ConfigError {
    /// The file name (or whatever the caller passed as origin).
    pub origin: String,
    /// Line and column (both from 1), when the error has a place in the text.
    pub location: Option<Location>,
    /// Dotted key such as `station[0].marker[1].faces[0].code`; empty for the whole file.
    pub key: String,
    /// What is wrong (boxed: the error travels up through many `?` and should stay small).
    /// Said in this error's message, so deliberately not its `source()`: an error-chain printer
    /// (anyhow's `{:#}`) would say it twice.
    pub kind: Box<ErrorKind>,
}

/// A place in the configuration text, both counted from 1 (columns in characters).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Location {
    /// Line number, from 1.
    pub line: usize,
    /// Column number in characters, from 1.
    pub column: usize,
}

struct DisplayLocation(Option<Location>);

impl fmt::Display for DisplayLocation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(l) => write!(f, ":{}:{}: ", l.line, l.column),
            None => f.write_str(": "),
        }
    }
}

struct DisplayKey<'a>(&'a str);

impl fmt::Display for DisplayKey<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0.is_empty() {
            Ok(())
        } else {
            write!(f, "{}: ", self.0)
        }
    }
}

/// What is wrong with a configuration, one variant per kind of mistake.
#[derive(Debug, thiserror::Error)]
pub enum ErrorKind {
    /// The file could not be read.
    #[error("cannot read the file: {source}")]
    Read {
        /// The path that was opened.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The file is larger than [`crate::MAX_CONFIG_BYTES`].
    #[error("the file has {size} bytes, more than the limit of {max} for a configuration")]
    TooLarge {
        /// Size of the file in bytes.
        size: u64,
        /// The limit.
        max: usize,
    },
    /// The text is not valid TOML (reported by the TOML parser).
    #[error("TOML syntax: {0}")]
    Syntax(String),
    /// The TOML is valid but does not match the schema: unknown key, wrong type, missing key.
    #[error("{0}")]
    Schema(String),
    /// A required table or key is absent.
    #[error("missing {0}")]
    Missing(&'static str),
    /// A number is NaN or infinite.
    #[error("{value} is not a finite number")]
    NotFinite {
        /// The value as read.
        value: f64,
    },
    /// A number lies outside its allowed range.
    #[error("{value} is out of range: {expected}")]
    OutOfRange {
        /// The value as read, formatted.
        value: String,
        /// The allowed range in words, e.g. "1 to 16".
        expected: String,
    },
    /// Two items of the same kind carry the same name (or listen address).
    #[error("duplicate {what} {name:?} (already used at line {first_line})")]
    Duplicate {
        /// What kind of item: "scanner name", "station name", "marker name", "listen address".
        what: &'static str,
        /// The repeated name.
        name: String,
        /// Line of the first use.
        first_line: usize,
    },
    /// A name is empty.
    #[error("a name must not be empty")]
    EmptyName,
    /// A file path is empty.
    #[error("a file path must not be empty")]
    EmptyPath,
    /// A list has fewer entries than needed.
    #[error("{what} needs at least {min} {items}, found {found}")]
    TooFew {
        /// The list owner, e.g. "a station".
        what: &'static str,
        /// What it lists, e.g. "markers".
        items: &'static str,
        /// The minimum.
        min: usize,
        /// How many there are.
        found: usize,
    },
    /// A list has more entries than a named limit allows.
    #[error("{what} may have at most {max} {items}, found {found}")]
    TooMany {
        /// The list owner, e.g. "a station".
        what: &'static str,
        /// What it lists, e.g. "markers".
        items: &'static str,
        /// The limit.
        max: usize,
        /// How many there are.
        found: usize,
    },
    /// A face code does not fit in the configured number of bits.
    #[error("code {code} does not fit in {bits} bits (max {max})")]
    CodeTooWide {
        /// The code as written.
        code: u64,
        /// `codes.bits`.
        bits: u32,
        /// The largest code that fits.
        max: u64,
    },
    /// A face whose code is 0 has no reflective sub-face, so the detector can never see it.
    #[error("code 0 has no reflective sub-face: the detector finds faces by their reflective tape")]
    CodeZero,
    /// A face whose two ends coincide (or nearly).
    #[error("the face has length {length:.4} m; a face must be at least {min} m long")]
    FaceTooShort {
        /// Length of the face in metres.
        length: f64,
        /// [`crate::MIN_FACE_LENGTH_M`].
        min: f64,
    },
    /// A face that shares no end with any earlier face of its marker.
    #[error(
        "face {face} does not meet any earlier face of its marker at a corner \
         (ends at ({x0:.3}, {y0:.3}) and ({x1:.3}, {y1:.3}); the faces of a marker must \
         share ends within {tolerance} m)"
    )]
    NoCorner {
        /// Index of the face.
        face: usize,
        /// The face's `from`.
        x0: f64,
        /// The face's `from`.
        y0: f64,
        /// The face's `to`.
        x1: f64,
        /// The face's `to`.
        y1: f64,
        /// [`crate::CORNER_TOLERANCE_M`].
        tolerance: f64,
    },
    /// Two faces meet at an angle so flat that the scanner sees one straight segment, or so
    /// sharp that they lie on each other.
    #[error(
        "faces {a} and {b} meet at an angle of {angle_deg:.1} deg; faces at a corner must be \
         between {min_deg} and {max_deg} deg apart, or they look like one straight segment \
         (or lie on each other)"
    )]
    BadCorner {
        /// First face index.
        a: usize,
        /// Second face index.
        b: usize,
        /// The angle between the two faces at their common end, degrees (180 = straight on).
        angle_deg: f64,
        /// Smallest angle allowed, [`crate::MIN_CORNER_TURN_DEG`].
        min_deg: f64,
        /// Largest angle allowed, 180 − [`crate::MIN_CORNER_TURN_DEG`].
        max_deg: f64,
    },
    /// Two markers of a station look the same to the scanner (same codes, same arrangement,
    /// possibly rotated or mirrored), so the detector could not tell them apart.
    #[error(
        "markers {a:?} and {b:?} carry the same codes in the same arrangement{how}; \
         give one of them a different code"
    )]
    AmbiguousMarkers {
        /// First marker name.
        a: String,
        /// Second marker name.
        b: String,
        /// " (mirrored)" when only a reflection maps one onto the other.
        how: &'static str,
    },
    /// The detector refuses the station models or the `[detector]` values (its own checks,
    /// which also compare markers across stations).
    #[error("the detector refuses this: {0}")]
    Detector(dock_detect::ModelError),
    /// `mqtt.broker` is not `HOST:PORT`.
    #[error("{value:?} is not HOST:PORT ({reason})")]
    BadBroker {
        /// The value as written.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A name that becomes an MQTT topic segment cannot be one.
    #[error("{value:?} cannot be an MQTT topic segment: {reason}")]
    BadTopicSegment {
        /// The name as written.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// `api.socket` cannot be a Unix socket's path.
    #[error("{value:?} cannot be a Unix socket's path: {reason}")]
    BadSocketPath {
        /// The value as written.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `api.socket_group` is neither a group name nor a numeric GID.
    #[error("{value:?} is not a group: {reason}")]
    BadGroup {
        /// The value as written.
        value: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// Two keys that must be given together (or be consistent) are not.
    #[error("{0}")]
    Inconsistent(String),
}
