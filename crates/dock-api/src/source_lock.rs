//! Which sender a scanner's datagrams are taken from: the intake locks onto one.
//!
//! UDP senders are not authenticated, so anyone who reaches a scanner's port could feed dockd
//! scans. The lock narrows that to the sender that was there first:
//! - a configured `source` (address, or address and port) admits nothing else, ever;
//! - within it (or without one), the first sender (address and port) whose datagrams complete a
//!   scan that parses is locked onto, together with the device serial number in that scan's data
//!   header. From then on datagrams from any other sender are refused before reassembly
//!   ([`Admit::Reject`]), and complete scans with another serial number are refused
//!   ([`Verdict::WrongSerial`]);
//! - the lock is released once the locked sender has been silent for the release time (the
//!   scanner restarted, or was replaced), and the next sender to complete a scan gets it;
//! - a scan whose scan number lies more than [`REORDER_WINDOW`] behind the newest one of its
//!   channel, or whose device time lies more than [`REORDER_TIME`] behind, is a replay
//!   ([`Verdict::Replayed`]) unless [`REBASE_RUN`] such scans in a row, ascending among
//!   themselves, with no scan ahead in between, show that the sender restarted its counters:
//!   the last of them is then accepted and the history starts over ([`Verdict::Rebased`]).
//!
//! Pure: the caller passes `now` (any monotonic time) and the fields of each scan's header.

use std::net::SocketAddr;
use std::time::Duration;

use dock_config::SourceFilter;

/// A scan up to 8 scan numbers behind the newest is a late one (held up in a switch queue or
/// reordered on the way; at most ~240 ms old at 33 Hz, so it still shows the real scene): taken,
/// as before the lock. The tests' streams that cycle 8 rendered scans rely on it too.
pub const REORDER_WINDOW: u32 = 8;
/// A scan whose device time is up to 500 ms behind the newest is a late one, not a replay:
/// well beyond any reordering a LAN does, well short of the seconds an old recording lags.
pub const REORDER_TIME: Duration = Duration::from_millis(500);
/// Eight backward scans in a row (a quarter of a second at 33 Hz), ascending among themselves
/// with no scan ahead in between, are a sender that restarted its counters (a device reboot, a
/// looping recording), not a replay interleaved with the live stream.
pub const REBASE_RUN: u32 = 8;
/// Data-output channels a device numbers separately (0–3).
const CHANNELS: usize = 4;

/// The header fields of one complete scan that the lock looks at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanStamp {
    /// Device serial number.
    pub serial: u32,
    /// Data-output channel (0–3; higher values share channel 3's history).
    pub channel: u8,
    /// Scan number.
    pub scan_number: u32,
    /// Device time, ms since the Unix epoch (or since power-on).
    pub time_ms: u64,
}

impl ScanStamp {
    /// The stamp of a parsed instance.
    pub fn of(h: &sick_proto::DataHeader) -> Self {
        ScanStamp {
            serial: h.serial_number,
            channel: h.channel,
            scan_number: h.scan_number,
            time_ms: sick_proto::stamp_to_unix_ms(h.date_days, h.time_ms),
        }
    }
}

/// The sender locked onto.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Locked {
    /// Its address and port.
    pub addr: SocketAddr,
    /// The device serial number its scans carry.
    pub serial: u32,
    /// `now` when the lock was taken.
    pub since: Duration,
    /// `now` of its last datagram.
    pub last_seen: Duration,
}

/// What to do with a datagram before reassembly.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admit {
    /// Pass it to the reassembler.
    Accept,
    /// Pass it on; the lock on `previous` was released first because it had been silent for
    /// `silent` (at least the release time).
    Released {
        /// The sender that was locked onto.
        previous: Locked,
        /// How long it had been silent.
        silent: Duration,
    },
    /// Refuse it: it is outside the configured `source`, or the intake is locked onto another
    /// sender (`locked`).
    Reject {
        /// The sender locked onto, when that is why.
        locked: Option<SocketAddr>,
    },
}

