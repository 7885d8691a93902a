//! The scanner's clock on the host's: a software PLL (as SICK's LiDAR-LOC driver keeps one)
//! that tracks the offset and the drift between the two clocks from pairs (device instant of a
//! scan's end, host receipt time of its last datagram), and maps any device instant to the host
//! clock with an error bound. Pure: the caller passes every time in; no clock is read here.
//!
//! # The model
//!
//! A scanner sends a scan once it is complete, so the receipt of its last datagram is the
//! device instant of the scan's end (its last beam, `timestamp + pose_offset_s`) mapped to the
//! host clock, plus a delay: the datagrams' time on the scanner's 100 Mbit/s link, which
//! [`stamp_line`] takes off ([`wire_time_ns`]), and a rest `d ≥ 0` (the scanner's send delay,
//! the host's network stack and scheduling). Each pair gives an offset `o = host − device`
//! that lies *above* the true offset by its delay. The filter therefore follows the lower
//! envelope of the offsets:
//!
//! 1. Samples are grouped in blocks of [`BLOCK`] scans; each block gives one measurement, the
//!    sample lowest above the current prediction (its residual minimum): a scan delayed by a
//!    busy host or a burst on the network never becomes a measurement unless every scan of its
//!    block was delayed.
//! 2. The block minima feed a two-state Kalman filter (offset θ and drift δ = dθ/d(device
//!    time); a PI loop whose gains follow the uncertainties): θ and δ random-walk with
//!    [`OFFSET_WALK_S`] and [`DRIFT_WALK`]; the drift starts unknown within ±[`DRIFT_PRIOR`]
//!    (a quartz of ±100 ppm is well inside).
//! 3. The measurement noise is the scatter `s` of the last [`MINIMA_KEPT`] block minima about
//!    the fitted line (RMS, at least [`MIN_SCATTER_S`]).
//!
//! It is locked after [`LOCK_BLOCKS`] blocks ([`LOCK_BLOCKS`] × [`BLOCK`] scans, about 1 s at a
//! 30 ms cycle). Before that [`ClockSync::map`] says nothing: a handful of receipts bounds
//! neither the offset (one scan's delay may be anything) nor the drift well.
//!
//! # Before the lock
//!
//! So that clients (the ROS 2 bridge) need not wait a second for their first stamp,
//! [`ClockSync::estimate`] maps a device instant from the first scan on, with a larger bound
//! while the filter is not locked: the host time is the device instant plus the lowest offset
//! seen since the (re)lock (the envelope's best point so far, no drift), and its bound is
//! `max(spread, UNLOCKED_MIN_BOUND_S) + SIGMAS · DRIFT_PRIOR · |t − t_low| + J`, where
//! `spread` is the range of the offsets seen (the delays' spread: the lowest offset lies above
//! the envelope by the smallest delay seen, which is within the spread of the delays unless
//! every scan shares it, the constant no filter sees), [`UNLOCKED_MIN_BOUND_S`] stands in for
//! it while few scans show little spread, and the drift term covers the drift the estimate
//! leaves out from the lowest sample's instant `t_low` to `t`.
//!
//! # The error bound
//!
//! For a device instant t, [`Mapped::bound_s`] is
//! `s + SIGMAS · √(P_θθ(t) + s²) + J`:
//! - `s`: the scatter of the last block minima about their own least-squares line (RMS). A
//!   block minimum lies above the true envelope by the smallest delay of its block; the filter
//!   follows the minima's mean, so its host times are late by that smallest delay's mean,
//!   which for delays of any spread is about the minima's scatter: the first `s`;
//! - `P_θθ(t)`: the filter's offset variance carried from its last measurement to t with the
//!   drift's variance (it grows with the distance to the last block), and `s²` the scatter of
//!   the measurements themselves, together the estimate's noise, taken [`SIGMAS`] times;
//! - `J`: the stamps' irregularity, the largest deviation of an interval between consecutive
//!   device stamps from a whole number of the shortest interval among the last [`STAMPS_KEPT`]
//!   stamps. A scanner stamps in whole milliseconds; when its cycle is a whole number of them
//!   (30 ms) every stamp is off the beam's true instant by the same fraction of a millisecond,
//!   which the offset absorbs, and `J = 0`; when it is not, stamps are off by a varying
//!   fraction, up to the resolution, and `J` shows it.
//!
//! What no filter can see is the part of the delay every scan shares (the scanner's own delay
//! from the last beam to sending, the serialization of the scan's datagrams, the shortest path
//! through the host): host times are late by that constant. `docs/concepts.md` lists the budget.
//!
//! # Jumps
//!
//! A scanner clock that is reset (power cycle, a time synchronisation stepping it) moves every
//! offset at once. A sample whose offset lies below the envelope by more than its bound plus
//! [`BELOW_MARGIN_NS`] (impossible with a delay ≥ 0), or above it by more than
//! [`MAX_DELAY_NS`], or whose device time does not advance, is held back; [`CONFIRM`] such
//! samples in a row whose offsets agree within [`JUMP_AGREE_NS`] are a jump: the filter starts
//! afresh from them (re-lock, counted in [`ClockState::relocks`]). Fewer are outliers (counted)
//! and change nothing. So are held samples that do not agree: after a stall of the host (or of
//! the sender) longer than `MAX_DELAY_NS`, the scans that queued meanwhile are read one right
//! after the other, each a scan period less late than the one before, and their offsets fall by
//! about a scan period per scan; the oldest held sample is then dropped (an outlier) and the
//! filter stays locked, where a jumped clock gives offsets that agree to within the delays.
//!
//! # Memory
//!
//! Bounded by constants: one block of samples ([`BLOCK`]), the minima ([`MINIMA_KEPT`]), the
//! stamps ([`STAMPS_KEPT`]) and the held-back samples ([`CONFIRM`]).

