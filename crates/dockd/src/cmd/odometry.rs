//! `odometry`: checks a pushed twist ([`crate::odometry::OdometryInbox`]) and queues it for
//! the pipeline worker, which hands the queue to the pipeline before each scan (and at each of
//! its heartbeats, so that the queue does not fill while no scans come).
//!
//! The sample's `time` (Unix seconds on this host's clock) becomes the pipeline's clock (time
//! since [`Shared::started`], the worker's `now`) through this request's receipt: its instant
//! since start minus the sample's age at receipt on the wall clock. So a wall-clock step since
//! start does not shift samples against scans.

use std::time::{Duration, SystemTime};

use dock_api::method::odometry::{Accepted, Params};
use dock_api::rpc::RpcError;
use tokio::time::Instant;
use tracing::warn;

use crate::odometry::unix;
pub use crate::odometry::{ODOMETRY_QUEUE, OdometryInbox};
use crate::state::Shared;
use crate::util::lock;

/// Checks the sample and queues it.
pub fn execute(p: Params, shared: &Shared) -> Result<Accepted, RpcError> {
    let received = Instant::now();
    let wall = unix(SystemTime::now());
    let mut intake = lock(&shared.odometry);
    match intake.gate.check(&p, wall) {
        Ok(twist) => {
            let age = wall - p.time;
            let since = received
                .saturating_duration_since(shared.started)
                .as_secs_f64()
                - age;
            let at = Duration::try_from_secs_f64(since.max(0.0)).unwrap_or_default();
            // Never waits: full means the pipeline thread is stuck (see ODOMETRY_QUEUE).
            let _ = intake.queue.try_send((at, twist));
            Ok(Accepted {
                accepted: true,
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
