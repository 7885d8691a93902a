//! The pure glue from a reassembled data-output instance to a detect line.
//!
//! [`Pipeline::on_instance`] decodes the instance into a `dock_detect::Scan` (range = distance ×
//! multiplication factor × 1e-3 m, beam angles from the derived values), runs the detector's
//! per-scan stage, fuses the result with the latest features of every other scanner that are
//! fresh (within `daemon.fusion_window_ms` of `now`), fits the stations, pushes each docking
//! pose into its station's moving average and returns the [`DetectLine`].
//!
//! No sockets, no clock: `now` is an argument (the daemon passes its monotonic time, `dockctl
//! detect` the capture timestamps), so the daemon and `dockctl detect` run exactly this code
//! and a capture replays to the same lines every time.
//!
//! Motion: every scan's beams are moved to its reference instant, the last beam
//! (`DetectLine::pose_offset_s` after the first), with the vehicle's twist before segmentation
//! (`Detector::scan_features_moving`), and each station's filter carries its window with the
//! same twist. The twist is, in this order: odometry pushed by the vehicle
//! ([`Pipeline::on_odometry`]; the newest sample within [`ODOMETRY_FRESH`] of the scan), dockd's
//! own estimate from the station track ([`Track`]: the fitted station poses of the last
//! [`TRACK_WINDOW`] scans, in time) when one is fresh and `[detector] motion_track` is on, else
//! zero; the station objects say which (`motion`, `twist`). Standing still the estimate is zero
//! to the noise and the lines are the ones a static detector gives.
//!
//! A station appears in a scanner's line only when that scan contributed faces to its fit: a
//! station seen by the rear scanner alone is reported on the rear scanner's lines, not again on
//! the front's, so its filter does not count the same faces twice.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dock_config::{Config, MAX_SCANNERS, ScannerConfig};
use dock_detect::{
    Beam, Detector, DockFilter, ModelError, Pose, Scan, ScanFeatures, StationFit, SweepTiming,
    TapeBiasEstimator, TapeReport, Twist, Workspace, correction,
};
use sick_proto::Instance;
use sick_proto::angle::{UNITS_PER_DEGREE, sick_to_rad};

use crate::json::{
    self, CorrectionJson, DetectLine, FaceJson, MarkerJson, MotionSource, PoseJson, StationJson,
    TwistJson,
};
use crate::prelude::{PoseJsonExt, TwistJsonExt};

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
    moving: bool,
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

/// Why a pipeline could not be built or a scan not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    /// The detector refuses the configuration's station models or parameters.
    #[error("the detector refuses the configuration: {0}")]
    Model(#[from] ModelError),
    /// `on_instance` was called with a scanner index the configuration does not have.
    #[error("scanner index {index} is not configured (there are {count} scanners)")]
    UnknownScanner {
        /// The index given.
        index: usize,
        /// Number of configured scanners.
        count: usize,
    },
    /// The instance carries no derived-values block, so beam angles are unknown.
    #[error(
        "scanner {scanner}: scan {scan_number} has no derived-values block; enable \"derived \
         values\" in the scanner's data output (CoLa2 feature bit 1)"
    )]
    NoDerivedValues {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
    },
    /// The instance carries no measurement-data block, so there are no beams.
    #[error(
        "scanner {scanner}: scan {scan_number} has no measurement-data block; enable \
         \"measurement data\" in the scanner's data output (CoLa2 feature bit 2)"
    )]
    NoMeasurement {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
    },
    /// The derived values and the measurement block disagree on the number of beams.
    #[error(
        "scanner {scanner}: scan {scan_number}: the derived values announce {derived} beams but \
         the measurement block holds {measured}"
    )]
    BeamCountMismatch {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
        /// `num_beams` of the derived values.
        derived: u16,
        /// Beams in the measurement block.
        measured: usize,
    },
    /// A derived value that makes the beams meaningless.
    #[error("scanner {scanner}: scan {scan_number}: derived value {field} = {value} {why}")]
    BadDerivedValue {
        /// Scanner name.
        scanner: String,
        /// The device's scan number.
        scan_number: u32,
        /// Which field.
        field: &'static str,
        /// Its value.
        value: i64,
        /// What it must be.
        why: &'static str,
    },
}

