//! The odometry inbox between the API and the pipeline thread: a pushed twist's checks
//! ([`dock_api::method::odometry::Gate`]), the bounded queue of accepted samples, and the rate
//! limit of the refusal log line. The `odometry` method ([`crate::cmd::odometry`]) fills it;
//! the pipeline worker drains the queue's receiver.

use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::method::odometry::{Gate, OdometryStatus};
use dock_api::rpc::{RpcError, code};
use tokio::sync::mpsc;
use tokio::time::Instant;

use crate::util::Repeats;

/// An accepted odometry sample on its way to the pipeline: its instant on the pipeline's clock
/// and the twist (`cmd::odometry` queues it, the worker hands it over).
pub type OdometrySample = (Duration, dock_detect::Twist);

/// Accepted samples waiting for the pipeline thread: a second at 50 Hz. It takes them at
/// least every `crate::worker::HEARTBEAT`, so the queue is full only when that thread is
/// stuck; a sample that finds it full is dropped and answered `accepted: false`.
pub const ODOMETRY_QUEUE: usize = 64;

/// How long the owner of the odometry may send nothing before another connection may take
/// it over: ten samples of a 10 Hz sender, longer than any pause of a live odometry stream
/// (the pipeline stops using a sample after `pipeline::ODOMETRY_FRESH`, 0.1 s, anyway).
pub const OWNER_QUIET: Duration = Duration::from_secs(1);

/// The odometry checks, the queue to the pipeline thread, the connection that owns the
/// odometry, and the rate limit of the refusal log line.
#[derive(Debug)]
pub struct OdometryInbox {
    pub(crate) gate: Gate,
    pub(crate) queue: mpsc::Sender<OdometrySample>,
    pub(crate) log: Repeats,
    /// The owning connection's id ([`connection_id`]) and its last sample's receipt.
    pub(crate) owner: Option<(u64, Instant)>,
}

/// A connection's identity for the odometry owner, unique for the daemon's life.
pub fn connection_id() -> u64 {
    static NEXT: AtomicU64 = AtomicU64::new(1);
    NEXT.fetch_add(1, Relaxed)
}

impl OdometryInbox {
    /// The checks, queueing accepted samples on `queue` (the worker holds its receiver).
    pub fn new(queue: mpsc::Sender<OdometrySample>) -> Self {
        OdometryInbox {
            gate: Gate::default(),
            queue,
            log: Repeats::default(),
            owner: None,
        }
    }

    /// The queue and its receiver for the worker, [`ODOMETRY_QUEUE`] deep.
    pub fn channel() -> (Self, mpsc::Receiver<OdometrySample>) {
        let (tx, rx) = mpsc::channel(ODOMETRY_QUEUE);
        (OdometryInbox::new(tx), rx)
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
    pub(crate) fn push(&mut self, at: Duration, twist: dock_detect::Twist) -> bool {
        let queued = self.queue.try_send((at, twist)).is_ok();
        if !queued {
            self.gate.dropped();
        }
        queued
    }

    /// Whether `connection` may send at `now`: it owns the odometry, or nobody does (or the
    /// owner has been quiet for [`OWNER_QUIET`]).
    pub(crate) fn owns(&self, connection: u64, now: Instant) -> Result<(), RpcError> {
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

pub(crate) fn unix(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dock_api::method::odometry::Params;

    #[tokio::test]
    async fn a_second_connection_is_refused_until_the_owner_goes_quiet_or_leaves() {
        let (tx, _rx) = mpsc::channel(4);
        let mut intake = OdometryInbox::new(tx);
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
        let mut intake = OdometryInbox::new(tx);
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
