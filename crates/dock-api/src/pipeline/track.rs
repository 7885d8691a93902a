//! The station track: the fitted poses of one station in time and the vehicle twist they
//! imply, and the choice of the twist a scan is compensated with (odometry, the track, or none).

use std::collections::VecDeque;
use std::time::Duration;

use dock_config::VehicleConfig;
use dock_detect::geometry::{wrap_angle, yaw_of};
use dock_detect::{Pose, Scan, StationFit, SweepTiming, Twist};

use crate::json::{MotionSource, MotionState, RestartReason};

/// Station poses a track estimates the twist from: the last 10 scans (270 ms at 30 ms a
/// scan), by least squares (the slope of the motion from each pose to the newest against
/// time). With a fitted-pose noise σ, the slope's noise is σ / (30 ms · √82.5) ≈ 3.7 σ per
/// second: 1.1 mm/s for σ = 0.3 mm. Carried over the filter window's mean age (60 ms for a
/// window of 5) that adds 0.07 mm to the filtered pose, against the 0.13 mm its own mean of 5
/// has; 5 poses (60 ms span) would add 0.3 mm. A longer window lags a change of speed more.
pub const TRACK_WINDOW: usize = 10;

/// A track needs this many poses of one scanner before it estimates a twist, and the motion
/// they show must be significant ([`TRACK_SIGNIFICANCE`]). From three, the turn-rate noise is
/// σ_yaw / (30 ms · √2) ≈ 0.6°/s (σ_yaw ≈ 0.025°) and the station's apparent speed
/// σ_pos / (30 ms · √2) ≈ 7 mm/s (σ_pos ≈ 0.3 mm): the significance test, with standard
/// errors never below those the fits' own covariance predicts ([`PoseSigma`]), keeps a
/// standing vehicle at zero, and a vehicle driving 0.1 m/s shows 14 σ. Three, not more: after
/// a restart the third scan's pose makes the track significant, so the fourth scan after a
/// change is compensated again.
pub const TRACK_MIN_POSES: usize = 3;

/// After a restart, a track estimates a twist from this many poses: the restart is confirmed
/// by the scan after the change, so the change's second and third scans make it, and the
/// fourth scan is compensated again. With two poses the slope's error is the fits' noise
/// alone (σ·√2 / 30 ms, 17 mm/s for σ = 0.36 mm: a vehicle at 0.3 m/s shows 17 σ), which
/// moves the station's beams by 0.2 mm on average; standing still it is 5 σ from zero in
/// 6·10⁻⁷ of the estimates.
pub const TRACK_MIN_POSES_RESTARTED: usize = 2;

/// A track's motion counts only when at least one of its rates (the station's apparent speed
/// along x or y, the turn rate) is this many standard errors from zero, the errors measured
/// from the poses' own scatter about the fitted line and never below what the fits'
/// covariance predicts: poses consistent with standing still give exactly zero. A rate of a standing vehicle passes 5 σ in about 4 % of the windows of
/// four poses (Student's t, 2 degrees of freedom), 1.5 % of five, 0.2 % of ten, and then the
/// absolute thresholds ([`TRACK_STILL_M_S`], [`TRACK_STILL_RAD_S`]) must be passed too; a
/// vehicle driving at 0.1 m/s shows 30 σ.
pub const TRACK_SIGNIFICANCE: f64 = 5.0;

/// A track whose station moves slower than this (m/s, the apparent speed of the station's
/// origin in base_link, which is what smears its beams) and turning slower than
/// [`TRACK_STILL_RAD_S`] says the vehicle stands still: the twist is then exactly zero, and the
/// lines are bit for bit those of a static detector. 10 mm/s is about 9 σ of the estimate's noise (1.1 mm/s, see
/// [`TRACK_WINDOW`]); a vehicle creeping below it smears its scan by at most 10 mm/s × 22 ms
/// = 0.2 mm at the sweep's start, 0.1 mm on average.
pub const TRACK_STILL_M_S: f64 = 0.01;

/// See [`TRACK_STILL_M_S`]: 0.5°/s, about 5 σ of the turn-rate noise (fitted yaw σ ≈ 0.025°).
pub const TRACK_STILL_RAD_S: f64 = 0.5 * std::f64::consts::PI / 180.0;

/// A track whose latest pose is older than this is stale: its estimate is not used and the
/// next pose starts it afresh (three microScan3 cycles: one lost scan may pass).
pub const TRACK_MAX_AGE: Duration = Duration::from_millis(100);

/// An odometry sample is used for a scan when its instant is within this of the scan's `now`
/// (either side); the newest such sample wins, and without one the track estimate (or zero)
/// stands in. 100 ms is five samples at the 50 Hz odometry of a typical AGV controller, so a
/// few lost ones pass; a twist that old is off by at most 50 mm/s under a braking of
/// 0.5 m/s², which moves the station's beams (on average 11 ms before the scan's reference
/// instant) by 0.55 mm. The track estimate, averaging 270 ms, lags more.
pub const ODOMETRY_FRESH: Duration = Duration::from_millis(100);

/// Odometry samples the pipeline keeps, newest last (at 50 Hz, 320 ms: more than
/// [`ODOMETRY_FRESH`] on either side of a scan).
pub const ODOMETRY_SAMPLES: usize = 16;

/// One fitted station pose of a [`Track`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct TrackPose {
    /// When the pipeline saw it (its `now`): the track's freshness and gaps.
    now: Duration,
    /// The scanner whose scan it came from: instants compare within one scanner's clock only.
    scanner: usize,
    /// The instant the pose refers to on that scanner's clock (ns since the Unix epoch): the
    /// scan's reference instant when the scan was compensated, else the instant the station's
    /// beams were taken (see [`Track::push`]).
    instant_ns: i64,
    pose: Pose,
    /// The fit's own noise of `pose`.
    sigma: PoseSigma,
    /// The tape range correction the fit used (m).
    tape: f64,
}

/// Poses a track holds across scanners (each scanner's own are at most [`TRACK_WINDOW`]).
const TRACK_HELD: usize = 4 * TRACK_WINDOW;

/// The fitted poses of one station in time, and the vehicle twist they imply (a station is
/// fixed to the ground, so its apparent motion in base_link is the vehicle's, reversed).
///
/// Its time base is the scanner's clock (the data header's stamp and the beams' offsets), not
/// the receipt: scans that a busy host takes in bunches are still 30 ms apart on the scanner,
/// and its stamps are whole milliseconds of a cycle that is a whole number of them.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    poses: VecDeque<TrackPose>,
    /// The station's latest scan was compensated with a nonzero twist.
    pub(super) moving: bool,
    /// Poses of compensated scans in a row at the end of the track.
    compensated_run: usize,
    /// What restarted the track last, until it gives a twist again.
    restarted: Option<RestartReason>,
    /// Restarts so far, per reason.
    restarts: RestartCounts,
    /// Fresh odometry and this track disagree (see [`Track::disagrees_with`]).
    disagrees: bool,
    /// Times the disagreement began.
    disagreements: u64,
    /// The poses before the latest restart, while the pose that restarted it waits for the
    /// next to confirm it (a single wrong fit must not end a good track).
    backup: VecDeque<TrackPose>,
    /// The docking pose that restarted the track and when, until the next scan confirms it
    /// (then the filter restarts from it) or returns to the backup.
    pending: Option<(Pose, Duration)>,
}

