//! systemd integration (`Type=notify`): READY once the sockets are bound and the configuration
//! is valid, STOPPING at shutdown, STATUS lines, and the watchdog, which is kicked only while
//! the pipeline worker's heartbeat is recent — a stuck pipeline lets systemd restart us.
//! Outside systemd (no `NOTIFY_SOCKET`) every call does nothing.

use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;

use sd_notify::NotifyState;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::state::Shared;

/// Tells systemd we are ready.
pub fn ready(status: &str) {
    if let Err(e) = sd_notify::notify(&[NotifyState::Ready, NotifyState::Status(status)]) {
        warn!(cause = %e, "sd_notify ready failed");
    }
}

/// Tells systemd we are stopping.
pub fn stopping() {
    let _ = sd_notify::notify(&[NotifyState::Stopping]);
}

/// Sets the status line `systemctl status` shows.
pub fn status(text: &str) {
    let _ = sd_notify::notify(&[NotifyState::Status(text)]);
}

/// Tells systemd a reload started (so `systemctl reload` waits for it).
pub fn reloading() {
    let now = sd_notify::NotifyState::monotonic_usec_now();
    match now {
        Ok(t) => {
            let _ = sd_notify::notify(&[NotifyState::Reloading, t]);
        }
        Err(_) => {
            let _ = sd_notify::notify(&[NotifyState::Reloading]);
        }
    }
}

/// Tells systemd the reload is over (whatever its outcome: the daemon runs either way).
pub fn reloaded() {
    let _ = sd_notify::notify(&[NotifyState::Ready]);
}

/// The watchdog interval systemd asked for, if any.
pub fn watchdog_interval() -> Option<Duration> {
    sd_notify::watchdog_enabled()
}

/// Whether the pipeline worker's heartbeat is younger than `max_age`.
pub fn healthy(shared: &Shared, now: Instant, max_age: Duration) -> bool {
    let beat = Duration::from_nanos(shared.worker_heartbeat_ns.load(Relaxed));
    let age = now
        .saturating_duration_since(shared.started)
        .saturating_sub(beat);
    age <= max_age
}

/// Kicks the watchdog every half interval while the pipeline is healthy.
pub async fn watchdog(shared: Arc<Shared>, interval: Duration, shutdown: CancellationToken) {
    info!(
        interval_ms = interval.as_millis() as u64,
        "watchdog enabled"
    );
    let mut tick = tokio::time::interval(interval / 2);
    let mut was_healthy = true;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => return,
            _ = tick.tick() => {}
        }
        // The worker beats every `HEARTBEAT`; allow two beats even for a very short watchdog.
        let max_age = (interval / 2).max(crate::worker::HEARTBEAT * 2);
        let ok = healthy(&shared, Instant::now(), max_age);
        if ok {
            let _ = sd_notify::notify(&[NotifyState::Watchdog]);
        }
        if ok != was_healthy {
            if ok {
                info!("pipeline healthy again, watchdog kicked");
            } else {
                warn!("pipeline stuck, watchdog not kicked");
            }
            was_healthy = ok;
        }
    }
}
