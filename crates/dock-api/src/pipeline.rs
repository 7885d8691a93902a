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

use dock_config::{Config, ScannerConfig};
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

/// Station poses a track estimates the twist from: the last 10 scans (270 ms at 30 ms a
/// scan), by least squares (the slope of the motion from each pose to the newest against
/// time). With a fitted-pose noise σ, the slope's noise is σ / (30 ms · √82.5) ≈ 3.7 σ per
/// second: 1.1 mm/s for σ = 0.3 mm. Carried over the filter window's mean age (60 ms for a
/// window of 5) that adds 0.07 mm to the filtered pose, against the 0.13 mm its own mean of 5
/// has; 5 poses (60 ms span) would add 0.3 mm. A longer window lags a change of speed more.
pub const TRACK_WINDOW: usize = 10;

/// A track needs this many poses before it estimates a twist: from two, the speed noise is
/// σ·√2 / 30 ms ≈ 14 mm/s, enough to smear the filter by half a millimetre.
pub const TRACK_MIN_POSES: usize = 3;

/// A track slower than this (m/s) and turning slower than [`TRACK_STILL_RAD_S`] says the
/// vehicle stands still: the twist is then exactly zero, and the lines are bit for bit those of
/// a static detector. 10 mm/s is about 9 σ of the estimate's noise (1.1 mm/s, see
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

/// The fitted poses of one station in time, and the vehicle twist they imply (a station is
/// fixed to the ground, so its apparent motion in base_link is the vehicle's, reversed).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Track {
    poses: VecDeque<(Duration, Pose)>,
    /// The station's latest scan was compensated with a nonzero twist.
    moving: bool,
    /// The twist the track had when motion started: its poses until then were not
    /// compensated, so they are dropped, and this stands in until there are enough new ones.
    seed: Option<Twist>,
}

impl Track {
    /// Adds a fitted station pose (in base_link at its scan's reference instant) seen at `now`;
    /// a pose after a gap longer than [`TRACK_MAX_AGE`] starts the track afresh.
    pub fn push(&mut self, pose: Pose, now: Duration) {
        if self
            .poses
            .back()
            .is_some_and(|(at, _)| now.abs_diff(*at) > TRACK_MAX_AGE || now <= *at)
        {
            self.poses.clear();
            self.seed = None;
        }
        if self.poses.len() == TRACK_WINDOW {
            self.poses.pop_front();
        }
        self.poses.push_back((now, pose));
    }

    /// The vehicle's twist by least squares over the track, when it holds at least
    /// [`TRACK_MIN_POSES`] and its newest is at most [`TRACK_MAX_AGE`] before `now`; exactly
    /// zero below [`TRACK_STILL_M_S`] and [`TRACK_STILL_RAD_S`].
    pub fn twist(&self, now: Duration) -> Option<Twist> {
        let &(tn, sn) = self.poses.back()?;
        if now.abs_diff(tn) > TRACK_MAX_AGE {
            return None;
        }
        if self.poses.len() < TRACK_MIN_POSES {
            return self.seed;
        }
        let sn_inv = sn.inverse();
        // S = V⁻¹·W for the fixed station W, so Sⱼ·Sₙ⁻¹ = Vⱼ⁻¹·Vₙ: the vehicle's motion from
        // scan j to the newest, whose logarithm grows linearly with the time between.
        let samples: Vec<(f64, Twist)> = self
            .poses
            .iter()
            .map(|&(t, s)| {
                let tau = (tn - t).as_secs_f64();
                let log = Twist::from_motion(&(s * sn_inv), 1.0).unwrap_or(Twist::ZERO);
                (tau, log)
            })
            .collect();
        let n = samples.len() as f64;
        let mean = |f: &dyn Fn(&(f64, Twist)) -> f64| samples.iter().map(f).sum::<f64>() / n;
        let tau_m = mean(&|s| s.0);
        let den: f64 = samples.iter().map(|s| (s.0 - tau_m).powi(2)).sum();
        if den <= 0.0 {
            return None;
        }
        let slope = |f: &dyn Fn(&Twist) -> f64| {
            let m = mean(&|s| f(&s.1));
            samples
                .iter()
                .map(|s| (s.0 - tau_m) * (f(&s.1) - m))
                .sum::<f64>()
                / den
        };
        let t = Twist {
            vx: slope(&|t| t.vx),
            vy: slope(&|t| t.vy),
            wz: slope(&|t| t.wz),
        };
        let still = t.vx.hypot(t.vy) < TRACK_STILL_M_S && t.wz.abs() < TRACK_STILL_RAD_S;
        Some(if still { Twist::ZERO } else { t })
    }

