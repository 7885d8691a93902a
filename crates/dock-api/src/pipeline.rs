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
//! A station appears in a scanner's line only when that scan contributed faces to its fit: a
//! station seen by the rear scanner alone is reported on the rear scanner's lines, not again on
//! the front's, so its filter does not count the same faces twice.

use std::net::IpAddr;
use std::sync::Arc;
use std::time::Duration;

use dock_config::{Config, ScannerConfig};
use dock_detect::{
    Beam, Detector, DockFilter, ModelError, Pose, Scan, ScanFeatures, StationFit,
    TapeBiasEstimator, TapeReport, correction,
};
use sick_proto::Instance;
use sick_proto::angle::{UNITS_PER_DEGREE, sick_to_rad};

use crate::json::{self, CorrectionJson, DetectLine, FaceJson, MarkerJson, PoseJson, StationJson};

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
    fusion_window: Duration,
}

impl Pipeline {
    /// Builds the detector from the configuration (which the detector validates again).
    pub fn new(config: &Config) -> Result<Pipeline, PipelineError> {
        let detector = Detector::new(
            config.detector.clone(),
            config.bits,
            config.stations.clone(),
        )?;
        let filters = config
            .stations
            .iter()
            .map(|s| DockFilter::new(s.filter_window))
            .collect();
        Ok(Pipeline {
            detector: Arc::new(detector),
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
            fusion_window: config.daemon.fusion_window,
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
    /// instead). A scanner whose `source` is set takes only datagrams from that address; among
    /// several scanners on one port, one whose `source` matches wins over one without `source`.
    pub fn scanner_for(&self, dst_port: u16, src: IpAddr) -> Option<usize> {
        scanner_for(self.scanners.iter().map(|s| &s.config), dst_port, src)
    }

    /// Clears station `name`'s moving average; false if there is no such station.
    pub fn reset(&mut self, name: &str) -> bool {
        let Some(i) = self.detector.stations().iter().position(|s| s.name == name) else {
            return false;
        };
        self.filters[i].reset();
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
        let scan = match to_scan(&slot.config.name, instance) {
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
        let mut features = self.detector.scan_features(&slot.config.mount, &scan);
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
        let fits = self.detector.fit(&refs);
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
            let filtered = self.filters[fit.station].push(fit.dock, now);
            let held = self.filters[fit.station].holding();
            let scanners = fit
                .scans
                .iter()
                .filter_map(|&k| used.get(k))
                .map(|&i| self.scanners[i].config.name.clone())
                .collect();
            let mut line = station_json(model, fit, &filtered, scanners);
            line.held = held;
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
        })
    }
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
    src: IpAddr,
) -> Option<usize> {
    let mut fallback = None;
    for (i, s) in scanners.into_iter().enumerate() {
        if s.listen.port() != dst_port {
            continue;
        }
        match s.source {
            Some(want) if want == src => return Some(i),
            Some(_) => {}
            None => {
                fallback.get_or_insert(i);
            }
        }
    }
    fallback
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
