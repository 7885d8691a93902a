//! Small tools every task uses: a poison-tolerant lock and the rate limit of repeated log lines.
//! A leaf: it imports nothing of the daemon but its limits.

use std::sync::{Mutex, MutexGuard};

use tokio::time::Instant;

use crate::limits;

/// Locks a mutex, carrying on with the data if a panicking holder poisoned it: every section
/// leaves the data consistent, so poison only means another task died.
pub fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A little log hygiene: the first event of a kind is logged, repeats at most once per
/// [`limits::LOG_REPEAT_PERIOD`] with the number suppressed in between.
#[derive(Debug, Default)]
pub struct Repeats {
    last: Option<Instant>,
    suppressed: u64,
}

impl Repeats {
    /// Whether to log this event now; `Some(n)` carries the number of events not logged since.
    pub fn check(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.saturating_duration_since(t) < limits::LOG_REPEAT_PERIOD => {
                self.suppressed += 1;
                None
            }
            _ => {
                self.last = Some(now);
                Some(std::mem::take(&mut self.suppressed))
            }
        }
    }
}

/// Whether to log now under `repeats` (see [`Repeats::check`]).
pub fn log_now(repeats: &Mutex<Repeats>, now: Instant) -> Option<u64> {
    lock(repeats).check(now)
}
