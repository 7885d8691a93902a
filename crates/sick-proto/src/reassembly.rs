//! Reassembly of data-output instances from datagrams, keyed by (source, identification).
//!
//! Rules (see `docs/protocol.md`):
//! - fragments are placed by their offset, not by arrival order;
//! - a scan is emitted only when every byte of its announced total length is present;
//! - an exact duplicate (same offset, length and bytes) is ignored, also after completion
//!   (SICK's driver never completes a scan once a duplicate arrived);
//! - a fragment that overlaps another differently, carries different bytes for the same range, or
//!   disagrees on the total length or protocol version rejects the whole scan; later fragments of
//!   a rejected scan are rejected too until it times out;
//! - incomplete scans leave only through [`Reassembler::expire`], which reports them (SICK's
//!   driver keeps them forever);
//! - scans in flight, bytes per scan and fragments per scan are capped by [`Limits`];
//! - when every in-flight slot is taken, a new identification does not get refused: the least
//!   promising scan held makes room for it ([`Outcome::Evicted`]). Least promising is, in this
//!   order, a rejected scan, then the partial scan with the fewest bytes, then the oldest; a scan
//!   whose identification follows its source's last completed one (within [`EXPECTED_WINDOW`])
//!   is never evicted, so stray first fragments with made-up identifications cannot crowd out a
//!   scanner's real stream. Only when every held scan is such an expected one is the new
//!   identification refused ([`RejectReason::TooManyInFlight`]);
//! - a datagram that completes a scan on its own needs no slot and is never refused for lack of
//!   one.
//!
//! The reassembler is sans-IO: the caller passes `now`, a monotonic time since any epoch of its
//! choosing (the daemon's elapsed time, or capture timestamps), and should call `expire(now)`
//! regularly (e.g. before every `push`) so that stale scans free their slot.

use std::collections::VecDeque;
use std::hash::Hash;
use std::time::Duration;

use bytes::Bytes;
use thiserror::Error;

use crate::datagram::{DatagramError, DatagramHeader, parse_datagram};

/// Default cap on scans in flight: two scanners × four channels × two overlapping instances.
pub const DEFAULT_MAX_IN_FLIGHT: usize = 16;
/// Default cap on one instance's total length: the block table's u16 offsets and sizes cannot
/// address past 65 535 + 65 535 bytes, so nothing larger is a meaningful instance.
pub const DEFAULT_MAX_SCAN_BYTES: u32 = 131_072;
/// Default cap on fragments per scan: a 131 072-byte instance in 1436-byte fragments needs 92.
pub const DEFAULT_MAX_FRAGMENTS: usize = 128;
/// Default time a scan may take to complete, measured from its first fragment: the scanner sends
/// all fragments within one 30 ms cycle, and data older than ~8 cycles is useless for docking.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(250);
/// How many completed (source, identification) pairs are remembered so that a late duplicate is
/// recognised as such instead of starting a new scan that would later expire.
pub const RECENT_COMPLETED: usize = 64;
/// A new identification counts as its source's expected next one when it lies 1..=8 after the
/// last one completed from that source: a scanner numbers its instances consecutively, so a few
/// lost scans still leave the next real one inside, while a made-up identification lands there
/// with odds of 8 in 2³².
pub const EXPECTED_WINDOW: u32 = 8;

/// The reassembler's caps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Scans (partial or rejected) held at once; a new identification beyond this evicts the
    /// least promising one (or is rejected when every held scan is an expected one).
    pub max_in_flight: usize,
    /// Largest total length accepted.
    pub max_scan_bytes: u32,
    /// Most fragments one scan may consist of.
    pub max_fragments: usize,
    /// Age (since the first fragment) at which `expire` drops an incomplete scan.
    pub timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_in_flight: DEFAULT_MAX_IN_FLIGHT,
            max_scan_bytes: DEFAULT_MAX_SCAN_BYTES,
            max_fragments: DEFAULT_MAX_FRAGMENTS,
            timeout: DEFAULT_TIMEOUT,
        }
    }
}

