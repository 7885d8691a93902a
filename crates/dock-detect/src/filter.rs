//! The moving average of docking poses and the correction (docs/concepts.md, "The correction, exactly").

use std::collections::VecDeque;
use std::time::Duration;

use crate::geometry::{circular_mean, pose, wrap_angle, yaw_of};
use crate::model::Pose;
use crate::motion::{Twist, carry};

/// Most detections a filter window may hold: the paper averages 5; at 40 scans/s, 1024 is
/// 25 s, longer than any sensible docking average, and bounds the filter's memory.
pub const MAX_FILTER_WINDOW: usize = 1024;

/// A docking pose farther than this (m) from the window's mean is an outlier until the next
/// detection confirms it. An AGV at 2 m/s moves 6 cm in a 30 ms scan and the mean of 5 lags
/// two scans behind, so a real pose stays within 12 cm of the mean; a fit that is wrong is wrong
/// by decimetres to metres (the false stations of docs/accuracy.md were 0.5–4 m off).
pub const GATE_M: f64 = 0.2;

/// As [`GATE_M`] for yaw (rad, 10°): turning at 90°/s the mean lags about 5°.
pub const GATE_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// A held pose counts as confirmed only by a detection at most this long after it: three scan
/// cycles of a microScan3 (30 ms), room for one lost scan or the other scanner's scan in
/// between. A wrong fit that recurs only now and then (bait seen again a second later) starts
/// over each time instead of confirming itself.
pub const CONFIRM_WITHIN: Duration = Duration::from_millis(100);

/// Moving average over the last `window` docking poses: arithmetic mean of x and y, circular
/// mean of yaw (so poses around ±180° average correctly).
///
/// A pose that jumps from the mean by more than [`GATE_M`] or [`GATE_RAD`] is held back, not
/// averaged: if the next detection agrees with it (within the same gate), the vehicle really is
/// elsewhere (it moved while the station was out of view, or the window held a wrong fit) and
/// the window restarts from the two; if not, it was a single wrong fit and is dropped. An empty
/// window (at start, after [`DockFilter::reset`]) is held back the same way: it starts from two
/// agreeing detections. One wrong fit therefore never enters the average, at the price of one
/// scan's delay after a real jump and before the first output.
///
/// While the vehicle moves ([`DockFilter::push_moving`]) the window is an average in a frame
/// fixed to the ground: before each new detection, every stored pose (and a waiting one) is
/// carried to the new detection's instant with the vehicle's twist over the time between, so
/// that the mean describes the station as seen now rather than two scans ago. With a zero
/// twist nothing is carried and the filter is exactly the paper's mean of N.
#[derive(Clone, Debug, PartialEq)]
pub struct DockFilter {
    window: usize,
    poses: VecDeque<Pose>,
    /// When the stored poses were last carried (the latest push).
    at: Option<Duration>,
    /// A pose outside the gate and when it was seen, waiting for the next detection to
    /// confirm it.
    candidate: Option<(Pose, Duration)>,
    /// Poses held back and then dropped as outliers.
    outliers: u64,
    /// Restarts on a confirmed jump.
    restarts: u64,
}

/// Whether `a` and `b` are within the gate of each other.
fn within_gate(a: &Pose, b: &Pose) -> bool {
    (a.translation.vector - b.translation.vector).norm() <= GATE_M
        && wrap_angle(yaw_of(a) - yaw_of(b)).abs() <= GATE_RAD
}

impl DockFilter {
    /// A filter over `window` detections (clamped to 1..=[`MAX_FILTER_WINDOW`]).
    pub fn new(window: usize) -> DockFilter {
        let window = window.clamp(1, MAX_FILTER_WINDOW);
        DockFilter {
            window,
            poses: VecDeque::with_capacity(window),
            at: None,
            candidate: None,
            outliers: 0,
            restarts: 0,
        }
    }

    /// Adds a detection seen at `now` and returns the filtered pose: the mean before it while
    /// a jump waits for confirmation, `dock` itself while an empty window does
    /// ([`DockFilter::holding`] tells).
    pub fn push(&mut self, dock: Pose, now: Duration) -> Pose {
        self.push_moving(dock, now, &Twist::ZERO)
    }

