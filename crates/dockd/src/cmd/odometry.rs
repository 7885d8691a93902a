//! `odometry`: checks a pushed twist ([`dock_api::method::odometry::Gate`]) and queues it for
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
//! connection meanwhile are refused ([`code::ODOMETRY_OWNED`]), so that two senders cannot
//! interleave their twists (or one with a clock ahead lock the other out).

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::method::odometry::{Accepted, Gate, OdometryStatus, Params};
use dock_api::rpc::{RpcError, code};
use tokio::sync::mpsc;
use tokio::time::Instant;
use tracing::warn;

use crate::state::{Repeats, Shared, lock};
use crate::worker::OdometrySample;

/// Accepted samples waiting for the pipeline thread: a second at 50 Hz. It takes them at
/// least every [`crate::worker::HEARTBEAT`], so the queue is full only when that thread is
/// stuck; a sample that finds it full is dropped and answered `accepted: false`.
pub const ODOMETRY_QUEUE: usize = 64;

/// How long the owner of the odometry may send nothing before another connection may take
/// it over: ten samples of a 10 Hz sender, longer than any pause of a live odometry stream
/// (the pipeline stops using a sample after `pipeline::ODOMETRY_FRESH`, 0.1 s, anyway).
pub const OWNER_QUIET: Duration = Duration::from_secs(1);

/// The odometry checks, the queue to the pipeline thread, the connection that owns the
/// odometry, and the rate limit of the refusal log line.
#[derive(Debug)]
pub struct Intake {
    gate: Gate,
    queue: mpsc::Sender<OdometrySample>,
    log: Repeats,
    /// The owning connection's id ([`connection_id`]) and its last sample's receipt.
    owner: Option<(u64, Instant)>,
}

/// A connection's identity for the odometry owner, unique for the daemon's life.
pub fn connection_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Relaxed)
}

impl Intake {
    /// The checks, queueing accepted samples on `queue` (the worker holds its receiver).
    pub fn new(queue: mpsc::Sender<OdometrySample>) -> Self {
        Intake {
            gate: Gate::default(),
            queue,
            log: Repeats::default(),
            owner: None,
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

    /// Frees the odometry when `connection` owned it (it disconnected).
    pub fn release(&mut self, connection: u64) {
        if self.owner.is_some_and(|(o, _)| o == connection) {
            self.owner = None;
        }
    }

    /// For `status`, at `now` on the wall clock.
    pub fn status(&self, now: SystemTime) -> OdometryStatus {
        self.gate.status(unix(now))
    }

    /// Queues an accepted sample for the pipeline without waiting; false (and counted as
    /// dropped) when the queue is full, which means the pipeline thread is stuck (see
    /// [`ODOMETRY_QUEUE`]).
    fn push(&mut self, at: Duration, twist: dock_detect::Twist) -> bool {
        let queued = self.queue.try_send((at, twist)).is_ok();
        if !queued {
            self.gate.dropped();
        }
        queued
    }

    /// Whether `connection` may send at `now`: it owns the odometry, or nobody does (or the
    /// owner has been quiet for [`OWNER_QUIET`]).
    fn owns(&self, connection: u64, now: Instant) -> Result<(), RpcError> {
        match self.owner {
            Some((o, last))
                if o != connection && now.saturating_duration_since(last) < OWNER_QUIET =>
            {
                Err(RpcError::new(
                    code::ODOMETRY_OWNED,
                    format!(
                        "odometry refused: another connection sends the odometry (its last \
                         sample {} ms ago); a vehicle has one odometry source: stop the other \
                         sender, or send once it has been quiet for {} ms or disconnected",
                        now.saturating_duration_since(last).as_millis(),
                        OWNER_QUIET.as_millis()
                    ),
                ))
            }
            _ => Ok(()),
        }
    }
}

fn unix(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_second_connection_is_refused_until_the_owner_goes_quiet_or_leaves() {
        let (tx, _rx) = mpsc::channel(4);
        let mut intake = Intake::new(tx);
        let t0 = Instant::now();
        intake.owner = Some((1, t0));
        intake.owns(1, t0).unwrap();
        let e = intake.owns(2, t0 + Duration::from_millis(500)).unwrap_err();
        assert_eq!(e.code, code::ODOMETRY_OWNED);
        assert!(e.message.contains("another connection"), "{}", e.message);
        intake.owns(2, t0 + OWNER_QUIET).unwrap();
        intake.release(2); // not the owner: nothing changes
        intake.owns(3, t0).unwrap_err();
        intake.release(1);
        intake.owns(3, t0).unwrap();
    }

    #[tokio::test]
    async fn a_sample_that_finds_the_queue_full_is_not_accepted() {
        let (tx, _rx) = mpsc::channel(1);
        let mut intake = Intake::new(tx);
        let twist = dock_detect::Twist {
            vx: 0.1,
            vy: 0.0,
            wz: 0.0,
        };
        let now = unix(SystemTime::now());
        let p = Params {
            vx: 0.1,
            vy: 0.0,
            wz: 0.0,
            time: now,
        };
        intake.gate.check(&p, now, 1.0).unwrap();
        assert!(intake.push(Duration::from_secs(1), twist));
        intake.gate.check(&p, now, 1.0).unwrap();
        assert!(
            !intake.push(Duration::from_secs(1), twist),
            "the queue holds one"
        );
        let s = intake.status(SystemTime::now());
        assert_eq!((s.accepted, s.dropped), (1, 1), "{s:?}");
    }
}