impl Default for Track {
    /// An empty track whose pose buffer is reserved whole (`TRACK_HELD`), so that pushing
    /// never allocates.
    fn default() -> Track {
        Track {
            poses: VecDeque::with_capacity(TRACK_HELD),
            moving: false,
            compensated_run: 0,
            restarted: None,
            restarts: RestartCounts::default(),
            disagrees: false,
            disagreements: 0,
            backup: VecDeque::with_capacity(TRACK_HELD),
            pending: None,
        }
    }
}

impl Track {
    /// Adds a fitted station pose (in base_link) of scanner `scanner`'s scan seen at `now`,
    /// which refers to `instant_ns` on that scanner's clock. A pose after a gap longer than
    /// [`TRACK_MAX_AGE`] (or earlier than the newest) starts the track afresh; one whose
    /// instant is not after its scanner's newest, or more than [`TRACK_MAX_AGE`] after it (the
    /// scanner's clock jumped), starts that scanner's poses afresh.
    ///
    /// A scan taken as standing still (not compensated) sees the station smeared over its
    /// beams' times: its pose is the station's at about the middle of them, which is the
    /// instant to give here (the pipeline does), so that poses from before the motion was
    /// known stay in the track consistently with the compensated ones.
    pub fn push(&mut self, pose: Pose, now: Duration, scanner: usize, instant_ns: i64) {
        let fit = TrackFit {
            pose,
            sigma: PoseSigma::FLOOR,
            tape: 0.0,
        };
        self.push_fit(&fit, now, scanner, instant_ns);
    }

    /// [`Track::push`] of a pose with its fit's noise and tape correction.
    pub fn push_fit(&mut self, fit: &TrackFit, now: Duration, scanner: usize, instant_ns: i64) {
        let TrackFit { pose, sigma, tape } = *fit;
        if self
            .poses
            .back()
            .is_some_and(|b| now.abs_diff(b.now) > TRACK_MAX_AGE || now < b.now)
        {
            self.poses.clear();
        }
        let max_gap = i64::try_from(TRACK_MAX_AGE.as_nanos()).unwrap_or(i64::MAX);
        if let Some(last) = self.poses.iter().rev().find(|p| p.scanner == scanner)
            && (instant_ns <= last.instant_ns || instant_ns - last.instant_ns > max_gap)
        {
            self.poses.retain(|p| p.scanner != scanner);
        }
        let own = self.poses.iter().filter(|p| p.scanner == scanner).count();
        if own >= TRACK_WINDOW
            && let Some(i) = self.poses.iter().position(|p| p.scanner == scanner)
        {
            self.poses.remove(i);
        }
        if self.poses.len() >= TRACK_HELD {
            self.poses.pop_front();
        }
        self.poses.push_back(TrackPose {
            now,
            scanner,
            instant_ns,
            pose,
            sigma,
            tape,
        });
    }

    /// Forgets the poses, quietly (no restart is counted or reported), when a fit with tape
    /// correction `tape` would not compare with them: the newest pose's correction differs from
    /// it by more than [`TRACK_TAPE_CHANGE_M`]. Returns whether it did.
    pub fn forget_other_tape(&mut self, tape: f64) -> bool {
        let other = self
            .poses
            .back()
            .is_some_and(|p| (p.tape - tape).abs() > TRACK_TAPE_CHANGE_M);
        if other {
            self.poses.clear();
        }
        other
    }

    /// The vehicle's twist by least squares over the newest pose's scanner's poses, against
    /// their instants, when there are at least [`TRACK_MIN_POSES`] and the newest is at most
    /// [`TRACK_MAX_AGE`] before `now`; exactly zero when the motion is not significant
    /// ([`TRACK_SIGNIFICANCE`]) or below [`TRACK_STILL_M_S`] and [`TRACK_STILL_RAD_S`].
    pub fn twist(&self, now: Duration) -> Option<Twist> {
        let newest = self.poses.back()?;
        if now.abs_diff(newest.now) > TRACK_MAX_AGE {
            return None;
        }
        let line = self.line(TRACK_WINDOW)?;
        let min = if self.restarted.is_some() {
            TRACK_MIN_POSES_RESTARTED
        } else {
            TRACK_MIN_POSES
        };
        if line.n < min {
            return None;
        }
        let [vx, vy, wz, ux, uy] = line.slopes();
        let significant = line.fit[2..]
            .iter()
            .any(|f| f.slope.abs() > TRACK_SIGNIFICANCE * f.se);
        let still = ux.hypot(uy) < TRACK_STILL_M_S && wz.abs() < TRACK_STILL_RAD_S;
        // A turn rate the poses do not tell from zero is none: the vehicle's motion is then
        // the station's apparent velocity alone (the turn rate of a short track is its
        // noisiest rate, 1.2°/s from two poses, 70 mm/s at a station 2 m away).
        let turning = line.fit[2].slope.abs() > TRACK_SIGNIFICANCE * line.fit[2].se;
        Some(if still || !significant {
            Twist::ZERO
        } else if turning {
            Twist { vx, vy, wz }
        } else {
            Twist {
                vx: ux,
                vy: uy,
                wz: 0.0,
            }
        })
    }

    /// The least-squares line through the newest pose's scanner's newest `max_poses` poses
    /// (at least two): per quantity its slope against time, its value at the newest instant
    /// and the slope's standard error (from the residuals, never below the fits' noise).
    fn line(&self, max_poses: usize) -> Option<Line> {
        let newest = *self.poses.back()?;
        let sn_inv = newest.pose.inverse();
        let p = newest.pose.translation.vector;
        // S = V⁻¹·W for the fixed station W, so Sⱼ·Sₙ⁻¹ = Vⱼ⁻¹·Vₙ: the vehicle's motion from
        // scan j to the newest, whose logarithm grows linearly with the time between. Per
        // sample: τ, then vx, vy, wz and the station's apparent velocity (v + ω × p). On the
        // stack: a track holds at most TRACK_HELD poses.
        let mut samples = [(0.0, [0.0; 5]); TRACK_HELD];
        let (mut n, mut s_xy, mut s_yaw) = (0, 0.0, 0.0);
        let own = self
            .poses
            .iter()
            .rev()
            .filter(|tp| tp.scanner == newest.scanner);
        for (slot, tp) in samples.iter_mut().zip(own.take(max_poses)) {
            let tau = (newest.instant_ns - tp.instant_ns) as f64 * 1e-9;
            let l = Twist::from_motion(&(at_tape(tp, newest.tape) * sn_inv), 1.0)
                .unwrap_or(Twist::ZERO);
            *slot = (
                tau,
                [l.vx, l.vy, l.wz, l.vx - l.wz * p.y, l.vy + l.wz * p.x],
            );
            s_xy += tp.sigma.xy;
            s_yaw += tp.sigma.yaw;
            n += 1;
        }
        let fits = line_fits(&samples[..n])?;
        let sigma = PoseSigma {
            xy: s_xy / n as f64,
            yaw: s_yaw / n as f64,
        };
        let floor = [sigma.xy, sigma.xy, sigma.yaw, sigma.xy, sigma.xy];
        let fit = std::array::from_fn(|k| {
            let f = fits.per[k];
            LineFit {
                se: f.se.max(floor[k] / fits.den.sqrt()),
                ..f
            }
        });
        Some(Line {
            n,
            newest,
            fit,
            tau_mean: fits.tau_mean,
            den: fits.den,
            sigma,
        })
    }

