//! `stations`: the latest station objects (as in a detect line) with `age_ms` and `scanners`.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use tokio::time::Instant;

use super::{millis, unknown_station};
use crate::rpc::RpcError;
use crate::state::{Shared, StationRecord, lock};

/// `stations` optionally narrows to one station.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Only this station.
    #[serde(default)]
    pub station: Option<String>,
}

/// The `stations` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Stations {
    /// One entry per station detected at least once since start (or reload), by name.
    pub stations: Vec<Map<String, Value>>,
}

/// The latest stations.
pub fn execute(p: Params, shared: &Shared) -> Result<Stations, RpcError> {
    if let Some(name) = &p.station
        && !shared.has_station(name)
    {
        return Err(unknown_station(shared, name));
    }
    let now = Instant::now();
    let latest = lock(&shared.latest);
    let stations = latest
        .stations
        .values()
        .filter(|r| {
            p.station
                .as_deref()
                .is_none_or(|n| r.object.get("station") == Some(&Value::from(n)))
        })
        .map(|r| entry(r, now))
        .collect();
    Ok(Stations { stations })
}

/// A station object with its age and scanners added.
pub fn entry(r: &StationRecord, now: Instant) -> Map<String, Value> {
    let mut o = r.object.clone();
    o.insert(
        "age_ms".into(),
        millis(now.saturating_duration_since(r.at)).into(),
    );
    o.insert("scanners".into(), r.scanners.clone().into());
    o
}
