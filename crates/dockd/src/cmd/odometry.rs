//! `odometry`: checks a pushed twist ([`crate::odometry::OdometryInbox`]) and queues it for
//! the pipeline worker, which hands the queue to the pipeline before each scan (and at each of
//! its heartbeats, so that the queue does not fill while no scans come).
//!
//! The sample's `time` (Unix seconds on this host's clock) becomes the pipeline's clock (time
//! since [`Shared::started`], the worker's `now`) through this request's receipt: its instant
//! since start minus the sample's age at receipt on the wall clock. So a wall-clock step since
//! start does not shift samples against scans, and the order check uses that instant too.
//!
//! One vehicle has one odometry: the first authenticated connection that sends a sample owns
//! it until it disconnects or sends nothing for [`OWNER_QUIET`]; samples from any other
//! connection meanwhile are refused ([`dock_api::rpc::code::ODOMETRY_OWNED`]), so that two
//! senders cannot interleave their twists (or one with a clock ahead lock the other out).

use std::time::{Duration, SystemTime};

use dock_api::method::odometry::{Accepted, Params};
use dock_api::rpc::RpcError;
use tokio::time::Instant;
use tracing::warn;

use crate::odometry::unix;
pub use crate::odometry::{ODOMETRY_QUEUE, OWNER_QUIET, OdometryInbox, connection_id};
use crate::state::Shared;
use crate::util::lock;

/// Checks the sample from `connection` and queues it.
pub fn execute(p: Params, shared: &Shared, connection: u64) -> Result<Accepted, RpcError> {
    let received = Instant::now();
    let wall = unix(SystemTime::now());
    let since = received
        .saturating_duration_since(shared.started)
        .as_secs_f64();
    let mut intake = lock(&shared.odometry);
    if let Err(e) = intake.owns(connection, received) {
        intake.gate.not_owner();
        if let Some(suppressed) = intake.log.check(received) {
            warn!(cause = %e.message, suppressed, "odometry refused");
        }
        return Err(e);
    }
    match intake.gate.check(&p, wall, since) {
        Ok(twist) => {
            intake.owner = Some((connection, received));
            let age = wall - p.time;
            let at = Duration::try_from_secs_f64((since - age).max(0.0)).unwrap_or_default();
            let queued = intake.push(at, twist);
            Ok(Accepted {
                accepted: queued,
                age_s: dock_api::json::round_to(age, 1e-6),
            })
        }
        Err(e) => {
            if let Some(suppressed) = intake.log.check(received) {
                warn!(cause = %e, suppressed, "odometry refused");
            }
            Err(e.to_rpc())
        }
    }
}
