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

mod decode;
mod fill;
mod track;

pub use decode::{
    PipelineError, scanner_for, to_scan, to_scan_into, to_scan_timed, to_scan_timed_into,
};
pub use fill::SPARE_OBJECTS;
pub use track::{
    DISAGREE_M_S, DISAGREE_MIN_POSES, DISAGREE_RAD_S, ODOMETRY_FRESH, ODOMETRY_SAMPLES, PoseSigma,
    RestartCounts, SIGMA_FLOOR_M, SIGMA_FLOOR_RAD, TRACK_CHECK_POSES, TRACK_GATE_SIGMAS,
    TRACK_MAX_AGE, TRACK_MIN_POSES, TRACK_MIN_POSES_RESTARTED, TRACK_SIGNIFICANCE, TRACK_STILL_M_S,
    TRACK_STILL_RAD_S, TRACK_TAPE_CHANGE_M, TRACK_WINDOW, Track, TrackFit, within_limits,
};

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dock_config::VehicleConfig;
use dock_config::{Config, MAX_SCANNERS, ScannerConfig};
use dock_detect::{
    Detector, DockFilter, Scan, ScanFeatures, StationFit, SweepTiming, TapeBiasEstimator,
    TapeReport, Twist, Workspace,
};
use sick_proto::Instance;

