//! `odometry`: checks a pushed twist ([`dock_api::method::odometry::Gate`]) and queues it for
//! the pipeline worker, which hands the queue to the pipeline before each scan (and at each of
//! its heartbeats, so that the queue does not fill while no scans come).
//!
//! The sample's `time` (Unix seconds on this host's clock) becomes the pipeline's clock (time
//! since [`Shared::started`], the worker's `now`) through this request's receipt: its instant
//! since start minus the sample's age at receipt on the wall clock. So a wall-clock step since
//! start does not shift samples against scans.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::method::odometry::{Accepted, Gate, OdometryStatus, Params};
use dock_api::rpc::RpcError;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tracing::warn;

use crate::state::{Repeats, Shared, lock};
use crate::worker::OdometrySample;

/// Accepted samples waiting for the pipeline thread: a second at 50 Hz. It takes them at
/// least every [`crate::worker::HEARTBEAT`], so the queue is full only when that thread is
/// stuck; a sample that finds it full is dropped (the pipeline uses only the newest anyway).
pub const ODOMETRY_QUEUE: usize = 64;

/// The odometry checks, the queue to the pipeline thread, and the rate limit of the refusal
/// log line.
#[derive(Debug)]
pub struct Intake {
    gate: Gate,
    queue: mpsc::Sender<OdometrySample>,
    log: Repeats,
}

impl Intake {
    /// The checks, queueing accepted samples on `queue` (the worker holds its receiver).
    pub fn new(queue: mpsc::Sender<OdometrySample>) -> Self {
        Intake {
            gate: Gate::default(),
            queue,
            log: Repeats::default(),
        }
    }

    /// The queue and its receiver for the worker, [`ODOMETRY_QUEUE`] deep.
    pub fn channel() -> (Self, mpsc::Receiver<OdometrySample>) {
        let (tx, rx) = mpsc::channel(ODOMETRY_QUEUE);
        (Intake::new(tx), rx)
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