    /// Whether a pose of a scan `compensated` or not is compared with the track: poses of
    /// scans not compensated are smeared over their beams' times (the legs seen milliseconds
    /// apart, a difference of a few millimetres that no change of motion made), so a
    /// compensated pose is compared only with compensated ones, once the last
    /// [`TRACK_CHECK_POSES`] are.
    pub(super) fn comparable(&self, compensated: bool) -> bool {
        !compensated || self.compensated_run >= TRACK_CHECK_POSES
    }

    /// Notes that the pose just pushed was of a scan `compensated` or not.
    pub(super) fn note_compensated(&mut self, compensated: bool) {
        self.compensated_run = if compensated {
            self.compensated_run + 1
        } else {
            0
        };
    }

    /// Forgets the poses (the counts stay).
    pub fn clear(&mut self) {
        self.compensated_run = 0;
        self.poses.clear();
        self.backup.clear();
        self.pending = None;
        self.moving = false;
        self.restarted = None;
        self.disagrees = false;
    }

    /// Forgets the poses because the newest could not be explained, and counts it; the
    /// station reports `reason` until the track gives a twist again. The poses before are kept
    /// aside until the next restart or `Track::restore_if_fits` (when a restart is already
    /// waiting for confirmation, the poses aside stay those before it).
    pub fn restart(&mut self, reason: RestartReason) {
        if self.pending.is_none() {
            self.backup.clone_from(&self.poses);
        }
        self.poses.clear();
        self.compensated_run = 0;
        self.restarted = Some(reason);
        self.disagrees = false;
        self.restarts.add(reason);
    }

    /// While a restart waits for confirmation: when `fit` agrees with the poses from before
    /// it ([`Track::check`]), they are the track again (the pose that restarted it was a
    /// single wrong fit) and this returns true.
    pub(super) fn restore_if_fits(
        &mut self,
        fit: &TrackFit,
        scanner: usize,
        instant_ns: i64,
        limits: &VehicleConfig,
    ) -> bool {
        if self.backup.is_empty() {
            return false;
        }
        std::mem::swap(&mut self.poses, &mut self.backup);
        let fits = self.check(fit, scanner, instant_ns, limits).is_none()
            && self.poses.back().is_some_and(|b| b.scanner == scanner);
        if fits {
            self.restarted = None;
            self.backup.clear();
        } else {
            std::mem::swap(&mut self.poses, &mut self.backup);
        }
        fits
    }

    /// Sets (or with `None` takes) the docking pose that restarted the track.
    pub(super) fn replace_pending(
        &mut self,
        pending: Option<(Pose, Duration)>,
    ) -> Option<(Pose, Duration)> {
        std::mem::replace(&mut self.pending, pending)
    }

    /// Restarts so far, per reason.
    pub fn restarts(&self) -> RestartCounts {
        self.restarts
    }

    /// Times fresh odometry and this track began to disagree.
    pub fn disagreements(&self) -> u64 {
        self.disagreements
    }

    /// Poses held.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether no pose is held.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }
}

/// `tp`'s pose as a fit under tape correction `tape` would have found it: a larger correction
/// shortens the tape points' ranges, which moves the fitted station towards the vehicle by
/// about the change, along its bearing (the scanner's offset from base_link is neglected: a
/// 0.25 mm change off by a few degrees). The track's line then takes every pose under the
/// newest correction, and the self-calibration's wander from scan to scan is not averaged
/// into it as noise: steady 0.1 m/s with 2°/s, `dock_filtered` σ 0.300 → below 0.3 mm
/// (the opposite sign gives 0.332).
fn at_tape(tp: &TrackPose, tape: f64) -> Pose {
    let mut pose = tp.pose;
    if let Some(u) = pose.translation.vector.try_normalize(1e-9) {
        pose.translation.vector -= u * (tape - tp.tape);
    }
    pose
}

/// One quantity's least-squares line against τ.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct LineFit {
    /// Change per second of τ.
    slope: f64,
    /// Value at τ = 0 (the newest instant).
    at_zero: f64,
    /// Standard error of the slope.
    se: f64,
}

/// [`line_fits`]' result: per quantity its line, and the samples' τ spread.
struct LineFits<const K: usize> {
    per: [LineFit; K],
    /// Mean τ.
    tau_mean: f64,
    /// Σ (τ − mean τ)².
    den: f64,
}

/// Per quantity, the least-squares line of `samples`' values against their τ, with the
/// slope's standard error from the residuals (n − 2 degrees of freedom; 0 with two samples);
/// `None` with fewer than two samples or all at one τ.
fn line_fits<const K: usize>(samples: &[(f64, [f64; K])]) -> Option<LineFits<K>> {
    if samples.len() < 2 {
        return None;
    }
    let n = samples.len() as f64;
    let tau_m = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let den: f64 = samples.iter().map(|s| (s.0 - tau_m).powi(2)).sum();
    if den <= 0.0 {
        return None;
    }
    let per = std::array::from_fn(|k| {
        let m = samples.iter().map(|s| s.1[k]).sum::<f64>() / n;
        let slope = samples
            .iter()
            .map(|s| (s.0 - tau_m) * (s.1[k] - m))
            .sum::<f64>()
            / den;
        let ss: f64 = samples
            .iter()
            .map(|s| (s.1[k] - m - slope * (s.0 - tau_m)).powi(2))
            .sum();
        let se = if samples.len() > 2 {
            (ss / (n - 2.0) / den).sqrt()
        } else {
            0.0
        };
        LineFit {
            slope,
            at_zero: m - slope * tau_m,
            se,
        }
    });
    Some(LineFits {
        per,
        tau_mean: tau_m,
        den,
    })
}