use crate::json::{self, DetectLine, MotionSource, MotionState, RestartReason, TwistJson};
use crate::prelude::TwistJsonExt;
use fill::{Spare, fill_faces_and_markers, fill_station, retire, set};
use track::{pose_instant_ns, vehicle_twist};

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
    /// The vehicle's limits: no motion beyond them is used.
    vehicle: VehicleConfig,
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
            vehicle: config.vehicle,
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

    /// Station `index`'s track restarts so far, per reason, and the times fresh odometry
    /// began to disagree with its poses.
    pub fn motion_counters(&self, index: usize) -> Option<MotionCounters> {
        let t = self.tracks.get(index)?;
        Some(MotionCounters {
            restarts: t.restarts(),
            disagreements: t.disagreements(),
        })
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
        let timing = self.decode(scanner, instance)?;
        let track_on = self.detector.params().motion_track;
        let limits = self.vehicle;
        let tracks = track_on.then_some(&mut self.tracks[..]);
        let (source, mut twist) = vehicle_twist(&self.odometry, tracks, now, &limits);
        let mut features = self.scanners[scanner]
            .latest
            .take()
            .map(|(f, _)| f)
            .unwrap_or_default();
        let header = instance.header();
        // While a station's motion is unknown (its track restarted and is not significant
        // again), its faces are smeared by a motion nobody knows: the tape self-calibration
        // does not learn from them.
        let known = !self.tracks.iter().any(|t| t.restart_reason(now).is_some());
        let mut tape = self.detect(scanner, &twist, &timing, known, &mut features);
        let mut rejected = 0;
        self.fuse(scanner, now);
        if source == MotionSource::Track && !twist.is_zero() {
            // A twist whose own scan the check rejects is not kept alive: the scan is detected
            // again standing still, and only that version feeds the track and the tape.
            rejected = self.rejected(scanner, &features, header, &timing, tape.bias);
            if rejected != 0 {
                twist = Twist::ZERO;
                tape = self.detect(scanner, &twist, &timing, false, &mut features);
            }
        }
        if !twist.is_zero() {
            let slot = &mut self.scanners[scanner];
            if self.detector.params().tape_self_calibration {
                let ws = &mut self.workspace;
                slot.tape
                    .push(self.detector.tape_samples_with(&features, ws));
            }
        }
        let motion = ScanMotion {
            source,
            twist,
            rejected,
            track_on,
        };
        let n = self.stations_into(
            scanner, &features, header, &timing, &motion, &tape, now, line,
        );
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

    /// Decodes scanner `scanner`'s instance into the pipeline's scan buffer, counting a
    /// refusal.
    fn decode(
        &mut self,
        scanner: usize,
        instance: &Instance<'_>,
    ) -> Result<SweepTiming, PipelineError> {
        let count = self.scanners.len();
        let slot = self
            .scanners
            .get_mut(scanner)
            .ok_or(PipelineError::UnknownScanner {
                index: scanner,
                count,
            })?;
        to_scan_timed_into(&slot.config.name, instance, &mut self.scan).inspect_err(|e| match e {
            PipelineError::NoDerivedValues { .. } => slot.counters.no_derived_values += 1,
            PipelineError::NoMeasurement { .. } => slot.counters.no_measurement += 1,
            _ => slot.counters.bad_derived_values += 1,
        })
    }

    /// The decoded scan's features with `twist`, into `features`, and the tape correction
    /// they take. Standing still the scan's tape samples join the estimator first when it may
    /// `learn` from them (the correction includes them); moving, the correction is the
    /// estimator's before this scan and the caller adds the samples once the scan's version is
    /// settled.
    fn detect(
        &mut self,
        scanner: usize,
        twist: &Twist,
        timing: &SweepTiming,
        learn: bool,
        features: &mut ScanFeatures,
    ) -> TapeInUse {
        let slot = &mut self.scanners[scanner];
        let (det, ws) = (&self.detector, &mut self.workspace);
        det.scan_features_with(&slot.config.mount, &self.scan, twist, timing, ws, features);
        if !det.params().tape_self_calibration {
            return TapeInUse {
                bias: det.params().tape_range_correction_m,
                std: None,
            };
        }
        if twist.is_zero() && learn {
            slot.tape.push(det.tape_samples_with(features, ws));
        }
        let report = slot.tape.report();
        features.tape = slot.tape.correction(&report);
        let o = &report.overall;
        TapeInUse {
            bias: if o.significant() { o.bias } else { 0.0 },
            std: o.usable().then_some(o.std),
        }
    }

    /// Fits the stations in `features` (scanner `scanner`'s) fused with every other
    /// scanner's fresh features (`self.used` names them, this scan's first).
    fn fit<'w>(
        detector: &Detector,
        ws: &'w mut Workspace,
        scanners: &[Slot],
        used: &[usize],
        features: &ScanFeatures,
    ) -> &'w [StationFit] {
        // On the stack for any configuration the loader accepts (at most MAX_SCANNERS).
        let mut on_stack = [features; MAX_SCANNERS];
        let mut spilled = Vec::new();
        let others = used[1..]
            .iter()
            .filter_map(|&i| scanners[i].latest.as_ref().map(|(f, _)| f));
        let refs: &[&ScanFeatures] = if used.len() <= MAX_SCANNERS {
            let mut n = 1;
            for (r, f) in on_stack[1..].iter_mut().zip(others) {
                *r = f;
                n += 1;
            }
            &on_stack[..n]
        } else {
            spilled.push(features);
            spilled.extend(others);
            &spilled
        };
        &detector.fit_report_with(refs, ws).fits
    }

    /// Sets `self.used` to scanner `scanner` and every other scanner whose features are
    /// fresh at `now`.
    fn fuse(&mut self, scanner: usize, now: Duration) {
        self.used.clear();
        self.used.push(scanner);
        for (i, s) in self.scanners.iter().enumerate() {
            if i != scanner
                && let Some((_, at)) = &s.latest
                && at.abs_diff(now) <= self.fusion_window
            {
                self.used.push(i);
            }
        }
    }

    /// The stations (a bit per station index, below 64) whose track's check rejects this
    /// scan's fitted pose (of the scan compensated, with tape correction `tape`).
    fn rejected(
        &mut self,
        scanner: usize,
        features: &ScanFeatures,
        header: &sick_proto::DataHeader,
        timing: &SweepTiming,
        tape: f64,
    ) -> u64 {
        let fits = Self::fit(
            &self.detector,
            &mut self.workspace,
            &self.scanners,
            &self.used,
            features,
        );
        let mount = &self.scanners[scanner].config.mount;
        let mut rejected = 0u64;
        for fit in fits
            .iter()
            .filter(|f| f.scans.contains(&0) && f.station < 64)
        {
            let instant = pose_instant_ns(header, timing, true, &self.scan, mount, fit);
            let own = TrackFit {
                pose: fit.pose,
                sigma: PoseSigma::of(fit),
                tape,
            };
            let track = &self.tracks[fit.station];
            // Compensated poses are compared with compensated ones only (`Track::comparable`).
            if track.comparable(true)
                && track.check(&own, scanner, instant, &self.vehicle).is_some()
            {
                rejected |= 1 << fit.station;
            }
        }
        rejected
    }

    /// Fits this scan's stations, checks each against its track (restarting it on a pose it
    /// cannot explain), pushes it into the track and the filter, and fills the line's station
    /// objects and faces; returns the number of stations.
    #[allow(clippy::too_many_arguments)]
    fn stations_into(
        &mut self,
        scanner: usize,
        features: &ScanFeatures,
        header: &sick_proto::DataHeader,
        timing: &SweepTiming,
        motion: &ScanMotion,
        tape: &TapeInUse,
        now: Duration,
        line: &mut DetectLine,
    ) -> usize {
        self.fuse(scanner, now);
        let fits = Self::fit(
            &self.detector,
            &mut self.workspace,
            &self.scanners,
            &self.used,
            features,
        );
        let stations = self.detector.stations();
        fill_faces_and_markers(line, features, stations, &mut self.spare.markers);
        let twist = motion.twist;
        let compensated = !twist.is_zero();
        let mut n = 0;
        for fit in fits.iter().filter(|f| f.scans.contains(&0)) {
            let Some(model) = stations.get(fit.station) else {
                continue;
            };
            let mount = &self.scanners[scanner].config.mount;
            let instant = pose_instant_ns(header, timing, compensated, &self.scan, mount, fit);
            let own = TrackFit {
                pose: fit.pose,
                sigma: PoseSigma::of(fit),
                tape: tape.bias,
            };
            let at = (now, scanner, instant);
            let forced = fit.station < 64 && motion.rejected & (1 << fit.station) != 0;
            let pair = (
                &mut self.tracks[fit.station],
                &mut self.filters[fit.station],
            );
            let m = follow(pair, &self.vehicle, &own, fit.dock, at, motion, forced);
            let filtered = if m.smoothed {
                m.filtered * model.dock
            } else {
                m.filtered
            };
            let scanners = fit
                .scans
                .iter()
                .filter_map(|&k| self.used.get(k))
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
            st.held = m.held;
            st.motion = motion.source;
            st.twist = TwistJson::from_twist(&twist);
            st.tape_bias = json::length(tape.bias);
            st.tape_bias_std = tape.std.map(json::length);
            st.motion_state = m.state;
            st.motion_restart_reason = m.reason.filter(|_| m.state == MotionState::Restarted);
            st.motion_restarts = m.restarts;
            st.motion_disagrees = m.disagrees;
        }
        retire(&mut line.stations, n, &mut self.spare.stations);
        n
    }
}