use std::collections::VecDeque;

/// Scans per block: each block gives one measurement, its lowest sample (240 ms at 30 ms).
pub const BLOCK: usize = 8;
/// Block minima kept for the scatter `s` (about 4 s of scans).
pub const MINIMA_KEPT: usize = 16;
/// Device stamps kept for the irregularity `J` (about 2 s of scans).
pub const STAMPS_KEPT: usize = 64;
/// Blocks after which the filter is locked (the drift is then measured).
pub const LOCK_BLOCKS: u32 = 4;
/// Inconsistent samples in a row that are a clock jump.
pub const CONFIRM: usize = 4;
/// A sample this far above the envelope (50 ms) is inconsistent: no scan is that late unless
/// the scanner's clock stepped back (or the host stalled: see [`JUMP_AGREE_NS`]).
pub const MAX_DELAY_NS: i64 = 50_000_000;
/// The [`CONFIRM`] held samples of a clock jump have offsets within this (20 ms) of each other:
/// a busy host's spread of delays (the synthetic tests' stalls reach 20 ms). A backlog read
/// after a longer stall has offsets a scan period apart per scan and is not taken for a jump.
pub const JUMP_AGREE_NS: i64 = 20_000_000;
/// A sample below the envelope by more than its bound plus this (0.5 ms) is inconsistent.
pub const BELOW_MARGIN_NS: i64 = 500_000;
/// The drift's starting uncertainty (1 σ): 200 ppm.
pub const DRIFT_PRIOR: f64 = 200e-6;
/// The offset's random walk (s per √s): 1 µs in a second (white frequency noise).
pub const OFFSET_WALK_S: f64 = 1e-6;
/// The drift's random walk (per √s): 0.1 ppm in a second (temperature).
pub const DRIFT_WALK: f64 = 0.1e-6;
/// The least scatter the measurement noise is taken to have: 2 µs.
pub const MIN_SCATTER_S: f64 = 2e-6;
/// The measurement noise taken before three block minima show their scatter: 1 ms, so that
/// the first blocks do not pin the drift.
pub const FIRST_SCATTER_S: f64 = 1e-3;
/// Standard deviations in the bound.
pub const SIGMAS: f64 = 3.0;
/// The least bound of an estimate before the lock (10 ms): a single scan's delay on a busy host
/// (the synthetic tests' stalls reach 20 ms in 5 % of the scans, and from the second scan on
/// the spread covers such a first scan). See the module documentation, "Before the lock".
pub const UNLOCKED_MIN_BOUND_S: f64 = 10e-3;
/// A filter whose latest sample is older than this (2 s) on the host clock is not locked.
pub const STALE_NS: i64 = 2_000_000_000;

