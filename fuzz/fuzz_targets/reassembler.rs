//! A stream of u16-LE-length-prefixed datagrams from three sources into one reassembler with
//! small limits: never panics, never holds more than its limit, and every completed scan has
//! exactly the length its datagrams announced.
#![no_main]

use std::time::Duration;

use libfuzzer_sys::fuzz_target;
use sick_proto::reassembly::{Limits, Outcome, Reassembler};

fuzz_target!(|data: &[u8]| {
    let limits = Limits { max_in_flight: 4, max_scan_bytes: 16_384, ..Limits::default() };
    let mut r = Reassembler::new(limits);
    let mut rest = data;
    let mut k = 0u64;
    while let [a, b, tail @ ..] = rest {
        let n = usize::from(u16::from_le_bytes([*a, *b])).min(tail.len());
        let (d, tail) = tail.split_at(n);
        rest = tail;
        let now = Duration::from_millis(k * 7);
        if let Outcome::Complete(s) = r.push((k % 3) as u8, d, now) {
            let total = u32::from_le_bytes([d[8], d[9], d[10], d[11]]);
            assert_eq!(s.bytes.len(), total as usize);
        }
        assert!(r.in_flight() <= limits.max_in_flight);
        r.expire(now);
        k += 1;
    }
});
