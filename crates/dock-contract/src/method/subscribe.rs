//! `subscribe` / `unsubscribe`: topics `scans`, `stations`, `status`, `beams`. The connection keeps the
//! subscriptions; these types only parse and answer. Also the `lost` notification.

use serde::{Deserialize, Serialize};

/// How many topics there are.
pub const TOPICS: usize = 4;

/// A notification topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Topic {
    /// Every processed scan: `scan` notifications carrying a detect line.
    Scans,
    /// Detected stations: `stations` notifications.
    Stations,
    /// Daemon status, on change and every second: `status` notifications.
    Status,
    /// Every beam of every scan: `beams` notifications ([`crate::beams`]), written only while
    /// someone subscribes.
    Beams,
}

impl Topic {
    /// All topics.
    pub const ALL: [Topic; TOPICS] = [Topic::Scans, Topic::Stations, Topic::Status, Topic::Beams];

    /// The topic's name on the wire.
    pub fn name(self) -> &'static str {
        match self {
            Topic::Scans => "scans",
            Topic::Stations => "stations",
            Topic::Status => "status",
            Topic::Beams => "beams",
        }
    }
}

/// `subscribe` lists topics.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Topics to add.
    pub topics: Vec<Topic>,
}

/// `unsubscribe` lists topics, or none for all.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnsubscribeParams {
    /// Topics to drop; absent drops all.
    #[serde(default)]
    pub topics: Option<Vec<Topic>>,
}

/// The result of both: the topics subscribed now.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Subscribed {
    /// Topics this connection now receives.
    pub subscribed: Vec<Topic>,
}

/// The `lost` notification: a slow subscriber's queue overflowed and lost its oldest entries.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lost {
    /// The topic (`scans`, `stations`, `status`, `beams`).
    pub topic: String,
    /// Notifications lost this time.
    pub lost: u64,
    /// Notifications this connection lost in all.
    pub lost_total: u64,
}