/// The vehicle's twist for a scan at `now`: the newest odometry sample within
/// [`ODOMETRY_FRESH`] of it that is within the vehicle's `limits`, else the track estimate of
/// the station seen most recently (the longest track among equals; `tracks` is `None` when the
/// track estimate is off), else standing still. A track whose twist is beyond the limits is
/// restarted ([`RestartReason::Limits`]) and gives none.
pub(super) fn vehicle_twist(
    odometry: &VecDeque<(Duration, Twist)>,
    tracks: Option<&mut [Track]>,
    now: Duration,
    limits: &VehicleConfig,
) -> (MotionSource, Twist) {
    if let Some((_, tw)) = odometry
        .iter()
        .rev()
        .find(|(at, tw)| at.abs_diff(now) <= ODOMETRY_FRESH && within_limits(tw, limits))
    {
        return (MotionSource::Odometry, *tw);
    }
    let mut best: Option<(Duration, usize, Twist)> = None;
    for t in tracks.unwrap_or_default() {
        let (Some(back), Some(tw)) = (t.poses.back(), t.twist(now)) else {
            continue;
        };
        if !within_limits(&tw, limits) {
            t.restart(RestartReason::Limits);
            continue;
        }
        let key = (back.now, t.len());
        if best.is_none_or(|(at, len, _)| key >= (at, len)) {
            best = Some((key.0, key.1, tw));
        }
    }
    best.map_or((MotionSource::None, Twist::ZERO), |(_, _, tw)| {
        (MotionSource::Track, tw)
    })
}

/// The instant a station's fitted pose `fit.pose` refers to, on the scanner's clock (ns since the
/// Unix epoch): the scan's reference instant when it was `compensated`, else the instant of the
/// beam towards the station's origin, about the middle of the beams that saw it (a smeared
/// station is fitted where it was then). Beam `i` was taken `i × interbeam` after the header's
/// stamp; the beam towards a bearing follows the scan's angles as `points::scan_points` lays
/// them out (mirrored for a scanner mounted upside down).
pub(super) fn pose_instant_ns(
    header: &sick_proto::DataHeader,
    timing: &SweepTiming,
    compensated: bool,
    scan: &Scan,
    mount: &dock_detect::Mount,
    fit: &StationFit,
) -> i64 {
    let station = &fit.pose;
    let offset_s = if compensated {
        timing.reference_s
    } else {
        let q = mount.pose.rotation.inverse_transform_vector(
            &(station.translation.vector - mount.pose.translation.vector),
        );
        let mirror = if mount.upside_down { -1.0 } else { 1.0 };
        let last = scan.beams.len().saturating_sub(1) as f64;
        let i = (mirror * q.y.atan2(q.x) - scan.start_angle).rem_euclid(std::f64::consts::TAU)
            / scan.resolution;
        if i.is_finite() {
            i.min(last) * timing.interbeam_s
        } else {
            timing.reference_s
        }
    };
    crate::clock::line_device_ns(header.date_days, header.time_ms, offset_s)
}

/// A pose the track's prediction misses by more than this many standard errors (of the new
/// fit and of the prediction together), beyond what the vehicle's acceleration limits allow,
/// restarts the track. 6 σ: a standing or steadily driving vehicle passes it in all but
/// about 2·10⁻⁸ of its scans (the norm of two Gaussian components beyond 6 σ, e^−18), so the
/// filter of a standing vehicle is never restarted by the noise; a stop at 0.3 m/s misses the
/// prediction by 9 mm in its first scan, against a gate of about 5 mm.
pub const TRACK_GATE_SIGMAS: f64 = 6.0;

/// Poses of the newest scanner the check's prediction is made from: the line through the last
/// three lags a constant acceleration a by at most ½·a·D² (D: 60 ms from their mean instant to
/// the next scan, 1.8 mm at 1 m/s²), and extrapolates the poses' noise σ by 1.5 σ; ten, the
/// twist's window, would lag 13.6 mm at 1 m/s², more than a stop at 0.3 m/s moves in a scan.
pub const TRACK_CHECK_POSES: usize = 3;

/// The least noise a fitted pose's position is taken to have (m), whatever the fit's
/// covariance says: the model of the station (faces drawn to 0.1 mm) and the wire's
/// millimetre ranges are not in the covariance.
pub const SIGMA_FLOOR_M: f64 = 1e-4;

/// As [`SIGMA_FLOOR_M`] for yaw (rad): 0.01°.
pub const SIGMA_FLOOR_RAD: f64 = 0.01 * std::f64::consts::PI / 180.0;

/// Fresh odometry disagrees with a station track when their station velocities differ by
/// more than this (m/s) beyond the track's noise and lag: 50 mm/s moves a station's beams by
/// 0.6 mm over a sweep, twice the fit's noise.
pub const DISAGREE_M_S: f64 = 0.05;

/// As [`DISAGREE_M_S`] for the turn rate (rad/s): 3°/s.
pub const DISAGREE_RAD_S: f64 = 3.0 * std::f64::consts::PI / 180.0;

/// Poses a track needs before it can disagree with odometry: five scans (150 ms) of the
/// station's own motion.
pub const DISAGREE_MIN_POSES: usize = 5;

/// A track's poses compare only when consecutive fits took tape corrections within this (m) of
/// each other (a larger step forgets the poses before it): the correction moves the fitted
/// station along the beams by about its own change, so a self-calibration that converges (0 to
/// 2–3 mm within the first scans of a station) is a step in the poses that no motion made, and
/// a line through it shows a phantom speed. A step δ below it tilts the line through
/// [`TRACK_WINDOW`] poses by at most δ·12.5 / (82.5 · 30 ms) ≈ 5 δ per second: 2.5 mm/s for
/// 0.5 mm, a quarter of [`TRACK_STILL_M_S`], and 0.03 mm of smear over a sweep. The estimate
/// wanders by up to 0.25 mm from one scan to the next while driving; a smaller limit forgets
/// a moving track for that noise, and the next scans go uncompensated (5 mm at 0.5 m/s).
pub const TRACK_TAPE_CHANGE_M: f64 = 5e-4;

/// A fitted station pose as a track takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackFit {
    /// The station frame in base_link.
    pub pose: Pose,
    /// The fit's noise.
    pub sigma: PoseSigma,
    /// The tape range correction the fit used (m).
    pub tape: f64,
}

/// The noise (1 σ) of a fitted station pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSigma {
    /// Position (m): the larger of x's and y's.
    pub xy: f64,
    /// Yaw (rad).
    pub yaw: f64,
}

impl PoseSigma {
    /// The floors ([`SIGMA_FLOOR_M`], [`SIGMA_FLOOR_RAD`]).
    pub const FLOOR: PoseSigma = PoseSigma {
        xy: SIGMA_FLOOR_M,
        yaw: SIGMA_FLOOR_RAD,
    };

    /// From a fit's Cramér–Rao covariance, never below the floors.
    pub fn of(fit: &StationFit) -> PoseSigma {
        let c = &fit.covariance;
        let v = |x: f64| {
            if x.is_finite() {
                x.max(0.0).sqrt()
            } else {
                f64::INFINITY
            }
        };
        PoseSigma {
            xy: v(c[(0, 0)].max(c[(1, 1)])).max(SIGMA_FLOOR_M),
            yaw: v(c[(2, 2)]).max(SIGMA_FLOOR_RAD),
        }
    }
}