/// Where a scanner's tape correction comes from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TapeStatus {
    /// `tape_range_correction_m` (m), as configured (0 = none).
    Configured(f64),
    /// Measured from the mixed-code faces.
    SelfCalibrated(TapeReport),
}

/// Per-scanner counts of what the pipeline did with its scans.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PipelineCounters {
    /// Scans turned into a detect line.
    pub scans: u64,
    /// Of those, scans whose line holds at least one station.
    pub with_station: u64,
    /// Scans refused for a missing derived-values block.
    pub no_derived_values: u64,
    /// Scans refused for a missing measurement-data block.
    pub no_measurement: u64,
    /// Scans refused because derived values and measurement disagree or are unusable.
    pub bad_derived_values: u64,
}

impl PipelineCounters {
    /// Scans refused, all reasons together.
    pub fn refused(&self) -> u64 {
        self.no_derived_values + self.no_measurement + self.bad_derived_values
    }
}

#[derive(Debug)]
struct Slot {
    config: ScannerConfig,
    latest: Option<(ScanFeatures, Duration)>,
    counters: PipelineCounters,
    /// The scanner's tape bias, from its mixed-code faces (when self-calibration is on).
    tape: TapeBiasEstimator,
}

/// The detector, one moving average per station, and the latest features of every scanner.
///
/// It keeps no results: each call returns its [`DetectLine`], and whoever serves results (the
/// daemon's worker) keeps the latest of them.
#[derive(Debug)]
pub struct Pipeline {
    /// Shared, not copied, with whoever reruns it on a stored scan (the `scan` method).
    detector: Arc<Detector>,
    scanners: Vec<Slot>,
    filters: Vec<DockFilter>,
    /// Per station, its recent fitted poses (the track estimate of the twist).
    tracks: Vec<Track>,
    /// Accepted odometry (instant on the pipeline's clock, twist), in time order.
    odometry: VecDeque<(Duration, Twist)>,
    fusion_window: Duration,
    /// The detector's buffers, reused by every scan (and refilled features replace a
    /// scanner's latest in place), so that detecting allocates nothing in steady state.
    workspace: Workspace,
    /// The scan's beams, decoded into the same buffer every time.
    scan: Scan,
    /// The scanners whose features a fit uses (this scan's first), refilled every scan.
    used: Vec<usize>,
    /// Objects refilled lines no longer needed, for the next that needs more.
    spare: Spare,
}

/// Objects of detect lines that a refilled line no longer needed, with their buffers, for the
/// next line that needs more (a line reused for another scanner has more or fewer stations
/// and markers): at most [`SPARE_OBJECTS`] of each kind, reserved up front.
#[derive(Debug)]
struct Spare {
    stations: Vec<StationJson>,
    markers: Vec<MarkerJson>,
    /// Marker and scanner names of station objects.
    names: Vec<String>,
}

/// Spare objects of each kind a pipeline keeps for refilled lines; those beyond are dropped.
pub const SPARE_OBJECTS: usize = 64;

impl Spare {
    fn new() -> Spare {
        Spare {
            stations: Vec::with_capacity(SPARE_OBJECTS),
            markers: Vec::with_capacity(SPARE_OBJECTS),
            names: Vec::with_capacity(SPARE_OBJECTS),
        }
    }
}