/// One scan: the device instant of its end and the host instant its last datagram arrived,
/// both in nanoseconds (device: since the device's epoch; host: since the Unix epoch).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sample {
    /// The scan's end on the device clock (ns).
    pub device_ns: i64,
    /// Its last datagram's receipt on the host clock (ns).
    pub host_ns: i64,
}

impl Sample {
    /// Host minus device time (ns), in a type that cannot overflow.
    fn offset_ns(&self) -> i128 {
        i128::from(self.host_ns) - i128::from(self.device_ns)
    }
}

/// A device instant on the host clock.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mapped {
    /// Host time (ns since the Unix epoch).
    pub host_ns: i64,
    /// The error bound (s): see the module documentation.
    pub bound_s: f64,
    /// Mapped by the locked filter (else the estimate before the lock, with its larger bound).
    pub locked: bool,
}

/// What `status` shows of a filter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockState {
    /// Locked and fed within [`STALE_NS`].
    pub locked: bool,
    /// Host minus device time at the latest sample (s); 0 before the first.
    pub offset_s: f64,
    /// How much faster the scanner's clock runs than the host's (ppm).
    pub drift_ppm: f64,
    /// The error bound at the latest sample (s): the locked filter's, or before the lock the
    /// larger one of [`ClockSync::estimate`]; `None` before the first sample and while stale.
    pub bound_s: Option<f64>,
    /// Samples taken in.
    pub samples: u64,
    /// Re-locks after a clock jump.
    pub relocks: u64,
    /// Samples held back and then found not to be a jump.
    pub outliers: u64,
}

/// What [`ClockSync::push`] made of a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// It fits the clocks as the filter knows them and was taken in.
    Accepted,
    /// It does not fit (below the envelope, far above it, or not later than the last): held
    /// back; its instant is not mapped.
    Held,
    /// It was the [`CONFIRM`]th inconsistent sample in a row, all with one new offset: the
    /// clock jumped and the filter started afresh from the held samples (not locked yet).
    Relocked,
}

/// The Kalman filter on (offset, drift), times in device seconds since the anchor.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Kalman {
    /// When the state holds (device s since the anchor).
    t: f64,
    /// Offset (s) relative to the anchor's.
    theta: f64,
    /// Drift (s/s).
    delta: f64,
    /// Covariance.
    p: [[f64; 2]; 2],
}

impl Kalman {
    /// The state and covariance carried to `t`.
    fn predicted(&self, t: f64) -> Kalman {
        let dt = t - self.t;
        let a = dt.abs();
        let (qt, qd) = (OFFSET_WALK_S * OFFSET_WALK_S, DRIFT_WALK * DRIFT_WALK);
        let p = self.p;
        let p00 = p[0][0] + 2.0 * dt * p[0][1] + dt * dt * p[1][1] + qt * a + qd * a * a * a / 3.0;
        let p01 = p[0][1] + dt * p[1][1] + qd * dt * a / 2.0;
        let p11 = p[1][1] + qd * a;
        Kalman {
            t,
            theta: self.theta + self.delta * dt,
            delta: self.delta,
            p: [[p00, p01], [p01, p11]],
        }
    }

    /// Takes the measurement `z` of the offset with variance `r`, at the state's time.
    fn update(&mut self, z: f64, r: f64) {
        let s = self.p[0][0] + r;
        let k0 = self.p[0][0] / s;
        let k1 = self.p[0][1] / s;
        let nu = z - self.theta;
        self.theta += k0 * nu;
        self.delta += k1 * nu;
        let p = self.p;
        self.p = [
            [(1.0 - k0) * p[0][0], (1.0 - k0) * p[0][1]],
            [(1.0 - k0) * p[0][1], p[1][1] - k1 * p[0][1]],
        ];
    }
}

/// The filter's origin: device and offset (ns) everything else is relative to, so that f64
/// seconds keep nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Anchor {
    device_ns: i64,
    offset_ns: i64,
}

/// A software PLL for one scanner's clock (see the module documentation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClockSync {
    anchor: Option<Anchor>,
    kalman: Option<Kalman>,
    /// This block's samples: (t, offset) relative to the anchor, s.
    block: Vec<(f64, f64)>,
    /// The last block minima: (t, offset).
    minima: VecDeque<(f64, f64)>,
    /// The last device stamps (ns).
    stamps: VecDeque<i64>,
    /// Blocks measured since the last (re)lock.
    blocks: u32,
    /// Samples held back in a row.
    held: Vec<Sample>,
    last: Option<Sample>,
    samples: u64,
    relocks: u64,
    outliers: u64,
    /// The scatter `s` (s); 0 until the first block.
    scatter: f64,
    /// The stamps' irregularity `J` (s).
    irregularity: f64,
    /// Since the (re)lock: the sample with the lowest offset (t, offset) and the highest offset,
    /// relative to the anchor (s): the estimate before the lock.
    low: Option<(f64, f64)>,
    high: Option<f64>,
}