/// A completely reassembled instance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompletedScan<K> {
    /// Where it came from.
    pub source: K,
    /// Identification shared by its datagrams.
    pub identification: u32,
    /// Number of distinct datagrams that made it.
    pub datagrams: u32,
    /// `now` of its first fragment.
    pub first_seen: Duration,
    /// The instance bytes, ready for [`crate::instance::Instance::parse`].
    pub bytes: Bytes,
}

/// Why a datagram made its scan (or itself) unacceptable.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum RejectReason {
    /// The fragment overlaps a different, earlier fragment of the same scan.
    #[error("fragment {offset}+{len} overlaps fragment {existing_offset}+{existing_len}")]
    Overlap {
        /// This fragment's offset.
        offset: u32,
        /// This fragment's length.
        len: u32,
        /// The earlier fragment's offset.
        existing_offset: u32,
        /// The earlier fragment's length.
        existing_len: u32,
    },
    /// Same offset and length as an earlier fragment, but different bytes.
    #[error("fragment {offset}+{len} repeats an earlier one with different bytes")]
    Inconsistent {
        /// The fragment's offset.
        offset: u32,
        /// The fragment's length.
        len: u32,
    },
    /// The total length differs from the scan's first fragment.
    #[error("total length {found} differs from {expected} announced by the first fragment")]
    LengthMismatch {
        /// From the first fragment.
        expected: u32,
        /// From this one.
        found: u32,
    },
    /// The protocol version differs from the scan's first fragment.
    #[error("protocol version {found:?} differs from {expected:?} of the first fragment")]
    VersionMismatch {
        /// (major, minor) of the first fragment.
        expected: (u8, u8),
        /// (major, minor) of this one.
        found: (u8, u8),
    },
    /// The total length exceeds [`Limits::max_scan_bytes`].
    #[error("total length {total_length} exceeds the limit of {max} bytes")]
    TooLarge {
        /// Announced length.
        total_length: u32,
        /// The limit.
        max: u32,
    },
    /// The scan would consist of more than [`Limits::max_fragments`] fragments.
    #[error("more than {max} fragments")]
    TooManyFragments {
        /// The limit.
        max: usize,
    },
    /// A new scan while [`Limits::max_in_flight`] are already held, each of them its source's
    /// expected next identification (so none may be evicted for it).
    #[error("{max} scans already in flight, all expected ones")]
    TooManyInFlight {
        /// The limit.
        max: usize,
    },
    /// A fragment of a scan that was already rejected and has not timed out yet.
    #[error("scan was already rejected")]
    AlreadyRejected,
}

/// What one datagram did; every case is meant to be counted by the caller.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome<K> {
    /// This datagram completed a scan.
    Complete(CompletedScan<K>),
    /// Accepted; the scan still misses bytes.
    Pending {
        /// Where it came from.
        source: K,
        /// Its identification.
        identification: u32,
        /// Bytes present so far.
        received: u32,
        /// Bytes the scan needs.
        total_length: u32,
    },
    /// Accepted as a new scan (still missing bytes) after the least promising scan in flight was
    /// dropped to make room for it.
    Evicted {
        /// Where it came from.
        source: K,
        /// Its identification.
        identification: u32,
        /// Bytes present so far.
        received: u32,
        /// Bytes the scan needs.
        total_length: u32,
        /// The scan dropped for it.
        evicted: Evicted<K>,
    },
    /// An exact repeat of a fragment already held (or of a recently completed scan); ignored.
    Duplicate {
        /// Where it came from.
        source: K,
        /// Its identification.
        identification: u32,
    },
    /// The scan this datagram belongs to was rejected (and its bytes dropped).
    Rejected {
        /// Where it came from.
        source: K,
        /// Its identification.
        identification: u32,
        /// Why.
        reason: RejectReason,
    },
    /// The datagram itself could not be parsed.
    Malformed {
        /// Where it came from.
        source: K,
        /// Why.
        error: DatagramError,
    },
}

/// An incomplete scan dropped by [`Reassembler::expire`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Expired<K> {
    /// Where it came from.
    pub source: K,
    /// Its identification.
    pub identification: u32,
    /// Bytes that had arrived.
    pub received: u32,
    /// Bytes it needed.
    pub total_length: u32,
    /// Distinct datagrams that had arrived.
    pub datagrams: u32,
}

