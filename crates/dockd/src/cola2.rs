//! CoLa2 start-up and re-arm for a scanner with `[scanner.cola2]`.
//!
//! The task connects to the scanner's CoLa2 service, reads type code, serial number and
//! firmware version, and sends ChangeCommSettings so that the scanner streams general system
//! state, derived values and measurement data to `host` and this scanner's bound UDP port
//! (the OS-chosen one when the configuration says port 0). Then it watches the scans: when none
//! came for `silence_timeout` (the scanner restarted and forgot the setting, the cable was
//! pulled), it connects again and re-sends the settings. Failed attempts are retried forever,
//! the delay doubling from `backoff_initial` to `backoff_max`. Every state change is logged once
//! and shown in `status`.

pub mod session;

use std::sync::Arc;
use std::time::Duration;

use dock_config::Cola2Config;
use sick_proto::cola2::Features;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;
use tracing::{info, warn};

use crate::state::{Cola2State, Cola2Status, ScannerState, Shared, lock};

/// Features requested: general system state (bit 0), derived values (bit 1) and measurement
/// data (bit 2) — what the pipeline reads; the other blocks only cost bandwidth.
pub const FEATURES: Features = Features(
    Features::GENERAL_SYSTEM_STATE.0 | Features::DERIVED_VALUES.0 | Features::MEASUREMENT_DATA.0,
);

/// Shortest pause between two silence checks.
const MIN_CHECK_PERIOD: Duration = Duration::from_millis(20);

/// Runs until `shutdown`.
pub async fn run(
    shared: Arc<Shared>,
    scanner: usize,
    cfg: Cola2Config,
    shutdown: CancellationToken,
) {
    let me = &shared.scanners[scanner];
    *lock(&me.cola2) = Some(Cola2Status {
        address: cfg.address,
        state: Cola2State::Connecting,
        since: Instant::now(),
        attempts: 0,
        rearms: 0,
        last_error: None,
        device: None,
    });
    let _ = shutdown
        .run_until_cancelled(arm_forever(&shared, me, &cfg))
        .await;
}

fn set_state(shared: &Shared, me: &ScannerState, state: Cola2State) {
    let mut g = lock(&me.cola2);
    let Some(c) = g.as_mut() else { return };
    if c.state == state {
        return;
    }
    c.state = state;
    c.since = Instant::now();
    drop(g);
    match state {
        Cola2State::Silent | Cola2State::BackingOff => {}
        _ => info!(scanner = %me.name, %state, "cola2 state"),
    }
    shared.changed.notify_one();
}

async fn arm_forever(shared: &Shared, me: &ScannerState, cfg: &Cola2Config) {
    let mut backoff = cfg.backoff_initial;
    loop {
        if let Some(c) = lock(&me.cola2).as_mut() {
            c.attempts += 1;
        }
        let port = me.listen.port();
        let step = |s| set_state(shared, me, s);
        match session::arm(cfg, port, FEATURES, &step).await {
            Ok(device) => {
                info!(scanner = %me.name, address = %cfg.address,
                    type_code = device.type_code.as_deref().unwrap_or("?"),
                    serial = device.serial.as_deref().unwrap_or("?"),
                    firmware = device.firmware.as_deref().unwrap_or("?"),
                    host = %cfg.host, port, "scanner armed");
                if let Some(c) = lock(&me.cola2).as_mut() {
                    c.device = Some(device);
                    c.last_error = None;
                }
                set_state(shared, me, Cola2State::Armed);
                backoff = cfg.backoff_initial;
                watch(shared, me, cfg).await;
                if let Some(c) = lock(&me.cola2).as_mut() {
                    c.rearms += 1;
                }
                warn!(scanner = %me.name, silence_ms = cfg.silence_timeout.as_millis() as u64,
                    "scanner silent, re-arming");
                set_state(shared, me, Cola2State::Silent);
            }
            Err(e) => {
                warn!(scanner = %me.name, address = %cfg.address, cause = %e,
                    retry_ms = backoff.as_millis() as u64, "cola2 start-up failed");
                if let Some(c) = lock(&me.cola2).as_mut() {
                    c.last_error = Some(e.to_string());
                }
                set_state(shared, me, Cola2State::BackingOff);
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(cfg.backoff_max);
            }
        }
    }
}

/// Returns once no scan came for the silence timeout; marks the scanner streaming meanwhile.
async fn watch(shared: &Shared, me: &ScannerState, cfg: &Cola2Config) {
    let armed = Instant::now();
    let period = (cfg.silence_timeout / 4).max(MIN_CHECK_PERIOD);
    loop {
        tokio::time::sleep(period).await;
        let now = Instant::now();
        let last = me
            .last_scan_age(now)
            .map(|age| now - age)
            .filter(|t| *t >= armed);
        if last.is_some() {
            set_state(shared, me, Cola2State::Streaming);
        }
        let since = last.unwrap_or(armed);
        if now.saturating_duration_since(since) >= cfg.silence_timeout {
            return;
        }
    }
}
