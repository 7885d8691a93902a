//! What the MQTT bridge reports in `status`: written by the bridge's tasks ([`crate::mqtt`]),
//! read by `status` and `/metrics`. A leaf, so that the shared state can hold it.

use std::sync::Mutex;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::atomic::{AtomicBool, AtomicU64};

use dock_api::method::status::MqttStatus;
use dock_config::MqttConfig;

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
    /// The last failure, as a sentence.
    pub last_error: Mutex<Option<String>>,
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
            last_error: Mutex::new(None),
        }
    }

    /// The `mqtt` block of `status`.
    pub fn report(&self) -> MqttStatus {
        MqttStatus {
            broker: self.broker.clone(),
            vehicle: self.vehicle.clone(),
            connected: self.connected.load(Relaxed),
            last_error: lock(&self.last_error).clone(),
            published: self.published.load(Relaxed),
            dropped: self.dropped.load(Relaxed),
            reconnects: self.reconnects.load(Relaxed),
        }
    }

    /// Marks the bridge disconnected, keeping `why` as the last failure.
    pub(crate) fn fail(&self, why: String) {
        self.connected.store(false, Relaxed);
        *lock(&self.last_error) = Some(why);
    }
}
