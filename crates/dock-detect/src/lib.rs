//! The dockd detector: scan → points → segments → coded faces → markers → station pose →
//! docking pose → correction.
//!
//! Pure: nalgebra and arithmetic only. No I/O, no clock, no threads, no serde on its types.
//!
//! ```text
//! Detector::scan_features(mount, scan) ─► ScanFeatures (points, segments, faces, markers)
//! Detector::fit(&[&front, &rear])      ─► StationFit (pose, rms, points, dock)
//!   (`scan_features_with`, `fit_report_with`: the same into a caller's reused [`Workspace`])
//! DockFilter::push(fit.dock)           ─► dock_filtered ─► correction()
//! ```
//!
//! Degenerate geometry is refused, never guessed: a direction is built with `Unit::try_new`
//! (`geometry::direction`), a line fit of one point or coincident points is `None`, parallel
//! lines have no intersection (`geometry::PARALLEL_EPS`), a marker whose faces are all parallel
//! (or a single face) is a `ModelError::Degenerate` at construction, and a station fit whose
//! faces leave a direction of the pose free (one face seen, or only parallel ones) is rejected
//! as `FitRejection::Degenerate` by the smallest eigenvalue of its scaled normal matrix
//! (`fit::DEGENERATE_EPS`). An empty or all-invalid scan yields no points and no station.

#![forbid(unsafe_code)]

pub mod code;
pub mod filter;
pub mod fit;
pub mod geometry;
pub mod marker;
pub mod model;
pub mod motion;
pub mod params;
pub mod points;
pub mod segment;
pub mod tape;
pub mod validate;

use nalgebra::Point2;

pub use code::{CodedFace, FaceAssignment, Threshold};
pub use filter::{Correction, DockFilter, correction};
pub use fit::{FitRejection, FitReport, StationFit};
pub use geometry::{Line, wrap_angle};
pub use marker::{MarkerObservation, ObservedFace};
pub use model::{Beam, FaceModel, MarkerModel, Mount, Pose, Scan, StationModel};
pub use motion::{SweepTiming, Twist};
pub use params::{DetectorParams, ReflectivityStatistic, ThresholdMode};
pub use points::ScanPoint;
pub use segment::Segment;
pub use tape::{TapeBiasEstimator, TapeCorrection, TapeEstimate, TapeReport, TapeSample};
pub use validate::{MAX_BITS, ModelError};

/// What was dropped, and why, at each stage of one scan.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DropCounts {
    /// Beams in the scan.
    pub beams: usize,
    /// Beams skipped for their status bits (not valid, infinite, glare).
    pub beams_status: usize,
    /// Beams skipped for a range that is not finite or outside the configured range.
    pub beams_range: usize,
    /// Segments found.
    pub segments: usize,
    /// Point runs too short to be a segment.
    pub short_runs: usize,
    /// Segments whose length matched no face.
    pub length_mismatch: usize,
    /// Faces of the right length whose bits could not be read (too few points per sub-face).
    pub undecodable: usize,
    /// Faces whose code is no model code (either reading).
    pub unknown_code: usize,
    /// Faces with a sub-face read too close to the threshold (`min_code_margin`).
    pub low_margin: usize,
    /// Faces whose 1 and 0 sub-faces differ too little (`min_bit_contrast`).
    pub low_contrast: usize,
    /// Candidate faces beyond `code::MAX_CANDIDATE_FACES`.
    pub over_limit: usize,
    /// Coded faces that fit no marker.
    pub unpaired: usize,
    /// Markers found.
    pub markers: usize,
}

/// Everything one scan yields, in base_link.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScanFeatures {
    /// The scanner's origin in base_link.
    pub scanner: Point2<f64>,
    /// The valid beams as points.
    pub points: Vec<ScanPoint>,
    /// Straight segments.
    pub segments: Vec<Segment>,
    /// Segments of a model face length with a model code.
    pub faces: Vec<CodedFace>,
    /// Markers found (each at most once).
    pub markers: Vec<MarkerObservation>,
    /// The threshold that decided the bits (`None` if no face was of a model length).
    pub threshold: Option<Threshold>,
    /// What was dropped.
    pub counts: DropCounts,
    /// What the station fit subtracts from tape points along their beams: the configured
    /// `tape_range_correction_m` unless the caller (the pipeline, with a
    /// [`tape::TapeBiasEstimator`]) sets a self-calibrated one.
    pub tape: TapeCorrection,
}

/// The detector: validated station models plus tuning.
#[derive(Clone, Debug)]
pub struct Detector {
    params: DetectorParams,
    bits: u32,
    stations: Vec<StationModel>,
    /// Distinct model face lengths, with the codes faces of that length carry.
    lengths: Vec<(f64, Vec<u32>)>,
    /// The stations' model face lines, for the fit.
    lines: fit::ModelLines,
}