    /// Forgets the poses.
    pub fn clear(&mut self) {
        self.poses.clear();
        self.moving = false;
        self.seed = None;
    }

    /// Motion starts with `twist`: the poses so far (taken as standing still) are dropped,
    /// `twist` stands in until [`TRACK_MIN_POSES`] compensated ones are in.
    fn start_moving(&mut self, twist: Twist) {
        self.poses.clear();
        self.seed = Some(twist);
        self.moving = true;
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
    tape_report: TapeReport,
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
                    tape_report: TapeReport::default(),
                })
                .collect(),
            filters,
            odometry: VecDeque::with_capacity(ODOMETRY_SAMPLES),
            fusion_window: config.daemon.fusion_window,
            workspace: Workspace::default(),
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
                slot.tape_report = old.tape_report;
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
            TapeStatus::SelfCalibrated(slot.tape_report)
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
        let count = self.scanners.len();
        let slot = self
            .scanners
            .get_mut(scanner)
            .ok_or(PipelineError::UnknownScanner {
                index: scanner,
                count,
            })?;
        let (scan, timing) = match to_scan_timed(&slot.config.name, instance) {
            Ok(scan) => scan,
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
        det.scan_features_with(mount, &scan, &twist, &timing, ws, &mut features);
        let tape = if self.detector.params().tape_self_calibration {
            slot.tape.push(&self.detector.tape_samples(&features));
            slot.tape_report = slot.tape.report();
            features.tape = slot.tape.correction(&slot.tape_report);
            let o = &slot.tape_report.overall;
            TapeInUse {
                bias: if o.significant() { o.bias } else { 0.0 },
                std: o.usable().then_some(o.std),
            }
        } else {
            TapeInUse {
                bias: self.detector.params().tape_range_correction_m,
                std: None,
            }
        };
        slot.latest = Some((features, now));

        // This scan first, then every other scanner's features that are fresh.
        let mut used: Vec<usize> = vec![scanner];
        for (i, s) in self.scanners.iter().enumerate() {
            if i != scanner
                && let Some((_, at)) = &s.latest
                && at.abs_diff(now) <= self.fusion_window
            {
                used.push(i);
            }
        }
        let refs: Vec<&ScanFeatures> = used
            .iter()
            .filter_map(|&i| self.scanners[i].latest.as_ref().map(|(f, _)| f))
            .collect();
        let report = self.detector.fit_report_with(&refs, &mut self.workspace);
        let fits = &report.fits;
        // Cannot be out of bounds: `used[0]` is this scanner, whose features were stored above.
        let own = refs[0];

        let header = instance.header();
        let stations = self.detector.stations();
        let segments = own
            .faces
            .iter()
            .map(|f| FaceJson {
                code: f.code,
                from: json::point(f.from.x, f.from.y),
                to: json::point(f.to.x, f.to.y),
                points: f.points,
            })
            .collect();
        let markers: Vec<MarkerJson> = own
            .markers
            .iter()
            .filter_map(|m| {
                let station = stations.get(m.station)?;
                Some(MarkerJson {
                    station: station.name.clone(),
                    marker: station.markers.get(m.marker)?.name.clone(),
                    x: json::length(m.centre.x),
                    y: json::length(m.centre.y),
                    yaw: json::angle(m.yaw),
                })
            })
            .collect();

        let mut station_lines = Vec::new();
        for fit in fits.iter().filter(|f| f.scans.contains(&0)) {
            let Some(model) = stations.get(fit.station) else {
                continue;
            };
            let track = &mut self.tracks[fit.station];
            // The window's poses were taken as if standing still: carried with the new twist
            // they would be off by the smear they were never corrected for. Start afresh.
            let starting = !twist.is_zero() && !track.moving;
            if starting {
                self.filters[fit.station].reset();
                track.start_moving(twist);
            }
            track.moving = !twist.is_zero();
            let filtered = self.filters[fit.station].push_moving(fit.dock, now, &twist);
            let held = self.filters[fit.station].holding();
            // The filter holds the first pose after its reset back; the track takes it.
            if !held || starting {
                self.tracks[fit.station].push(fit.pose, now);
            }
            let scanners = fit
                .scans
                .iter()
                .filter_map(|&k| used.get(k))
                .map(|&i| self.scanners[i].config.name.clone())
                .collect();
            let mut line = station_json(model, fit, &filtered, scanners);
            line.held = held;
            line.motion = source;
            line.twist = TwistJson::from_twist(&twist);
            line.tape_bias = json::length(tape.bias);
            line.tape_bias_std = tape.std.map(json::length);
            station_lines.push(line);
        }

        let slot = &mut self.scanners[scanner];
        slot.counters.scans += 1;
        if !station_lines.is_empty() {
            slot.counters.with_station += 1;
        }
        Ok(DetectLine {
            scanner: slot.config.name.clone(),
            scan_number: header.scan_number,
            sequence: header.sequence,
            timestamp: json::device_timestamp(header.date_days, header.time_ms),
            segments,
            markers,
            stations: station_lines,
            pose_offset_s: json::round_to(timing.reference_s, POSE_OFFSET_QUANTUM_S),
            host_time: None,
        })
    }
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
        .filter_map(|t| Some((t.poses.back()?.0, t.len(), t.twist(now)?)))
        .max_by_key(|&(at, len, _)| (at, len))
        .map_or((MotionSource::None, Twist::ZERO), |(_, _, tw)| {
            (MotionSource::Track, tw)
        })
}