    /// [`DockFilter::push`] for a vehicle driving `twist` since the previous push: the stored
    /// poses are first carried to `now` (see the type's documentation).
    pub fn push_moving(&mut self, dock: Pose, now: Duration, twist: &Twist) -> Pose {
        if let Some(at) = self.at {
            let dt = if now >= at {
                (now - at).as_secs_f64()
            } else {
                -(at - now).as_secs_f64()
            };
            for p in &mut self.poses {
                *p = carry(p, twist, dt);
            }
            if let Some((c, _)) = &mut self.candidate {
                *c = carry(c, twist, dt);
            }
        }
        self.at = Some(now);
        // A waiting pose the new detection confirms (in time and in place), or `None`; one it
        // does not confirm is dropped as an outlier.
        let confirmed = match self.candidate.take() {
            Some((c, at)) if now.abs_diff(at) <= CONFIRM_WITHIN && within_gate(&dock, &c) => {
                Some(c)
            }
            Some(_) => {
                self.outliers += 1;
                None
            }
            None => None,
        };
        match (self.mean(), confirmed) {
            (Some(mean), _) if within_gate(&dock, &mean) => self.add(dock),
            (Some(_), Some(c)) => {
                self.poses.clear();
                self.poses.push_back(c);
                self.add(dock);
                self.restarts += 1;
            }
            (None, Some(c)) => {
                self.poses.push_back(c);
                self.add(dock);
            }
            (_, None) => self.candidate = Some((dock, now)),
        }
        self.mean().unwrap_or(dock)
    }

    /// Appends to the window, dropping the oldest when full.
    fn add(&mut self, dock: Pose) {
        if self.poses.len() == self.window {
            self.poses.pop_front();
        }
        self.poses.push_back(dock);
    }

    /// Whether the latest detection is held back as a possible outlier.
    pub fn holding(&self) -> bool {
        self.candidate.is_some()
    }

    /// Detections dropped as outliers so far.
    pub fn outliers(&self) -> u64 {
        self.outliers
    }

    /// Restarts of the window on a confirmed jump so far.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// The current filtered pose, `None` when empty.
    pub fn mean(&self) -> Option<Pose> {
        let n = self.poses.len();
        if n == 0 {
            return None;
        }
        let (sx, sy) = self.poses.iter().fold((0.0, 0.0), |(x, y), p| {
            (x + p.translation.x, y + p.translation.y)
        });
        // Yaws that cancel out (e.g. 0 and π) have no mean; the latest yaw stands then.
        let yaw = circular_mean(self.poses.iter().map(|p| (yaw_of(p), 1.0)))
            .unwrap_or_else(|| yaw_of(self.poses.back().expect("n > 0")));
        Some(pose(sx / n as f64, sy / n as f64, yaw))
    }

    /// Forgets all detections (the counters stay).
    pub fn reset(&mut self) {
        self.poses.clear();
        self.at = None;
        self.candidate = None;
    }

    /// Number of detections held.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether no detection is held.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The window length.
    pub fn window(&self) -> usize {
        self.window
    }
}

/// What the vehicle must still move, in the docking pose's own axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    /// Along the docking pose's x axis (m).
    pub dx: f64,
    /// Along its y axis (m).
    pub dy: f64,
    /// Rotation (rad, (−π, π]).
    pub dyaw: f64,
}