impl Pipeline {
    /// Builds the detector from the configuration (which the detector validates again).
    pub fn new(config: &Config) -> Result<Pipeline, PipelineError> {
        let detector = Detector::new(
            config.detector.clone(),
            config.bits,
            config.stations.clone(),
        )?;
        let filters: Vec<DockFilter> = config
            .stations
            .iter()
            .map(|s| DockFilter::new(s.filter_window))
            .collect();
        let tracks = vec![Track::default(); filters.len()];
        Ok(Pipeline {
            detector: Arc::new(detector),
            tracks,
            scanners: config
                .scanners
                .iter()
                .map(|c| Slot {
                    config: c.clone(),
                    latest: None,
                    counters: PipelineCounters::default(),
                    tape: TapeBiasEstimator::default(),
                })
                .collect(),
            filters,
            odometry: VecDeque::with_capacity(ODOMETRY_SAMPLES),
            fusion_window: config.daemon.fusion_window,
            workspace: Workspace::default(),
            scan: Scan {
                start_angle: 0.0,
                resolution: 0.0,
                beams: Vec::new(),
            },
            used: Vec::with_capacity(config.scanners.len()),
            spare: Spare::new(),
        })
    }

    /// A pipeline for a reloaded configuration that keeps what is still valid: the filter
    /// window and latest fit of every station whose model is unchanged, and the latest features
    /// of every scanner whose configuration is unchanged (same name, mount, addresses), when the
    /// detector tuning is unchanged too. A station whose `dock` or markers changed starts afresh,
    /// so a `teach`-then-reload never averages old and new docking poses. On error (the detector
    /// refuses the new configuration) nothing changes.
    pub fn reload(&mut self, config: &Config) -> Result<(), PipelineError> {
        let mut next = Pipeline::new(config)?;
        next.odometry = std::mem::take(&mut self.odometry);
        // Buffers only: what they held never changes a result.
        next.workspace = std::mem::take(&mut self.workspace);
        next.scan.beams = std::mem::take(&mut self.scan.beams);
        if self.detector.params() != next.detector.params()
            || self.detector.bits() != next.detector.bits()
        {
            *self = next;
            return Ok(());
        }
        let old_stations = self.detector.stations();
        for (i, model) in next.detector.stations().iter().enumerate() {
            if let Some(j) = old_stations.iter().position(|o| o == model) {
                next.filters[i] = self.filters[j].clone();
                next.tracks[i] = self.tracks[j].clone();
            }
        }
        for slot in &mut next.scanners {
            if let Some(old) = self.scanners.iter().find(|o| o.config == slot.config) {
                slot.latest = old.latest.clone();
                slot.tape = old.tape.clone();
                slot.counters = old.counters;
            }
        }
        *self = next;
        Ok(())
    }

    /// The detector (station models and tuning), shared: a reload replaces it, so a holder
    /// keeps the one that processed its scan.
    pub fn detector(&self) -> &Arc<Detector> {
        &self.detector
    }

    /// The tape bias of scanner `index`: where the fit's correction comes from and, when
    /// self-calibrated, what the estimator knows.
    pub fn tape(&self, index: usize) -> Option<TapeStatus> {
        let slot = self.scanners.get(index)?;
        let p = self.detector.params();
        Some(if p.tape_self_calibration {
            TapeStatus::SelfCalibrated(slot.tape.report())
        } else {
            TapeStatus::Configured(p.tape_range_correction_m)
        })
    }

    /// The mount of scanner `index`, as its scans are processed.
    pub fn mount(&self, index: usize) -> Option<&dock_detect::Mount> {
        self.scanners.get(index).map(|s| &s.config.mount)
    }

    /// The features of scanner `index`'s latest accepted scan (what the next fusion uses), at
    /// the detector's full precision.
    pub fn features(&self, index: usize) -> Option<&ScanFeatures> {
        self.scanners.get(index)?.latest.as_ref().map(|(f, _)| f)
    }

    /// Configured scanner names, by index.
    pub fn scanner_names(&self) -> impl ExactSizeIterator<Item = &str> {
        self.scanners.iter().map(|s| s.config.name.as_str())
    }

    /// Counters of scanner `index`.
    pub fn counters(&self, index: usize) -> Option<PipelineCounters> {
        self.scanners.get(index).map(|s| s.counters)
    }

