//! The clock filter (`dock_api::clock`) on synthetic stamp sequences with a known offset and
//! drift and seeded random delays: the host time of every scan's end lies within the bound
//! the filter reports (in at least 99 % of the scans), the bound is tight enough to be of use,
//! and a clock jump re-locks.
//!
//! The truth: the scanner's clock runs `ppm` fast against the host's. Scan k's first beam is
//! at device time `F0 + k × cycle` (F0 with a fraction of a millisecond), the header stamp is
//! that in whole milliseconds (truncated, as a device clock counting milliseconds does), the
//! poses refer to `stamp + POSE_OFFSET`. Its last datagram arrives at the host time of the
//! scan's end plus a delay: exponential (mean `mean_delay`), and in 5 % of the scans a stall
//! of up to 20 ms (a busy host).

use dock_api::clock::{
    BLOCK, ClockSync, LOCK_BLOCKS, MAX_DELAY_NS, Sample, UNLOCKED_MIN_BOUND_S, Verdict,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp};

/// 2751 beams 10 µs apart: the last beam is 27.5 ms after the first.
const POSE_OFFSET_NS: i64 = 27_500_000;
/// The host clock's reading at device time 0 (an unsynchronised scanner counts from power-on).
const HOST_AT_ZERO_NS: i64 = 1_797_000_000_123_456_789;

struct Run {
    ppm: f64,
    cycle_ns: i64,
    mean_delay_ns: f64,
    seed: u64,
    scans: usize,
    /// A host stall (scan index, length in ns): the scans whose datagrams arrive meanwhile
    /// queue and are read at its end, 50 µs apart.
    stall: Option<(usize, i64)>,
}

/// Per locked scan: (error of the mapped host time, bound), both in s.
fn run(r: &Run, jump_at: Option<(usize, i64)>) -> (Vec<(f64, f64)>, ClockSync) {
    let (locked, sync, _) = run_all(r, jump_at);
    (locked, sync)
}

/// [`run`], and per scan before the lock the error and bound of `ClockSync::estimate`.
type Errors = Vec<(f64, f64)>;
fn run_all(r: &Run, jump_at: Option<(usize, i64)>) -> (Errors, ClockSync, Errors) {
    let mut rng = ChaCha8Rng::seed_from_u64(r.seed);
    let delay = Exp::new(1.0 / r.mean_delay_ns).unwrap();
    let f0: i64 = 5_000_000_370_000; // device ns: ~58 days after power-on, +0.37 ms
    let mut jump = 0i64;
    let mut sync = ClockSync::new();
    let mut out = Vec::new();
    let mut before = Vec::new();
    // Host time of a device instant (before the jump): the device runs ppm fast.
    let host_of = |dev: i64| HOST_AT_ZERO_NS + (dev as f64 / (1.0 + r.ppm * 1e-6)) as i64;
    // The end of the stall on the host clock, and the scan it starts at.
    let stall = r.stall.map(|(at, len)| {
        (
            at,
            host_of(f0 + at as i64 * r.cycle_ns + POSE_OFFSET_NS) + len,
        )
    });
    for k in 0..r.scans {
        if let Some((at, by)) = jump_at
            && k == at
        {
            jump = by;
        }
        // The physical first beam, on the device clock before and after its jump.
        let physical = f0 + k as i64 * r.cycle_ns;
        let end = physical + POSE_OFFSET_NS;
        let mut d = delay.sample(&mut rng);
        if rng.random_bool(0.05) {
            d += rng.random_range(0.0..20e6);
        }
        let mut receipt = host_of(end) + d as i64;
        if let Some((at, until)) = stall
            && k >= at
            && receipt < until
        {
            receipt = until + (k - at) as i64 * 50_000;
        }
        let stamp = (physical + jump).div_euclid(1_000_000) * 1_000_000;
        let device_ns = stamp + POSE_OFFSET_NS;
        let verdict = sync.push(Sample {
            device_ns,
            host_ns: receipt,
        });
        if verdict == Verdict::Accepted
            && let Some(m) = sync.map(device_ns)
        {
            out.push(((m.host_ns - host_of(end)) as f64 * 1e-9, m.bound_s));
        }
        if verdict == Verdict::Accepted
            && jump == 0
            && let Some(m) = sync.estimate(device_ns)
            && !m.locked
        {
            before.push(((m.host_ns - host_of(end)) as f64 * 1e-9, m.bound_s));
        }
    }
    (out, sync, before)
}

