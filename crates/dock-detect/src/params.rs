//! All tuning of the detector in one plain struct (numbers, bools and enums only), so the
//! configuration can expose each field as a key. Defaults are measured on the synthetic
//! generator (see `docs/accuracy.md`) and hold for the microScan3 noise figures.

/// Which number stands for a sub-face's reflectivity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ReflectivityStatistic {
    /// The paper's: mean of the three most frequent reflectivity values of the sub-face.
    ModeMean,
    /// The median of the sub-face's reflectivities (robust to a few stray beams).
    #[default]
    Median,
}

/// How a sub-face's statistic becomes a bit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ThresholdMode {
    /// Compare with the fixed [`DetectorParams::reflectivity_threshold`] (the paper's way;
    /// device-specific).
    Fixed,
    /// A bit is 1 when at least half the sub-face's beams carry the device's reflector bit.
    ReflectorBit,
    /// Otsu's threshold per scan, over the points of all faces of a model length (then over
    /// all points of the scan), accepted only with enough contrast; without contrast every
    /// sub-face is decided by the reflector bit. Independent of the reflectivity scale.
    #[default]
    Adaptive,
}

/// Detector tuning. Lengths in metres, angles in degrees (`_deg`), reflectivities in the
/// device's raw units.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectorParams {
    /// Beams nearer than this are ignored (m): the scanner's own housing and dust.
    pub min_range_m: f64,
    /// Beams farther than this are ignored (m): beyond any marker's readable range.
    pub max_range_m: f64,
    /// Range noise σ at zero range (m), the scanner's data sheet figure (microScan3: 2.5 mm).
    pub noise_sigma_m: f64,
    /// Range noise σ growth per metre of range (m/m; microScan3: 0.5 mm per m).
    pub noise_sigma_per_m: f64,
    /// Range bias reflective tape may add (m, sick_safetyscanners #67); thresholds that decide
    /// "is this still one straight face" allow for it so tape/paper edges do not split a face.
    pub tape_bias_m: f64,
    /// Range the device adds on reflective tape (m): subtracted, along the beam, from every
    /// tape point used in the station fit. 0 = no correction. Measure it once per device and
    /// tape (see `docs/markers.md`); the fit cannot see this offset by itself.
    pub tape_range_correction_m: f64,
    /// Measure the tape bias from the mixed-code faces (codes with both 0 and 1 bits) and
    /// subtract it from tape points in the station fit (see `tape`). The configuration turns
    /// it off when `tape_range_correction_m` is given: a measured value wins.
    pub tape_self_calibration: bool,
    /// Breakpoint detector: the smallest surface-to-beam angle still seen as one surface
    /// (deg, Borges & Aldon's λ). Larger breaks more eagerly.
    pub break_lambda_deg: f64,
    /// Breakpoint detector: noise multiple added to the adaptive jump threshold.
    pub break_sigma_k: f64,
    /// Never join neighbours further apart than this many beams (invalid beams between).
    pub max_gap_beams: usize,
    /// IEPF: a run is split where a point lies farther than this from the chord (m), at least.
    pub split_min_m: f64,
    /// IEPF: or farther than this many range-noise σ (plus `tape_bias_m`), whichever is larger.
    pub split_sigma_k: f64,
    /// Segments with fewer points are dropped.
    pub min_segment_points: usize,
    /// A segment matches a face length when |observed − model| ≤ this plus the beam spacing
    /// allowance (m).
    pub length_tol_m: f64,
    /// Fraction of a sub-face length ignored at each sub-face boundary when reading bits.
    pub subface_guard: f64,
    /// A sub-face with fewer points in its guarded span cannot be read.
    pub min_subface_points: usize,
    /// The per-sub-face statistic.
    pub statistic: ReflectivityStatistic,
    /// How statistics become bits.
    pub threshold_mode: ThresholdMode,
    /// Fixed threshold for [`ThresholdMode::Fixed`]: statistic above it reads 1 (raw units).
    pub reflectivity_threshold: f64,
    /// Adaptive: Otsu's separability η = σ²_between / σ²_total (0..1) needed to trust a
    /// threshold; one Gaussian class gives η ≈ 0.64, tape against paper > 0.9.
    pub min_separability: f64,
    /// Adaptive: the two classes' means must differ by at least this (raw units).
    pub min_contrast: f64,
    /// A face counts as coded only if every sub-face's statistic is at least this fraction of
    /// half the tape/paper separation away from the threshold (0..1): bits decided at the
    /// threshold are guesses, and a guessed code can make a false marker. Off (0) by default:
    /// tape seen at grazing incidence (a docked vehicle's view of the front faces) reads with
    /// margins of 0.1–0.2 and would be lost; see docs/accuracy.md.
    pub min_code_margin: f64,
    /// A face that reads both bit values counts as coded only if its dimmest 1 sub-face
    /// outshines its brightest 0 sub-face by this fraction of the tape/paper separation
    /// (0..1). Both ends of that comparison lie on one face, at one range and incidence, so
    /// tape that dims at grazing incidence still passes, while an all-tape face whose bits
    /// straddle the threshold (a taped box corner seen obliquely) does not; see
    /// docs/accuracy.md.
    pub min_bit_contrast: f64,
    /// Markers: largest difference between observed and model corner angle (deg).
    pub angle_tol_deg: f64,
    /// Markers: largest distance of an observed face end from where the model puts it (m),
    /// beyond the beam spacing allowance; catches gaps at corners.
    pub corner_tol_m: f64,
    /// Station: two markers' centres may disagree with the model's spacing by this (m).
    pub marker_spacing_tol_m: f64,
    /// Station: two markers' yaws may disagree by this (deg).
    pub marker_yaw_tol_deg: f64,
    /// Station fit: Gauss-Newton iterations at most (per round; two rounds).
    pub max_iterations: usize,
    /// Station fit: points farther than this many σ from their face are dropped after the
    /// first round.
    pub outlier_sigma_k: f64,
    /// Station fit: a fit with RMS residual above this is rejected (m).
    pub max_rms_m: f64,
    /// Station fit: a fit with fewer points is rejected.
    pub min_fit_points: usize,
    /// Motion: estimate the vehicle's twist from the station track (consecutive fitted poses)
    /// when no fresh odometry is pushed. Off, only odometry moves the beams (else none); the
    /// pipeline (`dock-api`) reads it, the detector does not.
    pub motion_track: bool,
    /// Marker health: a face whose bits read, on average over its last
    /// `marker_health_window` detections, with less margin than this is `degraded` (the
    /// margin as a fraction of half the tape/paper contrast; the detector refuses a face at 0).
    /// The pipeline's caller (dockd) reads it, the detector does not; see docs/markers.md.
    pub marker_degraded_margin: f64,
    /// Marker health: detections each face's mean margin runs over.
    pub marker_health_window: usize,
    /// Marker health: a marker read before and missing from this many consecutive detections
    /// of its station is `unreadable`.
    pub marker_unreadable_after: usize,
}