    /// The scanner a datagram belongs to by its UDP destination port and source address, as
    /// `dockctl detect` assigns captured datagrams (the daemon has one socket per scanner
    /// instead). A scanner whose `source` is set takes only datagrams from that address (and
    /// port, when the `source` gives one); among several scanners on one port, one whose `source`
    /// matches wins over one without `source`.
    pub fn scanner_for(&self, dst_port: u16, src: SocketAddr) -> Option<usize> {
        scanner_for(self.scanners.iter().map(|s| &s.config), dst_port, src)
    }

    /// Takes an odometry sample: the vehicle's `twist` (base_link) measured at `at` on the
    /// pipeline's clock (the `now` of [`Pipeline::on_instance`]). The caller checks it
    /// (`method::odometry`); a sample older than the newest held is ignored, and at most
    /// [`ODOMETRY_SAMPLES`] are kept.
    pub fn on_odometry(&mut self, twist: Twist, at: Duration) {
        if !twist.is_finite() || self.odometry.back().is_some_and(|(t, _)| at < *t) {
            return;
        }
        if self.odometry.len() == ODOMETRY_SAMPLES {
            self.odometry.pop_front();
        }
        self.odometry.push_back((at, twist));
    }

    /// Clears station `name`'s moving average; false if there is no such station.
    pub fn reset(&mut self, name: &str) -> bool {
        let Some(i) = self.detector.stations().iter().position(|s| s.name == name) else {
            return false;
        };
        self.filters[i].reset();
        self.tracks[i].clear();
        true
    }

    /// Runs one reassembled instance of scanner `scanner` received at `now` through the
    /// detector and returns its detect line. A refused scan is counted and changes nothing
    /// else (the scanner's previous features stay available for fusion until they age out).
    pub fn on_instance(
        &mut self,
        scanner: usize,
        instance: &Instance<'_>,
        now: Duration,
    ) -> Result<DetectLine, PipelineError> {
        let mut line = DetectLine::default();
        self.on_instance_into(scanner, instance, now, &mut line)?;
        Ok(line)
    }