/// What to do with a complete scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Use it.
    Accept,
    /// Use it: the intake just locked onto its sender.
    Locked(Locked),
    /// Use it: the sender restarted its counters (see the module rules); history starts over.
    Rebased,
    /// Refuse it: it completed from a sender other than the one locked onto (its fragments
    /// were in flight when the lock was taken).
    OtherSender {
        /// The sender locked onto.
        locked: SocketAddr,
    },
    /// Refuse it: its serial number is not the locked device's.
    WrongSerial {
        /// The locked device's serial number.
        expected: u32,
        /// This scan's.
        found: u32,
    },
    /// Refuse it: its scan number or time lies too far behind the newest (a replay).
    Replayed {
        /// The newest scan number of its channel.
        newest: u32,
        /// Its scan number.
        found: u32,
    },
}

#[derive(Debug, Clone, Copy, Default)]
struct History {
    /// Newest (scan number, time) accepted.
    newest: Option<(u32, u64)>,
    /// The backward run so far: its last (scan number, time) and length.
    run: Option<((u32, u64), u32)>,
}

/// The lock of one scanner's intake.
#[derive(Debug, Clone)]
pub struct SourceLock {
    filter: Option<SourceFilter>,
    release: Duration,
    locked: Option<Locked>,
    history: [History; CHANNELS],
}

/// Whether `a` lies ahead of `b` (scan numbers wrap).
fn ahead(a: u32, b: u32) -> bool {
    let d = a.wrapping_sub(b);
    d != 0 && d < u32::MAX / 2
}

impl SourceLock {
    /// A lock admitting only `filter` (when set), released after `release` of silence.
    pub fn new(filter: Option<SourceFilter>, release: Duration) -> Self {
        SourceLock {
            filter,
            release,
            locked: None,
            history: [History::default(); CHANNELS],
        }
    }

    /// The sender locked onto, if any.
    pub fn locked(&self) -> Option<Locked> {
        self.locked
    }

    /// The configured filter.
    pub fn filter(&self) -> Option<SourceFilter> {
        self.filter
    }

    /// Decides on a datagram from `from` at `now`, before reassembly.
    pub fn admit(&mut self, from: SocketAddr, now: Duration) -> Admit {
        if self.filter.is_some_and(|f| !f.matches(from)) {
            return Admit::Reject { locked: None };
        }
        let Some(l) = &mut self.locked else {
            return Admit::Accept;
        };
        if l.addr == from {
            l.last_seen = now;
            return Admit::Accept;
        }
        match self.expire(now) {
            Some((previous, silent)) => Admit::Released { previous, silent },
            None => Admit::Reject {
                locked: self.locked.map(|l| l.addr),
            },
        }
    }

    /// When [`expire`](SourceLock::expire) would release the lock if its sender stays silent:
    /// its last datagram plus the release time; `None` while nothing is locked.
    pub fn release_at(&self) -> Option<Duration> {
        self.locked
            .map(|l| l.last_seen.saturating_add(self.release))
    }

    /// Releases the lock when its sender has been silent for the release time; returns the
    /// released sender and how long it had been silent. Call it regularly (e.g. with the
    /// reassembler's expiry) so that the release is seen without waiting for a new sender.
    pub fn expire(&mut self, now: Duration) -> Option<(Locked, Duration)> {
        let l = self.locked?;
        let silent = now.saturating_sub(l.last_seen);
        if silent < self.release {
            return None;
        }
        self.locked = None;
        self.history = [History::default(); CHANNELS];
        Some((l, silent))
    }