/// The share of scans whose error lies within the bound, and the largest bound.
fn coverage(errs: &[(f64, f64)]) -> (f64, f64) {
    let inside = errs.iter().filter(|(e, b)| e.abs() <= *b).count();
    let worst = errs.iter().map(|e| e.1).fold(0.0, f64::max);
    (inside as f64 / errs.len() as f64, worst)
}

#[test]
fn drifting_clock_is_tracked_within_an_honest_bound() {
    for (ppm, mean_us, seed) in [
        (80.0, 150.0, 1),
        (-100.0, 50.0, 2),
        (0.0, 300.0, 3),
        (80.0, 20.0, 4),
    ] {
        let r = Run {
            ppm,
            cycle_ns: 30_000_000,
            mean_delay_ns: mean_us * 1e3,
            seed,
            scans: 3000,
            stall: None,
        };
        let (errs, sync) = run(&r, None);
        // Locked after LOCK_BLOCKS blocks and never lost.
        assert_eq!(
            errs.len(),
            r.scans - (LOCK_BLOCKS as usize * BLOCK - 1),
            "{ppm} ppm"
        );
        let (inside, _) = coverage(&errs);
        assert!(
            inside >= 0.99,
            "{ppm} ppm, {mean_us} µs: only {inside} inside the bound"
        );
        // After the first 5 s.
        let (_, worst) = coverage(&errs[170..]);
        // Of use: the bound is within a few block minima's spread of delays (the minimum of
        // 8 exponential delays has a spread of mean / 8), never a millisecond.
        assert!(
            worst < 10.0 * mean_us * 1e-6 / 8.0 + 60e-6,
            "{ppm} ppm: bound {worst} s"
        );
        let st = sync.state(HOST_AT_ZERO_NS + 200_000_000_000);
        assert_eq!(st.relocks, 0);
        // The drift is measured to a few ppm.
        assert!(
            (st.drift_ppm - ppm).abs() < 5.0,
            "{ppm} ppm: measured {}",
            st.drift_ppm
        );
    }
}

#[test]
fn before_the_lock_every_scan_is_mapped_within_a_larger_honest_bound() {
    let mut all = Vec::new();
    for seed in 10..40 {
        let r = Run {
            ppm: [80.0, -100.0, 0.0][seed as usize % 3],
            cycle_ns: 30_000_000,
            mean_delay_ns: 150e3,
            seed,
            scans: LOCK_BLOCKS as usize * BLOCK + 5,
            stall: None,
        };
        let (locked, sync, before) = run_all(&r, None);
        // Every scan before the lock has a host time, the first one included.
        assert_eq!(
            before.len(),
            LOCK_BLOCKS as usize * BLOCK - 1,
            "seed {seed}"
        );
        assert_eq!(locked.len(), 6, "seed {seed}");
        // The bound before the lock is the larger one, at least UNLOCKED_MIN_BOUND_S.
        assert!(before.iter().all(|&(_, b)| b >= UNLOCKED_MIN_BOUND_S));
        assert!(locked.iter().all(|&(_, b)| b < UNLOCKED_MIN_BOUND_S));
        // `status` before the lock: not locked, with the larger bound.
        let mut early = ClockSync::new();
        early.push(Sample {
            device_ns: 1_000_000_000,
            host_ns: HOST_AT_ZERO_NS,
        });
        let st = early.state(HOST_AT_ZERO_NS + 1_000_000);
        assert!(
            !st.locked && st.bound_s == Some(UNLOCKED_MIN_BOUND_S),
            "{st:?}"
        );
        assert!(sync.state(HOST_AT_ZERO_NS + 2_000_000_000).samples > 0);
        all.extend(before);
    }
    // Honest: the error lies within the bound in every scan but a first one that stalled
    // beyond it (5 % of the scans stall by up to 20 ms; from the second scan on the offsets'
    // spread shows such a stall). 30 runs × 31 scans.
    let (inside, worst) = coverage(&all);
    assert!(inside >= 0.98, "only {inside} inside the bound");
    assert!(worst < 0.03, "bound {worst} s");
}

