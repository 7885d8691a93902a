//! The reassembler: placement by offset, duplicates, losses, rejections, limits, expiry.

mod common;

use std::time::Duration;

use proptest::prelude::*;
use sick_proto::datagram::DatagramError;
use sick_proto::encode::{Layout, fragment};
use sick_proto::reassembly::{Evicted, Expired, Limits, Outcome, Reassembler, RejectReason};

const MS: Duration = Duration::from_millis(1);

fn scan(beams: u16, n: u32) -> Vec<u8> {
    common::instance(beams, n, Layout::NanoScan3, true).encode()
}

fn complete(o: Outcome<u8>) -> Vec<u8> {
    match o {
        Outcome::Complete(s) => s.bytes.to_vec(),
        other => panic!("expected a complete scan, got {other:?}"),
    }
}

#[test]
fn fragment_one_is_pending_fragment_two_completes() {
    let bytes = scan(300, 1);
    let d = fragment(&bytes, 9, 1000);
    assert_eq!(d.len(), 2);
    let mut r = Reassembler::default();
    assert!(matches!(
        r.push(1u8, &d[0], MS),
        Outcome::Pending { received: 1000, .. }
    ));
    assert_eq!(r.in_flight(), 1);
    let Outcome::Complete(s) = r.push(1u8, &d[1], 2 * MS) else {
        panic!()
    };
    assert_eq!(
        (s.source, s.identification, s.datagrams, s.first_seen),
        (1, 9, 2, MS)
    );
    assert_eq!(s.bytes, bytes);
    assert_eq!(r.in_flight(), 0);
}

#[test]
fn reordered_fragments_are_placed_by_offset() {
    let bytes = scan(1651, 1);
    let mut d = fragment(&bytes, 1, 1436);
    d.reverse();
    let mut r = Reassembler::default();
    for x in &d[..4] {
        assert!(matches!(r.push(0u8, x, MS), Outcome::Pending { .. }));
    }
    assert_eq!(complete(r.push(0u8, &d[4], MS)), bytes);
}

/// SICK's merger sums byte counts, so one duplicate makes a scan never complete.
#[test]
fn duplicate_fragment_does_not_block_completion() {
    let bytes = scan(1651, 1);
    let d = fragment(&bytes, 5, 1436);
    let mut r = Reassembler::default();
    r.push(0u8, &d[0], MS);
    assert!(matches!(
        r.push(0u8, &d[0], MS),
        Outcome::Duplicate {
            identification: 5,
            ..
        }
    ));
    for x in &d[1..4] {
        r.push(0u8, x, MS);
    }
    assert_eq!(complete(r.push(0u8, &d[4], MS)), bytes);
    // A late duplicate after completion is recognised, not a new scan.
    assert!(matches!(r.push(0u8, &d[2], MS), Outcome::Duplicate { .. }));
    assert_eq!(r.in_flight(), 0);
}

/// SICK's merger never evicts an instance that lost a fragment.
#[test]
fn lost_fragment_expires_and_frees_its_slot() {
    let d = fragment(&scan(1651, 1), 5, 1436);
    let mut r = Reassembler::default();
    for x in d.iter().take(4) {
        r.push(0u8, x, MS);
    }
    assert!(r.expire(MS + Limits::default().timeout - MS).is_empty());
    let e = r.expire(MS + Limits::default().timeout);
    assert_eq!(
        e,
        vec![Expired {
            source: 0,
            identification: 5,
            received: 4 * 1436,
            total_length: 6812,
            datagrams: 4
        }]
    );
    assert_eq!(r.in_flight(), 0);
}