/// A scan in flight dropped to make room for a new identification (see [`Outcome::Evicted`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Evicted<K> {
    /// Where it came from.
    pub source: K,
    /// Its identification.
    pub identification: u32,
    /// Bytes that had arrived (0 for a scan already rejected).
    pub received: u32,
}

#[derive(Debug)]
struct Partial {
    total_length: u32,
    version: (u8, u8),
    /// The instance; shorter than `total_length` while only an in-order prefix has arrived.
    buf: Vec<u8>,
    /// Disjoint (start, end) ranges, sorted by start.
    ranges: Vec<(u32, u32)>,
    received: u32,
}

#[derive(Debug)]
enum State {
    Partial(Partial),
    Rejected,
}

#[derive(Debug)]
struct Entry {
    first_seen: Duration,
    state: State,
}

/// Reassembles instances from datagrams of many sources at once.
///
/// The scans in flight and the recently completed ones are kept in small vectors searched
/// linearly: both are capped (16 and 64 by default), so a scan costs no hashing, and an outsider
/// choosing identifications cannot provoke hash collisions.
#[derive(Debug)]
pub struct Reassembler<K: Eq + Hash + Clone> {
    limits: Limits,
    scans: Vec<((K, u32), Entry)>,
    /// Recently completed scans, oldest first: key, first-fragment time and bytes, to
    /// recognise late duplicates.
    recent: VecDeque<((K, u32), Duration, Bytes)>,
    /// The fragment ranges' buffer of the last completed scan, emptied, for the next one (the
    /// instance's own buffer leaves with its bytes).
    spare_ranges: Vec<(u32, u32)>,
}

impl<K: Eq + Hash + Clone> Default for Reassembler<K> {
    fn default() -> Self {
        Self::new(Limits::default())
    }
}

impl<K: Eq + Hash + Clone> Reassembler<K> {
    /// A reassembler with the given caps.
    pub fn new(limits: Limits) -> Self {
        Reassembler {
            limits,
            scans: Vec::with_capacity(limits.max_in_flight.min(64)),
            recent: VecDeque::with_capacity(RECENT_COMPLETED),
            spare_ranges: Vec::new(),
        }
    }

    /// The caps in force.
    pub fn limits(&self) -> Limits {
        self.limits
    }

    /// Scans held (incomplete or rejected-and-not-yet-expired).
    pub fn in_flight(&self) -> usize {
        self.scans.len()
    }

    /// Feeds one datagram received from `source` at `now`.
    pub fn push(&mut self, source: K, datagram: &[u8], now: Duration) -> Outcome<K> {
        let (h, payload) = match parse_datagram(datagram) {
            Ok(v) => v,
            Err(error) => return Outcome::Malformed { source, error },
        };
        let id = h.identification;
        // Completed scans older than the timeout are no longer repeats to recognise, whether
        // or not `expire` ran since.
        self.forget_recent(now);
        let reject = |source: K, reason| Outcome::Rejected {
            source,
            identification: id,
            reason,
        };
        let found = self
            .scans
            .iter()
            .position(|((k, i), _)| *i == id && *k == source);

        let Some(at) = found else {
            if self.repeats_recent(&source, &h, payload) {
                return Outcome::Duplicate {
                    source,
                    identification: id,
                };
            }
            if h.total_length > self.limits.max_scan_bytes {
                let max = self.limits.max_scan_bytes;
                return reject(
                    source,
                    RejectReason::TooLarge {
                        total_length: h.total_length,
                        max,
                    },
                );
            }
            return self.start(source, &h, payload, now);
        };

        let entry = &mut self.scans[at].1;
        let p = match &mut entry.state {
            State::Rejected => return reject(source, RejectReason::AlreadyRejected),
            State::Partial(p) => p,
        };
        let problem = if h.total_length != p.total_length {
            Some(RejectReason::LengthMismatch {
                expected: p.total_length,
                found: h.total_length,
            })
        } else if (h.major, h.minor) != p.version {
            Some(RejectReason::VersionMismatch {
                expected: p.version,
                found: (h.major, h.minor),
            })
        } else {
            match check_range(p, h.fragment_offset, payload) {
                Fit::New if p.ranges.len() >= self.limits.max_fragments => {
                    Some(RejectReason::TooManyFragments {
                        max: self.limits.max_fragments,
                    })
                }
                Fit::New => None,
                Fit::Duplicate => {
                    return Outcome::Duplicate {
                        source,
                        identification: id,
                    };
                }
                Fit::Problem(r) => Some(r),
            }
        };
        if let Some(reason) = problem {
            // Drop the bytes now; keep the entry so later fragments are not taken for a new scan.
            entry.state = State::Rejected;
            return reject(source, reason);
        }
        insert_range(p, h.fragment_offset, payload);
        if p.received != p.total_length {
            return Outcome::Pending {
                source,
                identification: id,
                received: p.received,
                total_length: p.total_length,
            };
        }
        let (key, entry) = self.scans.swap_remove(at);
        match entry.state {
            State::Partial(p) => self.complete(key, p, entry.first_seen),
            // Unreachable: a rejected entry returned above.
            State::Rejected => reject(source, RejectReason::AlreadyRejected),
        }
    }

