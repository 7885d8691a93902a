//! Seeded fault injection on a stream of datagrams: drop, duplicate, reorder, corrupt,
//! truncate, and garbage from another source. Every injected fault is counted, so tests can
//! compare a receiver's counters with what was done to the stream.

use std::net::SocketAddrV4;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::Datagram;

/// Largest garbage datagram, bytes: the scanner's own largest UDP payload (1460).
pub const MAX_GARBAGE_LEN: usize =
    sick_proto::wire::datagram::HEADER_LEN + sick_proto::wire::datagram::MAX_FRAGMENT_PAYLOAD;
/// Most bits flipped in one corrupted datagram.
pub const MAX_FLIPPED_BITS: usize = 4;
/// Time between a datagram and its duplicate or a garbage datagram that follows it.
pub const FOLLOW_GAP: Duration = Duration::from_micros(20);

/// Per-datagram fault probabilities (a `[faults]` table in a scene, or command-line flags).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    /// Probability that a datagram is not sent.
    #[serde(default)]
    pub drop: f64,
    /// Probability that a datagram is sent twice.
    #[serde(default)]
    pub duplicate: f64,
    /// Probability that a datagram is held back and sent after the next one.
    #[serde(default)]
    pub reorder: f64,
    /// Probability that 1…4 bits of a datagram are flipped.
    #[serde(default)]
    pub corrupt: f64,
    /// Probability that a datagram is cut short (to a random shorter length, possibly 0).
    #[serde(default)]
    pub truncate: f64,
    /// Probability that a garbage datagram from `garbage_src` follows a datagram.
    #[serde(default)]
    pub garbage: f64,
    /// Source address of the garbage datagrams (data in a pcap; replay uses a second socket).
    #[serde(default = "default_garbage_src")]
    pub garbage_src: SocketAddrV4,
}

fn default_garbage_src() -> SocketAddrV4 {
    SocketAddrV4::new([192, 168, 1, 66].into(), 40_000)
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            drop: 0.0,
            duplicate: 0.0,
            reorder: 0.0,
            corrupt: 0.0,
            truncate: 0.0,
            garbage: 0.0,
            garbage_src: default_garbage_src(),
        }
    }
}

impl FaultConfig {
    /// Checks that every probability is in 0..=1; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        for (k, v) in self.probabilities() {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{k} must be a probability 0..=1, found {v}"));
            }
        }
        Ok(())
    }

    /// True when any fault can happen.
    pub fn any(&self) -> bool {
        self.probabilities().iter().any(|(_, p)| *p > 0.0)
    }

    fn probabilities(&self) -> [(&'static str, f64); 6] {
        [
            ("drop", self.drop),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
            ("corrupt", self.corrupt),
            ("truncate", self.truncate),
            ("garbage", self.garbage),
        ]
    }
}

/// What was injected (written as `faults.json`).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultCounts {
    /// Datagrams offered to the injector.
    pub datagrams_in: u64,
    /// Datagrams that came out (including duplicates and garbage).
    pub datagrams_out: u64,
    /// Datagrams dropped.
    pub dropped: u64,
    /// Extra copies sent.
    pub duplicated: u64,
    /// Datagrams sent after their successor.
    pub reordered: u64,
    /// Datagrams with flipped bits.
    pub corrupted: u64,
    /// Datagrams cut short.
    pub truncated: u64,
    /// Garbage datagrams from the other source.
    pub garbage: u64,
}

/// A seeded injector; feed datagrams in order with [`FaultInjector::push`], then
/// [`FaultInjector::finish`].
#[derive(Debug)]
pub struct FaultInjector {
    config: FaultConfig,
    rng: ChaCha8Rng,
    held: Option<Datagram>,
    counts: FaultCounts,
}

impl FaultInjector {
    /// An injector whose choices depend only on `config` and `seed`.
    pub fn new(config: FaultConfig, seed: u64) -> FaultInjector {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // A stream of its own, so faults never shift the scene's noise.
        rng.set_stream(0xFA17);
        FaultInjector {
            config,
            rng,
            held: None,
            counts: FaultCounts::default(),
        }
    }

    /// The counts so far.
    pub fn counts(&self) -> &FaultCounts {
        &self.counts
    }

    /// Passes one datagram through; the datagrams to send now are appended to `out`.
    pub fn push(&mut self, mut d: Datagram, out: &mut Vec<Datagram>) {
        self.counts.datagrams_in += 1;
        let start = out.len();
        let c = &self.config;
        if self.rng.random_bool(c.drop) {
            self.counts.dropped += 1;
            return;
        }
        if self.rng.random_bool(c.corrupt) && !d.payload.is_empty() {
            let flips = self.rng.random_range(1..=MAX_FLIPPED_BITS);
            for _ in 0..flips {
                let bit = self.rng.random_range(0..d.payload.len() * 8);
                d.payload[bit / 8] ^= 1 << (bit % 8);
            }
            self.counts.corrupted += 1;
        }
        if self.rng.random_bool(c.truncate) && !d.payload.is_empty() {
            let len = self.rng.random_range(0..d.payload.len());
            d.payload.truncate(len);
            self.counts.truncated += 1;
        }
        let duplicate = self.rng.random_bool(c.duplicate);
        let garbage = self.rng.random_bool(c.garbage);
        let reorder = self.rng.random_bool(c.reorder);

        let mut now = vec![d.clone()];
        if duplicate {
            let mut copy = d.clone();
            copy.time += FOLLOW_GAP;
            now.push(copy);
            self.counts.duplicated += 1;
        }
        if garbage {
            let len = self.rng.random_range(1..=MAX_GARBAGE_LEN);
            let mut payload: Vec<u8> = (0..len).map(|_| self.rng.random()).collect();
            // Half of the garbage looks like a SICK datagram at first sight.
            if self.rng.random_bool(0.5) {
                let magic = b"MS3 MD";
                let n = magic.len().min(payload.len());
                payload[..n].copy_from_slice(&magic[..n]);
            }
            now.push(Datagram {
                time: d.time + FOLLOW_GAP * 2,
                src: c.garbage_src,
                dst: d.dst,
                payload,
            });
            self.counts.garbage += 1;
        }

        if let Some(mut held) = self.held.take() {
            // The held datagram goes out right after this one.
            let last = now.last().map_or(d.time, |x| x.time);
            held.time = last + FOLLOW_GAP;
            out.append(&mut now);
            out.push(held);
        } else if reorder {
            let mut it = now.into_iter();
            self.held = it.next();
            out.extend(it);
            self.counts.reordered += 1;
        } else {
            out.append(&mut now);
        }
        self.counts.datagrams_out += (out.len() - start) as u64;
    }