/// A caller may sleep until `next_expiry` instead of ticking: it names the instant the oldest
/// scan in flight is due, nothing once none is, and a repeat of a completed scan is recognised
/// only within the timeout even if `expire` never ran.
#[test]
fn next_expiry_is_the_oldest_scan_in_flight_plus_the_timeout() {
    let timeout = Limits::default().timeout;
    let a = fragment(&scan(1651, 1), 5, 1436);
    let b = fragment(&scan(1651, 2), 6, 1436);
    let mut r = Reassembler::default();
    assert_eq!(r.next_expiry(), None);
    r.push(0u8, &a[0], 3 * MS);
    r.push(0u8, &b[0], 7 * MS);
    assert_eq!(r.next_expiry(), Some(3 * MS + timeout));
    assert_eq!(r.expire(3 * MS + timeout).len(), 1);
    assert_eq!(r.next_expiry(), Some(7 * MS + timeout));
    for x in &b[1..] {
        r.push(0u8, x, 8 * MS);
    }
    assert_eq!(r.next_expiry(), None, "completed: nothing in flight");
    // Within the timeout of its first fragment a repeat is a duplicate; after it, the start
    // of a new scan, though `expire` was not called in between.
    assert!(matches!(
        r.push(0u8, &b[1], 7 * MS + timeout - MS),
        Outcome::Duplicate { .. }
    ));
    assert!(matches!(
        r.push(0u8, &b[1], 7 * MS + timeout),
        Outcome::Pending { .. }
    ));
    assert_eq!(r.next_expiry(), Some(7 * MS + 2 * timeout));
}

#[test]
fn same_identification_from_two_sources_is_two_scans() {
    let a = scan(100, 1);
    let b = scan(100, 2);
    let (da, db) = (fragment(&a, 3, 200), fragment(&b, 3, 200));
    let mut r = Reassembler::default();
    let mut done = Vec::new();
    for (x, y) in da.iter().zip(&db) {
        for (src, d) in [(1u8, x), (2u8, y)] {
            if let Outcome::Complete(s) = r.push(src, d, MS) {
                done.push((s.source, s.bytes.to_vec()));
            }
        }
    }
    assert_eq!(done, vec![(1, a), (2, b)]);
}

#[test]
fn overlapping_fragment_rejects_the_scan() {
    let bytes = scan(300, 1);
    let d = fragment(&bytes, 1, 500);
    let odd = fragment(&bytes, 1, 300);
    let mut r = Reassembler::default();
    r.push(0u8, &d[0], MS);
    assert_eq!(
        r.push(0u8, &odd[1], MS),
        Outcome::Rejected {
            source: 0,
            identification: 1,
            reason: RejectReason::Overlap {
                offset: 300,
                len: 300,
                existing_offset: 0,
                existing_len: 500
            }
        }
    );
    assert!(matches!(
        r.push(0u8, &d[1], MS),
        Outcome::Rejected {
            reason: RejectReason::AlreadyRejected,
            ..
        }
    ));
    // Rejected scans are not reported again as incomplete.
    assert!(r.expire(Duration::from_secs(10)).is_empty());
}

#[test]
fn same_range_with_different_bytes_is_inconsistent() {
    let bytes = scan(300, 1);
    let d = fragment(&bytes, 1, 500);
    let mut changed = d[0].clone();
    changed[30] ^= 0xFF;
    let mut r = Reassembler::default();
    r.push(0u8, &d[0], MS);
    assert!(matches!(
        r.push(0u8, &changed, MS),
        Outcome::Rejected {
            reason: RejectReason::Inconsistent {
                offset: 0,
                len: 500
            },
            ..
        }
    ));
}

#[test]
fn differing_total_length_is_a_length_mismatch() {
    let d = fragment(&scan(300, 1), 1, 500);
    let mut other = d[1].clone();
    other[8..12].copy_from_slice(&5000u32.to_le_bytes());
    let mut r = Reassembler::default();
    r.push(0u8, &d[0], MS);
    let total = u32::from_le_bytes(d[0][8..12].try_into().unwrap());
    assert!(matches!(
        r.push(0u8, &other, MS),
        Outcome::Rejected { reason: RejectReason::LengthMismatch { expected, found: 5000 }, .. } if expected == total
    ));
}

