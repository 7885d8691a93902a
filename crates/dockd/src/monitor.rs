//! Watches the scanners' states: logs each change once and publishes `status` notifications on
//! every change and every [`limits::STATUS_PERIOD`].

use std::sync::Arc;

use tokio::time::{Instant, MissedTickBehavior};
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::cmd::status::{scanner_state, snapshot};
use crate::limits;
use crate::state::Shared;
use dock_api::method::status::StreamState;
use dock_api::method::subscribe::Topic;
use dock_api::rpc;

/// Runs until `shutdown`.
pub async fn run(shared: Arc<Shared>, shutdown: CancellationToken) {
    let mut tick = tokio::time::interval(limits::STATUS_PERIOD / 4);
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    let mut states = vec![StreamState::Waiting; shared.scanners.len()];
    let mut last_publish = Instant::now();
    loop {
        let mut changed = tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = tick.tick() => false,
            _ = shared.changed.notified() => true,
        };
        let now = Instant::now();
        for (s, old) in shared.scanners.iter().zip(states.iter_mut()) {
            let new = scanner_state(s, now);
            if new != *old {
                match new {
                    StreamState::Silent => {
                        warn!(scanner = %s.name, after_ms = s.silence.as_millis() as u64, "scanner silent")
                    }
                    _ => info!(scanner = %s.name, state = new.as_str(), "scanner state"),
                }
                *old = new;
                changed = true;
            }
        }
        if changed || now.saturating_duration_since(last_publish) >= limits::STATUS_PERIOD {
            last_publish = now;
            if shared.topics.status.receiver_count() > 0 {
                let line = rpc::notification("status", &snapshot(&shared, now));
                shared.topics.publish(Topic::Status, &line);
            }
        }
    }
}