/// The station object of a detect line.
fn station_json(
    model: &dock_detect::StationModel,
    fit: &StationFit,
    filtered: &Pose,
    scanners: Vec<String>,
) -> StationJson {
    let c = correction(filtered);
    StationJson {
        station: model.name.clone(),
        markers: fit
            .markers
            .iter()
            .filter_map(|&m| model.markers.get(m).map(|m| m.name.clone()))
            .collect(),
        pose: PoseJson::from_pose(&fit.pose),
        rms: json::rms(fit.rms),
        points: fit.points,
        dock: PoseJson::from_pose(&fit.dock),
        dock_filtered: PoseJson::from_pose(filtered),
        correction: CorrectionJson::new(c.dx, c.dy, c.dyaw),
        scanners,
        held: false,
        motion: MotionSource::None,
        twist: TwistJson::default(),
        tape_bias: 0.0,
        tape_bias_std: None,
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
    let scan = to_scan(scanner, instance)?;
    // to_scan refuses an instance without derived values, so this is the period it used.
    let interbeam_us = instance.derived().map_or(0, |d| d.interbeam_period_us);
    let timing = SweepTiming::last_beam(scan.beams.len(), f64::from(interbeam_us) * 1e-6);
    Ok((scan, timing))
}

/// Decodes the beams of an instance into the detector's scan (scanner frame).
pub fn to_scan(scanner: &str, instance: &Instance<'_>) -> Result<Scan, PipelineError> {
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
    let beams = measurement
        .iter()
        .map(|b| Beam {
            range: f64::from(b.distance) * scale,
            reflectivity: b.reflectivity,
            valid: b.status.valid(),
            infinite: b.status.infinite(),
            glare: b.status.glare(),
            reflector: b.status.reflector(),
        })
        .collect();
    Ok(Scan {
        start_angle: sick_to_rad(derived.start_angle),
        resolution: (f64::from(derived.angular_resolution) / UNITS_PER_DEGREE).to_radians(),
        beams,
    })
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
            t.push(Pose::translation(x, 0.0), at);
        }
        t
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