    /// Releases a datagram still held for reordering; returns the final counts.
    pub fn finish(mut self, out: &mut Vec<Datagram>) -> FaultCounts {
        if let Some(h) = self.held.take() {
            out.push(h);
            self.counts.datagrams_out += 1;
        }
        self.counts
    }
}

/// Applies faults to a whole stream at once.
pub fn apply(
    datagrams: impl IntoIterator<Item = Datagram>,
    config: &FaultConfig,
    seed: u64,
) -> (Vec<Datagram>, FaultCounts) {
    let mut inj = FaultInjector::new(config.clone(), seed);
    let mut out = Vec::new();
    for d in datagrams {
        inj.push(d, &mut out);
    }
    let counts = inj.finish(&mut out);
    (out, counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(n: usize) -> Vec<Datagram> {
        (0..n)
            .map(|i| Datagram {
                time: Duration::from_millis(i as u64),
                src: "192.168.1.10:6060".parse().unwrap(),
                dst: "192.168.1.100:6060".parse().unwrap(),
                payload: vec![i as u8; 100],
            })
            .collect()
    }

    fn only(f: impl Fn(&mut FaultConfig)) -> FaultConfig {
        let mut c = FaultConfig::default();
        f(&mut c);
        c
    }

    #[test]
    fn no_faults_pass_everything_through_unchanged() {
        let (out, c) = apply(stream(50), &FaultConfig::default(), 1);
        assert_eq!(out, stream(50));
        assert_eq!((c.datagrams_in, c.datagrams_out), (50, 50));
    }

    #[test]
    fn each_fault_at_probability_one_does_what_it_says() {
        let s = stream(10);
        let (out, c) = apply(s.clone(), &only(|c| c.drop = 1.0), 1);
        assert!(out.is_empty() && c.dropped == 10);

        let (out, c) = apply(s.clone(), &only(|c| c.duplicate = 1.0), 1);
        assert_eq!((out.len(), c.duplicated), (20, 10));
        assert_eq!(out[0].payload, out[1].payload);

        let (out, c) = apply(s.clone(), &only(|c| c.corrupt = 1.0), 1);
        assert_eq!(c.corrupted, 10);
        for (a, b) in out.iter().zip(&s) {
            let flipped: u32 = a
                .payload
                .iter()
                .zip(&b.payload)
                .map(|(x, y)| (x ^ y).count_ones())
                .sum();
            assert!(
                (1..=MAX_FLIPPED_BITS as u32).contains(&flipped),
                "{flipped} bits"
            );
        }

        let (out, c) = apply(s.clone(), &only(|c| c.truncate = 1.0), 1);
        assert_eq!(c.truncated, 10);
        assert!(
            out.iter()
                .zip(&s)
                .all(|(a, b)| a.payload.len() < b.payload.len())
        );

        let (out, c) = apply(s.clone(), &only(|c| c.garbage = 1.0), 1);
        assert_eq!((out.len(), c.garbage), (20, 10));
        let g: Vec<_> = out
            .iter()
            .filter(|d| d.src == default_garbage_src())
            .collect();
        assert_eq!(g.len(), 10);
        assert!(
            g.iter()
                .all(|d| (1..=MAX_GARBAGE_LEN).contains(&d.payload.len()))
        );
    }

    #[test]
    fn reorder_sends_a_datagram_after_its_successor_with_monotonic_times() {
        let (out, c) = apply(stream(2), &only(|c| c.reorder = 1.0), 1);
        assert_eq!(c.reordered, 1);
        assert_eq!(out[0].payload[0], 1);
        assert_eq!(out[1].payload[0], 0);
        assert!(out[1].time > out[0].time);
    }

    #[test]
    fn counts_add_up_and_the_seed_decides() {
        let cfg = FaultConfig {
            drop: 0.1,
            duplicate: 0.1,
            reorder: 0.1,
            corrupt: 0.1,
            truncate: 0.1,
            garbage: 0.1,
            ..FaultConfig::default()
        };
        let (a, ca) = apply(stream(500), &cfg, 7);
        let (b, cb) = apply(stream(500), &cfg, 7);
        let (_, cc) = apply(stream(500), &cfg, 8);
        assert_eq!((a, &ca), (b, &cb));
        assert_ne!(ca, cc);
        assert_eq!(
            ca.datagrams_out,
            ca.datagrams_in - ca.dropped + ca.duplicated + ca.garbage
        );
    }

    #[test]
    fn probabilities_outside_zero_one_are_refused() {
        assert!(
            only(|c| c.corrupt = -0.1)
                .validate()
                .unwrap_err()
                .contains("corrupt")
        );
        assert!(only(|c| c.garbage = f64::NAN).validate().is_err());
    }
}
