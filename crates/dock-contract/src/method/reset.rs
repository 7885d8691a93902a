//! `reset`: clears a station's filter window (the moving average starts afresh).

use serde::{Deserialize, Serialize};

/// `reset` names the station.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The station to reset.
    pub station: String,
}

/// The `reset` result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reset {
    /// The station that was reset.
    pub station: String,
    /// Always true (an unknown station is an error).
    pub reset: bool,
}
