//! What the MQTT bridge reports in `status`: written by the bridge's tasks ([`crate::mqtt`]),
//! read by `status` and `/metrics`. A leaf, so that the shared state can hold it.

use std::sync::Mutex;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};
use std::time::SystemTime;

use dock_api::method::millis;
use dock_api::method::status::MqttStatus;
use dock_config::MqttConfig;
use tokio::time::Instant;

use crate::util::lock;

/// What the bridge reports in `status`, written by its two tasks.
#[derive(Debug)]
pub struct MqttState {
    /// `HOST:PORT`.
    pub broker: String,
    /// The vehicle name.
    pub vehicle: String,
    /// CONNACK received and no failure since.
    pub connected: AtomicBool,
    /// Publish packets written to the broker connection.
    pub published: AtomicU64,
    /// Messages not sent (queue full, not connected, a `verify` result missed).
    pub dropped: AtomicU64,
    /// CONNACKs after the first.
    pub reconnects: AtomicU64,
    /// Messages dropped because they were older than `mqtt.max_age_ms` when their turn came
    /// (also counted in `dropped`).
    pub expired: AtomicU64,
    /// The last failure, as a sentence, and when it happened (wall clock and monotonic).
    pub last_error: Mutex<Option<(String, SystemTime, Instant)>>,
}

impl MqttState {
    /// The state of a bridge that has not connected yet.
    pub fn new(config: &MqttConfig) -> Self {
        MqttState {
            broker: config.broker(),
            vehicle: config.vehicle.clone(),
            connected: AtomicBool::new(false),
            published: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            expired: AtomicU64::new(0),
            last_error: Mutex::new(None),
        }
    }

    /// The `mqtt` block of `status`.
    pub fn report(&self) -> MqttStatus {
        let last = lock(&self.last_error).clone();
        MqttStatus {
            broker: self.broker.clone(),
            vehicle: self.vehicle.clone(),
            connected: self.connected.load(Relaxed),
            last_error_at: last.as_ref().map(|(_, wall, _)| super::unix(*wall)),
            last_error_age_ms: last.as_ref().map(|(_, _, at)| millis(at.elapsed())),
            last_error: last.map(|(why, _, _)| why),
            published: self.published.load(Relaxed),
            dropped: self.dropped.load(Relaxed),
            expired: self.expired.load(Relaxed),
            reconnects: self.reconnects.load(Relaxed),
        }
    }

    /// Marks the bridge disconnected, keeping `why` as the last failure and when it happened.
    pub(crate) fn fail(&self, why: String) {
        self.connected.store(false, Relaxed);
        *lock(&self.last_error) = Some((why, SystemTime::now(), Instant::now()));
    }
}