    /// Decides on a complete scan from `from` at `now` with header fields `s`.
    pub fn on_scan(&mut self, from: SocketAddr, s: ScanStamp, now: Duration) -> Verdict {
        let locked = match self.locked {
            None => {
                let l = Locked {
                    addr: from,
                    serial: s.serial,
                    since: now,
                    last_seen: now,
                };
                self.locked = Some(l);
                self.history = [History::default(); CHANNELS];
                self.history[channel(s)].newest = Some((s.scan_number, s.time_ms));
                return Verdict::Locked(l);
            }
            Some(l) => l,
        };
        if locked.addr != from {
            return Verdict::OtherSender {
                locked: locked.addr,
            };
        }
        if locked.serial != s.serial {
            return Verdict::WrongSerial {
                expected: locked.serial,
                found: s.serial,
            };
        }
        let h = &mut self.history[channel(s)];
        let here = (s.scan_number, s.time_ms);
        let Some((n, t)) = h.newest else {
            h.newest = Some(here);
            return Verdict::Accept;
        };
        let far_back = ahead(n, s.scan_number) && n.wrapping_sub(s.scan_number) > REORDER_WINDOW
            || s.time_ms.saturating_add(REORDER_TIME.as_millis() as u64) < t;
        if !far_back {
            if ahead(s.scan_number, n) {
                h.newest = Some(here);
            }
            h.run = None;
            return Verdict::Accept;
        }
        let run = match h.run {
            Some(((rn, rt), len)) if ahead(s.scan_number, rn) && s.time_ms >= rt => len + 1,
            _ => 1,
        };
        if run >= REBASE_RUN {
            *h = History {
                newest: Some(here),
                run: None,
            };
            return Verdict::Rebased;
        }
        h.run = Some((here, run));
        Verdict::Replayed {
            newest: n,
            found: s.scan_number,
        }
    }
}