/// Whether the held samples' offsets (host − device) lie within [`JUMP_AGREE_NS`] of each
/// other: one new offset, as after a jump of the device clock.
fn agree(held: &[Sample]) -> bool {
    let offsets = || held.iter().map(Sample::offset_ns);
    match (offsets().min(), offsets().max()) {
        (Some(lo), Some(hi)) => hi - lo <= i128::from(JUMP_AGREE_NS),
        _ => true,
    }
}

impl ClockSync {
    /// A filter that has seen nothing.
    pub fn new() -> ClockSync {
        ClockSync::default()
    }

    /// Takes in one scan and says what became of it.
    pub fn push(&mut self, sample: Sample) -> Verdict {
        if self.anchor.is_some() && !self.consistent(sample) {
            self.held.push(sample);
            if self.held.len() == CONFIRM && !agree(&self.held) {
                // Not one new offset: the oldest was an outlier (a backlog after a stall).
                self.held.remove(0);
                self.outliers += 1;
            }
            if self.held.len() < CONFIRM {
                return Verdict::Held;
            }
            let mut held = std::mem::take(&mut self.held);
            let (samples, relocks, outliers) = (self.samples, self.relocks, self.outliers);
            // Afresh, but in the buffers of before (emptied): a re-lock allocates nothing.
            let (mut block, mut minima, mut stamps) = (
                std::mem::take(&mut self.block),
                std::mem::take(&mut self.minima),
                std::mem::take(&mut self.stamps),
            );
            block.clear();
            minima.clear();
            stamps.clear();
            *self = ClockSync {
                samples,
                relocks: relocks + 1,
                outliers,
                block,
                minima,
                stamps,
                ..ClockSync::default()
            };
            for s in held.drain(..) {
                self.accept(s);
            }
            self.held = held;
            return Verdict::Relocked;
        }
        self.outliers += self.held.len() as u64;
        self.held.clear();
        self.accept(sample);
        Verdict::Accepted
    }

    /// Whether `sample` fits the clocks as the filter knows them.
    fn consistent(&self, sample: Sample) -> bool {
        if self.last.is_some_and(|l| sample.device_ns <= l.device_ns) {
            return false;
        }
        let Some(k) = self.kalman else { return true };
        let (t, o) = self.relative(sample);
        let resid_ns = (o - k.predicted(t).theta) * 1e9;
        let below = self.bound_at(t) * 1e9 + BELOW_MARGIN_NS as f64;
        resid_ns >= -below && resid_ns <= MAX_DELAY_NS as f64
    }

    /// `sample` as (t, offset) relative to the anchor, in seconds.
    fn relative(&self, sample: Sample) -> (f64, f64) {
        let a = self.anchor.unwrap_or(Anchor {
            device_ns: sample.device_ns,
            offset_ns: 0,
        });
        let off = sample.offset_ns();
        let t = (i128::from(sample.device_ns) - i128::from(a.device_ns)) as f64 * 1e-9;
        (t, (off - i128::from(a.offset_ns)) as f64 * 1e-9)
    }

    fn accept(&mut self, sample: Sample) {
        if self.anchor.is_none() {
            let off = sample.offset_ns();
            self.anchor = Some(Anchor {
                device_ns: sample.device_ns,
                offset_ns: i64::try_from(off).unwrap_or(if off < 0 { i64::MIN } else { i64::MAX }),
            });
        }
        self.samples += 1;
        self.last = Some(sample);
        // The bounded windows allocated whole with their first sample: none grows scan by scan.
        if self.stamps.is_empty() {
            self.stamps.reserve(STAMPS_KEPT);
            self.minima.reserve(MINIMA_KEPT);
            self.block.reserve(BLOCK);
        }
        if self.stamps.len() == STAMPS_KEPT {
            self.stamps.pop_front();
        }
        self.stamps.push_back(sample.device_ns);
        self.irregularity = irregularity(&self.stamps);
        let rel = self.relative(sample);
        if self.low.is_none_or(|(_, o)| rel.1 < o) {
            self.low = Some(rel);
        }
        self.high = Some(self.high.map_or(rel.1, |h| h.max(rel.1)));
        self.block.push(rel);
        if self.block.len() >= BLOCK {
            self.measure();
        }
    }