    /// Whether a datagram of an identification not in flight repeats a scan completed
    /// recently (same bytes at its offset). The same identification with different bytes
    /// means the source restarted its counter: the completed scan is forgotten.
    fn repeats_recent(&mut self, source: &K, h: &DatagramHeader, payload: &[u8]) -> bool {
        let id = h.identification;
        let Some(pos) = self
            .recent
            .iter()
            .position(|((k, i), _, _)| *i == id && k == source)
        else {
            return false;
        };
        let done = &self.recent[pos].2;
        let off = h.fragment_offset as usize;
        let same = done.len() == h.total_length as usize
            && done.get(off..off + payload.len()) == Some(payload);
        if !same {
            self.recent.remove(pos);
        }
        same
    }

    /// A datagram of an identification not in flight: completes at once, or takes a slot
    /// (evicting the least promising scan when they are all taken).
    fn start(
        &mut self,
        source: K,
        h: &DatagramHeader,
        payload: &[u8],
        now: Duration,
    ) -> Outcome<K> {
        let id = h.identification;
        let mut ranges = std::mem::take(&mut self.spare_ranges);
        ranges.reserve(16);
        let mut p = Partial {
            total_length: h.total_length,
            version: (h.major, h.minor),
            buf: Vec::with_capacity(h.total_length as usize),
            ranges,
            received: 0,
        };
        insert_range(&mut p, h.fragment_offset, payload);
        if p.received == p.total_length {
            return self.complete((source, id), p, now);
        }
        let evicted = if self.scans.len() >= self.limits.max_in_flight {
            let Some(victim) = self.victim() else {
                let max = self.limits.max_in_flight;
                return Outcome::Rejected {
                    source,
                    identification: id,
                    reason: RejectReason::TooManyInFlight { max },
                };
            };
            let ((source, identification), entry) = self.scans.swap_remove(victim);
            let received = match entry.state {
                State::Partial(p) => p.received,
                State::Rejected => 0,
            };
            Some(Evicted {
                source,
                identification,
                received,
            })
        } else {
            None
        };
        let (received, total_length) = (p.received, p.total_length);
        self.scans.push((
            (source.clone(), id),
            Entry {
                first_seen: now,
                state: State::Partial(p),
            },
        ));
        match evicted {
            None => Outcome::Pending {
                source,
                identification: id,
                received,
                total_length,
            },
            Some(evicted) => Outcome::Evicted {
                source,
                identification: id,
                received,
                total_length,
                evicted,
            },
        }
    }

    /// The least promising scan in flight (see the module rules), or `None` when every one is
    /// its source's expected next identification.
    fn victim(&self) -> Option<usize> {
        let expected = |(k, id): &(K, u32)| {
            self.recent
                .iter()
                .rev()
                .find(|((rk, _), _, _)| rk == k)
                .is_some_and(|((_, last), _, _)| {
                    (1..=EXPECTED_WINDOW).contains(&id.wrapping_sub(*last))
                })
        };
        self.scans
            .iter()
            .enumerate()
            .filter(|(_, (key, _))| !expected(key))
            .min_by_key(|(_, (_, e))| {
                let received = match &e.state {
                    State::Rejected => None,
                    State::Partial(p) => Some(p.received),
                };
                (received, e.first_seen)
            })
            .map(|(i, _)| i)
    }

