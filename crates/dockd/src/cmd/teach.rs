//! `teach`: measure the station over N scans and return the `dock` entry that makes the
//! vehicle's current pose the docking pose (computed by
//! `dock_api::method::teach::Teach::from_samples`). Like `verify`, it needs a vehicle standing
//! still: a window in which it moved (`dock_api::method::verify::check_still`) fails with
//! `VEHICLE_MOVING`, since a `dock` entry taught from a smeared, moving window would be wrong.

use dock_api::method::teach::{Params, Teach};
use dock_api::method::verify;
use dock_api::prelude::TeachExt;
use dock_api::rpc::RpcError;
use tokio::time::Instant;

use super::unknown_station;
use super::verify::{check, collect};
use crate::state::Shared;

/// Runs the measurement.
pub async fn execute(p: Params, shared: &Shared) -> Result<Teach, RpcError> {
    let timeout = check(shared, "teach", p.scans, p.timeout_ms)?;
    if !shared.has_station(&p.station) {
        return Err(unknown_station(shared, &p.station));
    }
    let started = Instant::now();
    let samples = collect(shared, &p.station, p.scans, timeout).await?;
    verify::check_still("teach", &p.station, &samples)?;
    Ok(Teach::from_samples(p.station, &samples, started.elapsed()))
}