    /// [`Pipeline::on_instance`] into `line`, typically the previous line reused: its strings
    /// and lists keep their buffers, so that in steady state processing a scan allocates
    /// nothing. Every field is overwritten except `host_time`, which is not the pipeline's: it
    /// is left as it was, for the clock filter's stamp (`clock::stamp_line`) to overwrite in
    /// place (a fresh line has none). On error `line` is unchanged.
    pub fn on_instance_into(
        &mut self,
        scanner: usize,
        instance: &Instance<'_>,
        now: Duration,
        line: &mut DetectLine,
    ) -> Result<(), PipelineError> {
        let count = self.scanners.len();
        let slot = self
            .scanners
            .get_mut(scanner)
            .ok_or(PipelineError::UnknownScanner {
                index: scanner,
                count,
            })?;
        let timing = match to_scan_timed_into(&slot.config.name, instance, &mut self.scan) {
            Ok(timing) => timing,
            Err(e) => {
                match e {
                    PipelineError::NoDerivedValues { .. } => slot.counters.no_derived_values += 1,
                    PipelineError::NoMeasurement { .. } => slot.counters.no_measurement += 1,
                    _ => slot.counters.bad_derived_values += 1,
                }
                return Err(e);
            }
        };
        let track = self.detector.params().motion_track;
        let (source, twist) = vehicle_twist(&self.odometry, track.then_some(&self.tracks[..]), now);
        let mut features = slot.latest.take().map(|(f, _)| f).unwrap_or_default();
        let (det, mount, ws) = (&self.detector, &slot.config.mount, &mut self.workspace);
        det.scan_features_with(mount, &self.scan, &twist, &timing, ws, &mut features);
        let tape = if det.params().tape_self_calibration {
            slot.tape.push(det.tape_samples_with(&features, ws));
            let report = slot.tape.report();
            features.tape = slot.tape.correction(&report);
            let o = &report.overall;
            TapeInUse {
                bias: if o.significant() { o.bias } else { 0.0 },
                std: o.usable().then_some(o.std),
            }
        } else {
            TapeInUse {
                bias: det.params().tape_range_correction_m,
                std: None,
            }
        };

        // This scan first, then every other scanner's features that are fresh.
        let mut used = std::mem::take(&mut self.used);
        used.clear();
        used.push(scanner);
        for (i, s) in self.scanners.iter().enumerate() {
            if i != scanner
                && let Some((_, at)) = &s.latest
                && at.abs_diff(now) <= self.fusion_window
            {
                used.push(i);
            }
        }
        // On the stack for any configuration the loader accepts (at most MAX_SCANNERS).
        let mut on_stack = [&features; MAX_SCANNERS];
        let mut spilled = Vec::new();
        let others = used[1..]
            .iter()
            .filter_map(|&i| self.scanners[i].latest.as_ref().map(|(f, _)| f));
        let refs: &[&ScanFeatures] = if used.len() <= MAX_SCANNERS {
            let mut n = 1;
            for (r, f) in on_stack[1..].iter_mut().zip(others) {
                *r = f;
                n += 1;
            }
            &on_stack[..n]
        } else {
            spilled.push(&features);
            spilled.extend(others);
            &spilled
        };
        let fits = &self
            .detector
            .fit_report_with(refs, &mut self.workspace)
            .fits;
        let own = &features;

        let header = instance.header();
        let stations = self.detector.stations();
        fill_faces_and_markers(line, own, stations, &mut self.spare.markers);
        let mut n = 0;
        for fit in fits.iter().filter(|f| f.scans.contains(&0)) {
            let Some(model) = stations.get(fit.station) else {
                continue;
            };
            let mount = &self.scanners[scanner].config.mount;
            let compensated = !twist.is_zero();
            let instant = pose_instant_ns(header, &timing, compensated, &self.scan, mount, fit);
            let track = &mut self.tracks[fit.station];
            // The window's poses were taken as if standing still: carried with the new twist
            // they would be off by the smear they were never corrected for. Start afresh (the
            // track keeps them: their instants are those of their smeared beams).
            let starting = compensated && !track.moving;
            if starting {
                self.filters[fit.station].reset();
            }
            track.moving = compensated;
            let filtered = self.filters[fit.station].push_moving(fit.dock, now, &twist);
            let held = self.filters[fit.station].holding();
            // The filter holds the first pose after its reset back; the track takes it.
            if !held || starting {
                self.tracks[fit.station].push(fit.pose, now, scanner, instant);
            }
            let scanners = fit
                .scans
                .iter()
                .filter_map(|&k| used.get(k))
                .map(|&i| self.scanners[i].config.name.as_str());
            if n == line.stations.len() {
                line.stations
                    .push(self.spare.stations.pop().unwrap_or_default());
            }
            let Some(st) = line.stations.get_mut(n) else {
                continue;
            };
            n += 1;
            fill_station(st, model, fit, &filtered, scanners, &mut self.spare.names);
            st.held = held;
            st.motion = source;
            st.twist = TwistJson::from_twist(&twist);
            st.tape_bias = json::length(tape.bias);
            st.tape_bias_std = tape.std.map(json::length);
        }
        retire(&mut line.stations, n, &mut self.spare.stations);
        self.used = used;

        let slot = &mut self.scanners[scanner];
        slot.latest = Some((features, now));
        slot.counters.scans += 1;
        if n > 0 {
            slot.counters.with_station += 1;
        }
        set(&mut line.scanner, &slot.config.name);
        line.scan_number = header.scan_number;
        line.sequence = header.sequence;
        json::device_timestamp_into(&mut line.timestamp, header.date_days, header.time_ms);
        line.pose_offset_s = json::round_to(timing.reference_s, POSE_OFFSET_QUANTUM_S);
        Ok(())
    }
}