    fn complete(&mut self, key: (K, u32), p: Partial, first_seen: Duration) -> Outcome<K> {
        if self.recent.len() >= RECENT_COMPLETED {
            self.recent.pop_front();
        }
        let bytes = Bytes::from(p.buf);
        let datagrams = p.ranges.len() as u32;
        let mut ranges = p.ranges;
        ranges.clear();
        self.spare_ranges = ranges;
        self.recent
            .push_back((key.clone(), first_seen, bytes.clone()));
        Outcome::Complete(CompletedScan {
            source: key.0,
            identification: key.1,
            datagrams,
            first_seen,
            bytes,
        })
    }

    /// When [`expire`](Reassembler::expire) next has a scan in flight to drop: the first
    /// fragment of the oldest plus the timeout; `None` with nothing in flight. Recently
    /// completed scans need no call: [`push`](Reassembler::push) forgets those older than the
    /// timeout itself, so a caller may sleep until this instant instead of ticking.
    pub fn next_expiry(&self) -> Option<Duration> {
        let oldest = self.scans.iter().map(|(_, e)| e.first_seen).min()?;
        Some(oldest.saturating_add(self.limits.timeout))
    }

    /// Drops every scan whose first fragment is at least `timeout` older than `now`, returning
    /// the incomplete ones (rejected scans were already reported and are dropped silently).
    pub fn expire(&mut self, now: Duration) -> Vec<Expired<K>> {
        let timeout = self.limits.timeout;
        let old = |first: Duration| now.saturating_sub(first) >= timeout;
        let mut out = Vec::new();
        let mut i = 0;
        while i < self.scans.len() {
            if !old(self.scans[i].1.first_seen) {
                i += 1;
                continue;
            }
            let (key, entry) = self.scans.swap_remove(i);
            if let State::Partial(p) = entry.state {
                out.push(Expired {
                    source: key.0,
                    identification: key.1,
                    received: p.received,
                    total_length: p.total_length,
                    datagrams: p.ranges.len() as u32,
                });
            }
        }
        self.forget_recent(now);
        out
    }

    /// Forgets the recently completed scans whose first fragment is at least `timeout` older
    /// than `now` (oldest first, so only the front).
    fn forget_recent(&mut self, now: Duration) {
        let timeout = self.limits.timeout;
        while self
            .recent
            .front()
            .is_some_and(|(_, first, _)| now.saturating_sub(*first) >= timeout)
        {
            self.recent.pop_front();
        }
    }
}

enum Fit {
    New,
    Duplicate,
    Problem(RejectReason),
}

/// Classifies a fragment (already known to lie inside the total length) against those held.
fn check_range(p: &Partial, offset: u32, payload: &[u8]) -> Fit {
    let len = payload.len() as u32;
    let end = offset + len;
    // First held range that ends after this fragment starts.
    let idx = p.ranges.partition_point(|&(_, e)| e <= offset);
    match p.ranges.get(idx) {
        Some(&(s, e)) if s < end => {
            if s == offset && e == end {
                if p.buf[s as usize..e as usize] == *payload {
                    Fit::Duplicate
                } else {
                    Fit::Problem(RejectReason::Inconsistent { offset, len })
                }
            } else {
                Fit::Problem(RejectReason::Overlap {
                    offset,
                    len,
                    existing_offset: s,
                    existing_len: e - s,
                })
            }
        }
        _ => Fit::New,
    }
}

/// Copies a fragment that does not overlap any held range into place.
///
/// While fragments arrive in order the buffer only grows by appending (no zero-fill of the
/// whole instance first); the first out-of-order fragment zero-extends it to the full length.
fn insert_range(p: &mut Partial, offset: u32, payload: &[u8]) {
    let start = offset as usize;
    if start == p.buf.len() {
        p.buf.extend_from_slice(payload);
    } else {
        if p.buf.len() < p.total_length as usize {
            p.buf.resize(p.total_length as usize, 0);
        }
        p.buf[start..start + payload.len()].copy_from_slice(payload);
    }
    let end = offset + payload.len() as u32;
    let idx = p.ranges.partition_point(|&(s, _)| s < offset);
    p.ranges.insert(idx, (offset, end));
    p.received += payload.len() as u32;
}
