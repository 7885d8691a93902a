//! The station track: the fitted poses of one station in time and the vehicle twist they
//! imply, and the choice of the twist a scan is compensated with (odometry, the track, or none).

use std::collections::VecDeque;
use std::time::Duration;

use dock_detect::{Pose, Scan, StationFit, SweepTiming, Twist};

use crate::json::MotionSource;

/// Station poses a track estimates the twist from: the last 10 scans (270 ms at 30 ms a
/// scan), by least squares (the slope of the motion from each pose to the newest against
/// time). With a fitted-pose noise σ, the slope's noise is σ / (30 ms · √82.5) ≈ 3.7 σ per
/// second: 1.1 mm/s for σ = 0.3 mm. Carried over the filter window's mean age (60 ms for a
/// window of 5) that adds 0.07 mm to the filtered pose, against the 0.13 mm its own mean of 5
/// has; 5 poses (60 ms span) would add 0.3 mm. A longer window lags a change of speed more.
pub const TRACK_WINDOW: usize = 10;

/// A track needs this many poses of one scanner before it estimates a twist, and the motion
/// they show must be significant ([`TRACK_SIGNIFICANCE`]). From three, the turn-rate noise is
/// σ_yaw / (30 ms · √2) ≈ 0.6°/s (σ_yaw ≈ 0.025°) and the vehicle's sideways speed, taken at
/// the station 1.7 m away, that times the distance, 19 mm/s: a standing vehicle read 13–58 mm/s
/// in its first scans. From four the turn-rate noise is 0.38°/s, and the significance test
/// keeps a standing vehicle at zero. Four, not more: the track takes the poses the filter
/// accepts, from the second scan on, so a vehicle that drives from the first scan is
/// compensated from its sixth.
pub const TRACK_MIN_POSES: usize = 4;

/// A track's motion counts only when at least one of its rates (the station's apparent speed
/// along x or y, the turn rate) is this many standard errors from zero, the errors measured
/// from the poses' own scatter about the fitted line: poses consistent with standing still
/// give exactly zero. A rate of a standing vehicle passes 5 σ in about 4 % of the windows of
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
}

/// Poses a track holds across scanners (each scanner's own are at most [`TRACK_WINDOW`]).
const TRACK_HELD: usize = 4 * TRACK_WINDOW;