/// A track's restarts, per reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RestartCounts {
    /// [`RestartReason::Jump`].
    pub jump: u64,
    /// [`RestartReason::Change`].
    pub change: u64,
    /// [`RestartReason::Limits`].
    pub limits: u64,
}

impl RestartCounts {
    fn add(&mut self, reason: RestartReason) {
        match reason {
            RestartReason::Jump => self.jump += 1,
            RestartReason::Change => self.change += 1,
            RestartReason::Limits => self.limits += 1,
        }
    }

    /// All reasons together.
    pub fn total(&self) -> u64 {
        self.jump + self.change + self.limits
    }

    /// `other` added.
    pub fn plus(&self, other: &RestartCounts) -> RestartCounts {
        RestartCounts {
            jump: self.jump + other.jump,
            change: self.change + other.change,
            limits: self.limits + other.limits,
        }
    }
}

/// A least-squares line through a track's poses (see [`Track::line`]).
struct Line {
    n: usize,
    newest: TrackPose,
    /// vx, vy, wz of the vehicle's motion to the newest pose, then the station's apparent
    /// velocity (x, y).
    fit: [LineFit; 5],
    tau_mean: f64,
    den: f64,
    /// The poses' mean noise.
    sigma: PoseSigma,
}

impl Line {
    fn slopes(&self) -> [f64; 5] {
        self.fit.map(|f| f.slope)
    }

    /// The station pose the line gives at `tau` (seconds before the newest instant; negative
    /// after it).
    fn pose_at(&self, tau: f64) -> Pose {
        let l = |k: usize| self.fit[k].at_zero + self.fit[k].slope * tau;
        let motion = Twist {
            vx: l(0),
            vy: l(1),
            wz: l(2),
        };
        motion.integrate(1.0) * self.newest.pose
    }

    /// How far a pose at `tau` may be from [`Line::pose_at`] by the poses' noise alone, as a
    /// multiple of that noise: √(1/n + (τ − mean τ)² / Σ(τ − mean τ)²).
    fn spread_at(&self, tau: f64) -> f64 {
        (1.0 / self.n as f64 + (tau - self.tau_mean).powi(2) / self.den).sqrt()
    }
}

/// How far `pose` is from `predicted` beyond `turn` across the predicted station's bearing
/// (m): a change of turn rate moves a station at range r by α·r across its bearing (the
/// station turns about the vehicle), never along it, so a miss along the bearing (a start or
/// a stop of a station ahead) has only the vehicle's linear acceleration to explain it.
fn beyond_turn(pose: &Pose, predicted: &Pose, turn: f64) -> f64 {
    let m = pose.translation.vector - predicted.translation.vector;
    let Some(along) = predicted.translation.vector.try_normalize(1e-9) else {
        return (m.norm() - turn).max(0.0);
    };
    let m_along = m.dot(&along);
    let m_across = (m - along * m_along).norm();
    m_along.hypot((m_across - turn).max(0.0))
}

/// `tw` within the vehicle's speed and turn-rate limits.
pub fn within_limits(tw: &Twist, limits: &VehicleConfig) -> bool {
    tw.is_finite() && tw.vx.hypot(tw.vy) <= limits.max_speed && tw.wz.abs() <= limits.max_turn_rate
}

impl Track {
    /// Whether a new pose `fit` of scanner `scanner` at `instant_ns` is what
    /// the track predicts, within the poses' noise ([`TRACK_GATE_SIGMAS`]) plus what the
    /// vehicle's acceleration limits let the motion change meanwhile (and lag the line of the
    /// last [`TRACK_CHECK_POSES`] poses). `None` when the pose fits, or when there is nothing
    /// to check it against (no pose of that scanner, or one [`Track::push`] would start afresh
    /// from); else why it does not: [`RestartReason::Jump`] when even the vehicle's speed
    /// limits cannot take the newest pose to it, [`RestartReason::Change`] otherwise.
    pub fn check(
        &self,
        fit: &TrackFit,
        scanner: usize,
        instant_ns: i64,
        limits: &VehicleConfig,
    ) -> Option<RestartReason> {
        let (pose, sigma) = (&fit.pose, fit.sigma);
        let last = self.poses.back().filter(|b| b.scanner == scanner)?;
        let max_gap = i64::try_from(TRACK_MAX_AGE.as_nanos()).unwrap_or(i64::MAX);
        if instant_ns <= last.instant_ns || instant_ns - last.instant_ns > max_gap {
            return None;
        }
        let dt = (instant_ns - last.instant_ns) as f64 * 1e-9;
        let r = pose.translation.vector.norm();
        let miss = |a: &Pose| {
            let d = (pose.translation.vector - a.translation.vector).norm();
            (d, wrap_angle(yaw_of(pose) - yaw_of(a)).abs())
        };
        // Against the newest pose alone: what the vehicle could drive at its limits.
        let (d, dyaw) = miss(&last.pose);
        let gate = |own: f64, track: f64, spread: f64| {
            TRACK_GATE_SIGMAS * (own * own + (track * spread).powi(2)).sqrt()
        };
        let reach = limits.max_speed + limits.max_turn_rate * r;
        if d > gate(sigma.xy, last.sigma.xy, 1.0) + reach * dt
            || dyaw > gate(sigma.yaw, last.sigma.yaw, 1.0) + limits.max_turn_rate * dt
        {
            return Some(RestartReason::Jump);
        }
        let line = self.line(TRACK_CHECK_POSES)?;
        let tau = -dt;
        let predicted = line.pose_at(tau);
        let (_, dyaw) = miss(&predicted);
        let spread = line.spread_at(tau);
        // A constant acceleration since the poses' mean instant opens at most ½·a·D² from the
        // line through them: the vehicle's own (any direction) and, across the station's
        // bearing only, α·r of the turn's (see `beyond_turn`).
        let lag = 0.5 * (line.tau_mean - tau).powi(2);
        let turn = limits.max_angular_accel * r * lag;
        let d = beyond_turn(pose, &predicted, turn);
        let fits = d <= gate(sigma.xy, line.sigma.xy, spread) + limits.max_accel * lag
            && dyaw <= gate(sigma.yaw, line.sigma.yaw, spread) + limits.max_angular_accel * lag;
        (!fits).then_some(RestartReason::Change)
    }

    /// The station pose at the newest pose's instant, by the least-squares line through the
    /// track's poses (a constant-velocity estimate: each pose's noise averaged over the
    /// window, none of a carried pose's lag), when the track gives a nonzero twist at `now`.
    pub fn smoothed(&self, now: Duration) -> Option<Pose> {
        if self.twist(now).is_none_or(|t| t.is_zero()) {
            return None;
        }
        Some(self.line(TRACK_WINDOW)?.pose_at(0.0))
    }