fn channel(s: ScanStamp) -> usize {
    usize::from(s.channel).min(CHANNELS - 1)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);
    const RELEASE: Duration = Duration::from_secs(3);

    fn a(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    fn stamp(n: u32) -> ScanStamp {
        ScanStamp {
            serial: 21470000,
            channel: 0,
            scan_number: n,
            time_ms: 1_700_000_000_000 + 30 * u64::from(n),
        }
    }

    #[test]
    fn the_first_sender_to_complete_a_scan_holds_the_lock_until_silent() {
        let mut l = SourceLock::new(None, RELEASE);
        let (real, other) = (a("10.0.0.5:4000"), a("10.0.0.5:4001"));
        // Unlocked: everyone may try.
        assert_eq!(l.admit(other, MS), Admit::Accept);
        assert_eq!(l.admit(real, MS), Admit::Accept);
        assert!(matches!(l.on_scan(real, stamp(1), 2 * MS), Verdict::Locked(k) if k.addr == real));
        // A scan the other sender completes from fragments already in flight is refused.
        assert_eq!(
            l.on_scan(other, stamp(50), 3 * MS),
            Verdict::OtherSender { locked: real }
        );
        assert_eq!(l.admit(other, 4 * MS), Admit::Reject { locked: Some(real) });
        assert_eq!(l.admit(real, 100 * MS), Admit::Accept);
        // Still refused just short of the release time after the real sender's last datagram.
        assert_eq!(l.expire(100 * MS + RELEASE - MS), None);
        assert!(matches!(
            l.admit(other, 100 * MS + RELEASE - MS),
            Admit::Reject { .. }
        ));
        // Then released, and the next sender to complete a scan takes the lock.
        match l.admit(other, 100 * MS + RELEASE) {
            Admit::Released { previous, silent } => {
                assert_eq!((previous.addr, silent), (real, RELEASE));
            }
            x => panic!("{x:?}"),
        }
        assert_eq!(l.locked(), None);
        assert!(
            matches!(l.on_scan(other, stamp(1), 4000 * MS), Verdict::Locked(k) if k.addr == other)
        );
        assert!(matches!(l.admit(real, 4001 * MS), Admit::Reject { .. }));
    }

    #[test]
    fn expire_releases_without_a_new_sender() {
        let mut l = SourceLock::new(None, RELEASE);
        let real = a("10.0.0.5:4000");
        assert_eq!(l.release_at(), None, "nothing locked");
        l.on_scan(real, stamp(1), MS);
        assert_eq!(l.release_at(), Some(RELEASE + MS));
        assert_eq!(l.expire(RELEASE), None);
        // Each datagram of the sender moves the instant on.
        assert_eq!(l.admit(real, 2 * MS), Admit::Accept);
        assert_eq!(l.release_at(), Some(RELEASE + 2 * MS));
        assert_eq!(l.expire(RELEASE + MS), None);
        let (gone, silent) = l.expire(RELEASE + 2 * MS).unwrap();
        assert_eq!((gone.addr, silent), (real, RELEASE));
        assert_eq!(l.release_at(), None);
        assert_eq!(l.expire(RELEASE * 2), None);
    }

    #[test]
    fn a_configured_source_admits_nothing_else_even_unlocked() {
        let f: SourceFilter = "10.0.0.5".parse().unwrap();
        let mut l = SourceLock::new(Some(f), RELEASE);
        assert_eq!(
            l.admit(a("10.0.0.6:4000"), MS),
            Admit::Reject { locked: None }
        );
        assert_eq!(l.admit(a("10.0.0.5:4000"), MS), Admit::Accept);
        // Within the address, the port is locked onto too.
        l.on_scan(a("10.0.0.5:4000"), stamp(1), MS);
        assert!(matches!(
            l.admit(a("10.0.0.5:4001"), MS),
            Admit::Reject { locked: Some(_) }
        ));
        let f: SourceFilter = "10.0.0.5:4000".parse().unwrap();
        let mut l = SourceLock::new(Some(f), RELEASE);
        assert_eq!(
            l.admit(a("10.0.0.5:4001"), MS),
            Admit::Reject { locked: None }
        );
    }

    #[test]
    fn another_serial_is_refused() {
        let mut l = SourceLock::new(None, RELEASE);
        let real = a("10.0.0.5:4000");
        l.on_scan(real, stamp(1), MS);
        let mut s = stamp(2);
        s.serial = 1;
        assert_eq!(
            l.on_scan(real, s, 2 * MS),
            Verdict::WrongSerial {
                expected: 21470000,
                found: 1
            }
        );
    }

    #[test]
    fn old_scans_are_replays_late_ones_are_not() {
        let mut l = SourceLock::new(None, RELEASE);
        let real = a("10.0.0.5:4000");
        l.on_scan(real, stamp(100), MS);
        for n in 101..=110 {
            assert_eq!(l.on_scan(real, stamp(n), MS), Verdict::Accept);
        }
        // Reordered by a few scans, or the same scan again: taken.
        assert_eq!(l.on_scan(real, stamp(107), MS), Verdict::Accept);
        assert_eq!(l.on_scan(real, stamp(106), MS), Verdict::Accept);
        // Older: a replay, however it is interleaved with the live stream.
        for (old, live) in (10..30).zip(111..) {
            assert_eq!(
                l.on_scan(real, stamp(old), MS),
                Verdict::Replayed {
                    newest: live - 1,
                    found: old
                }
            );
            assert_eq!(l.on_scan(real, stamp(live), MS), Verdict::Accept);
        }
        // A time far behind with a scan number ahead is a replay too.
        let mut s = stamp(200);
        s.time_ms -= 10_000;
        assert!(matches!(l.on_scan(real, s, MS), Verdict::Replayed { .. }));
        // Another channel has its own numbers.
        let mut s = stamp(3);
        s.channel = 1;
        assert_eq!(l.on_scan(real, s, MS), Verdict::Accept);
    }

    #[test]
    fn a_run_of_restarted_counters_is_taken_after_rebase_run_scans() {
        let mut l = SourceLock::new(None, RELEASE);
        let real = a("10.0.0.5:4000");
        l.on_scan(real, stamp(1000), MS);
        for n in 1..REBASE_RUN {
            assert!(matches!(
                l.on_scan(real, stamp(n), MS),
                Verdict::Replayed { .. }
            ));
        }
        assert_eq!(l.on_scan(real, stamp(REBASE_RUN), MS), Verdict::Rebased);
        assert_eq!(l.on_scan(real, stamp(REBASE_RUN + 1), MS), Verdict::Accept);
        assert!(matches!(
            l.on_scan(real, stamp(0), MS),
            Verdict::Replayed { .. }
        ));
    }

    #[test]
    fn scan_numbers_wrap() {
        let mut l = SourceLock::new(None, RELEASE);
        let real = a("10.0.0.5:4000");
        let mut s = stamp(0);
        s.scan_number = u32::MAX - 1;
        l.on_scan(real, s, MS);
        for n in [u32::MAX, 0, 1, 2] {
            s.scan_number = n;
            s.time_ms += 30;
            assert_eq!(l.on_scan(real, s, MS), Verdict::Accept, "{n}");
        }
    }
}