/// The coded faces and markers of a scan's own features, into `line` (its lists and their
/// strings keep their buffers).
fn fill_faces_and_markers(
    line: &mut DetectLine,
    own: &ScanFeatures,
    stations: &[dock_detect::StationModel],
    spare: &mut Vec<MarkerJson>,
) {
    line.segments.clear();
    line.segments.extend(own.faces.iter().map(|f| FaceJson {
        code: f.code,
        from: json::point(f.from.x, f.from.y),
        to: json::point(f.to.x, f.to.y),
        points: f.points,
    }));
    let markers = own.markers.iter().filter_map(|m| {
        let station = stations.get(m.station)?;
        Some((station, station.markers.get(m.marker)?, m))
    });
    refill(
        &mut line.markers,
        spare,
        markers,
        |j, (station, model, m)| {
            set(&mut j.station, &station.name);
            set(&mut j.marker, &model.name);
            j.x = json::length(m.centre.x);
            j.y = json::length(m.centre.y);
            j.yaw = json::angle(m.yaw);
        },
    );
}

/// `pose_offset_s` is written to the microsecond, the resolution of the interbeam period.
pub const POSE_OFFSET_QUANTUM_S: f64 = 1e-6;

/// The vehicle's twist for a scan at `now`: the newest odometry sample within
/// [`ODOMETRY_FRESH`] of it, else the track estimate of the station seen most recently (the
/// longest track among equals; `tracks` is `None` when the track estimate is off), else
/// standing still.
fn vehicle_twist(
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
fn pose_instant_ns(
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

/// Fills the station object `st` of a detect line in place (its strings and lists keep their
/// buffers): `held`, `motion`, `twist` and the tape fields are the caller's.
fn fill_station<'a>(
    st: &mut StationJson,
    model: &dock_detect::StationModel,
    fit: &StationFit,
    filtered: &Pose,
    scanners: impl Iterator<Item = &'a str>,
    spare: &mut Vec<String>,
) {
    let c = correction(filtered);
    set(&mut st.station, &model.name);
    let markers = fit
        .markers
        .iter()
        .filter_map(|&m| model.markers.get(m).map(|m| m.name.as_str()));
    refill(&mut st.markers, spare, markers, set);
    st.pose = PoseJson::from_pose(&fit.pose);
    st.rms = json::rms(fit.rms);
    st.points = fit.points;
    st.dock = PoseJson::from_pose(&fit.dock);
    st.dock_filtered = PoseJson::from_pose(filtered);
    st.correction = CorrectionJson::new(c.dx, c.dy, c.dyaw);
    refill(&mut st.scanners, spare, scanners, set);
}

/// Sets `s` to `v`, keeping its buffer.
fn set(s: &mut String, v: &str) {
    s.clear();
    s.push_str(v);
}

/// Overwrites `v` with one element per item, each filled in place by `fill`: the elements
/// already there are reused with their buffers, new ones come from `spare` (else the
/// default), and those left over go to `spare` ([`retire`]).
fn refill<T: Default, I>(
    v: &mut Vec<T>,
    spare: &mut Vec<T>,
    items: impl IntoIterator<Item = I>,
    mut fill: impl FnMut(&mut T, I),
) {
    let mut n = 0;
    for item in items {
        if n == v.len() {
            v.push(spare.pop().unwrap_or_default());
        }
        if let Some(slot) = v.get_mut(n) {
            fill(slot, item);
        }
        n += 1;
    }
    retire(v, n, spare);
}

/// Keeps the first `n` elements of `v`; the others go to `spare` while it holds fewer than
/// [`SPARE_OBJECTS`] (within the capacity reserved for it), the rest are dropped.
fn retire<T>(v: &mut Vec<T>, n: usize, spare: &mut Vec<T>) {
    if n >= v.len() {
        return;
    }
    for x in v.drain(n..) {
        if spare.len() < SPARE_OBJECTS {
            spare.push(x);
        }
    }
}

/// The tape correction a scan's fit used, as its station objects report it.
struct TapeInUse {
    bias: f64,
    std: Option<f64>,
}

/// See [`Pipeline::scanner_for`]; usable on a configuration alone.
pub fn scanner_for<'a>(
    scanners: impl IntoIterator<Item = &'a ScannerConfig>,
    dst_port: u16,
    src: SocketAddr,
) -> Option<usize> {
    let mut fallback = None;
    for (i, s) in scanners.into_iter().enumerate() {
        if s.listen.port() != dst_port {
            continue;
        }
        match s.source {
            Some(want) if want.matches(src) => return Some(i),
            Some(_) => {}
            None => {
                fallback.get_or_insert(i);
            }
        }
    }
    fallback
}