    /// Why this station's motion is what it is, for a scan at `now` compensated with
    /// `source`'s twist (`track_on`: the track estimate is on).
    pub fn state(&self, now: Duration, source: MotionSource, track_on: bool) -> MotionState {
        match (source, self.twist(now)) {
            (MotionSource::Odometry, _) => MotionState::Odometry,
            (_, _) if !track_on => MotionState::Off,
            (_, None) if self.restarted.is_some() => MotionState::Restarted,
            (_, None) => MotionState::NotSignificant,
            (MotionSource::Track, Some(t)) if !t.is_zero() => MotionState::Track,
            (_, Some(_)) => MotionState::Standing,
        }
    }

    /// The reason of the latest restart while the track has not given a twist since.
    pub fn restart_reason(&self, now: Duration) -> Option<RestartReason> {
        self.restarted.filter(|_| self.twist(now).is_none())
    }

    /// Compares the track's motion with fresh odometry's `odometry` twist and remembers
    /// whether they disagree: the station's apparent velocity and the turn rate differ by
    /// more than [`TRACK_SIGNIFICANCE`] standard errors, the lag a ramp at the vehicle's
    /// limits gives the track's line, and [`DISAGREE_M_S`] or [`DISAGREE_RAD_S`]; it needs
    /// [`DISAGREE_MIN_POSES`] poses. Returns whether they disagree now.
    pub fn disagrees_with(&mut self, odometry: &Twist, limits: &VehicleConfig) -> bool {
        let Some(line) = self
            .line(TRACK_WINDOW)
            .filter(|l| l.n >= DISAGREE_MIN_POSES)
        else {
            self.disagrees = false;
            return false;
        };
        let [vx, vy, wz, _, _] = line.slopes();
        let p = line.newest.pose.translation.vector;
        let (dvx, dvy, dwz) = (vx - odometry.vx, vy - odometry.vy, wz - odometry.wz);
        let du = (dvx - dwz * p.y).hypot(dvy + dwz * p.x);
        let se_u = line.fit[3].se.hypot(line.fit[4].se);
        let lag = line.tau_mean;
        let r = p.norm();
        let off = du
            > TRACK_SIGNIFICANCE * se_u
                + (limits.max_accel + limits.max_angular_accel * r) * lag
                + DISAGREE_M_S
            || dwz.abs()
                > TRACK_SIGNIFICANCE * line.fit[2].se
                    + limits.max_angular_accel * lag
                    + DISAGREE_RAD_S;
        if off && !self.disagrees {
            self.disagreements += 1;
        }
        self.disagrees = off;
        off
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    /// Fitted-pose noise of the synthetic tracks below: a real fit's (0.3 mm, 0.025°).
    const NOISE: PoseSigma = PoseSigma {
        xy: 0.3e-3,
        yaw: 0.025 * std::f64::consts::PI / 180.0,
    };

    /// A vehicle in the world driving a twist that `profile` gives per second since the start,
    /// integrated in 1 ms steps; a station 1.7 m ahead (0.1 m left, yawed 0.05 rad). Scans every
    /// 30 ms; each is the station's pose in base_link with the fit's noise ([`NOISE`]).
    struct Drive {
        vehicle: Pose,
        t_ms: u64,
        station: Pose,
        rng: rand_chacha::ChaCha8Rng,
    }

    impl Drive {
        fn new(seed: u64) -> Drive {
            use rand::SeedableRng;
            Drive {
                vehicle: Pose::identity(),
                t_ms: 0,
                station: dock_detect::geometry::pose(1.7, 0.1, 0.05),
                rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            }
        }

        /// Drives to the next scan and returns its noisy fit (and its time, ms).
        fn scan(&mut self, profile: &dyn Fn(f64) -> Twist) -> (TrackFit, u64) {
            use rand_distr::{Distribution, Normal};
            for _ in 0..30 {
                let tw = profile(self.t_ms as f64 * 1e-3);
                self.vehicle *= tw.integrate(1e-3);
                self.t_ms += 1;
            }
            let truth = self.vehicle.inverse() * self.station;
            let (np, ny) = (
                Normal::new(0.0, NOISE.xy).unwrap(),
                Normal::new(0.0, NOISE.yaw).unwrap(),
            );
            let pose = dock_detect::geometry::pose(
                truth.translation.x + np.sample(&mut self.rng),
                truth.translation.y + np.sample(&mut self.rng),
                yaw_of(&truth) + ny.sample(&mut self.rng),
            );
            let fit = TrackFit {
                pose,
                sigma: NOISE,
                tape: 0.0,
            };
            (fit, self.t_ms)
        }
    }

    /// Feeds `scans` scans of `profile` through the check and the track as the pipeline does
    /// (restart on a rejection, then push); returns each scan's verdict.
    fn follow(
        seed: u64,
        scans: usize,
        profile: &dyn Fn(f64) -> Twist,
    ) -> Vec<Option<RestartReason>> {
        let limits = VehicleConfig::default();
        let (mut drive, mut track) = (Drive::new(seed), Track::default());
        (0..scans)
            .map(|_| {
                let (fit, ms) = drive.scan(profile);
                let instant = 1_797_000_000_000_000_000 + i64::try_from(ms).unwrap() * 1_000_000;
                let now = Duration::from_millis(ms);
                let verdict = track.check(&fit, 0, instant, &limits);
                if let Some(r) = verdict {
                    track.restart(r);
                }
                track.push_fit(&fit, now, 0, instant);
                verdict
            })
            .collect()
    }

    /// A twist per second since the start.
    type Profile = dyn Fn(f64) -> Twist;

    fn forward(v: f64, wz: f64) -> Twist {
        Twist { vx: v, vy: 0.0, wz }
    }

    /// Standing, driving steadily and ramping within the default limits (0.5 m/s², from
    /// 0.5 m/s to a stop and back, turning at 60°/s² to 30°/s) are what the track explains:
    /// no restart in 100 vehicles × 60 scans of each (the gate is 6 σ of the noise above).
    #[test]
    fn standing_steady_and_ramps_within_the_limits_never_restart() {
        let profiles: [(&str, &Profile); 5] = [
            ("standing", &|_| Twist::ZERO),
            ("steady 0.5 m/s", &|_| forward(0.5, 0.0)),
            ("0.25 m/s, 5°/s", &|_| forward(0.25, 5f64.to_radians())),
            ("braking 0.5 m/s²", &|t| {
                forward((0.5 - 0.5 * t).max(0.0), 0.0)
            }),
            ("turning up at 60°/s²", &|t| {
                forward(0.2, (60.0 * t).min(30.0).to_radians())
            }),
        ];
        for (name, profile) in profiles {
            for seed in 0..100 {
                let restarts = follow(seed, 60, profile).iter().flatten().count();
                assert_eq!(restarts, 0, "{name}, vehicle {seed}");
            }
        }
    }

    /// What the constant-velocity model does not cover restarts the track within two scans
    /// of the change (the change after scan 20), with the reason: a stop dead from 0.3 m/s, a
    /// start at once at 0.3 m/s, a stop from 0.3 m/s while turning at 6°/s, and a pose jump of
    /// 0.5 m. (A turn of 6°/s alone that stops dead moves the station 1.7 m away by 5 mm a
    /// scan, within what `max_angular_accel_deg_s2` = 60 lets a turn change: the track follows
    /// it instead, as it follows a ramp.)
    #[test]
    fn stops_starts_turn_changes_and_jumps_restart_the_track() {
        const AT: f64 = 0.6;
        let cases: [(&str, &Profile, RestartReason); 4] = [
            (
                "stop dead",
                &|t| forward(if t < AT { 0.3 } else { 0.0 }, 0.0),
                RestartReason::Change,
            ),
            (
                "start",
                &|t| forward(if t < AT { 0.0 } else { 0.3 }, 0.0),
                RestartReason::Change,
            ),
            (
                "stop turning",
                &|t| {
                    if t < AT {
                        forward(0.3, 6f64.to_radians())
                    } else {
                        Twist::ZERO
                    }
                },
                RestartReason::Change,
            ),
            // 0.5 m within one millisecond.
            (
                "jump",
                &|t| {
                    forward(
                        if (AT..AT + 0.001).contains(&t) {
                            500.0
                        } else {
                            0.0
                        },
                        0.0,
                    )
                },
                RestartReason::Jump,
            ),
        ];
        for (name, profile, reason) in cases {
            for seed in 0..20 {
                let v = follow(seed, 30, profile);
                assert!(v[..20].iter().all(Option::is_none), "{name} {seed}: {v:?}");
                let first = v[20..].iter().position(Option::is_some);
                assert!(first.is_some_and(|k| k < 2), "{name} {seed}: {v:?}");
                assert_eq!(
                    v[20..].iter().flatten().next(),
                    Some(&reason),
                    "{name} {seed}"
                );
            }
        }
    }

    /// The turn's allowance covers a miss across the station's bearing, never along it.
    #[test]
    fn the_turn_allowance_is_across_the_bearing_only() {
        let predicted = Pose::translation(2.0, 0.0);
        let along = Pose::translation(2.004, 0.0);
        let across = Pose::translation(2.0, 0.004);
        assert!((beyond_turn(&along, &predicted, 0.005) - 0.004).abs() < 1e-12);
        assert_eq!(beyond_turn(&across, &predicted, 0.005), 0.0);
        assert!((beyond_turn(&across, &predicted, 0.003) - 0.001).abs() < 1e-12);
    }

    /// After a restart two poses give the new motion; a fresh track needs three.
    #[test]
    fn a_restarted_track_gives_a_twist_from_two_poses() {
        let pose_at = |k: u32| Pose::translation(2.0 - 0.3 * 0.03 * f64::from(k), 0.0);
        let at = |k: u32| Duration::from_millis(1000 + 30 * u64::from(k));
        let ns = |k: u32| i64::try_from(at(k).as_nanos()).unwrap();
        let mut fresh = Track::default();
        let mut restarted = Track::default();
        restarted.push(pose_at(0), at(0), 0, ns(0));
        restarted.restart(RestartReason::Change);
        for k in 1..3 {
            fresh.push(pose_at(k), at(k), 0, ns(k));
            restarted.push(pose_at(k), at(k), 0, ns(k));
        }
        assert_eq!(fresh.twist(at(2)), None);
        let tw = restarted.twist(at(2)).expect("two poses after a restart");
        assert!((tw.vx - 0.3).abs() < 1e-9 && tw.wz == 0.0, "{tw:?}");
    }

    /// Poses fitted under different tape corrections enter the line under the newest one: a
    /// standing station whose correction grew by 0.3 mm reads no motion.
    #[test]
    fn poses_are_compared_under_the_newest_tape_correction() {
        let mut t = Track::default();
        for k in 0..5u32 {
            let tape = 2.0e-3 + 0.075e-3 * f64::from(k);
            let fit = TrackFit {
                pose: Pose::translation(2.0 - tape, 0.0),
                sigma: PoseSigma::FLOOR,
                tape,
            };
            let now = Duration::from_millis(1000 + 30 * u64::from(k));
            t.push_fit(&fit, now, 0, i64::try_from(now.as_nanos()).unwrap());
        }
        assert_eq!(t.twist(Duration::from_millis(1120)), Some(Twist::ZERO));
        let line = t.line(TRACK_WINDOW).unwrap();
        assert!(
            line.slopes().iter().all(|v| v.abs() < 1e-9),
            "{:?}",
            line.slopes()
        );
    }

    /// A track whose twist is beyond the vehicle's limits is never used: it restarts, and the
    /// scan takes no motion.
    #[test]
    fn a_twist_beyond_the_vehicle_limits_restarts_the_track() {
        let now = Duration::from_secs(10);
        let mut t = Track::default();
        for k in (0..5u32).rev() {
            let at = now - Duration::from_millis(30) * k;
            let x = 2.0 - 3.0 * at.as_secs_f64();
            t.push(
                Pose::translation(x, 0.0),
                at,
                0,
                i64::try_from(at.as_nanos()).unwrap(),
            );
        }
        let mut tracks = vec![t];
        let limits = VehicleConfig::default();
        let got = vehicle_twist(&VecDeque::new(), Some(&mut tracks), now, &limits);
        assert_eq!(got, (MotionSource::None, Twist::ZERO));
        assert_eq!(tracks[0].restarts().limits, 1);
        assert!(tracks[0].is_empty());
        assert_eq!(
            tracks[0].state(now, MotionSource::None, true),
            MotionState::Restarted
        );
        // Odometry beyond the limits is not used either.
        let odo = VecDeque::from([(now, forward(2.5, 0.0))]);
        assert_eq!(
            vehicle_twist(&odo, None, now, &limits).0,
            MotionSource::None
        );
    }

    /// Driving steadily at 0.5 m/s, the track's constant-velocity estimate of the station at
    /// the newest instant scatters less than a single fit: √(1/10 + 4.5²/82.5) ≈ 0.59 of it,
    /// within 0.75 over 2000 scans.
    #[test]
    fn the_smoothed_pose_is_better_than_the_raw_one_while_driving() {
        let (mut drive, mut track) = (Drive::new(7), Track::default());
        let limits = VehicleConfig::default();
        let (mut raw, mut smooth, mut n) = (0.0, 0.0, 0.0);
        let station = drive.station;
        for _ in 0..2000 {
            let (fit, ms) = drive.scan(&|_| forward(0.5, 0.0));
            let instant = i64::try_from(ms).unwrap() * 1_000_000;
            let now = Duration::from_millis(ms);
            assert_eq!(track.check(&fit, 0, instant, &limits), None);
            track.push_fit(&fit, now, 0, instant);
            let truth = drive.vehicle.inverse() * station;
            if let Some(s) = track.smoothed(now) {
                raw += (fit.pose.translation.vector - truth.translation.vector).norm_squared();
                smooth += (s.translation.vector - truth.translation.vector).norm_squared();
                n += 1.0;
            }
        }
        assert!(n > 1990.0, "a twist from the third scan on");
        let ratio = (smooth / raw).sqrt();
        assert!(ratio < 0.75, "smoothed / raw spread {ratio}");
    }

    /// Odometry saying 0.3 m/s while the station stands still is reported, once per episode;
    /// odometry that agrees is not.
    #[test]
    fn odometry_that_the_poses_contradict_is_reported() {
        let limits = VehicleConfig::default();
        let mut t = Track::default();
        let mut said = Vec::new();
        for k in 0..8i64 {
            let now = Duration::from_millis(30 * u64::try_from(k).unwrap());
            t.push(Pose::translation(1.7, 0.1), now, 0, k * 30_000_000);
            said.push(t.disagrees_with(&forward(0.3, 0.0), &limits));
        }
        assert_eq!(said, [false, false, false, false, true, true, true, true]);
        assert_eq!(t.disagreements(), 1);
        assert!(!t.disagrees_with(&Twist::ZERO, &limits));
    }

    /// A track of a station 2 m ahead, coming closer at 0.3 m/s: the vehicle drives 0.3 m/s.
    fn approaching_track(until: Duration) -> Track {
        let mut t = Track::default();
        for k in (0..5u32).rev() {
            let at = until - Duration::from_millis(30) * k;
            let x = 2.0 - 0.3 * at.as_secs_f64();
            let instant_ns = i64::try_from(at.as_nanos()).unwrap();
            t.push(Pose::translation(x, 0.0), at, 0, instant_ns);
        }
        t
    }

    /// A standing vehicle's first scans: the station 1.7 m ahead, fitted with the noise of a
    /// real fit (0.3 mm, 0.025°, both-legs' raw spread), the scans 30 ms apart on the scanner's
    /// clock but taken in by a busy host in bunches (receipts alternately 2 ms and 58 ms
    /// apart). Over 300 vehicles' first 12 scans the track says exactly zero in at least 97 %
    /// of the estimates, and none reads more than 6 σ of its own noise (a 3-pose estimate:
    /// turn rate σ_yaw·√(1/2)/30 ms = 0.59°/s, the station's speed σ_pos·√(1/2)/30 ms
    /// = 7.1 mm/s). Three poses against receipt times instead of the scanner's clock read
    /// 13–58 mm/s here.
    #[test]
    fn a_standing_vehicle_s_first_scans_give_a_zero_track_twist() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (s_pos, s_yaw) = (0.3e-3, 0.025f64.to_radians());
        let sigma_w = s_yaw * 0.5f64.sqrt() / 0.03;
        let sigma_u = s_pos * 0.5f64.sqrt() / 0.03;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(10);
        let (np, ny) = (
            Normal::new(0.0, s_pos).unwrap(),
            Normal::new(0.0, s_yaw).unwrap(),
        );
        let (mut estimates, mut zero) = (0, 0);
        for _ in 0..300 {
            let mut track = Track::default();
            let mut now = Duration::from_secs(100);
            for k in 0..12i64 {
                now += Duration::from_millis(if k % 2 == 0 { 2 } else { 58 });
                let instant_ns = 1_797_000_000_000_000_000 + k * 30_000_000;
                let pose = dock_detect::geometry::pose(
                    1.7 + np.sample(&mut rng),
                    0.1 + np.sample(&mut rng),
                    0.05 + ny.sample(&mut rng),
                );
                let sigma = PoseSigma {
                    xy: s_pos,
                    yaw: s_yaw,
                };
                let fit = TrackFit {
                    pose,
                    sigma,
                    tape: 0.0,
                };
                track.push_fit(&fit, now, 0, instant_ns);
                let Some(t) = track.twist(now) else { continue };
                estimates += 1;
                if t.is_zero() {
                    zero += 1;
                    continue;
                }
                let u = (t.vx - t.wz * 0.1).hypot(t.vy + t.wz * 1.7);
                assert!(
                    t.wz.abs() < 6.0 * sigma_w && u < 6.0 * sigma_u,
                    "scan {k}: {t:?}"
                );
            }
        }
        assert_eq!(estimates, 300 * 10, "an estimate from the third pose on");
        assert!(
            f64::from(zero) >= 0.97 * f64::from(estimates),
            "{zero} of {estimates} zero"
        );
    }

