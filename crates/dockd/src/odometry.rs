//! The odometry inbox between the API and the pipeline thread: a pushed twist's checks
//! ([`dock_api::method::odometry::Gate`]), the bounded queue of accepted samples, and the rate
//! limit of the refusal log line. The `odometry` method ([`crate::cmd::odometry`]) fills it;
//! the pipeline worker drains the queue's receiver.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use dock_api::method::odometry::{Gate, OdometryStatus};
use tokio::sync::mpsc;

use crate::util::Repeats;

/// An accepted odometry sample on its way to the pipeline: its instant on the pipeline's clock
/// and the twist (`cmd::odometry` queues it, the worker hands it over).
pub type OdometrySample = (Duration, dock_detect::Twist);

/// Accepted samples waiting for the pipeline thread: a second at 50 Hz. It takes them at
/// least every `crate::worker::HEARTBEAT`, so the queue is full only when that thread is
/// stuck; a sample that finds it full is dropped (the pipeline uses only the newest anyway).
pub const ODOMETRY_QUEUE: usize = 64;

/// The odometry checks, the queue to the pipeline thread, and the rate limit of the refusal
/// log line.
#[derive(Debug)]
pub struct OdometryInbox {
    pub(crate) gate: Gate,
    pub(crate) queue: mpsc::Sender<OdometrySample>,
    pub(crate) log: Repeats,
}

impl OdometryInbox {
    /// The checks, queueing accepted samples on `queue` (the worker holds its receiver).
    pub fn new(queue: mpsc::Sender<OdometrySample>) -> Self {
        OdometryInbox {
            gate: Gate::default(),
            queue,
            log: Repeats::default(),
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

    /// For `status`, at `now` on the wall clock.
    pub fn status(&self, now: SystemTime) -> OdometryStatus {
        self.gate.status(unix(now))
    }
}

pub(crate) fn unix(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}
