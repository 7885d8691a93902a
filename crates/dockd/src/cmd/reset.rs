//! `reset`: clears a station's filter window (the moving average starts afresh).

use serde::{Deserialize, Serialize};
use tokio::sync::oneshot;

use super::unknown_station;
use crate::rpc::{RpcError, code};
use crate::state::{Control, Shared, lock};

/// `reset` names the station.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The station to reset.
    pub station: String,
}

/// The `reset` result.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Reset {
    /// The station that was reset.
    pub station: String,
    /// Always true (an unknown station is an error).
    pub reset: bool,
}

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