    /// Poses of two scanners interleave in one station's track; each scanner's clock is its
    /// own (here days apart), and the estimate uses the newest pose's scanner's poses only.
    #[test]
    fn a_track_compares_instants_within_one_scanner_only() {
        let mut t = Track::default();
        for k in 0..8u32 {
            let now = Duration::from_millis(1000 + 15 * u64::from(k));
            let (scanner, clock) = if k % 2 == 0 {
                (0, 0)
            } else {
                (1, 3 * 86_400_000_000_000)
            };
            let instant_ns = clock + i64::from(k / 2) * 30_000_000 + 1_797_000_000_000_000_000;
            let x = 2.0 - 0.3 * 0.03 * f64::from(k / 2);
            t.push(Pose::translation(x, 0.0), now, scanner, instant_ns);
        }
        let tw = t
            .twist(Duration::from_millis(1110))
            .expect("four poses of each");
        assert!((tw.vx - 0.3).abs() < 1e-9 && tw.vy.abs() < 1e-9, "{tw:?}");
        // The scanner's clock jumping back starts its poses afresh.
        t.push(
            Pose::translation(1.9, 0.0),
            Duration::from_millis(1120),
            1,
            5,
        );
        assert_eq!(t.twist(Duration::from_millis(1120)), None);
    }

