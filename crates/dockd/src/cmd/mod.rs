//! The API methods, one file each: each executes a parsed [`Method`] against the shared state
//! and returns its typed result. The parameter and result types are `dock_api::method`'s, so
//! `dockctl` reads exactly what is written here. `subscribe`, `unsubscribe` and `auth` change
//! the connection, so the connection applies them itself.

use dock_api::method::{Method, Reply};
use dock_api::rpc::{RpcError, code};

use crate::state::Shared;

pub mod markers;
pub mod odometry;
pub mod reset;
pub mod scan;
pub mod stations;
pub mod status;
pub mod teach;
pub mod verify;

/// Runs a method that does not touch the connection (everything but (un)subscribe).
pub async fn execute(method: Method, shared: &Shared) -> Result<Reply, RpcError> {
    Ok(match method {
        Method::Status(p) => Reply::Status(Box::new(status::execute(p, shared))),
        Method::Stations(p) => Reply::Stations(stations::execute(p, shared)?),
        Method::Markers(p) => Reply::Markers(markers::execute(p, shared)),
        Method::Scan(p) => Reply::Scan(Box::new(scan::execute(p, shared).await?)),
        Method::Verify(p) => Reply::Verify(verify::execute(p, shared).await?),
        Method::Reset(p) => Reply::Reset(reset::execute(p, shared).await?),
        Method::Teach(p) => Reply::Teach(teach::execute(p, shared).await?),
        Method::Subscribe(_) | Method::Unsubscribe(_) | Method::Auth(_) | Method::Odometry(_) => {
            return Err(RpcError::new(
                code::INTERNAL_ERROR,
                "internal error: subscription, auth and odometry are handled by the connection",
            ));
        }
    })
}

/// The error for a station name that is not configured, listing those that are.
pub fn unknown_station(shared: &Shared, station: &str) -> RpcError {
    dock_api::method::unknown_station(&shared.station_names(), station)
}
