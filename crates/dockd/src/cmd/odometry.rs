//! `odometry`: checks a pushed twist ([`dock_api::method::odometry::Gate`]) and queues it for
//! the pipeline worker, which hands the queue to the pipeline before each scan.
//!
//! The sample's `time` (Unix seconds on this host's clock) becomes the pipeline's clock (time
//! since [`Shared::started`], the worker's `now`) through this request's receipt: its instant
//! since start minus the sample's age at receipt on the wall clock. So a wall-clock step since
//! start does not shift samples against scans.

use std::collections::VecDeque;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::Pipeline;
use dock_api::method::odometry::{Accepted, Gate, OdometryStatus, Params};
use dock_api::rpc::RpcError;
use dock_detect::Twist;
use tokio::time::Instant;
use tracing::warn;

use crate::state::{Repeats, Shared, lock};

/// Accepted samples waiting for the next scan: a second at 50 Hz. When no scans come the
/// oldest are dropped (the pipeline uses only the newest anyway).
pub const ODOMETRY_QUEUE: usize = 64;

/// The odometry checks, the samples waiting for the worker, and the rate limit of the refusal
/// log line.
#[derive(Debug, Default)]
pub struct Intake {
    gate: Gate,
    queue: VecDeque<(Duration, Twist)>,
    log: Repeats,
}

impl Intake {
    /// Hands the waiting samples to the pipeline (the worker calls this before each scan).
    pub fn drain_into(&mut self, pipeline: &mut Pipeline) {
        for (at, twist) in self.queue.drain(..) {
            pipeline.on_odometry(twist, at);
        }
    }

    /// Counts a sample refused for a connection without `auth`.
    pub fn unauthenticated(&mut self) {
        self.gate.unauthenticated();
    }

    /// For `status`, at `now` on the wall clock.
    pub fn status(&self, now: SystemTime) -> OdometryStatus {
        self.gate.status(unix(now))
    }
}

fn unix(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}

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
            if intake.queue.len() == ODOMETRY_QUEUE {
                intake.queue.pop_front();
            }
            intake.queue.push_back((at, twist));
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