    #[test]
    fn fresh_odometry_wins_then_the_track_then_nothing() {
        let now = Duration::from_secs(10);
        let mut tracks = vec![approaching_track(now)];
        let limits = VehicleConfig::default();
        let odo_twist = Twist {
            vx: 0.31,
            vy: 0.0,
            wz: 0.02,
        };
        let mut odo = VecDeque::new();
        odo.push_back((now - Duration::from_millis(300), Twist::ZERO));
        odo.push_back((now - Duration::from_millis(20), odo_twist));
        assert_eq!(
            vehicle_twist(&odo, Some(&mut tracks), now, &limits),
            (MotionSource::Odometry, odo_twist)
        );
        // Stale odometry: the track estimate, 0.3 m/s forward.
        let later = now + ODOMETRY_FRESH + Duration::from_millis(1);
        let mut tracks = vec![approaching_track(later)];
        let (source, tw) = vehicle_twist(&odo, Some(&mut tracks), later, &limits);
        assert_eq!(source, MotionSource::Track);
        assert!((tw.vx - 0.3).abs() < 1e-9 && tw.vy.abs() < 1e-9, "{tw:?}");
        // The track estimate switched off: nothing.
        assert_eq!(
            vehicle_twist(&odo, None, later, &limits),
            (MotionSource::None, Twist::ZERO)
        );
        // At the window's edge the sample still counts.
        assert_eq!(
            vehicle_twist(
                &odo,
                None,
                now - Duration::from_millis(20) + ODOMETRY_FRESH,
                &limits
            )
            .0,
            MotionSource::Odometry
        );
    }
}