#[test]
fn limits_cap_size_and_scans_in_flight() {
    let limits = Limits {
        max_in_flight: 2,
        max_scan_bytes: 1000,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    let big = fragment(&[0; 1001], 1, 100);
    assert!(matches!(
        r.push(0u8, &big[0], MS),
        Outcome::Rejected {
            reason: RejectReason::TooLarge {
                total_length: 1001,
                max: 1000
            },
            ..
        }
    ));
    for id in 0..2 {
        assert!(matches!(
            r.push(0u8, &fragment(&[0; 500], id, 100)[0], MS),
            Outcome::Pending { .. }
        ));
    }
    // Full: the new identification evicts the least promising scan (equal bytes: the oldest,
    // here the first one pushed) instead of being refused.
    assert!(matches!(
        r.push(0u8, &fragment(&[0; 500], 9, 100)[0], 2 * MS),
        Outcome::Evicted {
            identification: 9,
            evicted: Evicted {
                identification: 0,
                received: 100,
                ..
            },
            ..
        }
    ));
    assert_eq!(r.in_flight(), 2);
    let limits = Limits {
        max_fragments: 3,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    let d = fragment(&[0; 500], 1, 100);
    for x in &d[..3] {
        r.push(0u8, x, MS);
    }
    assert!(matches!(
        r.push(0u8, &d[3], MS),
        Outcome::Rejected {
            reason: RejectReason::TooManyFragments { max: 3 },
            ..
        }
    ));
}

#[test]
fn malformed_datagram_is_reported_and_loses_nothing_else() {
    let bytes = scan(100, 1);
    let d = fragment(&bytes, 1, 300);
    let mut r = Reassembler::default();
    r.push(0u8, &d[0], MS);
    assert_eq!(
        r.push(0u8, b"GET / HTTP/1.1\r\n", MS),
        Outcome::Malformed {
            source: 0,
            error: DatagramError::Truncated {
                needed: 24,
                found: 16
            }
        }
    );
    let mut last = None;
    for x in &d[1..] {
        last = Some(r.push(0u8, x, MS));
    }
    assert_eq!(complete(last.unwrap()), bytes);
}

#[test]
fn identification_reused_with_new_bytes_after_restart_is_a_new_scan() {
    let a = scan(50, 1);
    let b = scan(50, 2);
    let mut r = Reassembler::default();
    complete(r.push(0u8, &fragment(&a, 0, 1436)[0], MS));
    assert_eq!(complete(r.push(0u8, &fragment(&b, 0, 1436)[0], MS)), b);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Shuffled, partly duplicated, partly dropped: exactly the intact scans come out, byte-identical.
    #[test]
    fn shuffled_duplicated_dropped_stream_emits_exactly_the_intact_scans(
        scans in 1usize..8, seed in any::<u64>(), drop_mask in any::<u64>(), dup_mask in any::<u64>(),
        payload in 200usize..1436)
    {
        use rand::{Rng, SeedableRng, seq::SliceRandom};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut sent = Vec::new();
        let mut stream = Vec::new();
        let mut k = 0;
        for n in 0..scans {
            let bytes = scan(rng.random_range(1..800), n as u32);
            let frags = fragment(&bytes, 1000 + n as u32, payload);
            let mut intact = true;
            for f in frags {
                let bit = 1u64 << (k % 64);
                k += 1;
                if drop_mask & bit != 0 && drop_mask.count_ones() < 20 {
                    intact = false;
                    continue;
                }
                if dup_mask & bit != 0 {
                    stream.push(f.clone());
                }
                stream.push(f);
            }
            if intact {
                sent.push(bytes);
            }
        }
        stream.shuffle(&mut rng);
        let mut r = Reassembler::default();
        let mut got = Vec::new();
        for d in &stream {
            match r.push(0u8, d, MS) {
                Outcome::Complete(s) => got.push(s.bytes.to_vec()),
                Outcome::Pending { .. } | Outcome::Duplicate { .. } => {}
                other => prop_assert!(false, "unexpected {:?}", other),
            }
        }
        got.sort();
        sent.sort();
        prop_assert_eq!(got, sent);
    }

    #[test]
    fn arbitrary_datagrams_never_panic(ds in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..80), 0..40)) {
        let mut r = Reassembler::new(Limits { max_in_flight: 4, max_scan_bytes: 4096, ..Limits::default() });
        for (k, d) in ds.iter().enumerate() {
            let mut d = d.clone();
            if k % 2 == 0 && d.len() >= 8 {
                d[..6].copy_from_slice(b"MS3 MD");
                if d.len() >= 12 { d[10] = 0; d[11] = 0; }
            }
            let _ = r.push((k % 3) as u8, &d, MS * k as u32);
            let _ = r.expire(MS * k as u32);
        }
        prop_assert!(r.in_flight() <= 4);
    }
}