/// The detector's work buffers, owned by its caller and reused from scan to scan: with one
/// workspace (the pipeline keeps one), [`Detector::scan_features_with`] and
/// [`Detector::fit_report_with`] allocate nothing once the buffers have grown to the largest
/// scan and fit seen. What a workspace held before never changes a result; one workspace
/// serves any detector and any scanner, one call at a time.
#[derive(Debug, Default)]
pub struct Workspace {
    /// The beams' directions, a table per scanner geometry (start angle, resolution, beams,
    /// mount) kept from scan to scan.
    directions: points::Directions,
    segment: segment::SegmentScratch,
    /// Length-filter candidates: (segment, model length), and their beam spacing.
    cands: Vec<(usize, f64)>,
    spacing: Vec<f64>,
    /// One sub-face's reflectivities.
    values: Vec<u8>,
    markers: marker::MarkerScratch,
    fit: fit::FitScratch,
    /// The tape-bias samples of a scan and their combination.
    tape: tape::TapeScratch,
}

/// Model face lengths closer than this (m) are the same length class for matching.
const SAME_LENGTH_M: f64 = 1e-9;

impl Detector {
    /// Validates `stations` and `params` (see [`ModelError`]) and builds the detector.
    pub fn new(
        params: DetectorParams,
        bits: u32,
        stations: Vec<StationModel>,
    ) -> Result<Detector, ModelError> {
        validate::validate_params(&params)?;
        validate::validate_stations(bits, &stations, params.angle_tol_deg, params.length_tol_m)?;
        let mut lengths: Vec<(f64, Vec<u32>)> = Vec::new();
        for f in stations
            .iter()
            .flat_map(|s| &s.markers)
            .flat_map(|m| &m.faces)
        {
            let l = f.length();
            match lengths
                .iter_mut()
                .find(|(x, _)| (x - l).abs() <= SAME_LENGTH_M)
            {
                Some((_, codes)) => {
                    if !codes.contains(&f.code) {
                        codes.push(f.code);
                    }
                }
                None => lengths.push((l, vec![f.code])),
            }
        }
        Ok(Detector {
            params,
            bits,
            lines: fit::model_lines(&stations),
            stations,
            lengths,
        })
    }

    /// The station models.
    pub fn stations(&self) -> &[StationModel] {
        &self.stations
    }

    /// Bits per face.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    /// The tuning.
    pub fn params(&self) -> &DetectorParams {
        &self.params
    }

    /// Points, segments, coded faces and markers of one scan from a scanner at `mount`.
    pub fn scan_features(&self, mount: &Mount, scan: &Scan) -> ScanFeatures {
        self.scan_features_moving(mount, scan, &Twist::ZERO, &SweepTiming::last_beam(0, 0.0))
    }

    /// [`Detector::scan_features`] of a scan taken while the vehicle drove `twist`: every point
    /// is first moved to base_link at the reference instant of `timing`
    /// ([`motion::compensate`]), so segments, faces, markers and fits all refer to that
    /// instant. A zero twist is exactly [`Detector::scan_features`].
    pub fn scan_features_moving(
        &self,
        mount: &Mount,
        scan: &Scan,
        twist: &Twist,
        timing: &SweepTiming,
    ) -> ScanFeatures {
        let mut out = ScanFeatures::default();
        let mut ws = Workspace::default();
        self.scan_features_with(mount, scan, twist, timing, &mut ws, &mut out);
        out
    }

