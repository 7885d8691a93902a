//! `stations`: the latest station objects (as in a detect line) with `age_ms` and `scanners`.

use dock_api::method::millis;
use dock_api::method::stations::{Params, StationEntry, Stations};
use dock_api::rpc::RpcError;
use tokio::time::Instant;

use super::unknown_station;
use crate::state::{Shared, lock};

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
        .filter_map(|r| Some((r.station()?, r.record.at)))
        .filter(|(s, _)| p.station.as_deref().is_none_or(|n| s.station == n))
        .map(|(s, at)| StationEntry::new(s, millis(now.saturating_duration_since(at))))
        .collect();
    Ok(Stations { stations })
}