/// A station's new fit `own` (docking pose `dock`) of a scan at `at` (`now`, scanner, the
/// pose's instant) detected with `motion`: checks it against the station's track (restarting
/// the track and the filter on a pose it cannot explain, or when `forced`: the scan's first
/// version was rejected), pushes it into the track and the filter, and says what the station
/// reports.
fn follow(
    (track, filter): (&mut Track, &mut DockFilter),
    limits: &VehicleConfig,
    own: &TrackFit,
    dock: dock_detect::Pose,
    (now, scanner, instant): (Duration, usize, i64),
    motion: &ScanMotion,
    forced: bool,
) -> StationMotion {
    let compensated = !motion.twist.is_zero();
    let state = track.state(now, motion.source, motion.track_on);
    track.forget_other_tape(own.tape);
    let checked = (motion.track_on || motion.source == MotionSource::Odometry)
        && track.comparable(compensated);
    let verdict = checked
        .then(|| track.check(own, scanner, instant, limits))
        .flatten()
        .or(forced.then_some(RestartReason::Change));
    let pending = track.replace_pending(None);
    match (verdict, pending) {
        // Back on the track from before a restart: the pose that restarted it was a single
        // wrong fit, and never entered the filter.
        (Some(_), Some(_)) if !forced && track.restore_if_fits(own, scanner, instant, limits) => {}
        (Some(reason), _) => {
            // The track restarts from this pose; the filter keeps its window until the next
            // scan confirms the change, and reports its mean meanwhile (held).
            track.restart(reason);
            track.replace_pending(Some((dock, now)));
            track.push_fit(own, now, scanner, instant);
            track.note_compensated(compensated);
            return StationMotion {
                filtered: filter.mean().unwrap_or(dock),
                smoothed: false,
                held: true,
                state: MotionState::Restarted,
                reason: Some(reason),
                restarts: track.restarts().total(),
                disagrees: false,
            };
        }
        // Confirmed: the filter restarts from the two poses after the change.
        (None, Some((first, at))) => {
            filter.reset();
            filter.push_moving(first, at, &Twist::ZERO);
        }
        (None, None) => {}
    }
    // The window's poses were taken as if standing still: carried with the new twist
    // they would be off by the smear they were never corrected for. Start afresh (the
    // track keeps them: their instants are those of their smeared beams).
    let starting = compensated && !track.moving;
    if starting {
        filter.reset();
    }
    track.moving = compensated;
    let filtered = filter.push_moving(dock, now, &motion.twist);
    let held = filter.holding();
    // The filter holds the first pose after its reset back; the track takes it.
    if !held || starting {
        track.push_fit(own, now, scanner, instant);
        track.note_compensated(compensated);
    }
    // Moving by the track's own twist, the filtered pose is the track's constant-velocity
    // estimate of the station at this scan's instant.
    let smoothed = (motion.source == MotionSource::Track && compensated && !held)
        .then(|| track.smoothed(now))
        .flatten();
    StationMotion {
        filtered: smoothed.unwrap_or(filtered),
        smoothed: smoothed.is_some(),
        held,
        state,
        reason: track.restart_reason(now),
        restarts: track.restarts().total(),
        disagrees: motion.source == MotionSource::Odometry
            && track.disagrees_with(&motion.twist, limits),
    }
}

/// What [`follow`] says about a station.
struct StationMotion {
    /// The filtered docking pose, or (`smoothed`) the track's station pose.
    filtered: dock_detect::Pose,
    smoothed: bool,
    held: bool,
    state: MotionState,
    reason: Option<RestartReason>,
    restarts: u64,
    disagrees: bool,
}

/// What a station's track did (see [`Pipeline::motion_counters`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MotionCounters {
    /// Restarts, per reason.
    pub restarts: RestartCounts,
    /// Times fresh odometry began to disagree with the station's poses.
    pub disagreements: u64,
}

/// The motion a scan was detected with.
struct ScanMotion {
    source: MotionSource,
    twist: Twist,
    /// Stations whose check rejected the scan's first, compensated version (a bit each).
    rejected: u64,
    track_on: bool,
}

/// `pose_offset_s` is written to the microsecond, the resolution of the interbeam period.
pub const POSE_OFFSET_QUANTUM_S: f64 = 1e-6;

/// The tape correction a scan's fit used, as its station objects report it.
struct TapeInUse {
    bias: f64,
    std: Option<f64>,
}