    /// [`Detector::scan_features_moving`] into `out`, whose vectors are refilled (it holds
    /// this scan's features afterwards, whatever it held before), with the work buffers in
    /// `ws`: in steady state this allocates nothing.
    pub fn scan_features_with(
        &self,
        mount: &Mount,
        scan: &Scan,
        twist: &Twist,
        timing: &SweepTiming,
        ws: &mut Workspace,
        out: &mut ScanFeatures,
    ) {
        let p = &self.params;
        let points = &mut out.points;
        let bc = points::scan_points(p, mount, scan, &mut ws.directions, points);
        motion::compensate(points, twist, timing);
        let segments = &mut out.segments;
        let res = if scan.resolution.is_finite() {
            scan.resolution
        } else {
            0.0
        };
        let sc = segment::segment_with(p, points, res, segments, &mut ws.segment);
        let scanner = Point2::from(mount.pose.translation.vector);
        let mut counts = DropCounts {
            beams: bc.beams,
            beams_status: bc.status,
            beams_range: bc.range,
            segments: sc.segments,
            short_runs: sc.short,
            ..DropCounts::default()
        };

        // Length filter: (segment, model length, spacing).
        let (cands, spacing) = (&mut ws.cands, &mut ws.spacing);
        cands.clear();
        spacing.clear();
        for (i, s) in segments.iter().enumerate() {
            let sp = code::beam_spacing(s, &scanner, res);
            match self.matched_length(s, sp) {
                Some(l) if cands.len() < code::MAX_CANDIDATE_FACES => {
                    cands.push((i, l));
                    spacing.push(sp);
                }
                Some(_) => counts.over_limit += 1,
                None => counts.length_mismatch += 1,
            }
        }
        let threshold =
            (!cands.is_empty()).then(|| code::scan_threshold(p, points, cands, segments));
        let faces = &mut out.faces;
        faces.clear();
        if let Some(th) = threshold {
            for (&(si, l), &sp) in cands.iter().zip(spacing.iter()) {
                let seg = &segments[si];
                let reading = code::read_code(p, points, seg, l, self.bits, th, &mut ws.values);
                let Some(reading) = reading else {
                    counts.undecodable += 1;
                    continue;
                };
                if reading.margin < code::required_margin(p, th) {
                    counts.low_margin += 1;
                    continue;
                }
                if reading.split < code::required_split(p, th) {
                    counts.low_contrast += 1;
                    continue;
                }
                let codes = &self
                    .lengths
                    .iter()
                    .find(|(x, _)| *x == l)
                    .expect("l comes from lengths")
                    .1;
                let mut face = code::coded_face(si, seg, &reading, self.bits, l, sp);
                if codes.contains(&face.code) {
                    faces.push(face);
                } else if codes.contains(&face.reversed_code) {
                    face.flip();
                    faces.push(face);
                } else {
                    counts.unknown_code += 1;
                }
            }
        }
        let mc =
            marker::find_markers_with(p, &self.stations, faces, &mut ws.markers, &mut out.markers);
        counts.unpaired = mc.unpaired;
        counts.markers = mc.markers;
        out.scanner = scanner;
        out.threshold = threshold;
        out.counts = counts;
        out.tape = TapeCorrection::Fixed(p.tape_range_correction_m);
    }

    /// The model face length a segment of length `s.length` can be (beam spacing `sp` at
    /// its ends): the nearest within the length tolerance, `None` when none is.
    fn matched_length(&self, s: &segment::Segment, sp: f64) -> Option<f64> {
        let p = &self.params;
        self.lengths
            .iter()
            .map(|(l, _)| *l)
            .filter(|l| s.length <= l + p.length_tol_m && s.length >= l - 2.0 * sp - p.length_tol_m)
            .min_by(|a, b| {
                (s.length - (a - sp))
                    .abs()
                    .total_cmp(&(s.length - (b - sp)).abs())
            })
    }

    /// The tape-bias samples of this scan's paired mixed-code faces (see [`tape`]).
    pub fn tape_samples(&self, features: &ScanFeatures) -> Vec<tape::TapeSample> {
        tape::scan_samples(features, self.bits, &|r| self.params.sigma_at(r))
    }

    /// [`Detector::tape_samples`] with the work buffers of `ws`, where the samples stay until
    /// its next use: in steady state this allocates nothing.
    pub fn tape_samples_with<'w>(
        &self,
        features: &ScanFeatures,
        ws: &'w mut Workspace,
    ) -> &'w [tape::TapeSample] {
        tape::scan_samples_with(
            features,
            self.bits,
            &|r| self.params.sigma_at(r),
            &mut ws.tape,
        );
        &ws.tape.samples
    }

    /// One least-squares station pose per station seen in `features` (scans of several
    /// scanners at once, all in base_link).
    pub fn fit(&self, features: &[&ScanFeatures]) -> Vec<StationFit> {
        self.fit_report(features).fits
    }

    /// [`Detector::fit`] plus the reasons stations seen were rejected.
    pub fn fit_report(&self, features: &[&ScanFeatures]) -> FitReport {
        let mut ws = Workspace::default();
        self.fit_report_with(features, &mut ws);
        std::mem::take(&mut ws.fit.report)
    }

    /// [`Detector::fit_report`] with the work buffers in `ws`; the report lives in `ws` until
    /// its next fit (which reuses the vectors of this one's fits): in steady state this
    /// allocates nothing.
    pub fn fit_report_with<'w>(
        &self,
        features: &[&ScanFeatures],
        ws: &'w mut Workspace,
    ) -> &'w FitReport {
        fit::fit_with(
            &self.params,
            &self.stations,
            &self.lines,
            features,
            &mut ws.fit,
        )
    }
}