    /// The block's lowest sample (against the prediction) becomes a measurement.
    fn measure(&mut self) {
        let k = self.kalman;
        let resid = |&(t, o): &(f64, f64)| o - k.map_or(0.0, |k| k.predicted(t).theta);
        let Some(&(t, z)) = self
            .block
            .iter()
            .min_by(|a, b| resid(a).total_cmp(&resid(b)))
        else {
            return;
        };
        self.block.clear();
        let r = line_scatter(&self.minima).powi(2);
        let next = match k {
            Some(k) => {
                let mut next = k.predicted(t);
                next.update(z, r);
                next
            }
            // The first block: the offset is this minimum, the drift not known yet.
            None => Kalman {
                t,
                theta: z,
                delta: 0.0,
                p: [[r, 0.0], [0.0, DRIFT_PRIOR * DRIFT_PRIOR]],
            },
        };
        self.kalman = Some(next);
        if self.minima.len() == MINIMA_KEPT {
            self.minima.pop_front();
        }
        self.minima.push_back((t, z));
        self.blocks = self.blocks.saturating_add(1);
        self.scatter = line_scatter(&self.minima);
    }

    /// The bound at `t` (s relative to the anchor); infinite without a model.
    fn bound_at(&self, t: f64) -> f64 {
        match self.kalman {
            Some(k) => {
                let p = k.predicted(t).p[0][0].max(0.0);
                self.scatter + SIGMAS * (p + self.scatter * self.scatter).sqrt() + self.irregularity
            }
            None => f64::INFINITY,
        }
    }

    /// Whether the filter maps device instants (it has measured [`LOCK_BLOCKS`] blocks since
    /// its last (re)lock).
    pub fn locked(&self) -> bool {
        self.kalman.is_some() && self.blocks >= LOCK_BLOCKS
    }

    /// `device_ns` on the host clock, with its bound; `None` until locked.
    pub fn map(&self, device_ns: i64) -> Option<Mapped> {
        if !self.locked() {
            return None;
        }
        let (a, k) = (self.anchor?, self.kalman?);
        let t = (i128::from(device_ns) - i128::from(a.device_ns)) as f64 * 1e-9;
        let theta_ns = (k.predicted(t).theta * 1e9).round() as i128;
        let host = i128::from(device_ns) + i128::from(a.offset_ns) + theta_ns;
        Some(Mapped {
            host_ns: i64::try_from(host).ok()?,
            bound_s: self.bound_at(t),
            locked: true,
        })
    }

    /// `device_ns` on the host clock from the first scan on: [`ClockSync::map`] once locked,
    /// before that the lowest offset seen with its larger bound (module documentation, "Before
    /// the lock"); `None` before the first sample.
    pub fn estimate(&self, device_ns: i64) -> Option<Mapped> {
        if let Some(m) = self.map(device_ns) {
            return Some(m);
        }
        let (a, (_, o_low)) = (self.anchor?, self.low?);
        let t = (i128::from(device_ns) - i128::from(a.device_ns)) as f64 * 1e-9;
        let host = i128::from(device_ns)
            + i128::from(a.offset_ns)
            + i128::from((o_low * 1e9).round() as i64);
        Some(Mapped {
            host_ns: i64::try_from(host).ok()?,
            bound_s: self.unlocked_bound_at(t),
            locked: false,
        })
    }

    /// The bound of [`ClockSync::estimate`] before the lock at `t` (s relative to the anchor).
    fn unlocked_bound_at(&self, t: f64) -> f64 {
        let (Some((t_low, o_low)), Some(high)) = (self.low, self.high) else {
            return f64::INFINITY;
        };
        (high - o_low).max(UNLOCKED_MIN_BOUND_S)
            + SIGMAS * DRIFT_PRIOR * (t - t_low).abs()
            + self.irregularity
    }

    /// What `status` shows, at host time `now_ns`.
    pub fn state(&self, now_ns: i64) -> ClockState {
        self.snapshot().at(now_ns)
    }