/// The fitted poses of one station in time, and the vehicle twist they imply (a station is
/// fixed to the ground, so its apparent motion in base_link is the vehicle's, reversed).
///
/// Its time base is the scanner's clock (the data header's stamp and the beams' offsets), not
/// the receipt: scans that a busy host takes in bunches are still 30 ms apart on the scanner,
/// and its stamps are whole milliseconds of a cycle that is a whole number of them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Track {
    poses: VecDeque<TrackPose>,
    /// The station's latest scan was compensated with a nonzero twist.
    pub(super) moving: bool,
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
        });
    }

    /// The vehicle's twist by least squares over the newest pose's scanner's poses, against
    /// their instants, when there are at least [`TRACK_MIN_POSES`] and the newest is at most
    /// [`TRACK_MAX_AGE`] before `now`; exactly zero when the motion is not significant
    /// ([`TRACK_SIGNIFICANCE`]) or below [`TRACK_STILL_M_S`] and [`TRACK_STILL_RAD_S`].
    pub fn twist(&self, now: Duration) -> Option<Twist> {
        let newest = *self.poses.back()?;
        if now.abs_diff(newest.now) > TRACK_MAX_AGE {
            return None;
        }
        let sn_inv = newest.pose.inverse();
        let p = newest.pose.translation.vector;
        // S = V⁻¹·W for the fixed station W, so Sⱼ·Sₙ⁻¹ = Vⱼ⁻¹·Vₙ: the vehicle's motion from
        // scan j to the newest, whose logarithm grows linearly with the time between. Per
        // sample: τ, then vx, vy, wz and the station's apparent velocity (v + ω × p). On the
        // stack: a track holds at most TRACK_HELD poses.
        let mut samples = [(0.0, [0.0; 5]); TRACK_HELD];
        let mut n = 0;
        let own = self.poses.iter().filter(|tp| tp.scanner == newest.scanner);
        for (slot, tp) in samples.iter_mut().zip(own) {
            let tau = (newest.instant_ns - tp.instant_ns) as f64 * 1e-9;
            let l = Twist::from_motion(&(tp.pose * sn_inv), 1.0).unwrap_or(Twist::ZERO);
            *slot = (
                tau,
                [l.vx, l.vy, l.wz, l.vx - l.wz * p.y, l.vy + l.wz * p.x],
            );
            n += 1;
        }
        if n < TRACK_MIN_POSES {
            return None;
        }
        let fit = line_fits(&samples[..n])?;
        let [vx, vy, wz, ux, uy] = fit.map(|(slope, _)| slope);
        let significant = fit[2..]
            .iter()
            .any(|&(slope, se)| slope.abs() > TRACK_SIGNIFICANCE * se);
        let still = ux.hypot(uy) < TRACK_STILL_M_S && wz.abs() < TRACK_STILL_RAD_S;
        Some(if still || !significant {
            Twist::ZERO
        } else {
            Twist { vx, vy, wz }
        })
    }

    /// Forgets the poses.
    pub fn clear(&mut self) {
        self.poses.clear();
        self.moving = false;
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

/// Per quantity, the least-squares slope of `samples`' values against their τ and its
/// standard error (from the residuals, n − 2 degrees of freedom); `None` with fewer than
/// three samples or all at one τ.
fn line_fits<const K: usize>(samples: &[(f64, [f64; K])]) -> Option<[(f64, f64); K]> {
    if samples.len() < 3 {
        return None;
    }
    let n = samples.len() as f64;
    let tau_m = samples.iter().map(|s| s.0).sum::<f64>() / n;
    let den: f64 = samples.iter().map(|s| (s.0 - tau_m).powi(2)).sum();
    if den <= 0.0 {
        return None;
    }
    Some(std::array::from_fn(|k| {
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
        (slope, (ss / (n - 2.0) / den).sqrt())
    }))
}

/// The vehicle's twist for a scan at `now`: the newest odometry sample within
/// [`ODOMETRY_FRESH`] of it, else the track estimate of the station seen most recently (the
/// longest track among equals; `tracks` is `None` when the track estimate is off), else
/// standing still.
pub(super) fn vehicle_twist(
    odometry: &VecDeque<(Duration, Twist)>,
    tracks: Option<&[Track]>,
    now: Duration,
) -> (MotionSource, Twist) {
    if let Some((_, tw)) = odometry
        .iter()
        .rev()
        .find(|(at, _)| at.abs_diff(now) <= ODOMETRY_FRESH)
    {
        return (MotionSource::Odometry, *tw);
    }
    tracks
        .unwrap_or_default()
        .iter()
        .filter_map(|t| Some((t.poses.back()?.now, t.len(), t.twist(now)?)))
        .max_by_key(|&(at, len, _)| (at, len))
        .map_or((MotionSource::None, Twist::ZERO), |(_, _, tw)| {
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

#[cfg(test)]
mod tests {
    use super::*;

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
    /// of the estimates, and none reads more than 6 σ of its own noise (a 4-pose estimate:
    /// turn rate σ_yaw·√(12/60)/30 ms = 0.37°/s, the station's speed σ_pos·√(12/60)/30 ms
    /// = 4.5 mm/s). Before issue 10's follow-up, three poses against receipt times read
    /// 13–58 mm/s here.
    #[test]
    fn a_standing_vehicle_s_first_scans_give_a_zero_track_twist() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (s_pos, s_yaw) = (0.3e-3, 0.025f64.to_radians());
        let sigma_w = s_yaw * (12.0f64 / 60.0).sqrt() / 0.03;
        let sigma_u = s_pos * (12.0f64 / 60.0).sqrt() / 0.03;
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
                track.push(pose, now, 0, instant_ns);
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
        assert_eq!(estimates, 300 * 9, "an estimate from the fourth pose on");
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
        let tracks = vec![approaching_track(now)];
        let odo_twist = Twist {
            vx: 0.31,
            vy: 0.0,
            wz: 0.02,
        };
        let mut odo = VecDeque::new();
        odo.push_back((now - Duration::from_millis(300), Twist::ZERO));
        odo.push_back((now - Duration::from_millis(20), odo_twist));
        assert_eq!(
            vehicle_twist(&odo, Some(&tracks), now),
            (MotionSource::Odometry, odo_twist)
        );
        // Stale odometry: the track estimate, 0.3 m/s forward.
        let later = now + ODOMETRY_FRESH + Duration::from_millis(1);
        let tracks = vec![approaching_track(later)];
        let (source, tw) = vehicle_twist(&odo, Some(&tracks), later);
        assert_eq!(source, MotionSource::Track);
        assert!((tw.vx - 0.3).abs() < 1e-9 && tw.vy.abs() < 1e-9, "{tw:?}");
        // The track estimate switched off: nothing.
        assert_eq!(
            vehicle_twist(&odo, None, later),
            (MotionSource::None, Twist::ZERO)
        );
        // At the window's edge the sample still counts.
        assert_eq!(
            vehicle_twist(&odo, None, now - Duration::from_millis(20) + ODOMETRY_FRESH).0,
            MotionSource::Odometry
        );
    }
}