/// Pushes the first fragment of a made-up scan with identification `id` (1 of 5 fragments).
fn stray(r: &mut Reassembler<u8>, source: u8, id: u32, now: Duration) -> Outcome<u8> {
    r.push(source, &fragment(&[7; 500], id, 100)[0], now)
}

#[test]
fn stray_first_fragments_evict_each_other_not_the_expected_next_scan() {
    let limits = Limits {
        max_in_flight: 4,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    // The real stream completes scan 10, then its scan 11 is in flight (2 of 3 fragments).
    for x in fragment(&scan(100, 10), 10, 300) {
        r.push(1u8, &x, MS);
    }
    let next = fragment(&scan(100, 11), 11, 300);
    assert_eq!(next.len(), 3);
    r.push(1u8, &next[0], 2 * MS);
    // A flood of strays from the same source: each evicts an older stray once the slots are
    // full, never scan 11 (although a stray is younger and holds as few bytes as it once did).
    let mut evicted = 0;
    for (k, id) in (1000..1040u32).enumerate() {
        match stray(&mut r, 1, id, (3 + k as u32) * MS) {
            Outcome::Pending { .. } => {}
            Outcome::Evicted { evicted: e, .. } => {
                assert_ne!(e.identification, 11, "the expected scan was evicted");
                assert!((1000..1040).contains(&e.identification));
                evicted += 1;
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(r.in_flight() <= 4);
    }
    assert_eq!(evicted, 40 - 3);
    r.push(1u8, &next[1], 50 * MS);
    let done = complete(r.push(1u8, &next[2], 51 * MS));
    assert_eq!(done, scan(100, 11));
}

#[test]
fn fewest_bytes_are_evicted_first_and_rejected_scans_before_any() {
    let limits = Limits {
        max_in_flight: 3,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    let a = fragment(&[1; 500], 1, 100);
    r.push(0u8, &a[0], MS);
    r.push(0u8, &a[1], MS);
    stray(&mut r, 0, 2, 2 * MS);
    let c = fragment(&[3; 500], 3, 100);
    r.push(0u8, &c[0], 3 * MS);
    // Scan 3 gets rejected (different bytes for the same range): it goes first.
    let mut bad = c[0].clone();
    let last = bad.len() - 1;
    bad[last] ^= 0xFF;
    assert!(matches!(
        r.push(0u8, &bad, 4 * MS),
        Outcome::Rejected { .. }
    ));
    let o = stray(&mut r, 0, 4, 5 * MS);
    assert!(
        matches!(
            &o,
            Outcome::Evicted {
                evicted: Evicted {
                    identification: 3,
                    received: 0,
                    ..
                },
                ..
            }
        ),
        "{o:?}"
    );
    // Then scan 2 (100 bytes) before scan 1 (200 bytes), although scan 1 is older.
    let o = stray(&mut r, 0, 5, 6 * MS);
    assert!(
        matches!(
            &o,
            Outcome::Evicted {
                evicted: Evicted {
                    identification: 2,
                    received: 100,
                    ..
                },
                ..
            }
        ),
        "{o:?}"
    );
}

#[test]
fn only_expected_scans_in_flight_refuse_a_stranger_and_a_single_datagram_needs_no_slot() {
    let limits = Limits {
        max_in_flight: 2,
        ..Limits::default()
    };
    let mut r = Reassembler::new(limits);
    // Sources 1 and 2 each completed a scan, and each has its next one in flight.
    for src in [1u8, 2] {
        for x in fragment(&scan(100, 5), 5, 300) {
            r.push(src, &x, MS);
        }
        r.push(src, &fragment(&scan(100, 6), 6, 300)[0], 2 * MS);
    }
    assert!(matches!(
        stray(&mut r, 3, 77, 3 * MS),
        Outcome::Rejected {
            reason: RejectReason::TooManyInFlight { max: 2 },
            ..
        }
    ));
    // A scan that fits one datagram completes without taking a slot.
    let single = fragment(&scan(10, 9), 9, 1400);
    assert_eq!(single.len(), 1);
    assert!(matches!(
        r.push(3u8, &single[0], 4 * MS),
        Outcome::Complete(_)
    ));
    assert_eq!(r.in_flight(), 2);
}
