//! Rate-limited logging: one line per period per kind, with a count of what was suppressed.

use std::time::Duration;

use tokio::time::Instant;

/// Lets one event through per period and counts the others.
#[derive(Debug)]
pub struct Every {
    period: Duration,
    last: Option<Instant>,
    suppressed: u64,
}

impl Every {
    /// At most one per `period`.
    pub fn new(period: Duration) -> Every {
        Every {
            period,
            last: None,
            suppressed: 0,
        }
    }

    /// `Some(suppressed since the last one)` when this event should be logged.
    pub fn check(&mut self, now: Instant) -> Option<u64> {
        match self.last {
            Some(t) if now.saturating_duration_since(t) < self.period => {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_per_period_with_the_count_of_the_rest() {
        let mut e = Every::new(Duration::from_secs(1));
        let t = Instant::now();
        assert_eq!(e.check(t), Some(0));
        assert_eq!(e.check(t + Duration::from_millis(10)), None);
        assert_eq!(e.check(t + Duration::from_millis(20)), None);
        assert_eq!(e.check(t + Duration::from_secs(2)), Some(2));
    }
}