    /// The state as of the latest sample, to be read at a later host time with
    /// [`ClockSnapshot::at`]: what the thread that feeds the filter publishes for others.
    pub fn snapshot(&self) -> ClockSnapshot {
        let locked_now = self.locked();
        let (offset_s, bound_s) = match (self.anchor, self.kalman, self.last) {
            (Some(a), Some(k), Some(last)) if locked_now => {
                let t = self.relative(last).0;
                let theta = k.predicted(t).theta;
                (a.offset_ns as f64 * 1e-9 + theta, Some(self.bound_at(t)))
            }
            (Some(a), _, Some(last)) => {
                let t = self.relative(last).0;
                let low = self.low.map_or(0.0, |(_, o)| o);
                (
                    (a.offset_ns as f64 * 1e-9) + low,
                    Some(self.unlocked_bound_at(t)),
                )
            }
            (Some(a), _, _) => (a.offset_ns as f64 * 1e-9, None),
            _ => (0.0, None),
        };
        // host = device·(1 + δ) + c, so the device runs 1/(1 + δ) − 1 faster.
        let drift_ppm = self
            .kalman
            .map_or(0.0, |k| (1.0 / (1.0 + k.delta) - 1.0) * 1e6);
        ClockSnapshot {
            state: ClockState {
                locked: locked_now,
                offset_s,
                drift_ppm,
                bound_s,
                samples: self.samples,
                relocks: self.relocks,
                outliers: self.outliers,
            },
            last_host_ns: self.last.map(|l| l.host_ns),
        }
    }
}

/// A filter's state as of its latest sample ([`ClockSync::snapshot`]), small and `Copy`, so
/// that the thread feeding the filter can publish it and others read it at their own time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockSnapshot {
    /// `locked` and `bound_s` as if fed just now.
    state: ClockState,
    /// The latest sample's host instant (ns).
    last_host_ns: Option<i64>,
}

impl ClockSnapshot {
    /// What `status` shows at host time `now_ns`: locked only if fed within [`STALE_NS`].
    pub fn at(&self, now_ns: i64) -> ClockState {
        let fresh = self
            .last_host_ns
            .is_some_and(|l| now_ns.saturating_sub(l) <= STALE_NS);
        let locked = self.state.locked && fresh;
        ClockState {
            locked,
            // Before the lock the bound of the estimate so far; none once the feed is stale.
            bound_s: self.state.bound_s.filter(|_| fresh),
            ..self.state
        }
    }
}

/// The RMS scatter of the block minima about their own least-squares line (s), at least
/// [`MIN_SCATTER_S`]; [`FIRST_SCATTER_S`] with fewer than three (no scatter to see yet). It is
/// the filter's measurement noise, so it is measured without the filter: a filter whose drift
/// were off would otherwise see a large scatter, trust its measurements less and stay off.
fn line_scatter(minima: &VecDeque<(f64, f64)>) -> f64 {
    let n = minima.len() as f64;
    if minima.len() < 3 {
        return FIRST_SCATTER_S;
    }
    let (mt, mz) = minima
        .iter()
        .fold((0.0, 0.0), |(a, b), &(t, z)| (a + t / n, b + z / n));
    let (stt, stz) = minima.iter().fold((0.0, 0.0), |(a, b), &(t, z)| {
        (a + (t - mt) * (t - mt), b + (t - mt) * (z - mz))
    });
    let slope = if stt > 0.0 { stz / stt } else { 0.0 };
    let ss: f64 = minima
        .iter()
        .map(|&(t, z)| (z - mz - slope * (t - mt)).powi(2))
        .sum();
    (ss / (n - 2.0)).sqrt().max(MIN_SCATTER_S)
}

/// The largest deviation of an interval between consecutive stamps from a whole number of the
/// shortest positive interval (s); 0 with fewer than three stamps.
fn irregularity(stamps: &VecDeque<i64>) -> f64 {
    let gaps = || {
        stamps
            .iter()
            .zip(stamps.iter().skip(1))
            .map(|(a, b)| b.saturating_sub(*a))
            .filter(|&g| g > 0)
    };
    let Some(cycle) = gaps().min() else {
        return 0.0;
    };
    let worst = gaps()
        .map(|g| {
            let r = g % cycle;
            r.min(cycle - r)
        })
        .max()
        .unwrap_or(0);
    worst as f64 * 1e-9
}