impl Default for DetectorParams {
    fn default() -> Self {
        DetectorParams {
            min_range_m: 0.05,
            max_range_m: 30.0,
            noise_sigma_m: 0.0025,
            noise_sigma_per_m: 0.0005,
            tape_bias_m: 0.006,
            tape_range_correction_m: 0.0,
            tape_self_calibration: true,
            break_lambda_deg: 10.0,
            break_sigma_k: 3.0,
            max_gap_beams: 4,
            split_min_m: 0.015,
            split_sigma_k: 4.0,
            min_segment_points: 6,
            length_tol_m: 0.02,
            subface_guard: 0.15,
            min_subface_points: 2,
            statistic: ReflectivityStatistic::Median,
            threshold_mode: ThresholdMode::Adaptive,
            reflectivity_threshold: 128.0,
            min_separability: 0.8,
            min_contrast: 10.0,
            min_code_margin: 0.0,
            min_bit_contrast: 0.5,
            angle_tol_deg: 8.0,
            corner_tol_m: 0.02,
            marker_spacing_tol_m: 0.03,
            marker_yaw_tol_deg: 5.0,
            max_iterations: 10,
            outlier_sigma_k: 4.0,
            max_rms_m: 0.01,
            min_fit_points: 12,
            motion_track: true,
            marker_degraded_margin: 0.25,
            marker_health_window: 16,
            marker_unreadable_after: 30,
        }
    }
}

impl DetectorParams {
    /// Range noise σ at range `r` (m).
    pub fn sigma_at(&self, r: f64) -> f64 {
        self.noise_sigma_m + self.noise_sigma_per_m * r.max(0.0)
    }
}