#[test]
fn a_cycle_of_a_fraction_of_a_millisecond_widens_the_bound_by_the_stamp_resolution() {
    // 30.4 ms: the truncated stamps are off the beams by a varying fraction of a millisecond.
    let r = Run {
        ppm: 80.0,
        cycle_ns: 30_400_000,
        mean_delay_ns: 100e3,
        seed: 5,
        scans: 2000,
        stall: None,
    };
    let (errs, _) = run(&r, None);
    let (inside, _) = coverage(&errs);
    assert!(inside >= 0.99, "only {inside} inside the bound");
    let (_, worst) = coverage(&errs[170..]);
    assert!((1e-3..2e-3).contains(&worst), "bound {worst} s");
}

/// 1500 scans of a clock 80 ppm fast, 30 ms apart, 100 µs mean delay; `stall` as in [`Run`].
fn at_80_ppm(seed: u64, stall: Option<(usize, i64)>) -> Run {
    Run {
        ppm: 80.0,
        cycle_ns: 30_000_000,
        mean_delay_ns: 100e3,
        seed,
        scans: 1500,
        stall,
    }
}

#[test]
fn a_clock_jump_relocks_and_the_bound_holds_again() {
    for (seed, by) in [
        (6, 3_600_000_000_000i64),
        (7, -4_000_000_000_000),
        (8, 5_000_000),
    ] {
        let r = at_80_ppm(seed, None);
        let (errs, sync) = run(&r, Some((700, by)));
        let st = sync.state(i64::MAX);
        assert_eq!(st.relocks, 1, "jump {by} ns");
        // The mapping after the jump refers to the jumped device clock; the truth above is the
        // clock before it, so compare the scans before the jump, and check the lock is back.
        let before = 700 - (LOCK_BLOCKS as usize * BLOCK - 1);
        let (inside, _) = coverage(&errs[..before]);
        assert!(inside >= 0.99);
        // Unmapped from the jump until LOCK_BLOCKS blocks are measured again (the held samples
        // start the new lock).
        let lost = LOCK_BLOCKS as usize * BLOCK - 1;
        assert_eq!(
            errs.len(),
            r.scans - (LOCK_BLOCKS as usize * BLOCK - 1) - lost,
            "jump {by} ns, {st:?}"
        );
    }
}

#[test]
fn a_stalled_host_reading_its_backlog_is_not_a_clock_jump() {
    // Before JUMP_AGREE_NS a stall longer than MAX_DELAY_NS plus CONFIRM scan periods
    // relocked: the first CONFIRM queued scans are each far above the envelope.
    for (seed, stall_ms) in [(9, 200), (10, 400), (11, 1000)] {
        let r = at_80_ppm(seed, Some((700, stall_ms * 1_000_000)));
        let (errs, sync) = run(&r, None);
        let st = sync.state(i64::MAX);
        assert_eq!(st.relocks, 0, "stall {stall_ms} ms: {st:?}");
        // The queued scans that arrived more than MAX_DELAY_NS late are outliers, unmapped;
        // every other scan is mapped within its bound as without the stall.
        let late = ((stall_ms * 1_000_000 - MAX_DELAY_NS) / r.cycle_ns) as usize;
        assert!(
            st.outliers as usize >= late - 1 && st.outliers as usize <= late + 1,
            "stall {stall_ms} ms: {} outliers, {late} expected",
            st.outliers
        );
        assert!(
            errs.len() + late + 1 >= r.scans - (LOCK_BLOCKS as usize * BLOCK - 1),
            "stall {stall_ms} ms: {} mapped",
            errs.len()
        );
        // Within the bound as often as the same run without the stall (less 3 scans in 1460;
        // the seeded delays alone leave some runs at 98.9 %).
        let (inside, _) = coverage(&errs);
        let (calm, _) = coverage(&run(&Run { stall: None, ..r }, None).0);
        assert!(
            inside >= calm - 0.002 && inside >= 0.98,
            "stall {stall_ms} ms: {inside} inside, {calm} without the stall"
        );
    }
}