/// [`to_scan`] plus when its beams were taken: the derived values' interbeam period, and the
/// reference instant at the last beam.
pub fn to_scan_timed(
    scanner: &str,
    instance: &Instance<'_>,
) -> Result<(Scan, SweepTiming), PipelineError> {
    let mut scan = Scan {
        start_angle: 0.0,
        resolution: 0.0,
        beams: Vec::new(),
    };
    let timing = to_scan_timed_into(scanner, instance, &mut scan)?;
    Ok((scan, timing))
}

/// [`to_scan_timed`] into `scan`, whose beams' buffer is reused; on error `scan` is unchanged.
pub fn to_scan_timed_into(
    scanner: &str,
    instance: &Instance<'_>,
    scan: &mut Scan,
) -> Result<SweepTiming, PipelineError> {
    to_scan_into(scanner, instance, scan)?;
    // to_scan refuses an instance without derived values, so this is the period it used.
    let interbeam_us = instance.derived().map_or(0, |d| d.interbeam_period_us);
    Ok(SweepTiming::last_beam(
        scan.beams.len(),
        f64::from(interbeam_us) * 1e-6,
    ))
}

/// Decodes the beams of an instance into the detector's scan (scanner frame).
pub fn to_scan(scanner: &str, instance: &Instance<'_>) -> Result<Scan, PipelineError> {
    let mut scan = Scan {
        start_angle: 0.0,
        resolution: 0.0,
        beams: Vec::new(),
    };
    to_scan_into(scanner, instance, &mut scan)?;
    Ok(scan)
}

/// [`to_scan`] into `scan`, whose beams' buffer is reused; on error `scan` is unchanged.
pub fn to_scan_into(
    scanner: &str,
    instance: &Instance<'_>,
    scan: &mut Scan,
) -> Result<(), PipelineError> {
    let header = instance.header();
    let scan_number = header.scan_number;
    let derived = instance
        .derived()
        .ok_or_else(|| PipelineError::NoDerivedValues {
            scanner: scanner.to_string(),
            scan_number,
        })?;
    let measurement = instance
        .measurement()
        .ok_or_else(|| PipelineError::NoMeasurement {
            scanner: scanner.to_string(),
            scan_number,
        })?;
    if usize::from(derived.num_beams) != measurement.len() {
        return Err(PipelineError::BeamCountMismatch {
            scanner: scanner.to_string(),
            scan_number,
            derived: derived.num_beams,
            measured: measurement.len(),
        });
    }
    let bad = |field, value: i64, why| PipelineError::BadDerivedValue {
        scanner: scanner.to_string(),
        scan_number,
        field,
        value,
        why,
    };
    if derived.multiplication_factor == 0 {
        return Err(bad(
            "multiplication_factor",
            0,
            "would make every range 0; it must be at least 1",
        ));
    }
    if derived.angular_resolution <= 0 && measurement.len() > 1 {
        return Err(bad(
            "angular_resolution",
            i64::from(derived.angular_resolution),
            "must be positive (beams in order of increasing angle)",
        ));
    }
    let scale = f64::from(derived.multiplication_factor) * 1e-3;
    scan.beams.clear();
    scan.beams.extend(measurement.iter().map(|b| Beam {
        range: f64::from(b.distance) * scale,
        reflectivity: b.reflectivity,
        valid: b.status.valid(),
        infinite: b.status.infinite(),
        glare: b.status.glare(),
        reflector: b.status.reflector(),
    }));
    scan.start_angle = sick_to_rad(derived.start_angle);
    scan.resolution = (f64::from(derived.angular_resolution) / UNITS_PER_DEGREE).to_radians();
    Ok(())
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
