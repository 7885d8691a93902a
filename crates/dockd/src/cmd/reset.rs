//! `reset`: clears a station's filter window (the moving average starts afresh).

use dock_api::method::reset::{Params, Reset};
use dock_api::rpc::{RpcError, code};
use tokio::sync::oneshot;

use super::unknown_station;
use crate::state::{Control, Shared, lock};

/// Asks the pipeline worker to clear the station's filter and forgets its latest detection.
pub async fn execute(p: Params, shared: &Shared) -> Result<Reset, RpcError> {
    if !shared.has_station(&p.station) {
        return Err(unknown_station(shared, &p.station));
    }
    let (reply, answer) = oneshot::channel();
    let gone = || RpcError::new(code::SHUTTING_DOWN, "the daemon is shutting down");
    shared
        .control
        .send(Control::Reset {
            station: p.station.clone(),
            reply,
        })
        .await
        .map_err(|_| gone())?;
    if !answer.await.map_err(|_| gone())? {
        return Err(unknown_station(shared, &p.station));
    }
    lock(&shared.latest).stations.remove(&p.station);
    Ok(Reset {
        station: p.station,
        reset: true,
    })
}