/// The correction for docking pose `dock` (in base_link): (dx, dy) = R(yaw)ᵀ (x, y),
/// dyaw = yaw wrapped to (−π, π]. A docked vehicle reads (0, 0, 0).
pub fn correction(dock: &Pose) -> Correction {
    let yaw = yaw_of(dock);
    let (s, c) = yaw.sin_cos();
    let (x, y) = (dock.translation.x, dock.translation.y);
    Correction {
        dx: c * x + s * y,
        dy: -s * x + c * y,
        dyaw: wrap_angle(yaw),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;
    use std::ops::{Deref, DerefMut};

    /// Scan period of the tests' detections.
    const CYCLE: Duration = Duration::from_millis(30);

    /// A filter fed one detection a scan cycle.
    struct Scans {
        f: DockFilter,
        now: Duration,
    }

    impl Scans {
        fn new(window: usize) -> Scans {
            Scans {
                f: DockFilter::new(window),
                now: Duration::ZERO,
            }
        }

        fn push(&mut self, p: Pose) -> Pose {
            self.now += CYCLE;
            self.f.push(p, self.now)
        }
    }

    impl Deref for Scans {
        type Target = DockFilter;
        fn deref(&self) -> &DockFilter {
            &self.f
        }
    }

    impl DerefMut for Scans {
        fn deref_mut(&mut self) -> &mut DockFilter {
            &mut self.f
        }
    }

    #[test]
    fn correction_of_identity_is_zero_and_rotates_into_dock_axes() {
        let c = correction(&Pose::identity());
        assert_eq!((c.dx, c.dy, c.dyaw), (0.0, 0.0, 0.0));
        let c = correction(&pose(0.45, 0.0, 0.0));
        assert!((c.dx - 0.45).abs() < 1e-15 && c.dy.abs() < 1e-15);
        // Docking pose 1 m to the left, facing left: 1 m along its own -y... i.e. R(90°)ᵀ(0,1) = (1, 0).
        let c = correction(&pose(0.0, 1.0, PI / 2.0));
        assert!((c.dx - 1.0).abs() < 1e-12 && c.dy.abs() < 1e-12);
        assert!((c.dyaw - PI / 2.0).abs() < 1e-12);
        let c = correction(&pose(0.0, 0.0, -PI));
        assert_eq!(c.dyaw, PI);
    }

    #[test]
    fn filter_averages_over_the_window_with_circular_yaw() {
        let mut f = Scans::new(2);
        assert!(f.is_empty());
        // An empty window waits for a second, agreeing detection.
        let first = pose(1.0, 0.0, PI - 0.05);
        assert_eq!(f.push(first), first);
        assert!(f.holding() && f.is_empty());
        let m = f.push(pose(1.1, 0.1, -PI + 0.05));
        assert!(!f.holding());
        assert!((m.translation.x - 1.05).abs() < 1e-12);
        assert!((m.translation.y - 0.05).abs() < 1e-12);
        assert!((yaw_of(&m).abs() - PI).abs() < 1e-12);
        let m = f.push(pose(1.2, 0.1, -PI + 0.05));
        assert_eq!(f.len(), 2);
        assert!((m.translation.x - 1.15).abs() < 1e-12);
        f.reset();
        assert_eq!(f.len(), 0);
        assert_eq!(DockFilter::new(0).window(), 1);
    }

    #[test]
    fn a_single_wrong_fit_is_not_averaged_in() {
        let mut f = Scans::new(5);
        for k in 0..5 {
            f.push(pose(1.0 + 0.01 * k as f64, 0.0, 0.0));
        }
        let before = f.mean().unwrap();
        // Metres off: held back, the mean stands.
        let m = f.push(pose(3.0, -2.0, 1.0));
        assert_eq!(m, before);
        assert!(f.holding());
        // The next detection is back on track: the outlier is dropped, the track goes on.
        let m = f.push(pose(1.05, 0.0, 0.0));
        assert!(!f.holding());
        assert_eq!((f.outliers(), f.restarts()), (1, 0));
        assert!((m.translation.x - 1.03).abs() < 1e-12, "{m:?}");
        // A yaw jump beyond the gate counts too.
        let m = f.push(pose(1.06, 0.0, 2.0 * GATE_RAD));
        assert!(f.holding() && (m.translation.x - 1.03).abs() < 1e-12);
    }

    #[test]
    fn an_empty_window_starts_only_from_two_agreeing_detections() {
        let mut f = Scans::new(5);
        // A lone wrong fit, then the real pose twice: the wrong one never enters.
        f.push(pose(4.0, 4.0, 0.0));
        f.push(pose(1.0, 0.0, 0.0));
        assert!(f.is_empty() && f.holding());
        let m = f.push(pose(1.0, 0.01, 0.0));
        assert!(!f.holding() && f.len() == 2);
        assert!((m.translation.y - 0.005).abs() < 1e-12);
        assert_eq!((f.outliers(), f.restarts()), (1, 0));
    }

    #[test]
    fn a_pose_seen_again_too_late_confirms_nothing() {
        let mut f = Scans::new(5);
        f.push(pose(4.0, 4.0, 0.0));
        // The same wrong fit four cycles later (120 ms > CONFIRM_WITHIN): it starts over.
        f.now += 3 * CYCLE;
        f.push(pose(4.0, 4.0, 0.0));
        assert!(f.is_empty() && f.holding());
        assert_eq!(f.outliers(), 1);
        // One cycle later it would be confirmed: a real station seen twice in a row.
        f.push(pose(4.0, 4.0, 0.0));
        assert!(!f.holding() && f.len() == 2);
    }

    #[test]
    fn a_confirmed_jump_restarts_the_window() {
        let mut f = Scans::new(5);
        for _ in 0..6 {
            f.push(pose(1.0, 0.0, 0.0));
        }
        assert_eq!(f.len(), 5);
        // The station comes back into view from elsewhere: two agreeing detections.
        assert_eq!(f.push(pose(2.0, 1.0, 0.5)), pose(1.0, 0.0, 0.0));
        let m = f.push(pose(2.02, 1.0, 0.5));
        assert!((m.translation.x - 2.01).abs() < 1e-12 && (yaw_of(&m) - 0.5).abs() < 1e-12);
        assert_eq!((f.len(), f.outliers(), f.restarts()), (2, 0, 1));
        // Two outliers that disagree with each other: both dropped, the window untouched.
        f.push(pose(5.0, 5.0, 0.0));
        f.push(pose(-5.0, 5.0, 0.0));
        assert_eq!((f.len(), f.outliers()), (2, 1));
        assert!(f.holding());
        f.reset();
        assert!(f.is_empty() && !f.holding());
    }

    #[test]
    fn a_vehicle_driving_at_2_m_per_s_stays_inside_the_gate() {
        // 6 cm and 2.7° (90°/s) a scan: every detection is averaged, none held back.
        let mut f = Scans::new(5);
        for k in 0..100 {
            let t = k as f64;
            f.push(pose(3.0 - 0.06 * t, 0.0, 0.047 * t));
            assert_eq!(f.holding(), k == 0, "scan {k}");
        }
        assert_eq!((f.outliers(), f.restarts()), (0, 0));
    }

    #[test]
    fn driving_towards_a_station_the_mean_does_not_lag() {
        // 0.5 m/s straight at a station 1.5 m ahead, one exact detection per 30 ms cycle: the
        // carried mean equals the latest detection (to rounding), where the plain mean of 5
        // lags two scans (30 mm) behind.
        let twist = Twist {
            vx: 0.5,
            vy: 0.0,
            wz: 0.2,
        };
        let station = pose(1.5, 0.1, 0.3);
        let mut moving = DockFilter::new(5);
        let mut plain = DockFilter::new(5);
        let mut vehicle = Pose::identity();
        for k in 0..10u32 {
            let now = CYCLE * k;
            if k > 0 {
                vehicle *= twist.integrate(CYCLE.as_secs_f64());
            }
            let seen = vehicle.inverse() * station;
            let m = moving.push_moving(seen, now, &twist);
            let p = plain.push(seen, now);
            if k >= 5 {
                assert!((m.translation.vector - seen.translation.vector).norm() < 1e-12);
                assert!((yaw_of(&m) - yaw_of(&seen)).abs() < 1e-12);
                assert!((p.translation.vector - seen.translation.vector).norm() > 0.025);
            }
        }
        // A zero twist is the paper's mean, bit for bit.
        let mut a = DockFilter::new(5);
        let mut b = DockFilter::new(5);
        for k in 0..8u32 {
            let d = pose(1.0 + 1e-3 * f64::from(k), 0.01, 0.02);
            assert_eq!(
                a.push(d, CYCLE * k),
                b.push_moving(d, CYCLE * k, &Twist::ZERO)
            );
        }
    }

    #[test]
    fn opposite_yaws_keep_the_latest() {
        // The gate keeps such windows from forming; the mean still has an answer for them.
        let mut f = Scans::new(2);
        f.poses.push_back(pose(0.0, 0.0, 0.0));
        f.poses.push_back(pose(0.0, 0.0, PI));
        assert!((yaw_of(&f.mean().unwrap()) - PI).abs() < 1e-12);
    }
}
