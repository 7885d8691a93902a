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
    ODOMETRY_FRESH, ODOMETRY_SAMPLES, TRACK_MAX_AGE, TRACK_MIN_POSES, TRACK_SIGNIFICANCE,
    TRACK_STILL_M_S, TRACK_STILL_RAD_S, TRACK_WINDOW, Track,
};

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use dock_config::{Config, MAX_SCANNERS, ScannerConfig};
use dock_detect::{
    Detector, DockFilter, Scan, ScanFeatures, TapeBiasEstimator, TapeReport, Twist, Workspace,
};
use sick_proto::Instance;

use crate::json::{self, DetectLine, TwistJson};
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

/// `pose_offset_s` is written to the microsecond, the resolution of the interbeam period.
pub const POSE_OFFSET_QUANTUM_S: f64 = 1e-6;

/// The tape correction a scan's fit used, as its station objects report it.
struct TapeInUse {
    bias: f64,
    std: Option<f64>,
}