/// The device instant a detect line's poses refer to, in ns since the Unix epoch on the
/// scanner's clock: the data header's stamp (days since 1972, ms since midnight) plus
/// `pose_offset_s`. It is also the scan's end, the instant the filter's samples are about.
pub fn line_device_ns(date_days: u16, time_ms: u32, pose_offset_s: f64) -> i64 {
    let ms = sick_proto::stamp_to_unix_ms(date_days, time_ms);
    i64::try_from(ms)
        .unwrap_or(i64::MAX)
        .saturating_mul(1_000_000)
        .saturating_add((pose_offset_s * 1e9).round() as i64)
}

/// The scanners' Ethernet port: 100 Mbit/s (nanoScan3, microScan3, outdoorScan3). No scan
/// can arrive sooner after its end than its datagrams take at this rate.
pub const LINK_BITS_PER_S: u64 = 100_000_000;

/// Bytes each datagram takes on the wire besides its share of the instance: preamble and
/// start delimiter 8, Ethernet header 14, frame check 4, interframe gap 12, IPv4 20, UDP 8,
/// the data-output datagram header 24.
pub const WIRE_OVERHEAD_BYTES: u64 = 90;

/// The least time a reassembled instance of `instance_len` bytes takes on the scanner's link:
/// fragmented into the fewest datagrams a device sends
/// (`sick_proto::wire::datagram::MAX_FRAGMENT_PAYLOAD` each), at [`LINK_BITS_PER_S`]. Its last
/// datagram arrives at least this long after the scan's end (0.93 ms for a 2751-beam scan).
pub fn wire_time_ns(instance_len: usize) -> i64 {
    let max = sick_proto::wire::datagram::MAX_FRAGMENT_PAYLOAD;
    let n = instance_len.div_ceil(max).max(1) as u64;
    let bits = (instance_len as u64 + n * WIRE_OVERHEAD_BYTES) * 8;
    i64::try_from(bits * 1_000_000_000 / LINK_BITS_PER_S).unwrap_or(i64::MAX)
}

/// Feeds one scan to `sync` and sets its line's `host_time`: the filter's mapping of
/// `timestamp + pose_offset_s` ([`ClockSync::estimate`]: from the first scan on, with the
/// larger bound of the estimate before the lock until the filter is locked), absent for a scan
/// it held back. The sample is the line's device instant and the receipt of its last datagram on the
/// host clock, `receipt_ns`, less the instance's [`wire_time_ns`] (`instance_len` bytes): the
/// earliest the scan could have been complete by the datagrams' evidence.
pub fn stamp_line(
    sync: &mut ClockSync,
    line: &mut crate::DetectLine,
    header: &sick_proto::DataHeader,
    instance_len: usize,
    receipt_ns: i64,
) {
    let device_ns = line_device_ns(header.date_days, header.time_ms, line.pose_offset_s);
    let verdict = sync.push(Sample {
        device_ns,
        host_ns: receipt_ns.saturating_sub(wire_time_ns(instance_len)),
    });
    // Into the line's own buffer when it has one (a reused line): no allocation per scan.
    let mapped = match verdict {
        Verdict::Accepted => sync.estimate(device_ns),
        Verdict::Held | Verdict::Relocked => None,
    };
    match (mapped, &mut line.host_time) {
        (Some(m), Some(s)) => host_time_ns_into(s, m.host_ns),
        (Some(m), none) => *none = Some(host_time_ns(m.host_ns)),
        (None, t) => *t = None,
    }
}

/// A host instant in ns since the Unix epoch as RFC 3339 with microseconds
/// ([`crate::json::host_timestamp`]).
pub fn host_time_ns(host_ns: i64) -> String {
    let mut s = String::new();
    host_time_ns_into(&mut s, host_ns);
    s
}

/// [`host_time_ns`] into `out` (overwritten, its buffer kept).
pub fn host_time_ns_into(out: &mut String, host_ns: i64) {
    let at = std::time::UNIX_EPOCH
        + std::time::Duration::from_nanos(u64::try_from(host_ns).unwrap_or(0));
    crate::json::host_timestamp_into(out, at);
}

/// A host wall-clock instant in ns since the Unix epoch (0 before it, the largest after 2262).
pub fn unix_ns(at: std::time::SystemTime) -> i64 {
    at.duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}
